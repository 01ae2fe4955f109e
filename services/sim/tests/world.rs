//! Behaviour of the simulated world (all numbers here are simulated).

use std::sync::Arc;

use bvip_grid::{FREE, Grid, OCCUPIED, Origin};
use bvip_sim::person::Person;
use bvip_sim::population::volunteers;
use bvip_sim::{LeashTarget, Pose, SimParams, Twist, World};

/// A 20 m x 10 m room at 5 cm with a wall round the edge.
fn room() -> Arc<Grid> {
    walled(400, 200)
}

/// A walled area of `w` x `h` cells of 5 cm.
fn walled(w: usize, h: usize) -> Arc<Grid> {
    let mut g = Grid::filled(w, h, 0.05, Origin::default(), FREE).unwrap();
    for c in 0..w as i64 {
        g.set(c, 0, OCCUPIED);
        g.set(c, h as i64 - 1, OCCUPIED);
    }
    for r in 0..h as i64 {
        g.set(0, r, OCCUPIED);
        g.set(w as i64 - 1, r, OCCUPIED);
    }
    Arc::new(g)
}

fn guided(seed: u64) -> World {
    in_room(SimParams {
        seed,
        ..SimParams::default()
    })
    .unwrap()
}

/// The robot at (3, 5) facing +x in the room, the person 1.5 m behind it.
fn in_room(params: SimParams) -> Result<World, bvip_sim::SimError> {
    World::new(
        params,
        room(),
        Pose {
            x: 3.0,
            y: 5.0,
            yaw: 0.0,
        },
        Some((1.5, 5.0)),
    )
}

fn run(world: &mut World, steps: usize, cmd: Twist, leash: LeashTarget) -> Vec<bvip_sim::Truth> {
    (0..steps)
        .map(|_| {
            let t = world.step(cmd, leash);
            world.sense();
            t
        })
        .collect()
}

#[test]
fn the_same_seed_gives_the_same_run_and_another_seed_another() {
    let cmd = Twist {
        vx: 0.6,
        vy: 0.0,
        wz: 0.05,
    };
    let leash = LeashTarget {
        tension_n: 8.0,
        length_m: 0.0,
    };
    let (mut a, mut b, mut c) = (guided(7), guided(7), guided(8));
    for _ in 0..500 {
        let (ta, tb, tc) = (a.step(cmd, leash), b.step(cmd, leash), c.step(cmd, leash));
        assert_eq!(ta, tb);
        assert_eq!(a.sense(), b.sense());
        let _ = tc;
        c.sense();
    }
    assert_ne!(a.truth(), c.truth());
}

#[test]
fn nothing_tunnels_through_a_thin_wall_at_top_speed() {
    // A one-cell wall across the room at x = 10 m.
    let mut g = (*room()).clone();
    for r in 0..200 {
        g.set(200, r, OCCUPIED);
    }
    let grid = Arc::new(g);
    let params = SimParams::default();
    let mut w = World::new(
        params.clone(),
        grid,
        Pose {
            x: 7.0,
            y: 5.0,
            yaw: 0.0,
        },
        Some((5.5, 5.0)),
    )
    .unwrap();
    let cmd = Twist {
        vx: 10.0,
        vy: 0.0,
        wz: 0.0,
    }; // far above the controller's limit
    let truths = run(
        &mut w,
        1000,
        cmd,
        LeashTarget {
            tension_n: 20.0,
            length_m: 0.0,
        },
    );
    let max_x = truths
        .iter()
        .map(|t| t.robot_pose.x)
        .fold(f64::MIN, f64::max);
    assert!(
        max_x + params.robot.radius_m <= 10.0 + 1e-9,
        "robot reached x = {max_x}"
    );
    let last = truths.last().unwrap();
    assert_eq!(
        last.collisions.robot, 1,
        "one contact event, not one per step"
    );
    assert!(last.person_position_m.0 + params.person.radius_m <= 10.0 + 1e-9);
}

#[test]
fn the_leash_never_pulls_beyond_the_motor_and_is_slack_when_the_person_is_close() {
    let params = SimParams::default();
    let f_max = params.leash.max_tension_n();
    let mut w = guided(3);
    // The robot runs away at full speed with an absurd tension request: the clutch caps the pull.
    let truths = run(
        &mut w,
        400,
        Twist {
            vx: 1.5,
            vy: 0.0,
            wz: 0.0,
        },
        LeashTarget {
            tension_n: 500.0,
            length_m: 0.0,
        },
    );
    assert!(truths.iter().all(|t| t.tension_n <= f_max + 1e-9));
    assert!(
        truths.iter().any(|t| t.tension_n > 0.9 * f_max),
        "the cap is reached"
    );
    // The robot backs towards the person: the line goes slack and carries nothing.
    let mut w = guided(4);
    let truths = run(
        &mut w,
        150,
        Twist {
            vx: -0.8,
            vy: 0.0,
            wz: 0.0,
        },
        LeashTarget {
            tension_n: 0.0,
            length_m: 0.0,
        },
    );
    let slack: Vec<_> = truths.iter().filter(|t| t.slack).collect();
    assert!(!slack.is_empty());
    assert!(slack.iter().all(|t| t.tension_n == 0.0));
    for t in &truths {
        let (ax, ay) = t
            .robot_pose
            .transform(params.leash.attach_x_m, params.leash.attach_y_m);
        let horizontal = (t.person_position_m.0 - ax).hypot(t.person_position_m.1 - ay);
        let dz = params.leash.hand_height_m - params.leash.attach_height_m;
        if horizontal.hypot(dz) < t.leash_length_m - 0.01 {
            assert!(
                t.slack && t.tension_n == 0.0,
                "closer than the reeled length but taut: {t:?}"
            );
        }
    }
}

#[test]
fn the_leash_reads_the_line_where_it_is_at_the_end_of_the_step() {
    // The robot turns and walks off while the person is pulled after it, so the line moves every step;
    // its sensors must see it where the robot's pose and the person are after the step, not before.
    let params = SimParams::default();
    let mut w = guided(5);
    let truths = run(
        &mut w,
        300,
        Twist {
            vx: 0.8,
            vy: 0.0,
            wz: 0.4,
        },
        LeashTarget {
            tension_n: 12.0,
            length_m: 0.0,
        },
    );
    let dz = params.leash.hand_height_m - params.leash.attach_height_m;
    let mut moved = 0;
    for pair in truths.windows(2) {
        let t = &pair[1];
        let (ax, ay) = t
            .robot_pose
            .transform(params.leash.attach_x_m, params.leash.attach_y_m);
        let (dx, dy) = (t.person_position_m.0 - ax, t.person_position_m.1 - ay);
        let distance = (dx * dx + dy * dy + dz * dz).sqrt();
        let e = t.leash_direction;
        let off = (e.0 - dx / distance).hypot(e.1 - dy / distance);
        assert!(
            off < 1e-12,
            "direction {off} off the line's end-of-step geometry: {t:?}"
        );
        // Taut or not, the line is never shorter than the person's distance from the attachment point.
        assert!(
            t.leash_length_m >= distance.min(params.leash.max_length_m) - 1e-12,
            "reeled {} m, the hand {distance} m away: {t:?}",
            t.leash_length_m
        );
        let turned =
            (e.1.atan2(e.0) - pair[0].leash_direction.1.atan2(pair[0].leash_direction.0)).abs();
        if turned > 1e-3 {
            moved += 1;
        }
    }
    assert!(moved > 100, "the line turned in only {moved} steps");
}

/// The person's mean speed over the last `window` steps of a steady pull in a straight line.
fn steady_speed(person: &bvip_sim::PersonParams, tension_n: f64) -> f64 {
    let params = SimParams {
        person: person.clone(),
        seed: 11,
        ..SimParams::default()
    };
    // An 80 m corridor: 30 s at the fastest walker's pace fits.
    let mut w = World::new(
        params,
        walled(1600, 200),
        Pose {
            x: 3.0,
            y: 5.0,
            yaw: 0.0,
        },
        Some((1.5, 5.0)),
    )
    .unwrap();
    let mut speeds = Vec::new();
    for k in 0..1500 {
        // The robot keeps its distance: it walks at the person's speed plus a correction on the gap.
        let (hx, _) = w.person().unwrap().position_m;
        let rx = w.truth().map_or(3.0, |t| t.robot_pose.x);
        let v = w.person().unwrap().speed_mps + 0.8 * (1.8 - (rx - hx));
        let t = w.step(
            Twist {
                vx: v.clamp(0.0, 1.5),
                vy: 0.0,
                wz: 0.0,
            },
            LeashTarget {
                tension_n,
                length_m: 0.0,
            },
        );
        if k >= 1000 {
            speeds.push(t.person_velocity_mps.0.hypot(t.person_velocity_mps.1));
        }
    }
    speeds.iter().sum::<f64>() / speeds.len() as f64
}

#[test]
fn a_steady_pull_gives_each_person_their_own_speed() {
    let people = volunteers();
    let (slow, fast) = (
        people
            .iter()
            .min_by(|a, b| a.comfortable_speed_mps.total_cmp(&b.comfortable_speed_mps))
            .unwrap(),
        people
            .iter()
            .max_by(|a, b| a.comfortable_speed_mps.total_cmp(&b.comfortable_speed_mps))
            .unwrap(),
    );
    for p in [slow, fast] {
        // At their own comfortable tension each walks near their own comfortable speed (simulated).
        let v = steady_speed(p, p.comfortable_tension_n);
        let expected = Person::steady_speed(p, p.comfortable_tension_n);
        assert!(
            (v - expected).abs() < 0.12 * expected,
            "{}: {v:.3} vs {expected:.3} m/s",
            p.id
        );
    }
    let same_pull = 8.0;
    let (vs, vf) = (steady_speed(slow, same_pull), steady_speed(fast, same_pull));
    assert!(
        vf > vs + 0.2,
        "the same pull moves people differently: {vs:.2} vs {vf:.2} m/s"
    );
    // Below the threshold a person does not walk.
    assert!(steady_speed(slow, 0.5 * slow.threshold_n) < 0.05);
}

#[test]
fn bad_parameters_are_rejected_by_name() {
    let mut p = SimParams::default();
    p.person.reaction_delay_s = f64::NAN;
    let err = in_room(p).unwrap_err();
    assert!(err.to_string().contains("person.reaction_delay_s"), "{err}");
    let mut p = SimParams::default();
    p.robot.radius_m = -1.0;
    assert!(
        p.validate()
            .unwrap_err()
            .to_string()
            .contains("robot.radius_m")
    );
    let mut p = SimParams::default();
    p.leash.max_length_m = 0.2;
    assert!(
        p.validate()
            .unwrap_err()
            .to_string()
            .contains("leash.max_length_m")
    );
    let err = World::new(
        SimParams::default(),
        room(),
        Pose {
            x: 0.1,
            y: 5.0,
            yaw: 0.0,
        },
        None,
    )
    .unwrap_err();
    assert!(err.to_string().contains("robot start"), "{err}");
}

#[test]
fn the_lidar_sees_the_walls_and_the_person() {
    let mut w = guided(5);
    w.step(Twist::default(), LeashTarget::default());
    let frame = w.sense().unwrap();
    let scan = frame.scan.expect("a scan at t = 0");
    assert_eq!(scan.ranges_m.len(), 360);
    // Straight ahead (+x, beam 180) the east wall's inner face is at x = 19.95 m: beyond 12 m range.
    assert!(scan.ranges_m[180].is_infinite());
    // To the left (+y, beam 270) the north wall's face is at y = 9.95 m, 4.95 m away.
    assert!(
        (scan.ranges_m[270] - 4.95).abs() < 0.05,
        "{}",
        scan.ranges_m[270]
    );
    // Behind (beam 0, -x) the person stands 1.5 m away, body radius 0.25 m.
    assert!(
        (scan.ranges_m[0] - 1.25).abs() < 0.05,
        "{}",
        scan.ranges_m[0]
    );
    // The next scan comes 0.1 s later (10 Hz).
    let scans = (0..10)
        .filter(|_| {
            w.step(Twist::default(), LeashTarget::default());
            w.sense().unwrap().scan.is_some()
        })
        .count();
    assert_eq!(scans, 2);
}
