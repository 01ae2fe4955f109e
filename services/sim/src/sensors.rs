//! What the robot measures, with noise: SLAM pose and odometry, the leash's force sensor, length encoder
//! and direction IMU, the person's torso tag (when seen), and a 2D LiDAR by ray casting against the map.

use bvip_grid::{Grid, distance, line};
pub use bvip_types::{LeashReading, Scan};

use crate::noise::Noise;
use crate::params::{SensorParams, SimParams};
use crate::world::Truth;
use crate::{Pose, Twist, wrap_angle};

/// Tension below which the force sensor reports the leash slack, N.
pub const SLACK_BELOW_N: f64 = 0.5;
/// The torso tag camera sees behind the robot within this half-angle, rad (±75°).
pub const TAG_HALF_FOV_RAD: f64 = 1.309;
/// The torso tag is detected up to this distance, m.
pub const TAG_MAX_RANGE_M: f64 = 3.0;

/// Everything the sensors give in one step.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorFrame {
    /// Simulated time of the sample, s.
    pub t_s: f64,
    /// Robot pose (SLAM).
    pub robot_pose: Pose,
    /// Robot body twist (odometry).
    pub robot_twist: Twist,
    /// The leash.
    pub leash: LeashReading,
    /// The person's torso relative to the robot (body frame, m), when the tag is detected.
    pub tag_body_m: Option<(f64, f64)>,
    /// A LiDAR scan, when one is due this step.
    pub scan: Option<Scan>,
}

/// The sensors' own random stream and schedule: reading them never changes the dynamics.
#[derive(Debug, Clone)]
pub struct Sensors {
    noise: Noise,
    next_scan_s: f64,
    /// Clearance of every map cell, m, for fast ray casting; computed only when the LiDAR is on.
    clearance_m: Option<Vec<f32>>,
}

impl Sensors {
    /// Sensors with their own seed, for `grid`.
    pub fn new(params: &SensorParams, grid: &Grid, seed: u64) -> Self {
        let clearance_m = (params.lidar_hz > 0.0).then(|| distance::clearance_m(grid));
        Self {
            noise: Noise::new(seed),
            next_scan_s: 0.0,
            clearance_m,
        }
    }

    /// Reads every sensor against `truth`; the LiDAR also sees `bodies` (x, y, radius, m, map frame:
    /// the guided person and the crowd).
    pub fn read(
        &mut self,
        params: &SimParams,
        grid: &Grid,
        truth: &Truth,
        bodies: &[(f64, f64, f64)],
    ) -> SensorFrame {
        let s = &params.sensors;
        let n = &mut self.noise;
        let pose = truth.robot_pose;
        let robot_pose = Pose {
            x: pose.x + s.pose_sigma_m * n.gauss(),
            y: pose.y + s.pose_sigma_m * n.gauss(),
            yaw: wrap_angle(pose.yaw + s.yaw_sigma_rad * n.gauss()),
        };
        let tw = truth.robot_twist;
        let robot_twist = Twist {
            vx: tw.vx + s.velocity_sigma_mps * n.gauss(),
            vy: tw.vy + s.velocity_sigma_mps * n.gauss(),
            wz: tw.wz + s.velocity_sigma_mps * n.gauss(),
        };
        let (ex, ey, ez) = truth.leash_direction;
        let (bx, by) = pose.to_body(ex, ey);
        // A slack line droops and swings: its direction reading is far noisier.
        let dir_sigma = if truth.slack {
            10.0 * s.direction_sigma_rad
        } else {
            s.direction_sigma_rad
        };
        let tension_n = (truth.tension_n + s.force_sigma_n * n.gauss()).max(0.0);
        let leash = LeashReading {
            tension_n,
            length_m: truth.leash_length_m + s.length_sigma_m * n.gauss(),
            yaw_rad: wrap_angle(by.atan2(bx) + dir_sigma * n.gauss()),
            pitch_rad: ez.atan2(bx.hypot(by)) + dir_sigma * n.gauss(),
            motor_current_a: truth.motor_current_a,
            slack: tension_n < SLACK_BELOW_N,
            length_rate_mps: truth.leash_length_rate_mps + s.length_rate_sigma_mps * n.gauss(),
            // A slack line swings: its gyro reads the swing, not the person.
            yaw_rate_radps: truth.leash_yaw_rate_radps
                + if truth.slack { 10.0 } else { 1.0 } * s.gyro_sigma_radps * n.gauss(),
        };

        let tag_body_m = if s.tag_enabled && truth.person_position_m.0.is_finite() {
            let (px, py) = truth.person_position_m;
            let (rx, ry) = pose.to_body(px - pose.x, py - pose.y);
            let behind = wrap_angle(ry.atan2(rx) - std::f64::consts::PI).abs() <= TAG_HALF_FOV_RAD;
            let seen = behind && rx.hypot(ry) <= TAG_MAX_RANGE_M && n.chance(s.tag_detection_prob);
            seen.then(|| {
                (
                    rx + s.tag_sigma_m * n.gauss(),
                    ry + s.tag_sigma_m * n.gauss(),
                )
            })
        } else {
            None
        };

        // The clearance exists exactly when the LiDAR is on (computed once, at construction).
        let scan = match &self.clearance_m {
            Some(clearance) if truth.t_s + 1e-9 >= self.next_scan_s => {
                self.next_scan_s = truth.t_s + 1.0 / s.lidar_hz;
                Some(scan(s, grid, clearance, &pose, bodies, n))
            }
            _ => None,
        };
        SensorFrame {
            t_s: truth.t_s,
            robot_pose,
            robot_twist,
            leash,
            tag_body_m,
            scan,
        }
    }
}

/// Casts the LiDAR's beams from the robot's centre against the map and people's bodies (x, y, radius).
fn scan(
    s: &SensorParams,
    grid: &Grid,
    clearance_m: &[f32],
    pose: &Pose,
    bodies: &[(f64, f64, f64)],
    n: &mut Noise,
) -> Scan {
    let res = grid.resolution_m();
    let (gx, gy) = grid.to_grid_frame(pose.x, pose.y);
    let origin = (gx / res, gy / res);
    let max_cells = s.lidar_max_range_m / res;
    let increment = std::f64::consts::TAU / s.lidar_beams as f64;
    let angle_min = -std::f64::consts::PI;
    let grid_yaw = grid.origin().yaw_rad;
    let mut ranges = Vec::with_capacity(s.lidar_beams);
    for k in 0..s.lidar_beams {
        let body_angle = angle_min + k as f64 * increment;
        let world_angle = pose.yaw + body_angle;
        let (dy, dx) = (world_angle - grid_yaw).sin_cos();
        let wall = cast(grid, clearance_m, origin, (dx, dy), max_cells).map(|t| t * res);
        // People's bodies: ray-circle intersections in the map frame.
        let (wy, wx) = world_angle.sin_cos();
        let body = bodies
            .iter()
            .filter_map(|&(px, py, radius)| {
                let (ox, oy) = (pose.x - px, pose.y - py);
                let b = ox * wx + oy * wy;
                let c = ox * ox + oy * oy - radius * radius;
                let disc = b * b - c;
                (disc >= 0.0).then(|| -b - disc.sqrt()).filter(|&t| t > 0.0)
            })
            .reduce(f64::min);
        let hit = match (wall, body) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        let range = match hit {
            Some(d) if d >= s.lidar_min_range_m && d <= s.lidar_max_range_m => {
                (d + s.lidar_sigma_m * n.gauss()) as f32
            }
            _ => f32::INFINITY,
        };
        ranges.push(range);
    }
    Scan {
        angle_min_rad: angle_min,
        angle_increment_rad: increment,
        range_min_m: s.lidar_min_range_m,
        range_max_m: s.lidar_max_range_m,
        scan_time_s: 1.0 / s.lidar_hz,
        ranges_m: ranges,
    }
}

/// Distance (cells) along a ray to the first impassable cell, at most `max_cells`. Leaps by the cell
/// clearance while far from obstacles (sphere tracing: no obstacle lies within clearance - √2 cells of
/// any point of a cell), then finishes with the exact cell traversal, so the result is that of the
/// traversal alone, found in a fraction of the steps.
fn cast(
    grid: &Grid,
    clearance_m: &[f32],
    origin: (f64, f64),
    dir: (f64, f64),
    max_cells: f64,
) -> Option<f64> {
    let res = grid.resolution_m();
    let (w, h) = (grid.width() as f64, grid.height() as f64);
    let mut t = 0.0;
    loop {
        let p = (origin.0 + t * dir.0, origin.1 + t * dir.1);
        let Some(i) = grid.index(p.0.floor() as i64, p.1.floor() as i64) else {
            break;
        };
        // The grid edge counts as a wall: never leap past it.
        let to_edge = p.0.min(w - p.0).min(p.1).min(h - p.1);
        let safe = (f64::from(clearance_m[i]) / res - std::f64::consts::SQRT_2).min(to_edge - 1.0);
        if safe < 2.0 {
            break;
        }
        t += safe;
        if t > max_cells {
            return None;
        }
    }
    let p = (origin.0 + t * dir.0, origin.1 + t * dir.1);
    line::raycast(p, dir, max_cells - t, |c, r| !grid.is_passable(c, r)).map(|d| d + t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvip_grid::{FREE, OCCUPIED, Origin};

    #[test]
    fn leaping_casts_equal_plain_traversal() {
        let mut g = Grid::filled(300, 200, 0.05, Origin::default(), FREE).unwrap();
        let mut noise = Noise::new(3);
        for _ in 0..400 {
            let (c, r) = (
                noise.uniform(0.0, 300.0) as i64,
                noise.uniform(0.0, 200.0) as i64,
            );
            g.set(c, r, OCCUPIED);
        }
        let clearance = distance::clearance_m(&g);
        for _ in 0..3000 {
            let origin = (noise.uniform(0.0, 300.0), noise.uniform(0.0, 200.0));
            let a = noise.uniform(-3.2, 3.2);
            let dir = (a.cos(), a.sin());
            let plain = line::raycast(origin, dir, 240.0, |c, r| !g.is_passable(c, r));
            let fast = cast(&g, &clearance, origin, dir, 240.0);
            match (plain, fast) {
                (Some(x), Some(y)) => assert!((x - y).abs() < 1e-9, "{origin:?} {a}: {x} vs {y}"),
                (None, None) => {}
                other => panic!("{origin:?} {a}: {other:?}"),
            }
        }
    }
}
