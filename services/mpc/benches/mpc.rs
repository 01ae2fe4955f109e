//! `cargo bench --bench mpc`: the cost of one human-motion-planner period — the HMP rollout
//! sensitivity (CNN, batched in lockstep) and the convex subproblem solved by Clarabel — next to the
//! full-horizon TCN stream forecast (the peer the choice of linearisation is made against), same run;
//! then both planners per period over closed-loop runs with the simulator as the plant (simulated).

#[path = "closed_loop/mod.rs"]
mod closed_loop;

use std::ops::Range;
use std::path::Path;

use bvip_bench::{Report, mean_std, summarize, time_us};
use bvip_models::contract::Task;
use bvip_models::{Architecture, OnlinePredictor};
use bvip_mpc::human::{HumanProblem, HumanWeights, OpenSpace, block_ranges, build, plan_from};
use bvip_mpc::qp::{SolveLimits, solve_in};
use bvip_types::{Point2, Vector2};

const M: usize = bvip_msgs::defaults::HUMAN_HORIZON_STEPS;
const BLOCKS: usize = 5;
/// Longest closed-loop run, simulated s (the straight track is 17 m: the slowest volunteer needs more).
const CLOSED_LOOP_S: f64 = 40.0;

fn warmed(arch: Architecture) -> OnlinePredictor {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../onnx/models");
    let mut p = OnlinePredictor::load(&dir, Task::Hmp, arch).expect("model");
    for k in 0..p.needed() {
        let t = k as f32 * 0.02;
        p.push(&[0.8 + 0.1 * t.sin(), 0.05 * t.cos(), -6.0, 0.5])
            .unwrap();
    }
    p
}

fn main() {
    let mut report = Report::new("mpc");
    let cnn = warmed(Architecture::Cnn);
    let tcn = warmed(Architecture::Tcn);
    let ranges: Vec<Range<usize>> = block_ranges(M - 1, BLOCKS);
    let exo: Vec<f32> = std::iter::repeat_n([-6.0f32, 0.5], M - 1)
        .flatten()
        .collect();
    let sens = time_us(300, || {
        cnn.sensitivity(&exo, M, &[0, 1], &ranges).unwrap();
    });
    report.set_summary("hmp_cnn_sensitivity_us", &sens);
    // Peer: one nominal rollout. Every perturbed rollout in full would cost 1 + 2B of them; the
    // causal lockstep batch runs each from where its block starts.
    let rollout = time_us(300, || {
        cnn.rollout(&exo, M).unwrap();
    });
    report.set_summary("hmp_cnn_rollout_us", &rollout);
    report.set("hmp_cnn_sensitivity_over_rollout", sens.p50 / rollout.p50);
    let tcn_forecast = time_us(50, || {
        tcn.rollout(&exo, M).unwrap();
    });
    report.set_summary("hmp_tcn_forecast_us", &tcn_forecast);
    let tcn_lin = time_us(200, || {
        tcn.linearise().unwrap();
    });
    report.set_summary("hmp_tcn_linearise_us", &tcn_lin);

    let s = cnn.sensitivity(&exo, M, &[0, 1], &ranges).unwrap();
    let waypoints: Vec<Point2> = (1..=M).map(|k| Point2::new(0.02 * k as f64, 0.0)).collect();
    let nominal = vec![Vector2::new(6.0, -0.5); BLOCKS];
    let offsets = vec![Vector2::new(1.2, -0.1); BLOCKS];
    let leads: Vec<Point2> = waypoints
        .iter()
        .map(|w| w + Vector2::new(1.2, 0.0))
        .collect();
    let problem = HumanProblem {
        position: Point2::origin(),
        waypoints: &waypoints,
        leads: &leads,
        force_now: Vector2::new(6.0, -0.5),
        offset_now: Vector2::new(1.2, -0.1),
        nominal_force: &nominal,
        nominal_offset: &offsets,
        velocities: &s.nominal,
        jacobian: &s.jacobian,
        step_s: 0.02,
    };
    let weights = HumanWeights::default();
    let limits = SolveLimits {
        max_iter: 50,
        time_limit_s: 0.01,
    };
    let mut slot = None;
    let mut failures = 0u64;
    let solve = time_us(500, || {
        let (cost, rows) = build(&problem, &weights, &OpenSpace);
        match solve_in(&mut slot, &cost, &rows, limits) {
            Ok(x) => {
                std::hint::black_box(plan_from(&problem, &x.x));
            }
            Err(_) => failures += 1,
        }
    });
    report.set_summary("human_subproblem_us", &solve);
    report.set("human_subproblem_failures", failures);
    let (cost, rows) = build(&problem, &weights, &OpenSpace);
    report.set("human_subproblem_variables", cost.q.len() as u64);
    report.set("human_subproblem_rows", rows.len() as u64);
    let period = sens.p50 + solve.p50;
    report.set("human_period_cnn_us_p50", period);
    report.set("tcn_forecast_over_cnn_period", tcn_forecast.p50 / period);
    println!("mpc benchmark (horizon {M} steps, {BLOCKS} blocks; µs)");
    println!(
        "HMP CNN rollout sensitivity (1 + {} perturbed rollouts, causal lockstep batch): p50 {:8.1} p99 {:8.1} = {:.2}x one rollout (p50 {:8.1})",
        2 * BLOCKS,
        sens.p50,
        sens.p99,
        sens.p50 / rollout.p50,
        rollout.p50
    );
    println!(
        "human subproblem ({} variables, {} rows) build + Clarabel: p50 {:8.1} p99 {:8.1} ({failures} failures)",
        cost.q.len(),
        rows.len(),
        solve.p50,
        solve.p99
    );
    println!(
        "peer: HMP TCN one forecast of {M} steps p50 {:8.1} p99 {:8.1}; TCN linearisation p50 {:8.1}",
        tcn_forecast.p50, tcn_forecast.p99, tcn_lin.p50
    );
    println!(
        "one CNN human-planner period p50 {period:8.1} µs = {:.2}x one TCN forecast",
        period / tcn_forecast.p50
    );

    // Closed loop: the slowest, a middle and the fastest volunteer on the straight and the turning
    // track, each for at most CLOSED_LOOP_S simulated seconds.
    let mut people = bvip_sim::population::volunteers();
    people.sort_by(|a, b| a.comfortable_speed_mps.total_cmp(&b.comfortable_speed_mps));
    let chosen = [
        people[0].clone(),
        people[people.len() / 2 - 1].clone(),
        people[people.len() - 1].clone(),
    ];
    let (mut periods, mut human, mut robot) = (Vec::new(), Vec::new(), Vec::new());
    let (mut prepares, mut ahead) = (Vec::new(), 0);
    let (mut human_iter, mut robot_iter) = (Vec::new(), Vec::new());
    let (mut fallbacks, mut stops, mut solved) = (0, 0, 0);
    let tracks = [closed_loop::straight(), closed_loop::turning()];
    // The default run the peer below repeats with sensitivities made afresh every period.
    let mut default_straight_medium = None;
    for (track, person) in tracks
        .iter()
        .flat_map(|t| chosen.iter().map(move |p| (t, p)))
    {
        let o = closed_loop::run(track, person, bvip_mpc::Config::default(), CLOSED_LOOP_S);
        let run = format!("closed_loop_{}_{}", track.name, person.id);
        // Progress along the path per second: the waypoints are re-anchored at the person every
        // period, so the distance to the first one says little; progress says whether they are led.
        let progress_mps = (o.remaining_m.0 - o.remaining_m.1) / o.time_s.max(1e-9);
        // `bvip up`'s guiding figures, from a loop that is not real time (no bus, no scheduling; only
        // the solver's wall-clock limit can make two runs differ):
        // robot-to-person distance and the person's median speed against their comfortable one.
        let (distance_mean_m, distance_std_m) = mean_std(&o.distance_m);
        let speed_ratio =
            summarize(&o.speed_mps).map_or(0.0, |s| s.p50) / person.comfortable_speed_mps;
        println!(
            "[simulated] closed loop, {} track, {} (comfortable {:.2} m/s): {:.0} s, reached {}, ended at ({:.2}, {:.2}) m, progress {progress_mps:.2} m/s along the path, {} solved / {} fallback / {} stop, {} collisions | distance {distance_mean_m:.2} ± {distance_std_m:.3} m, median speed {speed_ratio:.2} of comfortable",
            track.name,
            person.id,
            person.comfortable_speed_mps,
            o.time_s,
            o.reached,
            o.final_person.0,
            o.final_person.1,
            o.solved,
            o.fallbacks,
            o.stops,
            o.collisions
        );
        report.set(&format!("{run}_distance_mean_m"), distance_mean_m);
        report.set(&format!("{run}_distance_std_m"), distance_std_m);
        report.set(&format!("{run}_speed_ratio"), speed_ratio);
        report.set(&format!("{run}_progress_mps"), progress_mps);
        report.set(&format!("{run}_reached"), u64::from(o.reached));
        report.set(&format!("{run}_time_s"), o.time_s);
        report.set(&format!("{run}_collisions"), o.collisions);
        if track.name == tracks[0].name && person.id == chosen[1].id {
            default_straight_medium =
                Some((mean_std(&o.prepare_us).0, distance_std_m, speed_ratio));
        }
        periods.extend(o.period_us);
        prepares.extend(o.prepare_us);
        ahead += o.linearised_ahead;
        human.extend(o.human_solve_us);
        robot.extend(o.robot_solve_us);
        human_iter.extend(o.iterations.0);
        robot_iter.extend(o.iterations.1);
        fallbacks += o.fallbacks;
        stops += o.stops;
        solved += o.solved;
    }
    for (name, samples) in [
        ("closed_loop_period_us", &periods),
        ("closed_loop_prepare_us", &prepares),
        ("closed_loop_human_solve_us", &human),
        ("closed_loop_robot_solve_us", &robot),
        ("closed_loop_human_iterations", &human_iter),
        ("closed_loop_robot_iterations", &robot_iter),
    ] {
        if let Some(s) = summarize(samples) {
            report.set_summary(name, &s);
            println!(
                "{name}: p50 {:8.1} p99 {:8.1} max {:8.1} ({} periods)",
                s.p50, s.p99, s.max, s.count
            );
        }
    }
    report.set("closed_loop_solved", solved);
    report.set("closed_loop_linearised_ahead", ahead);
    println!("closed loop: {ahead} of {solved} solved periods linearised a period ahead");
    report.set("closed_loop_fallbacks", fallbacks);
    report.set("closed_loop_stops", stops);
    if let Some((prepare_us, distance_std_m, speed_ratio)) = default_straight_medium {
        let config = bvip_mpc::Config {
            sensitivity_refresh_periods: 1,
            ..bvip_mpc::Config::default()
        };
        let o = closed_loop::run(&tracks[0], &chosen[1], config, CLOSED_LOOP_S);
        let peer_prepare_us = mean_std(&o.prepare_us).0;
        let peer_speed_ratio =
            summarize(&o.speed_mps).map_or(0.0, |s| s.p50) / chosen[1].comfortable_speed_mps;
        let ratio = prepare_us / peer_prepare_us.max(1e-9);
        println!(
            "peer: sensitivities afresh every period, straight track, {}: preparation mean {peer_prepare_us:8.1} µs; the default's (afresh every {} periods) {prepare_us:8.1} µs = {ratio:.2}x | [simulated] distance std {:.3} m vs {distance_std_m:.3} m, median speed {peer_speed_ratio:.2} vs {speed_ratio:.2} of comfortable",
            chosen[1].id,
            bvip_mpc::Config::default().sensitivity_refresh_periods,
            mean_std(&o.distance_m).1,
        );
        report.set("closed_loop_prepare_mean_us", prepare_us);
        report.set("peer_refresh_every_period_prepare_mean_us", peer_prepare_us);
        report.set("prepare_mean_over_refresh_every_period", ratio);
    }
    println!("wrote {}", report.write().expect("report").display());
}
