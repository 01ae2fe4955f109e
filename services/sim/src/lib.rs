//! The simulated world that stands in for a real robot and a real blindfolded person: a quadruped, a
//! motorized leash and people who differ, on an occupancy grid, with noisy sensors. Deterministic for a
//! given seed, fixed step (default 50 Hz), no Zenoh. Every number obtained from it is simulated.
//!
//! - [`params`]: every parameter with its default and the reason for it; [`SimParams::validate`].
//! - [`World`]: one robot, leash and person on a map, stepped with a velocity command and a leash target.
//! - [`population`]: the seeded "volunteers" and the held-out people.
//! - [`crowd`]: pedestrians on fixed routes, seen by the LiDAR, their contacts counted.
//! - [`sensors`]: what the robot measures (odometry, force sensor, length encoder, direction IMU, torso
//!   tag, 2D LiDAR by ray casting).

pub mod crowd;
pub mod dataset;
pub mod leash;
pub mod noise;
pub mod params;
pub mod person;
pub mod population;
pub mod protocol;
pub mod robot;
pub mod sensors;
pub mod world;

pub use bvip_types::{Pose, Twist};
pub use crowd::Pedestrian;
pub use params::{LeashParams, PersonParams, RobotParams, SensorParams, SimParams};
pub use world::{Collisions, LeashTarget, Truth, World};

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A parameter is out of range or not a number.
    #[error("simulation parameter {field}: {message}")]
    Parameter {
        /// The parameter's path, e.g. `person.reaction_delay_s`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A start position is inside an obstacle or off the map.
    #[error("{what} start ({x:.2}, {y:.2}) m is not on free space of the map")]
    BlockedStart {
        /// Robot or person.
        what: &'static str,
        /// x, m.
        x: f64,
        /// y, m.
        y: f64,
    },
}

/// Where a guided walk starts the person: this far behind the leash's attachment point, along the
/// robot's heading, m (0.95: 1.2 m between the robot's and the person's centres, the leash length the
/// human motion planner prefers, so a walk starts as it goes on; from 1.5 m the robot waited for the
/// person to close the gap while they picked up their pace, and met them at 0.8 m).
pub const PERSON_START_BEHIND_ATTACHMENT_M: f64 = 0.95;

/// The person's start for a robot starting at `robot`: [`PERSON_START_BEHIND_ATTACHMENT_M`] behind the
/// attachment point of `leash`, m (map frame).
pub fn person_start(robot: Pose, leash: &LeashParams) -> (f64, f64) {
    robot.transform(leash.attach_x_m - PERSON_START_BEHIND_ATTACHMENT_M, 0.0)
}

pub use bvip_types::wrap_angle;

/// `next`, moved from `current` by at most `max_step`.
pub fn rate_limit(current: f64, next: f64, max_step: f64) -> f64 {
    current + (next - current).clamp(-max_step, max_step)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_person_starts_behind_the_attachment_along_the_heading() {
        let leash = LeashParams::default();
        let robot = Pose {
            x: 2.0,
            y: 1.0,
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let (x, y) = person_start(robot, &leash);
        let behind = PERSON_START_BEHIND_ATTACHMENT_M - leash.attach_x_m;
        assert!(
            (x - 2.0).abs() < 1e-12 && (y - (1.0 - behind)).abs() < 1e-12,
            "({x}, {y})"
        );
    }

    #[test]
    fn angles_wrap_and_rates_limit() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
        assert_eq!(rate_limit(0.0, 5.0, 1.0), 1.0);
        assert_eq!(rate_limit(0.0, -0.5, 1.0), -0.5);
    }
}
