//! The model-free baseline: a guide that knows nothing of the person. It holds a constant pull on the
//! leash and keeps the robot a set leash length ahead of the person on the planner's path, by the
//! measured length alone: a PI loop on the length sets the speed (its integral finds the person's pace),
//! pure pursuit on the path sets the heading. Beyond the path's end it carries on along the last
//! tangent, as far as the set length and the free space allow, so that the person, not the robot,
//! arrives at the goal.

use std::sync::Arc;

use bvip_grid::Grid;
use bvip_msgs as msgs;

/// The follower's settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FollowerConfig {
    /// The constant pull, N: the guiding pull the MPC prefers (`GUIDE_TENSION_N`).
    pub tension_n: f64,
    /// The leash length held, m: the length at the start, the person
    /// `PERSON_START_BEHIND_ATTACHMENT_M` behind the attachment with the hand above it (1.05 m).
    pub length_m: f64,
    /// Proportional gain of the speed on the length error, (m/s)/m.
    pub kp_per_s: f64,
    /// Integral gain, (m/s)/(m s). With `kp_per_s` = 1 the loop's natural frequency is 0.7 rad/s and
    /// its damping 0.7 against a person walking at constant speed.
    pub ki_per_s2: f64,
    /// Fastest forward speed, m/s.
    pub max_speed_mps: f64,
    /// Fastest turn, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Heading gain, (rad/s)/rad.
    pub heading_gain_per_s: f64,
    /// Pure pursuit's look-ahead along the path, m.
    pub lookahead_m: f64,
    /// The robot's radius, for the free space past the path's end, m.
    pub robot_radius_m: f64,
    /// How long the gateway may apply each command, s.
    pub valid_for_s: f64,
}

impl Default for FollowerConfig {
    fn default() -> Self {
        Self {
            tension_n: msgs::defaults::GUIDE_TENSION_N,
            length_m: {
                let leash = bvip_sim::LeashParams::default();
                bvip_sim::PERSON_START_BEHIND_ATTACHMENT_M
                    .hypot(leash.hand_height_m - leash.attach_height_m)
            },
            kp_per_s: 1.0,
            ki_per_s2: 0.5,
            max_speed_mps: 1.5,
            max_yaw_rate_radps: 1.0,
            heading_gain_per_s: 2.0,
            lookahead_m: 0.8,
            robot_radius_m: msgs::defaults::ROBOT_RADIUS_M,
            valid_for_s: 0.1,
        }
    }
}

/// The follower's state.
pub struct Follower {
    config: FollowerConfig,
    grid: Arc<Grid>,
    path: Vec<(f64, f64, f64)>,
    /// Index of the path sample nearest the robot: searched over the whole path first, then forward
    /// only, so that a path passing close to itself does not send the robot back.
    nearest: Option<usize>,
    robot: Option<(f64, f64, f64)>,
    /// The newest leash sample not answered yet: length, its stamp and when it came.
    leash: Option<(f64, u64, f64)>,
    last_step_s: Option<f64>,
    integral_mps: f64,
    source_stamp_ns: u64,
}

impl Follower {
    /// A follower on `grid`.
    pub fn new(config: FollowerConfig, grid: Arc<Grid>) -> Self {
        Self {
            config,
            grid,
            path: Vec::new(),
            nearest: None,
            robot: None,
            leash: None,
            last_step_s: None,
            integral_mps: 0.0,
            source_stamp_ns: 0,
        }
    }

    /// The localized robot (`state/robot`).
    pub fn on_robot(&mut self, state: &msgs::RobotState) {
        if let Some(p) = state.pose
            && [p.x, p.y, p.yaw].iter().all(|v| v.is_finite())
        {
            self.robot = Some((p.x, p.y, p.yaw));
        }
    }

    /// The measured leash (`state/leash`): a fresh sample makes the next step due.
    pub fn on_leash(&mut self, leash: &msgs::LeashState, now_s: f64) {
        if leash.length_m.is_finite() {
            let stamp = leash.header.as_ref().map_or(0, |h| h.stamp_ns);
            self.leash = Some((leash.length_m, stamp, now_s));
        }
    }

    /// The planner's path (`plan/path`).
    pub fn on_path(&mut self, path: &msgs::Path) {
        self.path = path
            .samples
            .iter()
            .filter_map(|s| s.position.map(|p| (p.x, p.y, s.s_m)))
            .filter(|(x, y, s)| x.is_finite() && y.is_finite() && s.is_finite())
            .collect();
        self.nearest = None;
    }

    /// The oldest sensor stamp behind the last commands, ns.
    pub fn source_stamp_ns(&self) -> u64 {
        self.source_stamp_ns
    }

    /// Commands on a fresh leash sample, once there is a path and a robot.
    pub fn step(&mut self, now_s: f64) -> Option<(msgs::VelocityCommand, msgs::LeashCommand)> {
        let (length_m, stamp_ns, _) = self.leash.take()?;
        let (x, y, yaw) = self.robot?;
        if self.path.len() < 2 {
            return None;
        }
        let c = self.config.clone();
        let dt = self
            .last_step_s
            .map_or(0.0, |t| (now_s - t).clamp(0.0, 0.1));
        self.last_step_s = Some(now_s);
        self.source_stamp_ns = stamp_ns;

        // Speed: the person lags (leash longer than set) → slower.
        let error_m = length_m - c.length_m;
        self.integral_mps =
            (self.integral_mps - c.ki_per_s2 * error_m * dt).clamp(0.0, c.max_speed_mps);
        let mut speed = (self.integral_mps - c.kp_per_s * error_m).clamp(0.0, c.max_speed_mps);

        // Heading: pure pursuit on the path, carried on past its end.
        let (tx, ty, at_end) = self.target((x, y));
        let (dx, dy) = (tx - x, ty - y);
        let alpha = bvip_sim::wrap_angle(dy.atan2(dx) - yaw);
        if at_end && dx.hypot(dy) < 0.1 {
            speed = 0.0;
        }
        // Turn on the spot when facing away from the target.
        let vx = speed * alpha.cos().max(0.0);
        let wz = (c.heading_gain_per_s * alpha).clamp(-c.max_yaw_rate_radps, c.max_yaw_rate_radps);
        let velocity = msgs::VelocityCommand {
            twist: Some(msgs::Twist2D { vx, vy: 0.0, wz }),
            valid_for_s: c.valid_for_s,
            ..Default::default()
        };
        let leash = msgs::LeashCommand {
            target_tension_n: c.tension_n,
            payout_limit_m: 0.0,
            valid_for_s: c.valid_for_s,
            ..Default::default()
        };
        Some((velocity, leash))
    }

    /// The pursuit target for a robot at `at`, and whether it is past the path's end.
    fn target(&mut self, at: (f64, f64)) -> (f64, f64, bool) {
        let d = |p: &(f64, f64, f64)| (p.0 - at.0).hypot(p.1 - at.1);
        // The nearest sample, searched forward from the last one over the next few metres.
        let (from, window_m) = match self.nearest {
            Some(i) => (i, 3.0),
            None => (0, f64::INFINITY),
        };
        let s0 = self.path[from].2;
        let mut best = (d(&self.path[from]), from);
        for (i, p) in self.path.iter().enumerate().skip(from + 1) {
            if p.2 - s0 > window_m {
                break;
            }
            if d(p) < best.0 {
                best = (d(p), i);
            }
        }
        let nearest = best.1;
        self.nearest = Some(nearest);
        let want_s = self.path[nearest].2 + self.config.lookahead_m;
        if let Some(p) = self.path[nearest..].iter().find(|p| p.2 >= want_s) {
            return (p.0, p.1, false);
        }
        // Past the end: along the last tangent, as far as the held length and the free space allow.
        let n = self.path.len();
        let (a, b) = (self.path[n - 2], self.path[n - 1]);
        let (ux, uy) = {
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let l = dx.hypot(dy).max(1e-9);
            (dx / l, dy / l)
        };
        let mut reach = 0.0;
        let step = 0.05;
        while reach + step <= self.config.length_m
            && self.grid.disc_is_free(
                b.0 + ux * (reach + step),
                b.1 + uy * (reach + step),
                self.config.robot_radius_m,
            )
        {
            reach += step;
        }
        (b.0 + ux * reach, b.1 + uy * reach, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path(len_m: f64) -> msgs::Path {
        msgs::Path {
            samples: (0..=(len_m / 0.05) as usize)
                .map(|i| msgs::PathSample {
                    position: Some(msgs::Vec2 {
                        x: i as f64 * 0.05,
                        y: 2.0,
                    }),
                    s_m: i as f64 * 0.05,
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        }
    }

    fn leash(length_m: f64, t_s: f64) -> msgs::LeashState {
        msgs::LeashState {
            header: Some(msgs::Header {
                stamp_ns: (t_s * 1e9) as u64,
                ..Default::default()
            }),
            length_m,
            ..Default::default()
        }
    }

    fn robot(x: f64, yaw: f64) -> msgs::RobotState {
        msgs::RobotState {
            pose: Some(msgs::Pose2D { x, y: 2.0, yaw }),
            ..Default::default()
        }
    }

    fn follower() -> Follower {
        let grid = Grid::filled(200, 40, 0.1, bvip_grid::Origin::default(), 0).unwrap();
        let mut f = Follower::new(FollowerConfig::default(), Arc::new(grid));
        f.on_path(&path(10.0));
        f
    }

    #[test]
    fn slows_when_the_person_lags_and_hurries_when_they_close_in() {
        let speed = |length_m: f64| {
            let mut f = follower();
            f.on_robot(&robot(2.0, 0.0));
            let mut vx = 0.0;
            for k in 0..100 {
                let t = k as f64 * 0.02;
                f.on_leash(&leash(length_m, t), t);
                vx = f.step(t).unwrap().0.twist.unwrap().vx;
            }
            vx
        };
        let set = FollowerConfig::default().length_m;
        assert_eq!(speed(set + 0.5), 0.0, "a lagging person stops the robot");
        assert!(speed(set - 0.3) > 0.5, "a person close behind speeds it up");
    }

    #[test]
    fn steers_back_to_the_path_and_stops_past_its_end() {
        let mut f = follower();
        f.on_robot(&robot(2.0, 0.5));
        f.on_leash(&leash(1.0, 0.0), 0.0);
        let wz = f.step(0.0).unwrap().0.twist.unwrap().wz;
        assert!(wz < 0.0, "heading left of the path turns right: {wz}");
        // Answered once per leash sample.
        assert!(f.step(0.02).is_none());
        let mut f = follower();
        f.on_robot(&robot(10.0 + FollowerConfig::default().length_m, 0.0));
        f.on_leash(&leash(1.0, 0.0), 0.0);
        assert_eq!(f.step(0.0).unwrap().0.twist.unwrap().vx, 0.0);
    }
}
