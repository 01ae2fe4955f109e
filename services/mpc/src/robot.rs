//! The robot motion planner: body velocity commands so that the RDM-predicted robot reaches the targets
//! the human motion planner set (paper, J_r and its box bounds).
//!
//! Exact formulation (one convex subproblem per control period):
//! - Decision variables: the command u_b = (vx, vy, wz) per block b of the horizon M (move blocking).
//! - Model: the RDM rollout of body twists under the nominal commands ū (the previous plan shifted)
//!   and the measured leash force held, and its sensitivity J to each block's command. The pose is
//!   integrated in the map frame, x_k = x_{k−1} + T R(ψ_{k−1}) v_k^{xy}, ψ_k = ψ_{k−1} + T v_k^{wz},
//!   linearised about the nominal rollout with the rotation held at the nominal headings.
//! - Cost: ω6 Σ‖x_k − x*_k‖² + ω6_yaw Σ(ψ_k − ψ*_k)² (ψ* along the person's path, [`path_headings`])
//!   plus ω7 Σ‖u_b‖² (per component) and a smoothness term on the command changes (from the command
//!   now): the paper's J_r plus what keeps the quadruped's gait steady.
//! - Constraints: |u_x| ≤ u_xmax, |u_y| ≤ u_ymax, |u_ω| ≤ u_ωmax (the paper's infinity-norm bounds);
//!   and, beyond the paper, the predicted robot keeps r_robot from the nearest obstacle: a half-plane
//!   through it at the nominal position every
//!   [`CLEARANCE_STRIDE`](crate::human::CLEARANCE_STRIDE) steps, softened by one slack σ ≥ 0
//!   (cost ρσ + ρσ²). The human planner keeps the robot's *target* clear too, but a target the robot
//!   reaches late or overshoots is no guarantee: on the Willow Garage map the robot, tracking a
//!   target pulled diagonally by the leash, drove into an obstacle at 1.1 m/s.

use bvip_types::{Point2, Pose, Twist};

use crate::human::{Clearance, clearance_row, clearance_steps};
use crate::quad::{Cost, Rows};

/// The robot motion planner's weights and bounds.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotWeights {
    /// ω6: position tracking, per m².
    pub tracking: f64,
    /// ω6 (yaw): heading tracking, per rad².
    pub yaw_tracking: f64,
    /// ω7: effort on (vx, vy, wz).
    pub effort: [f64; 3],
    /// Command change, per (m/s)² or (rad/s)².
    pub command_change: f64,
    /// u_max: bounds on (vx, vy, wz), m/s and rad/s.
    pub command_max: [f64; 3],
    /// The fastest the robot backs up, m/s (0.1): a guide leads. Backing towards a person who has just
    /// been set walking brings them onto the robot.
    pub reverse_max_mps: f64,
    /// The heading target looks this far along the waypoints, m ([`path_headings`]).
    pub heading_lookahead_m: f64,
    /// r_robot: clearance of the predicted robot centre from obstacles, m (its radius and a margin).
    pub obstacle_clearance_m: f64,
    /// Obstacles farther than this from a nominal position get no half-plane, m.
    pub obstacle_horizon_m: f64,
    /// ρ: penalty of the clearance slack, per m (and per m²).
    pub slack_penalty: f64,
}

impl Default for RobotWeights {
    fn default() -> Self {
        Self {
            tracking: 20.0,
            yaw_tracking: 10.0,
            effort: [0.05, 0.2, 0.05],
            command_change: 0.5,
            command_max: bvip_msgs::defaults::ROBOT_MAX_TWIST,
            reverse_max_mps: 0.1,
            heading_lookahead_m: 0.1,
            obstacle_clearance_m: bvip_msgs::defaults::ROBOT_RADIUS_M + 0.1,
            obstacle_horizon_m: 1.0,
            // Ten times the human planner's: a slack the tracking term would buy at 1e3 (about
            // 0.1 m with the target 0.5 m off) is a collision here.
            slack_penalty: 1e4,
        }
    }
}

/// What the robot motion planner is given each period.
#[derive(Debug, Clone)]
pub struct RobotProblem<'a> {
    /// Pose now, map frame.
    pub pose: Pose,
    /// Targets x*_1 .. x*_M, m.
    pub targets: &'a [Point2],
    /// Heading targets ψ*_1 .. ψ*_M, rad (any branch: each is taken nearest the heading before it).
    pub headings: &'a [f64],
    /// The command being executed now.
    pub command_now: Twist,
    /// Nominal command per block.
    pub nominal: &'a [Twist],
    /// The RDM rollout under the nominal commands: body twists v̄_1 .. v̄_M, row-major [M, 3].
    pub twists: &'a [f32],
    /// Its sensitivity to each block's command: row-major [M × 3, B × 3].
    pub jacobian: &'a [f32],
    /// Step T, s.
    pub step_s: f64,
}

/// The robot motion planner's solution.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotPlan {
    /// Command per block.
    pub commands: Vec<Twist>,
    /// Predicted poses at steps 1 .. M under the planned commands.
    pub poses: Vec<Pose>,
    /// The obstacle slack used, m (0 when every clearance holds).
    pub slack_m: f64,
}

/// Headings along the person's waypoints: at each, the direction to the first later waypoint at least
/// `lookahead_m` away (the path's direction, steady however slowly the targets move), else the heading
/// before it (from `yaw_now`: near the goal the robot keeps facing as it does). The robot faces along
/// the path, as a guide dog does, rather than along the leash, which turns with every lag of the person.
pub fn path_headings(yaw_now: f64, waypoints: &[Point2], lookahead_m: f64) -> Vec<f64> {
    let mut prev = yaw_now;
    (0..waypoints.len())
        .map(|k| {
            let p = waypoints[k];
            if let Some(q) = waypoints[k + 1..]
                .iter()
                .find(|q| (q.x - p.x).hypot(q.y - p.y) >= lookahead_m)
            {
                prev = (q.y - p.y).atan2(q.x - p.x);
            }
            prev
        })
        .collect()
}

/// `headings` unwrapped from the heading now: each within π of the one before, so the tracking cost
/// never asks for a turn the long way round.
pub fn unwrap_from(yaw_now: f64, headings: &[f64]) -> Vec<f64> {
    let mut prev = yaw_now;
    headings
        .iter()
        .map(|&h| {
            prev += wrap(h - prev);
            prev
        })
        .collect()
}

pub use bvip_types::wrap_angle as wrap;

/// The rows index axes: poses as (x, y, ψ) and commands as (vx, vy, wz).
struct Linearised {
    /// Nominal poses (x, y, ψ) at steps 1..M.
    poses: Vec<[f64; 3]>,
    /// ∂(x, y, ψ)_k / ∂u, each [3][cols].
    grads: Vec<[Vec<f64>; 3]>,
}

fn linearise(problem: &RobotProblem<'_>) -> Linearised {
    let m = problem.targets.len();
    let cols = 3 * problem.nominal.len();
    let t = problem.step_s;
    let jac = |r: usize, c: usize| f64::from(problem.jacobian[r * cols + c]);
    let [mut x, mut y, mut psi] = problem.pose.axes();
    let mut gx = vec![0.0; cols];
    let mut gy = vec![0.0; cols];
    let mut gpsi = vec![0.0; cols];
    let mut poses = Vec::with_capacity(m);
    let mut grads = Vec::with_capacity(m);
    for k in 0..m {
        let v = &problem.twists[3 * k..3 * k + 3];
        let (vx, vy, wz) = (f64::from(v[0]), f64::from(v[1]), f64::from(v[2]));
        let (s, c) = psi.sin_cos();
        // The body twist rotated by the nominal heading, held there: the heading's effect on where
        // the twist goes is left out of the gradient, so position errors are corrected by moving
        // (the quadruped is holonomic), never by swinging the body round, which a linearisation
        // about one heading cannot predict.
        let (wx, wy) = (c * vx - s * vy, s * vx + c * vy);
        for i in 0..cols {
            let (jx, jy, jw) = (jac(3 * k, i), jac(3 * k + 1, i), jac(3 * k + 2, i));
            gx[i] += t * (c * jx - s * jy);
            gy[i] += t * (s * jx + c * jy);
            gpsi[i] += t * jw;
        }
        x += t * wx;
        y += t * wy;
        psi += t * wz;
        poses.push([x, y, psi]);
        grads.push([gx.clone(), gy.clone(), gpsi.clone()]);
    }
    Linearised { poses, grads }
}

/// Builds the robot subproblem on z = [u_0 .. u_{B−1}, σ].
pub fn build(
    problem: &RobotProblem<'_>,
    w: &RobotWeights,
    clearance: &dyn Clearance,
) -> (Cost, Rows) {
    let b = problem.nominal.len();
    let n = 3 * b;
    let sigma = n;
    let mut cost = Cost::new(n + 1);
    let mut rows = Rows::new(n + 1);
    let lin = linearise(problem);
    let yaw_targets = unwrap_from(problem.pose.yaw, problem.headings);
    let nominal = |i: usize| problem.nominal[i / 3].axes()[i % 3];
    let command_now = problem.command_now.axes();
    for (k, (pose, grad)) in lin.poses.iter().zip(&lin.grads).enumerate() {
        let targets = [problem.targets[k][0], problem.targets[k][1], yaw_targets[k]];
        for axis in 0..3 {
            let g = &grad[axis];
            let offset: f64 = (0..n).map(|i| g[i] * nominal(i)).sum();
            let coeffs: Vec<(usize, f64)> = (0..n).map(|i| (i, g[i])).collect();
            let weight = if axis < 2 { w.tracking } else { w.yaw_tracking };
            cost.square(weight, pose[axis] - offset - targets[axis], &coeffs);
        }
    }
    for blk in 0..b {
        for (j, now_j) in command_now.iter().enumerate() {
            let i = 3 * blk + j;
            cost.square(w.effort[j], 0.0, &[(i, 1.0)]);
            if blk == 0 {
                cost.square(w.command_change, -now_j, &[(i, 1.0)]);
            } else {
                cost.square(w.command_change, 0.0, &[(i, 1.0), (i - 3, -1.0)]);
            }
            rows.at_least(&[(i, -1.0)], -w.command_max[j]);
            let lowest = if j == 0 {
                w.reverse_max_mps.min(w.command_max[0])
            } else {
                w.command_max[j]
            };
            rows.at_least(&[(i, 1.0)], -lowest);
        }
    }
    rows.at_least(&[(sigma, 1.0)], 0.0);
    cost.linear(sigma, w.slack_penalty);
    cost.square(w.slack_penalty, 0.0, &[(sigma, 1.0)]);
    // A row with no obstacle near is kept (zero coefficients) so the problem's shape is fixed.
    for k in clearance_steps(lin.poses.len()) {
        let (pose, grad) = (&lin.poses[k], &lin.grads[k]);
        clearance_row(
            &mut rows,
            clearance,
            Point2::new(pose[0], pose[1]),
            w.obstacle_horizon_m,
            |dist, nrm| {
                // n·(x̄ + G (u − ū)) ≥ n·x̄ − dist + r_robot − σ.
                let mut coeffs: Vec<(usize, f64)> = (0..n)
                    .map(|i| (i, nrm[0] * grad[0][i] + nrm[1] * grad[1][i]))
                    .collect();
                let offset: f64 = coeffs.iter().map(|&(i, c)| c * nominal(i)).sum();
                coeffs.push((sigma, 1.0));
                (coeffs, w.obstacle_clearance_m - dist + offset)
            },
        );
    }
    (cost, rows)
}

/// The plan from a solution z of [`build`]'s problem.
pub fn plan_from(problem: &RobotProblem<'_>, z: &[f64]) -> RobotPlan {
    let b = problem.nominal.len();
    let commands: Vec<Twist> = (0..b)
        .map(|k| Twist::from_axes([z[3 * k], z[3 * k + 1], z[3 * k + 2]]))
        .collect();
    let lin = linearise(problem);
    let poses = lin
        .poses
        .iter()
        .zip(&lin.grads)
        .map(|(pose, grad)| {
            let mut p = *pose;
            for (axis, g) in grad.iter().enumerate() {
                p[axis] += (0..3 * b)
                    .map(|i| g[i] * (z[i] - problem.nominal[i / 3].axes()[i % 3]))
                    .sum::<f64>();
            }
            Pose::from_axes(p)
        })
        .collect();
    RobotPlan {
        commands,
        poses,
        slack_m: z[3 * b].max(0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::human::{block_of, block_ranges};
    use crate::qp::{SolveLimits, solve_in};

    /// A toy RDM: the robot's twist equals the command of the previous row (one step of lag).
    fn toy(m: usize, b: usize, nominal: &[Twist], now: Twist) -> (Vec<f32>, Vec<f32>) {
        let cols = 3 * b;
        let ranges = block_ranges(m - 1, b);
        let mut v = Vec::new();
        let mut j = vec![0.0f32; 3 * m * cols];
        for k in 0..m {
            if k == 0 {
                v.extend(now.axes().map(|x| x as f32));
                continue;
            }
            let blk = block_of(k - 1, &ranges);
            v.extend(nominal[blk].axes().map(|x| x as f32));
            for a in 0..3 {
                j[(3 * k + a) * cols + 3 * blk + a] = 1.0;
            }
        }
        (v, j)
    }

    fn solve(problem: &RobotProblem<'_>, w: &RobotWeights) -> RobotPlan {
        solve_near(problem, w, &crate::human::OpenSpace)
    }

    fn solve_near(
        problem: &RobotProblem<'_>,
        w: &RobotWeights,
        clearance: &dyn Clearance,
    ) -> RobotPlan {
        let (cost, rows) = build(problem, w, clearance);
        let limits = SolveLimits {
            max_iter: 100,
            time_limit_s: 1.0,
        };
        let s = solve_in(&mut None, &cost, &rows, limits).unwrap();
        plan_from(problem, &s.x)
    }

    #[test]
    fn drives_to_targets_ahead_and_to_the_side_within_the_bounds() {
        let (m, b) = (25, 5);
        let nominal = vec![Twist::default(); b];
        let (v, j) = toy(m, b, &nominal, Twist::default());
        // Targets moving along +x at 1 m/s from the robot, which faces +y.
        let targets: Vec<Point2> = (1..=m).map(|k| Point2::new(0.02 * k as f64, 0.0)).collect();
        let headings = vec![0.0; m];
        let problem = RobotProblem {
            pose: Pose {
                yaw: std::f64::consts::FRAC_PI_2,
                ..Pose::default()
            },
            targets: &targets,
            headings: &headings,
            command_now: Twist::default(),
            nominal: &nominal,
            twists: &v,
            jacobian: &j,
            step_s: 0.02,
        };
        let w = RobotWeights::default();
        let plan = solve(&problem, &w);
        for u in &plan.commands {
            for (a, axis) in u.axes().iter().enumerate() {
                assert!(axis.abs() <= w.command_max[a] + 1e-6, "{u:?}");
            }
        }
        // +x in the map is −y in the body of a robot facing +y: it steps right and turns right.
        let u = plan.commands[0];
        assert!(u.vy < -0.1 && u.wz < -0.1, "{u:?}");
        let end = plan.poses.last().unwrap();
        assert!(end.x > 0.15, "the robot moves towards the targets: {end:?}");
    }

    #[test]
    fn keeps_the_predicted_robot_off_a_wall_its_targets_run_into() {
        let (m, b) = (25, 5);
        let forward = Twist {
            vx: 0.8,
            ..Twist::default()
        };
        let nominal = vec![forward; b];
        let (v, j) = toy(m, b, &nominal, forward);
        // Targets ahead that drift into the wall (y from 0 to 1 m over the horizon).
        let targets: Vec<Point2> = (1..=m)
            .map(|k| Point2::new(0.016 * k as f64, 0.04 * k as f64))
            .collect();
        let headings = vec![0.0; m];
        let problem = RobotProblem {
            pose: Pose::default(),
            targets: &targets,
            headings: &headings,
            command_now: forward,
            nominal: &nominal,
            twists: &v,
            jacobian: &j,
            step_s: 0.02,
        };
        let w = RobotWeights::default();
        let free = solve(&problem, &w);
        // A wall along y = 0.6, the robot below it.
        let walled = solve_near(&problem, &w, &crate::human::tests::WallAlongX(0.6));
        let y_max = |plan: &RobotPlan| plan.poses.iter().map(|p| p.y).fold(f64::MIN, f64::max);
        // Unconstrained, the robot heads for the targets past where the wall allows it...
        assert!(
            y_max(&free) > 0.6 - w.obstacle_clearance_m + 0.02,
            "{}",
            y_max(&free)
        );
        // ...with the wall, no predicted pose comes closer than r_robot (the rows hold at every
        // CLEARANCE_STRIDE-th step; between them the pose moves by little more than a step's travel).
        assert!(walled.slack_m < 1e-6, "{}", walled.slack_m);
        let tolerance = crate::human::CLEARANCE_STRIDE as f64 * 0.02 * 0.5;
        assert!(
            y_max(&walled) <= 0.6 - w.obstacle_clearance_m + tolerance,
            "{}",
            y_max(&walled)
        );
        assert!(free.slack_m < 1e-6, "{}", free.slack_m);
    }

    #[test]
    fn path_headings_look_ahead_and_hold_at_the_goal() {
        // Slow targets along +y, then collapsed on the goal.
        let wps: Vec<Point2> = (0..10)
            .map(|k| Point2::new(0.0, 0.05 * k.min(6) as f64))
            .collect();
        let h = path_headings(1.0, &wps, 0.1);
        let up = std::f64::consts::FRAC_PI_2;
        assert!(h[..5].iter().all(|y| (y - up).abs() < 1e-12), "{h:?}");
        // Past the last waypoint 0.1 m ahead the heading holds.
        assert!(h[5..].iter().all(|y| (y - up).abs() < 1e-12), "{h:?}");
        // All on one point: the heading now.
        assert_eq!(
            path_headings(1.0, &[Point2::new(2.0, 2.0); 3], 0.1),
            vec![1.0; 3]
        );
    }

    #[test]
    fn headings_unwrap_from_the_heading_now() {
        // Just past the ±π cut from yaw 3.0: −3.1 is 3.18 on this branch, and the next stays near it.
        let yaws = unwrap_from(3.0, &[-3.1, 3.1]);
        let tau = std::f64::consts::TAU;
        assert!((yaws[0] - (tau - 3.1)).abs() < 1e-12, "{yaws:?}");
        assert!((yaws[1] - 3.1).abs() < 1e-12, "{yaws:?}");
        assert!((wrap(3.5) - (3.5 - tau)).abs() < 1e-12);
    }
}
