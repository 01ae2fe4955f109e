//! The predictor service's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the bus.
//!
//! Role: Runs the Human Motion Predictor (HMP) and the Robot Dynamics Model (RDM) on ONNX models and publishes their forecasts.
//! The algorithms (model loading, streaming inference and linearisation) live in this crate as they land; the binary already runs as a real
//! process: it loads its configuration, joins the bus, declares `bvip/<robot_id>/@alive/predictor` and publishes
//! its heartbeat.

use serde::{Deserialize, Serialize};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "predictor";

/// The `[predictor]` table of the service's configuration file (`BVIP_PREDICTOR__*` in the environment).
/// Unknown keys are refused, so a misspelt setting is an error rather than silently ignored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {}
