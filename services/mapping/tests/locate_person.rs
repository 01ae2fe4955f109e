//! The person located from the simulated leash and tag, against the simulator's truth (simulated).

use std::sync::Arc;

use bvip_grid::{FREE, Grid, Origin};
use bvip_mapping::Config;
use bvip_mapping::person::{LeashReading, PersonFilter, Pose, fix_from_leash, fix_from_tag};
use bvip_sim::population::volunteers;
use bvip_sim::{LeashTarget, SimParams, Twist, World};

struct Errors {
    position_rms_m: f64,
    velocity_rms_mps: f64,
    /// Against the true velocity averaged over one gait cycle (the walking velocity without the
    /// intra-stride ripple and sway, which move the body by millimetres and cannot be seen through
    /// centimetre position noise).
    walking_velocity_rms_mps: f64,
}

/// Guides a volunteer around a large open floor for `seconds` and runs the locator on the sensor frames.
fn run(person_index: usize, seconds: f64, use_tag: bool) -> Errors {
    let config = Config::default();
    let person = volunteers()[person_index].clone();
    let params = SimParams {
        person,
        seed: 40 + person_index as u64,
        ..SimParams::default()
    };
    let floor = Arc::new(Grid::filled(1200, 1200, 0.05, Origin::default(), FREE).unwrap());
    let start = bvip_sim::Pose {
        x: 30.0,
        y: 30.0,
        yaw: 0.0,
    };
    let mut world = World::new(params.clone(), floor, start, Some((28.3, 30.0))).unwrap();
    let mut filter = PersonFilter::new(config.person_accel_psd);
    let (mut sq_p, mut sq_v, mut n) = (0.0, 0.0, 0usize);
    let mut pairs: Vec<((f64, f64), (f64, f64))> = Vec::new();
    let steps = (seconds / params.step_s) as usize;
    for k in 0..steps {
        // A gentle S-curve at a pace the person can follow, the tension changing every 10 s.
        let t = k as f64 * params.step_s;
        let tension = [6.0, 10.0, 4.0, 14.0, 8.0][(t / 10.0) as usize % 5];
        let command = Twist {
            vx: 0.7,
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
        let robot = Pose {
            x: f.robot_pose.x,
            y: f.robot_pose.y,
            yaw: f.robot_pose.yaw,
        };
        filter.predict(params.step_s);
        let leash = LeashReading {
            tension_n: f.leash.tension_n,
            length_m: f.leash.length_m,
            yaw_rad: f.leash.yaw_rad,
            pitch_rad: f.leash.pitch_rad,
            slack: f.leash.slack,
        };
        if let Some(fix) =
            fix_from_leash(&robot, &config.leash_mount(), &leash, &config.fix_noise())
        {
            filter.update(&fix);
        }
        if use_tag
            && let Some(tag) = f
                .tag_body_m
                .and_then(|t| fix_from_tag(&robot, t, &config.fix_noise()))
        {
            filter.update(&tag);
        }
        if k > 250 && filter.is_initialised() {
            let p = filter.position();
            let v = filter.velocity();
            sq_p += (p.x - truth.person_position_m.0).powi(2)
                + (p.y - truth.person_position_m.1).powi(2);
            sq_v += (v.x - truth.person_velocity_mps.0).powi(2)
                + (v.y - truth.person_velocity_mps.1).powi(2);
            n += 1;
            pairs.push(((v.x, v.y), truth.person_velocity_mps));
        }
    }
    // One gait cycle: the sway repeats every two steps.
    let cycle = (2.0 / params.person.cadence_hz / params.step_s).round() as usize;
    let half = cycle / 2;
    let mut sq_w = 0.0;
    let mut m = 0usize;
    for i in half..pairs.len().saturating_sub(half) {
        let window = &pairs[i - half..=i + half];
        let avg = window
            .iter()
            .fold((0.0, 0.0), |a, (_, t)| (a.0 + t.0, a.1 + t.1));
        let avg = (avg.0 / window.len() as f64, avg.1 / window.len() as f64);
        let est = pairs[i].0;
        sq_w += (est.0 - avg.0).powi(2) + (est.1 - avg.1).powi(2);
        m += 1;
    }
    Errors {
        position_rms_m: (sq_p / n as f64).sqrt(),
        velocity_rms_mps: (sq_v / n as f64).sqrt(),
        walking_velocity_rms_mps: (sq_w / m as f64).sqrt(),
    }
}

#[test]
fn position_and_velocity_track_the_simulated_person() {
    for (i, use_tag) in [(0, true), (5, true), (9, true), (5, false)] {
        let e = run(i, 120.0, use_tag);
        eprintln!(
            "v{:02} tag {use_tag}: position RMS {:.3} m, velocity RMS {:.3} m/s, walking velocity RMS {:.3} m/s (simulated, 50 Hz)",
            i + 1,
            e.position_rms_m,
            e.velocity_rms_mps,
            e.walking_velocity_rms_mps
        );
        // Bounds a little above what this filter achieves today (see the mapping issue's note); the
        // issue's target for the velocity is 0.05 m/s and is not reached yet.
        assert!(
            e.position_rms_m < if use_tag { 0.04 } else { 0.07 },
            "{}",
            e.position_rms_m
        );
        assert!(e.velocity_rms_mps < 0.18, "{}", e.velocity_rms_mps);
        assert!(
            e.walking_velocity_rms_mps < 0.17,
            "{}",
            e.walking_velocity_rms_mps
        );
    }
}
