//! The hardware the gateway drives, as traits, so a CAN or UDP driver for a real quadruped and leash motor
//! replaces the simulation without touching the safety layer or the loops; and the simulation backend.

use std::sync::Arc;

use bvip_grid::Grid;
use bvip_sim::{Pose, SimParams, Twist as SimTwist, World};

use crate::safety::Twist;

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
    /// Pose in the map frame, m and rad.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Heading, rad.
    pub yaw_rad: f64,
    /// Body twist.
    pub twist: Twist,
}

/// What the leash's sensors report.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LeashSensors {
    /// Force sensor, N.
    pub tension_n: f64,
    /// Length encoder, m.
    pub length_m: f64,
    /// Direction IMU yaw in the body frame, rad.
    pub yaw_rad: f64,
    /// Direction IMU pitch, rad.
    pub pitch_rad: f64,
    /// Motor current, A.
    pub current_a: f64,
    /// Length rate from the motor's encoder, m/s.
    pub length_rate_mps: f64,
    /// Yaw rate of the leash direction in the world (leash IMU gyro), rad/s.
    pub yaw_rate_radps: f64,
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
    fn read(&mut self) -> Result<LeashSensors, DriverError>;
}

/// The simulation backend: one simulated world stepped at the tension loop's rate; the robot takes the
/// latest velocity command, the leash the latest current. Every number from it is simulated.
pub struct SimBackend {
    world: World,
    twist: Twist,
    current_a: f64,
    max_length_m: f64,
    frame: Option<bvip_sim::sensors::SensorFrame>,
    pending_scan: Option<bvip_sim::sensors::Scan>,
}

impl SimBackend {
    /// A world on `grid` with the robot at `robot` and the person at `person`, stepped every
    /// `params.step_s` (the tension loop's period, e.g. 0.002 s).
    pub fn new(
        params: SimParams,
        grid: Arc<Grid>,
        robot: Pose,
        person: Option<(f64, f64)>,
    ) -> Result<Self, bvip_sim::SimError> {
        let max_length_m = params.leash.max_length_m;
        Ok(Self {
            world: World::new(params, grid, robot, person)?,
            twist: Twist::default(),
            current_a: 0.0,
            max_length_m,
            frame: None,
            pending_scan: None,
        })
    }

    /// Advances the world one step with the commands given so far; returns the truth.
    pub fn step(&mut self) -> bvip_sim::Truth {
        let t = self.twist;
        let truth = self.world.step_current(
            SimTwist {
                vx: t.vx,
                vy: t.vy,
                wz: t.wz,
            },
            self.current_a,
            self.max_length_m,
        );
        self.frame = self.world.sense();
        // Scans come at their own rate: keep the newest until it is taken.
        if let Some(scan) = self.frame.as_mut().and_then(|f| f.scan.take()) {
            self.pending_scan = Some(scan);
        }
        truth
    }

    /// The newest LiDAR scan not taken yet.
    pub fn take_scan(&mut self) -> Option<bvip_sim::sensors::Scan> {
        self.pending_scan.take()
    }

    /// The latest sensor frame (LiDAR scan included when one was due).
    pub fn frame(&self) -> Option<&bvip_sim::sensors::SensorFrame> {
        self.frame.as_ref()
    }

    /// The simulated world.
    pub fn world(&self) -> &World {
        &self.world
    }
}

impl QuadrupedDriver for SimBackend {
    fn send_velocity(&mut self, twist: Twist) -> Result<(), DriverError> {
        self.twist = twist;
        Ok(())
    }

    fn read_odometry(&mut self) -> Result<Odometry, DriverError> {
        let f = self.frame.as_ref().ok_or(DriverError::Timeout {
            device: "sim quadruped",
            timeout_ms: 0,
        })?;
        Ok(Odometry {
            x_m: f.robot_pose.x,
            y_m: f.robot_pose.y,
            yaw_rad: f.robot_pose.yaw,
            twist: Twist {
                vx: f.robot_twist.vx,
                vy: f.robot_twist.vy,
                wz: f.robot_twist.wz,
            },
        })
    }
}

impl LeashDriver for SimBackend {
    fn set_current(&mut self, current_a: f64, max_length_m: f64) -> Result<(), DriverError> {
        self.current_a = current_a;
        self.max_length_m = max_length_m;
        Ok(())
    }

    fn read(&mut self) -> Result<LeashSensors, DriverError> {
        let f = self.frame.as_ref().ok_or(DriverError::Timeout {
            device: "sim leash",
            timeout_ms: 0,
        })?;
        Ok(LeashSensors {
            tension_n: f.leash.tension_n,
            length_m: f.leash.length_m,
            yaw_rad: f.leash.yaw_rad,
            pitch_rad: f.leash.pitch_rad,
            current_a: f.leash.motor_current_a,
            length_rate_mps: f.leash.length_rate_mps,
            yaw_rate_radps: f.leash.yaw_rate_radps,
        })
    }
}
