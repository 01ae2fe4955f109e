//! The mpc service's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the bus.
//!
//! Role: Model predictive control: the human motion planner (tension, leash length and angle) and the robot motion planner (velocity commands).
//! The algorithms (the human and robot motion planners) live in this crate as they land; the binary already runs as a real
//! process: it loads its configuration, joins the bus, declares `bvip/<robot_id>/@alive/mpc` and publishes
//! its heartbeat.

pub mod human;
pub mod qp;
pub mod quad;
pub mod robot;

use serde::{Deserialize, Serialize};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "mpc";

/// The `[mpc]` table of the service's configuration file (`BVIP_MPC__*` in the environment).
/// Unknown keys are refused, so a misspelt setting is an error rather than silently ignored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {}
