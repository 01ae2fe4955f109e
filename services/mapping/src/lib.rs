//! The mapping service's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the bus.
//!
//! Role: Serves the occupancy map, inflates it, localizes the robot and locates the person (x_h = x_r + l e_l).
//! The algorithms (map loading, inflation and localization) live in this crate as they land; the binary already runs as a real
//! process: it loads its configuration, joins the bus, declares `bvip/<robot_id>/@alive/mapping` and publishes
//! its heartbeat.

use serde::{Deserialize, Serialize};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "mapping";

/// The `[mapping]` table of the service's configuration file (`BVIP_MAPPING__*` in the environment).
/// Unknown keys are refused, so a misspelt setting is an error rather than silently ignored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {}
