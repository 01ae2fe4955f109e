//! The predictor service's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the
//! bus.
//!
//! The Human Motion Predictor (HMP) and the Robot Dynamics Model (RDM) as ONNX models run with tract, in
//! the order data flows: [`contract`] (what a model must take and give) → [`sidecar`] (each model's JSON
//! sidecar, checked against it) → [`history`] (the ring buffer of past inputs) → [`model`] (window models,
//! and streaming models pulsed one step at a time with a cloneable state; both loaded through
//! [`framework`], tract's ONNX framework with faster lowerings of the [`lstm`] and [`prelu`] operators)
//! → [`rollout`] (rollouts over a horizon with given future tensions or commands, and local
//! linearisations for the MPC) → [`online`] (one task's model fed a row per step: what the MPC and the
//! service use). [`features`] turns bus messages into rows as the datasets derive them; [`service`] is
//! the service without a bus.

pub mod contract;
pub mod features;
pub mod fit;
pub mod framework;
pub mod history;
pub mod lstm;
pub mod model;
pub mod online;
pub mod prelu;
pub mod rollout;
pub mod service;
pub mod sidecar;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use online::{Architecture, OnlinePredictor};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "predictor";

/// The `[predictor]` table of the service's configuration file (`BVIP_PREDICTOR__*` in the environment).
/// Unknown keys are refused, so a misspelt setting is an error rather than silently ignored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Folder of the ONNX models and their sidecars (`onnx/models` in the repository).
    pub models_dir: PathBuf,
    /// HMP architecture: `tcn`, `lstm`, `cnn`, `linear` or `geoc`.
    pub hmp_model: Architecture,
    /// RDM architecture: `tcn`, `lstm`, `cnn` or `vdcm`.
    pub rdm_model: Architecture,
    /// Steps of each forecast (at the models' step T).
    pub horizon_steps: usize,
    /// The pull the person's forecast assumes, N, along the leash's direction now: the guiding pull, so
    /// that the forecast is the pace they walk when guided (their own), whatever they feel now. 0 holds
    /// the pull felt now instead.
    pub guide_tension_n: f64,
    /// An input older than this is stale, s: the history is then cleared, since a window must be
    /// contiguous in time, and forecasts resume once it has refilled.
    pub input_timeout_s: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            models_dir: PathBuf::from("onnx/models"),
            // The best held-out scores of each task (onnx/results): the TCN for the HMP, the CNN for the RDM.
            hmp_model: Architecture::Tcn,
            rdm_model: Architecture::Cnn,
            horizon_steps: bvip_msgs::defaults::HORIZON_STEPS,
            guide_tension_n: bvip_msgs::defaults::GUIDE_TENSION_N,
            input_timeout_s: 0.2,
        }
    }
}

impl Config {
    /// Refuses settings no predictor can use, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        if self.horizon_steps == 0 {
            return Err("predictor.horizon_steps = 0: must be at least 1".into());
        }
        if !(self.input_timeout_s.is_finite() && self.input_timeout_s > 0.0) {
            return Err(format!(
                "predictor.input_timeout_s = {}: must be a positive number of seconds",
                self.input_timeout_s
            ));
        }
        if !(self.guide_tension_n.is_finite() && self.guide_tension_n >= 0.0) {
            return Err(format!(
                "predictor.guide_tension_n = {}: must be a pull of at least 0 N",
                self.guide_tension_n
            ));
        }
        for (key, arch, task) in [
            ("predictor.hmp_model", self.hmp_model, contract::Task::Hmp),
            ("predictor.rdm_model", self.rdm_model, contract::Task::Rdm),
        ] {
            if !arch.serves(task) {
                return Err(format!(
                    "{key} = {arch:?}: not a model of the {}",
                    task.name()
                ));
            }
        }
        Ok(())
    }
}
