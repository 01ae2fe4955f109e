//! The predictor service's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the
//! bus.
//!
//! The Human Motion Predictor (HMP) and the Robot Dynamics Model (RDM) as ONNX models run with tract, in
//! the order data flows: [`contract`] (what a model must take and give) → [`sidecar`] (each model's JSON
//! sidecar, checked against it) → [`history`] (the ring buffer of past inputs) → [`model`] (window models,
//! and streaming models pulsed one step at a time with a cloneable state) → [`rollout`] (rollouts over a
//! horizon with given future tensions or commands, and local linearisations for the MPC).

pub mod contract;
pub mod history;
pub mod model;
pub mod rollout;
pub mod sidecar;

use serde::{Deserialize, Serialize};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "predictor";

/// The `[predictor]` table of the service's configuration file (`BVIP_PREDICTOR__*` in the environment).
/// Unknown keys are refused, so a misspelt setting is an error rather than silently ignored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {}
