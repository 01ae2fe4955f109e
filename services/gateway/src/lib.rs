//! The gateway service's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the bus.
//!
//! Role: The only service on the robot: drives the quadruped and the leash motor and is the last line of safety.
//! The algorithms (the drivers, the tension loop and the safety layer) live in this crate as they land; the binary already runs as a real
//! process: it loads its configuration, joins the bus, declares `bvip/<robot_id>/@alive/gateway` and publishes
//! its heartbeat.

use serde::{Deserialize, Serialize};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "gateway";

/// The `[gateway]` table of the service's configuration file (`BVIP_GATEWAY__*` in the environment).
/// Unknown keys are refused, so a misspelt setting is an error rather than silently ignored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {}
