//! The hardware the gateway drives, as traits, so a CAN or UDP driver for a real quadruped and leash motor
//! replaces the simulation without touching the safety layer or the loops. Everything the control loop
//! needs of the hardware comes through them (the slack judgement included); the simulation backend is
//! one implementation (`crate::sim`).

pub use bvip_types::{LeashReading, Pose, Scan, Twist};

/// A driver failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriverError {
    /// The device did not answer in time.
    #[error("{device}: no answer within {timeout_ms} ms")]
    Timeout {
        /// Which device.
        device: &'static str,
        /// How long we waited.
        timeout_ms: u64,
    },
    /// The device reported a fault.
    #[error("{device}: {message}")]
    Fault {
        /// Which device.
        device: &'static str,
        /// Its report.
        message: String,
    },
}

/// What the robot's odometry (or SLAM) reports.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Odometry {
    /// Pose in the map frame.
    pub pose: Pose,
    /// Body twist.
    pub twist: Twist,
}

/// The quadruped's locomotion controller.
pub trait QuadrupedDriver {
    /// Sends a body velocity command.
    fn send_velocity(&mut self, twist: Twist) -> Result<(), DriverError>;
    /// Reads odometry.
    fn read_odometry(&mut self) -> Result<Odometry, DriverError>;
}

/// The leash motor and its sensors.
pub trait LeashDriver {
    /// Sets the motor current, A, and the longest length it may pay out, m.
    fn set_current(&mut self, current_a: f64, max_length_m: f64) -> Result<(), DriverError>;
    /// Reads the force sensor, length encoder, direction IMU and current.
    fn read(&mut self) -> Result<LeashReading, DriverError>;
}

/// The robot's 2D LiDAR.
pub trait LidarDriver {
    /// The newest scan since the last call (body frame), or None when none has come since.
    fn read_scan(&mut self) -> Result<Option<Scan>, DriverError>;
}
