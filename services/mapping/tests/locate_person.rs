//! The person located from the simulated leash and tag, against the simulator's truth (simulated).

use std::sync::Arc;

use bvip_grid::{FREE, Grid, Origin};
use bvip_mapping::Config;
use bvip_mapping::person::{PersonFilter, fix_from_tag, fold_leash};
use bvip_sim::population::volunteers;
use bvip_sim::{LeashTarget, SimParams, Twist, World};

/// RMS errors of the estimate against the truth.
struct Errors {
    position_m: f64,
    velocity_mps: f64,
    /// Velocity RMS over the frames whose leash read taut (velocity measured from its rates), m/s.
    taut_velocity_mps: f64,
    /// Velocity RMS over the frames whose leash read slack (no leash measurement at all), m/s.
    slack_velocity_mps: f64,
    /// Share of the frames with a slack leash.
    slack_share: f64,
}

/// Guides a volunteer around a large open floor for `seconds`, the robot no faster than
/// `robot_max_mps`, and runs the locator on the sensor frames.
fn run(person_index: usize, seconds: f64, use_tag: bool, robot_max_mps: f64) -> Errors {
    let config = Config::default();
    let person = volunteers()[person_index].clone();
    let params = SimParams {
        person,
        seed: 40 + person_index as u64,
        ..SimParams::default()
    };
    // 120 m across, started in the middle: the S-curve drifts about 36 m at 0.9 m/s in 120 s (53 m for
    // the fastest walker), so the walk never meets the floor's edge (on a 60 m floor it did, and the
    // pair's sliding along it was tracked as if they walked freely).
    let floor = Arc::new(Grid::filled(2400, 2400, 0.05, Origin::default(), FREE).unwrap());
    let start = bvip_sim::Pose {
        x: 60.0,
        y: 60.0,
        yaw: 0.0,
    };
    let mut world = World::new(params.clone(), floor, start, Some((58.3, 60.0))).unwrap();
    let mut filter = PersonFilter::new(config.person_accel_psd);
    let (mut sq_p, mut sq_v, mut n) = (0.0, 0.0, 0usize);
    let (mut sq_slack, mut n_slack) = (0.0, 0usize);
    let steps = (seconds / params.step_s) as usize;
    for k in 0..steps {
        // A gentle S-curve, the robot keeping about 1.6 m of leash out as a guide would (it waits for the
        // person rather than dragging them), the tension changing every 10 s.
        let t = k as f64 * params.step_s;
        let tension = [6.0, 10.0, 4.0, 14.0, 8.0][(t / 10.0) as usize % 5];
        let out = world.truth().map_or(1.6, |tr| tr.leash_length_m);
        let command = Twist {
            vx: (0.4 + 1.5 * (1.6 - out)).clamp(0.0, robot_max_mps),
            vy: 0.0,
            wz: 0.3 * (t / 6.0).sin(),
        };
        let truth = world.step(
            command,
            LeashTarget {
                tension_n: tension,
                length_m: 0.0,
            },
        );
        let f = world.sense().unwrap();
        let (robot, twist) = (f.robot_pose, f.robot_twist);
        filter.predict(params.step_s);
        let leash = f.leash;
        let (mount, noise) = (config.leash_mount(), config.noise);
        fold_leash(&mut filter, &robot, &twist, &mount, &leash, &noise);
        if use_tag && let Some(tag) = f.tag_body_m.and_then(|t| fix_from_tag(&robot, t, &noise)) {
            filter.update(&tag);
        }
        if k > 250 && filter.is_initialised() {
            let (p, v) = (filter.position(), filter.velocity());
            sq_p += (p.x - truth.person_position_m.0).powi(2)
                + (p.y - truth.person_position_m.1).powi(2);
            let sq = (v.x - truth.person_velocity_mps.0).powi(2)
                + (v.y - truth.person_velocity_mps.1).powi(2);
            sq_v += sq;
            n += 1;
            if leash.slack {
                sq_slack += sq;
                n_slack += 1;
            }
        }
    }
    Errors {
        position_m: (sq_p / n as f64).sqrt(),
        velocity_mps: (sq_v / n as f64).sqrt(),
        taut_velocity_mps: ((sq_v - sq_slack) / (n - n_slack) as f64).sqrt(),
        slack_velocity_mps: (sq_slack / n_slack.max(1) as f64).sqrt(),
        slack_share: n_slack as f64 / n as f64,
    }
}

fn report(label: &str, person_index: usize, use_tag: bool, e: &Errors) {
    eprintln!(
        "{label}: v{:02} tag {use_tag}: position RMS {:.3} m, velocity RMS {:.3} m/s; taut leash {:.3} \
         m/s, slack leash ({:.1} % of frames) {:.3} m/s (simulated, 50 Hz)",
        person_index + 1,
        e.position_m,
        e.velocity_mps,
        e.taut_velocity_mps,
        100.0 * e.slack_share,
        e.slack_velocity_mps
    );
}

/// The slowest, a medium and the fastest volunteer, and the medium one without the tag.
const CASES: [(usize, bool); 4] = [(0, true), (5, true), (9, true), (5, false)];

/// Bounds on position RMS (m), taut-leash velocity RMS and velocity RMS (m/s) for a case.
type Bounds = (f64, f64, f64);

fn check(e: &Errors, bounds: Bounds, case: &str) {
    let (position_m, taut_mps, velocity_mps) = bounds;
    assert!(
        e.position_m < position_m,
        "{case}: position {}",
        e.position_m
    );
    assert!(
        e.taut_velocity_mps < taut_mps,
        "{case}: taut velocity {}",
        e.taut_velocity_mps
    );
    assert!(
        e.velocity_mps < velocity_mps,
        "{case}: velocity {}",
        e.velocity_mps
    );
}

#[test]
fn position_and_velocity_track_the_simulated_person() {
    // The guide keeps ahead of the person within the robot's own forward limit, as the guiding loop
    // does: 0.010 m and 0.05 m/s RMS for every case. (On a floor too small for the walk, the fastest
    // walker and the untagged case measured 0.069 m / 0.127 m/s and 0.036 m: the pair had met the
    // floor's edge, not a limit of the filter.)
    for (i, use_tag) in CASES {
        let e = run(i, 120.0, use_tag, bvip_msgs::defaults::ROBOT_MAX_TWIST[0]);
        report("guide within the robot's limit", i, use_tag, &e);
        let bounds = (0.010, 0.045, 0.050);
        check(&e, bounds, &format!("v{:02} tag {use_tag}", i + 1));
    }
}

#[test]
fn a_person_who_catches_up_with_a_slower_robot_is_still_tracked() {
    // The robot capped at 1.0 m/s, below the fastest walker's pace: they walk up to it and the leash
    // goes slack while nothing but the tag measures them. The estimate coasts and degrades there, and
    // recovers once the leash is taut again. Without the tag, the medium walker measured 0.029 m and
    // 0.074 m/s (simulated, 2026-12-18; see above).
    for (i, use_tag) in CASES {
        let e = run(i, 120.0, use_tag, 1.0);
        report("robot capped at 1.0 m/s", i, use_tag, &e);
        let bounds = if use_tag {
            (0.015, 0.045, 0.060)
        } else {
            (0.035, 0.045, 0.085)
        };
        check(&e, bounds, &format!("v{:02} tag {use_tag}", i + 1));
    }
}
