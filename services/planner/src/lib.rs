//! The planner service's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the bus.
//!
//! Role: Global path planning: Dijkstra on the grid, LOPS/WRPS smoothing, spline interpolation (IPS) and the speed-adaptive waypoint selector.
//! The algorithms (Dijkstra, the smoothers, IPS and the waypoint selector) live in this crate as they land; the binary already runs as a real
//! process: it loads its configuration, joins the bus, declares `bvip/<robot_id>/@alive/planner` and publishes
//! its heartbeat.

use serde::{Deserialize, Serialize};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "planner";

/// The `[planner]` table of the service's configuration file (`BVIP_PLANNER__*` in the environment).
/// Unknown keys are refused, so a misspelt setting is an error rather than silently ignored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {}
