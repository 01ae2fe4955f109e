//! Closed loop in process with the simulator as the plant (the planner's, predictor's and MPC's cores;
//! see `benches/closed_loop`): every plan the MPC returns while guiding simulated people is checked
//! against the constraints — tension and length bounds, command bounds, finite horizons — rather than
//! assumed, and failed periods (served by the fallbacks) stay the exception. All figures are simulated.

// Shared with the benchmark, which also drives the turning track this test leaves out.
#[allow(dead_code)]
#[path = "../benches/closed_loop/mod.rs"]
mod closed_loop;

use bvip_mpc::Config;

#[test]
fn every_plan_in_closed_loop_satisfies_the_constraints() {
    let mut people = bvip_sim::population::volunteers();
    people.sort_by(|a, b| a.comfortable_speed_mps.total_cmp(&b.comfortable_speed_mps));
    let track = closed_loop::straight();
    for person in [&people[0], &people[people.len() - 1]] {
        // A generous solver time limit: this debug build on a shared machine must not turn timing
        // into failures (the release timing is the benchmark's business).
        let config = Config {
            solve_time_limit_s: 0.1,
            ..Config::default()
        };
        let o = closed_loop::run(&track, person, config, 20.0);
        let periods = o.period_us.len() as u64;
        eprintln!(
            "[simulated] {} {}: {} periods, {} solved, {} fallback, {} stop, person at ({:.2}, {:.2})",
            track.name,
            person.id,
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
        assert!(periods >= 900, "{}: {periods} periods", person.id);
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
    }
}
