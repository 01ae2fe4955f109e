//! Closed loop in process with the simulator as the plant (the planner's, predictor's and MPC's cores;
//! see `benches/closed_loop`): every plan the MPC returns while guiding simulated people is checked
//! against the constraints — tension and length bounds, command bounds, finite horizons — rather than
//! assumed, failed periods (served by the fallbacks) stay the exception, and five people from the
//! slowest to the fastest volunteer are led forward along the straight track within a stated
//! cross-track error. All figures are simulated.

// Shared with the benchmark, which also drives the turning track this test leaves out.
#[allow(dead_code)]
#[path = "../benches/closed_loop/mod.rs"]
mod closed_loop;

use bvip_mpc::Config;

/// The stated tracking error on the straight track: the person's distance from the path, RMS and
/// largest, m. Measured (simulated, this loop, 20 s each or to the goal, release build, the simulator's
/// default seed, 2026-12-18): RMS 0.051-0.149 m, largest 0.098-0.242 m over the five people, the
/// fastest the widest. Until the person kept their own pace and the pull was kept along their way
/// (2026-12-18) the fastest wove across the 8 m hall (RMS up to 0.63 m, largest 1.63 m).
const CROSS_TRACK_RMS_M: f64 = 0.3;
const CROSS_TRACK_MAX_M: f64 = 0.5;

#[test]
fn every_plan_in_closed_loop_satisfies_the_constraints() {
    let mut people = bvip_sim::population::volunteers();
    people.sort_by(|a, b| a.comfortable_speed_mps.total_cmp(&b.comfortable_speed_mps));
    let track = closed_loop::straight();
    // Five people spanning the volunteers' comfortable speeds, slowest to fastest.
    let n = people.len();
    let mut off_track = Vec::new();
    for person in [0, n / 4, n / 2, 3 * n / 4, n - 1].map(|i| &people[i]) {
        // A generous solver time limit: on a shared machine, timing must not turn into failures (the
        // timing is the benchmark's business).
        let config = Config {
            solve_time_limit_s: 0.1,
            ..Config::default()
        };
        let o = closed_loop::run(&track, person, config, 20.0);
        let periods = o.period_us.len() as u64;
        // The straight track's path is the line y = goal y: the person's distance from it.
        let cross: Vec<f64> = o
            .person_track
            .iter()
            .map(|p| (p.1 - track.goal.1).abs())
            .collect();
        let cross_rms_m = (cross.iter().map(|e| e * e).sum::<f64>() / cross.len() as f64).sqrt();
        let cross_max_m = cross.iter().copied().fold(0.0, f64::max);
        eprintln!(
            "[simulated] {} {} (comfortable {:.2} m/s): {} periods, {} solved, {} fallback, {} stop, person at ({:.2}, {:.2}), cross-track RMS {cross_rms_m:.3} m, max {cross_max_m:.3} m",
            track.name,
            person.id,
            person.comfortable_speed_mps,
            periods,
            o.solved,
            o.fallbacks,
            o.stops,
            o.final_person.0,
            o.final_person.1
        );
        assert!(
            o.violations.is_empty(),
            "{}: {:?}",
            person.id,
            &o.violations[..o.violations.len().min(5)]
        );
        // A period every step until the goal or the end (the first steps wait for the models' history).
        let steps = o.person_track.len() as u64;
        assert!(
            periods * 10 >= steps * 9,
            "{}: {periods} periods in {steps} steps",
            person.id
        );
        // Failed periods are served by the fallbacks; they must stay the exception.
        assert!(
            (o.fallbacks + o.stops) * 10 <= periods,
            "{}: {} fallback and {} stop periods of {periods}",
            person.id,
            o.fallbacks,
            o.stops
        );
        assert!(
            // The slowest volunteer (0.42 m/s comfortable) needs a few seconds to get going.
            o.final_person.0 > track.person.0 + 1.0,
            "{}: the person was led forward",
            person.id
        );
        // Checked after every person has run, so that one failure shows all five.
        if !(cross_rms_m <= CROSS_TRACK_RMS_M && cross_max_m <= CROSS_TRACK_MAX_M) {
            off_track.push(format!(
                "{}: cross-track RMS {cross_rms_m:.3} m, max {cross_max_m:.3} m",
                person.id
            ));
        }
    }
    assert!(
        off_track.is_empty(),
        "off the path beyond RMS {CROSS_TRACK_RMS_M} m / max {CROSS_TRACK_MAX_M} m: {off_track:?}"
    );
}
