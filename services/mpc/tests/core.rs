//! The MPC core on the committed CNN models: idle until the models have history and waypoints are
//! fresh, then solved periods whose commands lead the person along the waypoints; failed periods fall
//! back to the shifted previous plan and, after `max_failures`, to a controlled stop.

use bvip_msgs::defaults::{HORIZON_STEPS, HUMAN_HORIZON_STEPS};
use std::path::Path;

use bvip_mpc::Config;
use bvip_mpc::service::MpcCore;
use bvip_msgs as msgs;

const T: f64 = 0.02;

fn config() -> Config {
    Config {
        models_dir: Path::new(env!("CARGO_MANIFEST_DIR")).join("../../onnx/models"),
        // Debug builds solve several times slower than the release default of 8 ms allows for.
        solve_time_limit_s: 1.0,
        ..Config::default()
    }
}

/// The robot 1.2 m ahead of a person walking 0.8 m/s along +x on a 6 N leash; waypoints ahead of them.
fn feed(core: &mut MpcCore, k: usize) {
    let t = k as f64 * T;
    let x = 0.8 * t;
    core.on_robot(
        &msgs::RobotState {
            pose: Some(msgs::Pose2D {
                x: x + 1.2,
                y: 0.0,
                yaw: 0.0,
            }),
            twist: Some(msgs::Twist2D {
                vx: 0.8,
                vy: 0.0,
                wz: 0.0,
            }),
            ..Default::default()
        },
        t,
    )
    .unwrap();
    core.on_human(
        &msgs::HumanState {
            position: Some(msgs::Vec2 { x, y: 0.0 }),
            velocity: Some(msgs::Vec2 { x: 0.8, y: 0.0 }),
            ..Default::default()
        },
        t,
    )
    .unwrap();
    core.on_leash(
        &msgs::LeashState {
            tension_n: 6.0,
            length_m: 1.2,
            yaw_rad: std::f64::consts::PI,
            ..Default::default()
        },
        t,
    )
    .unwrap();
    let waypoints = msgs::Waypoints {
        waypoints: (1..=HUMAN_HORIZON_STEPS)
            .map(|i| msgs::Waypoint {
                position: Some(msgs::Vec2 {
                    x: x + 0.016 * i as f64,
                    y: 0.0,
                }),
                t_s: i as f64 * T,
                s_m: 0.016 * i as f64,
            })
            .collect(),
        step_s: T,
        ..Default::default()
    };
    core.on_waypoints(&waypoints, t).unwrap();
}

#[test]
fn solves_each_period_and_falls_back_then_stops_on_failures() {
    let mut core = MpcCore::new(config()).unwrap();
    let first = core.step(0.0);
    assert_eq!(first.status.outcome, "idle", "{:?}", first.status);
    assert_eq!(first.velocity.twist.unwrap(), msgs::Twist2D::default());
    let mut last = first;
    for k in 0..80 {
        feed(&mut core, k);
        last = core.step(k as f64 * T);
    }
    assert_eq!(last.status.outcome, "solved", "{:?}", last.status);
    let u = last.velocity.twist.unwrap();
    let leash = &last.leash;
    assert!(u.vx.is_finite() && u.vx > 0.0 && u.vx <= 1.5, "{u:?}");
    assert!(u.vy.abs() <= 0.5 && u.wz.abs() <= 1.5, "{u:?}");
    assert!((2.0..=20.0).contains(&leash.target_tension_n), "{leash:?}");
    assert!((0.8..=1.8).contains(&leash.target_length_m), "{leash:?}");
    // The robot plan spans M_r, the person's M_h.
    assert_eq!(last.velocity.planned.len(), HORIZON_STEPS);
    assert_eq!(leash.predicted_person.len(), HUMAN_HORIZON_STEPS);
    assert!(last.status.period_time_s > 0.0 && last.status.human_solve_s > 0.0);
    // Iterations reported, within the configured limit.
    let limit = config().max_iter;
    for it in [last.status.human_iterations, last.status.robot_iterations] {
        assert!((1..=limit).contains(&it), "{:?}", last.status);
    }

    // Solves that cannot finish: the shifted plan serves max_failures periods, then a stop.
    core.set_solve_limits(1, 1e-9);
    let mut outcomes = Vec::new();
    for k in 80..80 + 7 {
        feed(&mut core, k);
        let p = core.step(k as f64 * T);
        outcomes.push(p.status.outcome.clone());
        if p.status.outcome == "stop" {
            assert_eq!(p.velocity.twist.unwrap(), msgs::Twist2D::default());
            assert_eq!(p.leash.target_tension_n, 2.0);
        }
    }
    assert_eq!(
        outcomes,
        [
            "fallback", "fallback", "fallback", "fallback", "fallback", "stop", "stop"
        ],
    );
    // Restored limits: solved again at once.
    core.set_solve_limits(50, 1.0);
    feed(&mut core, 87);
    let p = core.step(87.0 * T);
    assert_eq!(p.status.outcome, "solved", "{:?}", p.status);
    assert_eq!((p.status.fallbacks, p.status.stops), (5, 2));
}

#[test]
fn stale_waypoints_make_it_stand_and_bad_messages_are_refused() {
    let mut core = MpcCore::new(config()).unwrap();
    for k in 0..60 {
        feed(&mut core, k);
        core.step(k as f64 * T);
    }
    // No waypoints for 1 s (states keep coming): idle, standing.
    let p = core.step(60.0 * T + 1.0);
    assert_eq!(p.status.outcome, "idle");
    assert_eq!(p.status.detail, "no fresh waypoints");
    let bad = msgs::Waypoints {
        waypoints: vec![msgs::Waypoint {
            position: Some(msgs::Vec2 {
                x: f64::NAN,
                y: 0.0,
            }),
            ..Default::default()
        }],
        ..Default::default()
    };
    let e = core.on_waypoints(&bad, 2.0).unwrap_err();
    assert!(e.contains("waypoints[0].position"), "{e}");
    let e = core
        .on_leash(
            &msgs::LeashState {
                tension_n: f64::INFINITY,
                ..Default::default()
            },
            2.0,
        )
        .unwrap_err();
    assert!(e.contains("LeashState.tension_n"), "{e}");
}
