//! The Human Motion Predictor (HMP) and the Robot Dynamics Model (RDM): the learned models both the
//! predictor service and the MPC run, from the same code. No bus here.
//!
//! In the order data flows: [`contract`] (what a model must take and give) → [`sidecar`] (each model's
//! JSON sidecar, checked against it) → [`history`] (the ring buffer of past inputs) → [`model`] (window
//! models, and streaming models pulsed one step at a time with a cloneable state; both loaded through
//! [`ops`], tract's ONNX framework with faster lowerings of the LSTM and PReLU operators) → [`rollout`]
//! (rollouts over a horizon with given future tensions or commands, and local linearisations for the
//! MPC) → [`online`] (one task's model fed a row per step). [`features`] turns bus messages into rows as
//! the datasets derive them; [`predictors`] holds both models fed by the latest inputs sampled every T.

pub mod contract;
pub mod features;
pub mod history;
pub mod model;
pub mod online;
pub mod ops;
pub mod predictors;
pub mod rollout;
pub mod sidecar;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use bvip_types::InvalidSetting;
pub use online::{Architecture, OnlinePredictor};
pub use predictors::Predictors;

/// Which HMP and RDM a process runs and how their inputs are sampled: the `models` sub-table of the
/// predictor's and the MPC's configuration (`[predictor.models]`, `[mpc.models]`). Unknown keys are
/// refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelsConfig {
    /// Folder of the ONNX models and their sidecars (`onnx/models` in the repository).
    pub dir: PathBuf,
    /// HMP architecture: `tcn`, `lstm`, `cnn`, `linear` or `geoc`.
    pub hmp: Architecture,
    /// RDM architecture: `tcn`, `lstm`, `cnn` or `vdcm`.
    pub rdm: Architecture,
    /// An input older than this is stale, s: the history is then cleared, since a window must be
    /// contiguous in time, and the model is ready again once it has refilled.
    pub input_timeout_s: f64,
}

impl Default for ModelsConfig {
    /// The window models (the CNN for both tasks): the ones a control period can linearise.
    fn default() -> Self {
        Self {
            dir: PathBuf::from("onnx/models"),
            hmp: Architecture::Cnn,
            rdm: Architecture::Cnn,
            input_timeout_s: 0.2,
        }
    }
}

impl ModelsConfig {
    /// Refuses settings no model can run with, naming the key under `table` (`predictor`, `mpc`).
    pub fn validate(&self, table: &str) -> Result<(), InvalidSetting> {
        if !(self.input_timeout_s.is_finite() && self.input_timeout_s > 0.0) {
            return Err(InvalidSetting::new(
                format!("{table}.models.input_timeout_s"),
                self.input_timeout_s,
                "must be a positive number of seconds",
            ));
        }
        for (key, arch, task) in [
            ("hmp", self.hmp, contract::Task::Hmp),
            ("rdm", self.rdm, contract::Task::Rdm),
        ] {
            if !arch.serves(task) {
                return Err(InvalidSetting::new(
                    format!("{table}.models.{key}"),
                    arch,
                    format!("must be a model of the {}", task.name()),
                ));
            }
        }
        Ok(())
    }
}
