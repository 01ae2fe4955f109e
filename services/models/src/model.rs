//! ONNX models of the contract run with tract: a window model (`fixed` [1, W, C] or `batch` [N, W, C])
//! and a streaming model (`stream`: the TCN pulsed over its time axis, one step per call, its state
//! cheaply cloned so that a rollout can branch).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_pulse::model::{PulsedModel, PulsedModelExt};

use crate::contract::Task;
use crate::sidecar::{ModelError, Sidecar};

fn onnx_err(path: &Path) -> impl Fn(TractError) -> ModelError + '_ {
    move |e| ModelError::Onnx {
        path: path.to_path_buf(),
        message: format!("{e:#}"),
    }
}

/// Why a prediction could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictError {
    /// An input value is not finite.
    #[error("input {channel} is {value} at step {step}: inputs must be finite")]
    NotFinite {
        /// Channel name.
        channel: &'static str,
        /// Step within the window (0 = oldest).
        step: usize,
        /// The value.
        value: f32,
    },
    /// The input has the wrong length.
    #[error("expected {expected} input values, got {found}")]
    WrongLength {
        /// Values expected.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// Not enough history for the model's window yet.
    #[error("not enough history yet: {have} of {need} steps")]
    NotReady {
        /// Steps available.
        have: usize,
        /// Steps needed.
        need: usize,
    },
    /// tract failed while running.
    #[error("inference failed: {0}")]
    Run(String),
}

/// Checks that `values` (rows of `task`'s inputs) are all finite.
pub fn check_finite(task: Task, values: &[f32]) -> Result<(), PredictError> {
    let c = task.inputs().len();
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PredictError::NotFinite {
            channel: task.inputs()[i % c].0,
            step: i / c,
            value: values[i],
        }),
    }
}

fn run_err(e: TractError) -> PredictError {
    PredictError::Run(format!("{e:#}"))
}

fn output_values(out: &TValue) -> Result<Vec<f32>, PredictError> {
    let view = out.to_plain_array_view::<f32>().map_err(run_err)?;
    Ok(view.iter().copied().collect())
}

fn read_sidecar(path: &Path, task: Task, variants: &[&str]) -> Result<Sidecar, ModelError> {
    let sidecar = Sidecar::load(&Sidecar::path_for(path), task)?;
    if !variants.contains(&sidecar.variant.as_str()) {
        return Err(ModelError::Mismatch {
            path: Sidecar::path_for(path),
            field: "variant".into(),
            expected: variants.join(" or "),
            found: sidecar.variant,
        });
    }
    Ok(sidecar)
}

/// Plans of a batched model by batch size.
type PlanCache = Arc<std::sync::Mutex<std::collections::HashMap<usize, Arc<TypedRunnableModel>>>>;

/// Loads `path` through `framework` (the predictor's is [`crate::framework::onnx`]) with the input pinned
/// to [n, w, c], optimised and runnable.
pub fn load_plan(
    framework: &tract_onnx::Onnx,
    path: &Path,
    n: usize,
    w: usize,
    c: usize,
) -> Result<Arc<TypedRunnableModel>, ModelError> {
    let err = onnx_err(path);
    framework
        .model_for_path(path)
        .and_then(|m| m.with_input_fact(0, f32::fact([n, w, c]).into()))
        .and_then(|m| m.into_optimized())
        .and_then(|m| m.into_runnable())
        .map_err(&err)
}

/// A window model: the next velocity from the last W input rows.
///
/// A `batch` model is pinned to each batch size it is asked for (one plan per size, made on first use
/// and kept): concrete shapes optimise best, and tract's own LSTM lowering (a Scan, still used for a
/// bidirectional LSTM) does not run a symbolic batch.
#[derive(Clone)]
pub struct WindowModel {
    plan: Arc<TypedRunnableModel>,
    batch_plans: PlanCache,
    task: Task,
    window: usize,
    batched: bool,
    sidecar: Arc<Sidecar>,
    path: PathBuf,
}

impl WindowModel {
    /// Loads a `fixed` or `batch` model of `task` with its sidecar (`<file>.json`), its input pinned to
    /// [1, W, C] and optimised; a `batch` model gets a plan per other batch size on first use.
    pub fn load(path: &Path, task: Task) -> Result<Self, ModelError> {
        let sidecar = read_sidecar(path, task, &["fixed", "batch"])?;
        let (w, c) = (sidecar.window, task.inputs().len());
        let batched = sidecar.variant == "batch";
        let plan = load_plan(&crate::ops::onnx(), path, 1, w, c)?;
        Ok(Self {
            plan,
            batch_plans: PlanCache::default(),
            task,
            window: w,
            batched,
            sidecar: Arc::new(sidecar),
            path: path.to_path_buf(),
        })
    }

    /// The window W, steps.
    pub fn window(&self) -> usize {
        self.window
    }

    /// The task.
    pub fn task(&self) -> Task {
        self.task
    }

    /// The sidecar.
    pub fn sidecar(&self) -> &Sidecar {
        &self.sidecar
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next velocity from one window (W rows of the task's inputs, oldest first, row-major).
    pub fn predict(&self, window: &[f32]) -> Result<Vec<f32>, PredictError> {
        self.predict_batch(window, 1)
    }

    /// The next velocities of `n` windows (row-major [n, W, C]); a `fixed` model runs them one by one.
    pub fn predict_batch(&self, windows: &[f32], n: usize) -> Result<Vec<f32>, PredictError> {
        let (w, c) = (self.window, self.task.inputs().len());
        if windows.len() != n * w * c {
            return Err(PredictError::WrongLength {
                expected: n * w * c,
                found: windows.len(),
            });
        }
        check_finite(self.task, windows)?;
        if n == 1 || self.batched {
            let plan = if n == 1 {
                self.plan.clone()
            } else {
                self.batch_plan(n)?
            };
            let x = Tensor::from_shape(&[n, w, c], windows).map_err(run_err)?;
            let out = plan.run(tvec!(x.into_tvalue())).map_err(run_err)?;
            return output_values(&out[0]);
        }
        let mut all = Vec::with_capacity(n * self.task.outputs().len());
        for one in windows.chunks(w * c) {
            all.extend(self.predict_batch(one, 1)?);
        }
        Ok(all)
    }
}

impl WindowModel {
    /// Makes the plans for every batch size from 2 to `max_n` now; otherwise each is made on first use.
    /// A caller with a deadline warms them at load: the lockstep rollouts of a linearisation grow their
    /// batch one rollout at a time, so a cold first linearisation makes every size in turn (the MPC's
    /// first period took 71-159 ms instead of 4-7, and the gateway's deadman stopped the robot).
    pub fn warm_batch_plans(&self, max_n: usize) -> Result<(), PredictError> {
        if self.batched {
            for n in 2..=max_n {
                self.batch_plan(n)?;
            }
        }
        Ok(())
    }

    /// Whether the plan for batch size `n` is made (1 always is; see [`Self::warm_batch_plans`]).
    pub fn has_batch_plan(&self, n: usize) -> bool {
        n == 1
            || self
                .batch_plans
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .contains_key(&n)
    }

    /// The plan for batch size `n`, made on first use.
    fn batch_plan(&self, n: usize) -> Result<Arc<TypedRunnableModel>, PredictError> {
        let mut cache = self
            .batch_plans
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(plan) = cache.get(&n) {
            return Ok(plan.clone());
        }
        let plan = load_plan(
            &crate::ops::onnx(),
            &self.path,
            n,
            self.window,
            self.task.inputs().len(),
        )
        .map_err(|e| PredictError::Run(e.to_string()))?;
        cache.insert(n, plan.clone());
        Ok(plan)
    }
}

/// Next velocity and its Jacobian with respect to the latest input row.
#[derive(Debug, Clone, PartialEq)]
pub struct Linearisation {
    /// The next velocity (the task's outputs).
    pub value: Vec<f32>,
    /// ∂value/∂row, row-major [outputs × inputs].
    pub jacobian: Vec<f32>,
}

/// A streaming model: one input row per step, its receptive field kept in the state.
///
/// A stream file may have a second output, named by its sidecar's `jacobian_output`: at each step,
/// the Jacobian of the velocity with respect to that step's row (`nets.SequenceJacobian`). Both plans
/// run one optimised graph, the plain one only the nodes the velocity needs; their node states are
/// therefore interchangeable, and a state stepped by one can be stepped by the other.
#[derive(Clone)]
pub struct StreamModel {
    /// The velocity only.
    plan: Arc<TypedRunnableModel>,
    /// The velocity and its Jacobian, when the file has the Jacobian output.
    jacobian_plan: Option<Arc<TypedRunnableModel>>,
    task: Task,
    receptive_field: usize,
    sidecar: Arc<Sidecar>,
}

impl StreamModel {
    /// Loads a `stream` model (dynamic time axis) and pulses it one step at a time; a model whose
    /// pulsed output lags its input (non-causal padding) is refused.
    pub fn load(path: &Path, task: Task) -> Result<Self, ModelError> {
        let sidecar = read_sidecar(path, task, &["stream"])?;
        let c = task.inputs().len();
        let err = onnx_err(path);
        let mut model = crate::ops::onnx().model_for_path(path).map_err(&err)?;
        let t = model.symbols.sym("time");
        model
            .set_input_fact(
                0,
                f32::fact(ShapeFact::from(&[
                    1.to_dim(),
                    TDim::from(t.clone()),
                    c.to_dim(),
                ]))
                .into(),
            )
            .map_err(&err)?;
        let mut typed = model.into_typed().map_err(&err)?;
        typed.declutter().map_err(&err)?;
        let pulsed = PulsedModel::new(&typed, t, &1.to_dim()).map_err(&err)?;
        let delay = pulsed
            .output_fact(0)
            .map_err(&err)?
            .stream
            .as_ref()
            .map_or(0, |s| s.delay);
        if delay != 0 {
            return Err(ModelError::Mismatch {
                path: path.to_path_buf(),
                field: "pulsed output delay".into(),
                expected: "0 steps (causal left padding)".into(),
                found: format!("{delay} steps"),
            });
        }
        if let Some(name) = &sidecar.jacobian_output {
            let n = task.inputs().len() * task.outputs().len();
            check_jacobian_output(&pulsed, path, name, n)?;
        }
        let full = pulsed
            .into_typed()
            .and_then(|m| m.into_optimized())
            .map_err(&err)?;
        // The same graph (the same node ids, so the same node states) with the velocity as its only
        // output: its plan runs none of the Jacobian's nodes.
        let mut velocity_only = full.clone();
        let velocity = full.output_outlets().map_err(&err)?[0];
        velocity_only
            .select_output_outlets(&[velocity])
            .map_err(&err)?;
        let plan = velocity_only.into_runnable().map_err(&err)?;
        let jacobian_plan = match sidecar.jacobian_output {
            Some(_) => Some(full.into_runnable().map_err(&err)?),
            None => None,
        };
        Ok(Self {
            plan,
            jacobian_plan,
            task,
            receptive_field: sidecar.receptive_field,
            sidecar: Arc::new(sidecar),
        })
    }

    /// The receptive field: rows before the output equals the full-window model's, steps.
    pub fn receptive_field(&self) -> usize {
        self.receptive_field
    }

    /// The sidecar.
    pub fn sidecar(&self) -> &Sidecar {
        &self.sidecar
    }

    /// The pulsed plan tract runs for one step (for profiling its nodes).
    pub fn plan(&self) -> &Arc<TypedRunnableModel> {
        &self.plan
    }

    /// The plan of the velocity with its Jacobian, when the file has the Jacobian output.
    pub fn jacobian_plan(&self) -> Option<&Arc<TypedRunnableModel>> {
        self.jacobian_plan.as_ref()
    }

    /// A fresh state (as if preceded by zeros, the causal padding).
    pub fn start(&self) -> Result<StreamState, PredictError> {
        Ok(StreamState {
            state: TypedSimpleState::new(&self.plan).map_err(run_err)?,
            jacobian_plan: self.jacobian_plan.clone(),
            task: self.task,
            steps: 0,
        })
    }

    /// True when the file gives the Jacobian of each step's velocity with respect to its row.
    pub fn has_jacobian(&self) -> bool {
        self.jacobian_plan.is_some()
    }
}

/// Checks that the pulsed model's output `name` (the sidecar's `jacobian_output`) is its second output,
/// `n` values per step, in step with the input.
fn check_jacobian_output(
    pulsed: &PulsedModel,
    path: &Path,
    name: &str,
    n: usize,
) -> Result<(), ModelError> {
    let mismatch = |expected: String, found: String| ModelError::Mismatch {
        path: path.to_path_buf(),
        field: format!("jacobian_output {name:?}"),
        expected,
        found,
    };
    let outlets = pulsed.output_outlets().map_err(onnx_err(path))?;
    let labels: Vec<String> = outlets
        .iter()
        .map(|o| pulsed.outlet_label(*o).unwrap_or("(unnamed)").to_owned())
        .collect();
    let ix = labels.iter().position(|l| l == name).ok_or_else(|| {
        mismatch(
            "an output of the ONNX graph".into(),
            format!("outputs {labels:?}"),
        )
    })?;
    if ix != 1 {
        return Err(mismatch("the second output".into(), format!("output {ix}")));
    }
    let fact = pulsed.output_fact(ix).map_err(onnx_err(path))?;
    let shape: Vec<TDim> = fact.shape.iter().cloned().collect();
    let delay = fact.stream.as_ref().map_or(0, |s| s.delay);
    if shape != [1.to_dim(), 1.to_dim(), n.to_dim()] || delay != 0 {
        return Err(mismatch(
            format!("[1, 1, {n}] per step with no delay"),
            format!("{shape:?} with delay {delay}"),
        ));
    }
    Ok(())
}

/// The state of a streaming model; `clone` branches it (its delay buffers are copied, the weights
/// shared).
#[derive(Clone)]
pub struct StreamState {
    state: TypedSimpleState,
    jacobian_plan: Option<Arc<TypedRunnableModel>>,
    task: Task,
    steps: usize,
}

impl StreamState {
    /// `row` checked (length, finite) and shaped as the model's one-step input [1, 1, C].
    fn input(&self, row: &[f32]) -> Result<Tensor, PredictError> {
        let c = self.task.inputs().len();
        if row.len() != c {
            return Err(PredictError::WrongLength {
                expected: c,
                found: row.len(),
            });
        }
        check_finite(self.task, row)?;
        Tensor::from_shape(&[1, 1, c], row).map_err(run_err)
    }

    /// Feeds one input row; returns the predicted next velocity.
    pub fn step(&mut self, row: &[f32]) -> Result<Vec<f32>, PredictError> {
        let x = self.input(row)?;
        let out = self.state.run(tvec!(x.into_tvalue())).map_err(run_err)?;
        self.steps += 1;
        output_values(&out[0])
    }

    /// Feeds one input row, as [`step`](Self::step), and returns the predicted next velocity with its
    /// Jacobian with respect to that row (row-major [outputs × inputs]) from the model's Jacobian
    /// output: one pass of the graph's pullback, no finite differences. `Ok(None)`, the state untouched, for a
    /// model without that output.
    pub fn step_with_jacobian(
        &mut self,
        row: &[f32],
    ) -> Result<Option<Linearisation>, PredictError> {
        let Some(plan) = self.jacobian_plan.clone() else {
            return Ok(None);
        };
        let x = self.input(row)?;
        // The full plan runs on this state's node states (the same graph: see `StreamModel`). A new
        // state of it is cheap: tract allocates delay buffers on a node's first run, and these nodes
        // have run.
        let mut full = TypedSimpleState::new(&plan).map_err(run_err)?;
        std::mem::swap(&mut full.op_states, &mut self.state.op_states);
        let out = full.run(tvec!(x.into_tvalue()));
        std::mem::swap(&mut full.op_states, &mut self.state.op_states);
        let out = out.map_err(run_err)?;
        self.steps += 1;
        Ok(Some(Linearisation {
            value: output_values(&out[0])?,
            jacobian: output_values(&out[1])?,
        }))
    }

    /// Rows fed so far.
    pub fn steps(&self) -> usize {
        self.steps
    }
}
