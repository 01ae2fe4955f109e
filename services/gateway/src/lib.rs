//! The gateway's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the bus.
//!
//! The gateway is the only service on the robot and the last line of safety.
//! - [`safety`]: the safety layer between commands and drivers (deadman, e-stop latch, clamps, rejection
//!   of non-finite, out-of-range, stale and reordered commands, intervention counts).
//! - [`collision`]: the collision monitor on the robot's own LiDAR (stop, slowdown and approach zones).
//! - [`leash_guard`]: the protective stop on the measured leash (over-force, a person who let go).
//! - [`odometry_watch`]: odometry jumps and the monitored stop (braking ramp, standstill).
//! - [`tension`]: the leash motor's PI tension loop with feed-forward and anti-windup.
//! - [`driver`]: the quadruped and leash drivers as traits: all the control loop knows of hardware.
//! - [`control`]: the control loop, one tick from commands to drivers to outgoing messages.
//! - [`mailbox`]: the bounded hand-over of commands from the bus to the control thread.
//! - `sim` (feature `sim`): the simulation backend behind the driver traits.

pub mod collision;
pub mod control;
pub mod driver;
pub mod leash_guard;
pub mod mailbox;
pub mod odometry_watch;
pub mod safety;
#[cfg(feature = "sim")]
pub mod sim;
pub mod tension;

use serde::{Deserialize, Serialize};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "gateway";

/// The `[gateway]` table of the configuration (`BVIP_GATEWAY__*` in the environment).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Limits of the safety layer.
    pub limits: safety::Limits,
    /// The leash motor's tension loop.
    pub tension: tension::TensionGains,
    /// The collision monitor on the LiDAR.
    pub collision: collision::CollisionSettings,
    /// The protective stop on the measured leash.
    pub leash_guard: leash_guard::LeashGuardSettings,
    /// Odometry jumps and the monitored stop.
    pub odometry_watch: odometry_watch::OdometryWatchSettings,
    /// A file that keeps a latched e-stop across restarts: written and fsynced when the e-stop engages,
    /// removed when it is reset; a gateway that starts and finds it starts e-stopped. None: the latch
    /// lives in memory only (and a restart forgets it).
    pub estop_latch_file: Option<std::path::PathBuf>,
    /// The simulation backend (the only backend so far).
    pub sim: SimSettings,
}

impl Config {
    /// Refuses settings the gateway cannot enforce, naming the key: checked at start, so a bad limit
    /// stops the process with its name instead of reaching the first command.
    pub fn validate(&self) -> Result<(), bvip_types::InvalidSetting> {
        self.limits.validate("gateway.limits")?;
        self.tension.validate("gateway.tension")?;
        self.collision.validate("gateway.collision")?;
        self.odometry_watch.validate("gateway.odometry_watch")?;
        self.leash_guard
            .validate("gateway.leash_guard", self.limits.max_tension_n)
    }
}

/// Settings of the simulation backend. Every number it produces is simulated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSettings {
    /// Map the simulated world is built on (ROS `.yaml` or MovingAI `.map`); None: the built-in 24 m x 16 m
    /// hall of the data-collection protocol.
    pub map: Option<std::path::PathBuf>,
    /// Which simulated person holds the leash: a volunteer (`v01`..`v10`) or held-out (`h01`..`h10`) id.
    pub person: String,
    /// Robot start, m and rad (map frame); the person starts behind it (`bvip_sim::person_start`).
    pub robot_x_m: f64,
    /// Robot start y, m.
    pub robot_y_m: f64,
    /// Robot start heading, rad.
    pub robot_yaw_rad: f64,
    /// Seed of the simulation.
    pub seed: u64,
    /// Pedestrians walking through the simulated world (`[[gateway.sim.crowd]]`, each with `path_m`
    /// corners and optionally `speed_mps`, `radius_m`, `start_s`, `back_and_forth`); none by default.
    #[cfg(feature = "sim")]
    pub crowd: Vec<bvip_sim::Pedestrian>,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            map: None,
            person: "v05".into(),
            robot_x_m: 6.0,
            robot_y_m: 8.0,
            robot_yaw_rad: 0.0,
            seed: 1,
            #[cfg(feature = "sim")]
            crowd: Vec::new(),
        }
    }
}
