//! A model's JSON sidecar, read and checked against the [`contract`](crate::contract): a model whose
//! task, shape, feature order, units, step or opset disagree is refused, naming the file, the field, the
//! expected and the found value.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::contract::{self, Task};

/// One channel as the sidecar lists it.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct SidecarChannel {
    /// Channel name.
    pub name: String,
    /// Unit.
    pub unit: String,
}

/// The fields of a sidecar the predictor uses (others, like metrics, are kept as JSON).
#[derive(Debug, Clone, Deserialize)]
pub struct Sidecar {
    /// Format version.
    pub format: u32,
    /// `hmp` or `rdm`.
    pub task: String,
    /// `linear`, `geoc`, `vdcm`, `cnn`, `lstm` or `tcn`.
    pub architecture: String,
    /// `fixed` ([1, W, C]), `batch` ([N, W, C]) or `stream` ([1, T, C]).
    pub variant: String,
    /// The ONNX file's name, beside the sidecar.
    pub onnx: String,
    /// ONNX opset.
    pub opset: u32,
    /// Input window W, steps.
    pub window: usize,
    /// Receptive field, steps.
    pub receptive_field: usize,
    /// Step T, s.
    pub step_s: f64,
    /// Frame of the planar quantities.
    pub frame: String,
    /// Input channels in order.
    pub inputs: Vec<SidecarChannel>,
    /// Output channels in order.
    pub outputs: Vec<SidecarChannel>,
    /// A stream file's output giving, at each step, the Jacobian of the velocity with respect to that
    /// step's input row, row-major [outputs × inputs]; absent when the file has none.
    #[serde(default)]
    pub jacobian_output: Option<String>,
    /// Everything else (training, metrics), for reports.
    #[serde(flatten)]
    pub rest: serde_json::Map<String, serde_json::Value>,
}

/// Why a model was refused.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The sidecar is not valid JSON of the expected form.
    #[error("{path}: not a model sidecar: {message}")]
    BadSidecar {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A sidecar field disagrees with what the caller expects.
    #[error("{path}: {field}: expected {expected}, found {found}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The field.
        field: String,
        /// What the predictor expects.
        expected: String,
        /// What the sidecar says.
        found: String,
    },
    /// tract could not load, shape or optimise the model.
    #[error("{path}: {message}")]
    Onnx {
        /// The file.
        path: PathBuf,
        /// tract's message.
        message: String,
    },
}

impl Sidecar {
    /// The sidecar of `onnx_path` (same stem, `.json`).
    pub fn path_for(onnx_path: &Path) -> PathBuf {
        onnx_path.with_extension("json")
    }

    /// Reads and checks the sidecar at `path` for `task`: format, task, opset, step, frame, the feature
    /// order and units of inputs and outputs.
    pub fn load(path: &Path, task: Task) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text, task)
    }

    /// Parses and checks the text of a sidecar for `task`, as [`Sidecar::load`] does; `path` names it
    /// in errors.
    pub fn parse(path: &Path, text: &str, task: Task) -> Result<Self, ModelError> {
        let sidecar: Sidecar = serde_json::from_str(text).map_err(|e| ModelError::BadSidecar {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        sidecar.check(path, task)?;
        Ok(sidecar)
    }

    fn check(&self, path: &Path, task: Task) -> Result<(), ModelError> {
        let mismatch = |field: &str, expected: String, found: String| ModelError::Mismatch {
            path: path.to_path_buf(),
            field: field.to_owned(),
            expected,
            found,
        };
        if self.format != contract::SIDECAR_FORMAT {
            return Err(mismatch(
                "format",
                contract::SIDECAR_FORMAT.to_string(),
                self.format.to_string(),
            ));
        }
        if self.task != task.name() {
            return Err(mismatch("task", task.name().into(), self.task.clone()));
        }
        if self.opset != contract::OPSET {
            return Err(mismatch(
                "opset",
                contract::OPSET.to_string(),
                self.opset.to_string(),
            ));
        }
        if (self.step_s - contract::STEP_S).abs() > 1e-9 {
            return Err(mismatch(
                "step_s",
                contract::STEP_S.to_string(),
                self.step_s.to_string(),
            ));
        }
        if self.frame != task.frame() {
            return Err(mismatch("frame", task.frame().into(), self.frame.clone()));
        }
        if self.window == 0 {
            return Err(mismatch("window", "at least 1".into(), "0".into()));
        }
        for (field, want, got) in [
            ("inputs", task.inputs(), &self.inputs),
            ("outputs", task.outputs(), &self.outputs),
        ] {
            let want_text = |c: &[contract::Channel]| {
                c.iter()
                    .map(|(n, u)| format!("{n} [{u}]"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let same = want.len() == got.len()
                && want
                    .iter()
                    .zip(got)
                    .all(|((n, u), g)| g.name == *n && g.unit == *u);
            if !same {
                let found = got
                    .iter()
                    .map(|c| format!("{} [{}]", c.name, c.unit))
                    .collect::<Vec<_>>()
                    .join(", ");
                return Err(mismatch(field, want_text(want), found));
            }
        }
        if !["fixed", "batch", "stream"].contains(&self.variant.as_str()) {
            return Err(mismatch(
                "variant",
                "fixed, batch or stream".into(),
                self.variant.clone(),
            ));
        }
        Ok(())
    }
}
