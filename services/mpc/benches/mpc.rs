//! `cargo bench --bench mpc`: the cost of one human-motion-planner period — the HMP rollout
//! sensitivity (CNN, batched in lockstep) and the convex subproblem solved by Clarabel — next to the
//! full-horizon TCN stream forecast (the peer the choice of linearisation is made against), same run.

use std::ops::Range;
use std::path::Path;
use std::time::Instant;

use bvip_bench::{Report, Summary, summarize};
use bvip_mpc::human::{HumanProblem, HumanWeights, OpenSpace, block_ranges, build, plan_from};
use bvip_mpc::qp::{SolveLimits, solve_in};
use bvip_predictor::contract::Task;
use bvip_predictor::{Architecture, OnlinePredictor};

const M: usize = bvip_msgs::defaults::HORIZON_STEPS;
const BLOCKS: usize = 5;

fn time_us(n: usize, mut f: impl FnMut()) -> Summary {
    for _ in 0..10 {
        f();
    }
    let s: Vec<f64> = (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    summarize(&s).expect("samples")
}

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
    let tcn_forecast = time_us(50, || {
        tcn.rollout(&exo, M).unwrap();
    });
    report.set_summary("hmp_tcn_forecast_us", &tcn_forecast);
    let tcn_lin = time_us(200, || {
        tcn.linearise().unwrap();
    });
    report.set_summary("hmp_tcn_linearise_us", &tcn_lin);

    let s = cnn.sensitivity(&exo, M, &[0, 1], &ranges).unwrap();
    let waypoints: Vec<[f64; 2]> = (1..=M).map(|k| [0.02 * k as f64, 0.0]).collect();
    let nominal = vec![[6.0, -0.5]; BLOCKS];
    let offsets = vec![[1.2, -0.1]; BLOCKS];
    let problem = HumanProblem {
        position: [0.0, 0.0],
        waypoints: &waypoints,
        force_now: [6.0, -0.5],
        offset_now: [1.2, -0.1],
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
        "HMP CNN rollout sensitivity ({} rollouts, lockstep batch): p50 {:8.1} p99 {:8.1}",
        1 + 2 * BLOCKS,
        sens.p50,
        sens.p99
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
    println!("wrote {}", report.write().expect("report").display());
}
