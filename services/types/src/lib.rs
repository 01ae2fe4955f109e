//! The vocabulary the cores share, one type per concept: a planar [`Point2`] and [`Vector2`]
//! (nalgebra's), a planar [`Pose`], a body [`Twist`], a [`LeashReading`] and a LiDAR [`Scan`]. The simulator's sensors produce them, the gateway's drivers report them, the
//! mapping service's person filter consumes them; the contract's messages (`bvip.v1`) are their form on
//! the bus, converted here and nowhere else. [`InvalidSetting`] is the one error of a setting no core
//! can use.

use bvip_msgs as msgs;

/// A point in the plane, m (map frame unless said otherwise).
pub type Point2 = nalgebra::Point2<f64>;

/// A vector in the plane: a force, N; an offset, m; a velocity, m/s (the unit is in the name that
/// holds it).
pub type Vector2 = nalgebra::Vector2<f64>;

/// `angle`, rad, wrapped into (-π, π].
pub fn wrap_angle(angle: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let a = (angle + PI).rem_euclid(TAU) - PI;
    if a <= -PI { a + TAU } else { a }
}

/// A planar pose: position, m, and heading, rad (map frame unless said otherwise).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pose {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Heading, rad.
    pub yaw: f64,
}

impl Pose {
    /// The map-frame point of body-frame point (bx, by).
    pub fn transform(&self, bx: f64, by: f64) -> (f64, f64) {
        let (s, c) = self.yaw.sin_cos();
        (self.x + c * bx - s * by, self.y + s * bx + c * by)
    }

    /// The body-frame components of map-frame vector (vx, vy).
    pub fn to_body(&self, vx: f64, vy: f64) -> (f64, f64) {
        let (s, c) = self.yaw.sin_cos();
        (c * vx + s * vy, -s * vx + c * vy)
    }

    /// (x, y, yaw): the axes a planner's rows index.
    pub fn axes(&self) -> [f64; 3] {
        [self.x, self.y, self.yaw]
    }

    /// The pose of axes (x, y, yaw).
    pub fn from_axes([x, y, yaw]: [f64; 3]) -> Self {
        Self { x, y, yaw }
    }
}

impl From<msgs::Pose2D> for Pose {
    fn from(p: msgs::Pose2D) -> Self {
        Self {
            x: p.x,
            y: p.y,
            yaw: p.yaw,
        }
    }
}

impl From<Pose> for msgs::Pose2D {
    fn from(p: Pose) -> Self {
        Self {
            x: p.x,
            y: p.y,
            yaw: p.yaw,
        }
    }
}

/// A planar body twist: m/s and rad/s, in the body frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Twist {
    /// Forward, m/s.
    pub vx: f64,
    /// Left, m/s.
    pub vy: f64,
    /// Yaw rate, rad/s.
    pub wz: f64,
}

impl Twist {
    /// Zero in every component.
    pub fn is_zero(&self) -> bool {
        self.vx == 0.0 && self.vy == 0.0 && self.wz == 0.0
    }

    /// (vx, vy, wz): the axes a planner's rows index.
    pub fn axes(&self) -> [f64; 3] {
        [self.vx, self.vy, self.wz]
    }

    /// The twist of axes (vx, vy, wz).
    pub fn from_axes([vx, vy, wz]: [f64; 3]) -> Self {
        Self { vx, vy, wz }
    }
}

impl From<msgs::Twist2D> for Twist {
    fn from(t: msgs::Twist2D) -> Self {
        Self {
            vx: t.vx,
            vy: t.vy,
            wz: t.wz,
        }
    }
}

impl From<Twist> for msgs::Twist2D {
    fn from(t: Twist) -> Self {
        Self {
            vx: t.vx,
            vy: t.vy,
            wz: t.wz,
        }
    }
}

/// What the leash's sensors read at one instant: the force sensor, the length encoder, the direction
/// IMU and the motor. One type from the sensor (or its driver) to the person filter; on the bus it is
/// `bvip.v1.LeashState`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LeashReading {
    /// Force sensor, N (≥ 0).
    pub tension_n: f64,
    /// Reeled-out length from the length encoder, m.
    pub length_m: f64,
    /// Direction IMU yaw in the body frame, rad.
    pub yaw_rad: f64,
    /// Direction IMU pitch (elevation), rad.
    pub pitch_rad: f64,
    /// Motor current, A.
    pub motor_current_a: f64,
    /// The line is slack as the force sensor sees it (below its slack threshold).
    pub slack: bool,
    /// Length rate from the motor's encoder, m/s.
    pub length_rate_mps: f64,
    /// Yaw rate of the leash direction in the map frame, from the leash IMU's gyro, rad/s.
    pub yaw_rate_radps: f64,
}

impl LeashReading {
    /// The reading as a `LeashState` under `header`.
    pub fn to_message(&self, header: msgs::Header) -> msgs::LeashState {
        msgs::LeashState {
            header: Some(header),
            tension_n: self.tension_n,
            length_m: self.length_m,
            yaw_rad: self.yaw_rad,
            pitch_rad: self.pitch_rad,
            motor_current_a: self.motor_current_a,
            slack: self.slack,
            length_rate_mps: self.length_rate_mps,
            direction_yaw_rate_radps: self.yaw_rate_radps,
        }
    }
}

impl From<&msgs::LeashState> for LeashReading {
    fn from(m: &msgs::LeashState) -> Self {
        Self {
            tension_n: m.tension_n,
            length_m: m.length_m,
            yaw_rad: m.yaw_rad,
            pitch_rad: m.pitch_rad,
            motor_current_a: m.motor_current_a,
            slack: m.slack,
            length_rate_mps: m.length_rate_mps,
            yaw_rate_radps: m.direction_yaw_rate_radps,
        }
    }
}

/// One 2D LiDAR scan in the robot's body frame, beams counter-clockwise from `angle_min_rad`. One type
/// from the sensor (or its driver) to the gateway's collision monitor; on the bus it is
/// `bvip.v1.LaserScan`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scan {
    /// Angle of the first beam, rad.
    pub angle_min_rad: f64,
    /// Angle between beams, rad.
    pub angle_increment_rad: f64,
    /// Shortest valid range, m.
    pub range_min_m: f64,
    /// Longest valid range, m.
    pub range_max_m: f64,
    /// Time between scans, s.
    pub scan_time_s: f64,
    /// Ranges, m; `f32::INFINITY` (or anything outside the valid range) when nothing was hit.
    pub ranges_m: Vec<f32>,
}

impl Scan {
    /// The body-frame points (m) of the valid ranges.
    pub fn points_m(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.ranges_m.iter().enumerate().filter_map(|(k, &r)| {
            let r = f64::from(r);
            (r.is_finite() && r >= self.range_min_m && r <= self.range_max_m).then(|| {
                let (s, c) = (self.angle_min_rad + k as f64 * self.angle_increment_rad).sin_cos();
                (r * c, r * s)
            })
        })
    }

    /// The scan as a `LaserScan` under `header`.
    pub fn to_message(&self, header: msgs::Header) -> msgs::LaserScan {
        msgs::LaserScan {
            header: Some(header),
            angle_min_rad: self.angle_min_rad,
            angle_max_rad: self.angle_min_rad
                + self.angle_increment_rad * self.ranges_m.len().saturating_sub(1) as f64,
            angle_increment_rad: self.angle_increment_rad,
            time_increment_s: 0.0,
            scan_time_s: self.scan_time_s,
            range_min_m: self.range_min_m,
            range_max_m: self.range_max_m,
            ranges_m: self.ranges_m.clone(),
            intensities: Vec::new(),
        }
    }
}

/// A setting no process can use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value}: {expected}")]
pub struct InvalidSetting {
    /// The key, with its table (`mpc.models.hmp`).
    pub key: String,
    /// The value found.
    pub value: String,
    /// What it must be.
    pub expected: String,
}

impl InvalidSetting {
    /// Refuses the first of `values` (name, value) under `table` that is not a positive finite
    /// number.
    pub fn require_positive(table: &str, values: &[(&str, f64)]) -> Result<(), InvalidSetting> {
        match values.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            Some((name, v)) => Err(Self::new(
                format!("{table}.{name}"),
                v,
                "must be a positive finite number",
            )),
            None => Ok(()),
        }
    }

    /// `key` = `value`, refused: it `expected`.
    pub fn new(
        key: impl Into<String>,
        value: impl std::fmt::Display,
        expected: impl Into<String>,
    ) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
            expected: expected.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_leash_reading_survives_the_bus_form() {
        let r = LeashReading {
            tension_n: 6.5,
            length_m: 1.2,
            yaw_rad: 3.0,
            pitch_rad: -0.4,
            motor_current_a: 1.1,
            slack: true,
            length_rate_mps: -0.2,
            yaw_rate_radps: 0.3,
        };
        let m = r.to_message(msgs::Header::default());
        assert_eq!(LeashReading::from(&m), r);
    }

    #[test]
    fn a_pose_maps_body_points_and_vectors_consistently() {
        let p = Pose {
            x: 1.0,
            y: 2.0,
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let (x, y) = p.transform(1.0, 0.0);
        assert!((x - 1.0).abs() < 1e-12 && (y - 3.0).abs() < 1e-12);
        let (bx, by) = p.to_body(0.0, 1.0);
        assert!((bx - 1.0).abs() < 1e-12 && by.abs() < 1e-12);
        let back: Pose = msgs::Pose2D::from(p).into();
        assert_eq!(back, p);
    }
}
