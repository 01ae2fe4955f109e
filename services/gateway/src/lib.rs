//! The gateway's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the bus.
//!
//! The gateway is the only service on the robot and the last line of safety.
//! - [`safety`]: the safety layer between commands and drivers (deadman, e-stop latch, clamps, rejection
//!   of non-finite, out-of-range, stale and reordered commands, intervention counts).
//! - [`tension`]: the leash motor's PI tension loop with feed-forward and anti-windup.
//! - [`driver`]: the quadruped and leash drivers as traits, and the simulation backend.
//!
//! The service loop that runs them over the bus arrives with the rest of the gateway issue; the binary
//! already joins the bus and reports its liveliness.

pub mod driver;
pub mod safety;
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
}
