//! Rollouts and local linearisations on the learned models.
//!
//! A rollout feeds each predicted velocity back as the next row's velocity inputs, with the exogenous
//! inputs (the HMP's tension, the RDM's command and force) given for every future step — the MPC's
//! "future tension = the decision variables". A linearisation is the next velocity and its Jacobian
//! with respect to the latest input row (a local linear model, as real-time neural MPC uses), by forward
//! differences: C + 1 evaluations, run as one batch on a batched window model; on the TCN the state
//! after the last row gives the first, and C branches of the state before it the others. Forward
//! rather than central differences halve the cost; the nets are piecewise linear (ReLU, PReLU), where
//! forward differences are exact within a linear region.

use crate::contract::Task;
pub use crate::model::Linearisation;
use crate::model::{PredictError, StreamState, WindowModel};

/// Relative perturbation of the rollout sensitivities' finite differences (scaled by max(1, |x|)):
/// over a horizon the planners use the secant across it.
pub const FD_STEP: f32 = 1e-2;

/// Relative perturbation of a one-step linearisation's forward differences (scaled by max(1, |x|)):
/// small, since a difference is exact only within one linear region of the net and a step that
/// straddles a kink averages two slopes. At 1e-2, 7 of the 24 entries of the RDM TCN of 2026-12-18
/// differed from its exact Jacobian by up to 0.05; f32 keeps 1e-3 well above rounding.
pub const ONE_STEP_FD_STEP: f32 = 1e-3;

/// Indices of the exogenous input channels (those not fed back from the outputs), in order.
pub fn exogenous_channels(task: Task) -> Vec<usize> {
    task.feedback()
        .iter()
        .enumerate()
        .filter(|(_, f)| f.is_none())
        .map(|(i, _)| i)
        .collect()
}

/// The next row: fed-back channels from `velocity`, the others from `exogenous`.
fn next_row(task: &[Option<usize>], velocity: &[f32], exogenous: &[f32]) -> Vec<f32> {
    let mut k = 0;
    task.iter()
        .map(|f| match f {
            Some(o) => velocity[*o],
            None => {
                k += 1;
                exogenous[k - 1]
            }
        })
        .collect()
}

fn check_exogenous(task: Task, exogenous: &[f32], steps: usize) -> Result<usize, PredictError> {
    let n_exo = exogenous_channels(task).len();
    if exogenous.len() != steps * n_exo {
        return Err(PredictError::WrongLength {
            expected: steps * n_exo,
            found: exogenous.len(),
        });
    }
    Ok(n_exo)
}

/// Rolls a window model `steps` steps ahead from `window` (W rows), with the exogenous inputs of rows
/// k+1 .. k+steps-1 given row-major in `exogenous` ([steps - 1, n_exo]; the first prediction needs
/// none). Returns the predicted velocities, row-major [steps, outputs].
pub fn rollout_window(
    model: &WindowModel,
    window: &[f32],
    exogenous: &[f32],
    steps: usize,
) -> Result<Vec<f32>, PredictError> {
    let task = model.task();
    let n_exo = check_exogenous(task, exogenous, steps.saturating_sub(1))?;
    let c = task.inputs().len();
    let feedback = task.feedback();
    let mut win = window.to_vec();
    let mut out = Vec::with_capacity(steps * task.outputs().len());
    for k in 0..steps {
        let v = model.predict(&win)?;
        if k + 1 < steps {
            let row = next_row(&feedback, &v, &exogenous[k * n_exo..(k + 1) * n_exo]);
            win.drain(..c);
            win.extend(row);
        }
        out.extend(v);
    }
    Ok(out)
}

/// Rolls a stream state ahead: `state` has consumed the history and `first` is its last output (the
/// predicted next velocity); the state itself is left untouched (the rollout runs on a branch).
pub fn rollout_stream(
    state: &StreamState,
    task: Task,
    first: &[f32],
    exogenous: &[f32],
    steps: usize,
) -> Result<Vec<f32>, PredictError> {
    let n_exo = check_exogenous(task, exogenous, steps.saturating_sub(1))?;
    let feedback = task.feedback();
    let mut branch = state.clone();
    let mut v = first.to_vec();
    let mut out = Vec::with_capacity(steps * task.outputs().len());
    out.extend_from_slice(&v);
    for k in 0..steps.saturating_sub(1) {
        let row = next_row(&feedback, &v, &exogenous[k * n_exo..(k + 1) * n_exo]);
        v = branch.step(&row)?;
        out.extend_from_slice(&v);
    }
    Ok(out)
}

fn perturbations(row: &[f32]) -> Vec<f32> {
    row.iter()
        .map(|x| ONE_STEP_FD_STEP * x.abs().max(1.0))
        .collect()
}

fn jacobian_from(base: &[f32], perturbed: &[Vec<f32>], steps: &[f32]) -> Vec<f32> {
    let (n_out, n_in) = (base.len(), steps.len());
    let mut j = vec![0.0; n_out * n_in];
    for (i, (p, h)) in perturbed.iter().zip(steps).enumerate() {
        for o in 0..n_out {
            j[o * n_in + i] = (p[o] - base[o]) / h;
        }
    }
    j
}

/// Linearises a window model at `window`: all C + 1 windows in one batch call.
pub fn linearise_window(
    model: &WindowModel,
    window: &[f32],
) -> Result<Linearisation, PredictError> {
    let c = model.task().inputs().len();
    let last = window
        .len()
        .checked_sub(c)
        .ok_or(PredictError::WrongLength {
            expected: model.window() * c,
            found: window.len(),
        })?;
    let steps = perturbations(&window[last..]);
    let mut batch = Vec::with_capacity((c + 1) * window.len());
    batch.extend_from_slice(window);
    for (i, h) in steps.iter().enumerate() {
        let start = batch.len();
        batch.extend_from_slice(window);
        batch[start + last + i] += h;
    }
    let all = model.predict_batch(&batch, c + 1)?;
    let n_out = model.task().outputs().len();
    let base = all[..n_out].to_vec();
    let perturbed: Vec<Vec<f32>> = all[n_out..].chunks(n_out).map(<[f32]>::to_vec).collect();
    Ok(Linearisation {
        jacobian: jacobian_from(&base, &perturbed, &steps),
        value: base,
    })
}

/// Linearises a stream model: `before` has consumed the history up to the row before `row`, and
/// `value` is its output after `row` (the caller stepped it there already). A model with a Jacobian
/// output gives the exact Jacobian in one pass on a branch of `before`; for one without, each of the
/// C forward differences runs on its own branch of `before`.
pub fn linearise_stream(
    before: &StreamState,
    row: &[f32],
    value: &[f32],
) -> Result<Linearisation, PredictError> {
    let base = value.to_vec();
    if let Some(Linearisation { jacobian, .. }) = before.clone().step_with_jacobian(row)? {
        if jacobian.len() != base.len() * row.len() {
            return Err(PredictError::WrongLength {
                expected: base.len() * row.len(),
                found: jacobian.len(),
            });
        }
        return Ok(Linearisation {
            jacobian,
            value: base,
        });
    }
    linearise_stream_by_differences(before, row, value)
}

/// [`linearise_stream`] by forward differences, whatever the model: C branches of `before`, each
/// stepped with one input perturbed (the fallback for a stream file without a Jacobian output, and the
/// exact Jacobian's peer in the benchmark).
pub fn linearise_stream_by_differences(
    before: &StreamState,
    row: &[f32],
    value: &[f32],
) -> Result<Linearisation, PredictError> {
    let base = value.to_vec();
    let steps = perturbations(row);
    let mut perturbed = Vec::with_capacity(row.len());
    for (i, h) in steps.iter().enumerate() {
        let mut r = row.to_vec();
        r[i] += h;
        perturbed.push(before.clone().step(&r)?);
    }
    if let Some(p) = perturbed.first().filter(|p| p.len() != base.len()) {
        return Err(PredictError::WrongLength {
            expected: p.len(),
            found: base.len(),
        });
    }
    Ok(Linearisation {
        jacobian: jacobian_from(&base, &perturbed, &steps),
        value: base,
    })
}

/// A rollout and its sensitivity to blocked changes of some exogenous channels (the MPC's decision
/// variables: the HMP's tension, the RDM's command).
#[derive(Debug, Clone, PartialEq)]
pub struct Sensitivity {
    /// The nominal rollout, row-major [steps, outputs].
    pub nominal: Vec<f32>,
    /// ∂rollout/∂(block, control), row-major [steps × outputs, blocks × controls]: column
    /// `b * controls + c` is the effect of adding 1 to control `c` on every future row of block `b`.
    pub jacobian: Vec<f32>,
}

/// The rollout of `steps` steps from `window` under `exogenous` ([steps - 1, n_exo], as
/// [`rollout_window`]) and its sensitivity to the exogenous channels `controls` (indices into the
/// exogenous row) moved together over each of `blocks` (ranges of future rows, 0 = the first
/// future row; move blocking keeps the derivative count small). Forward differences, every perturbed
/// rollout run in lockstep with the nominal one, in one batch call per step. The models are causal, so
/// a rollout perturbed from row `s` on equals the nominal one up to step `s` and joins the batch only
/// at step `s + 1`, from the nominal window: with equal blocks that saves about 40% of the calls.
pub fn sensitivity_window(
    model: &WindowModel,
    window: &[f32],
    exogenous: &[f32],
    steps: usize,
    controls: &[usize],
    blocks: &[std::ops::Range<usize>],
) -> Result<Sensitivity, PredictError> {
    let task = model.task();
    let future_rows = steps.saturating_sub(1);
    let n_exo = check_exogenous(task, exogenous, future_rows)?;
    let (c, n_out) = (task.inputs().len(), task.outputs().len());
    let feedback = task.feedback();
    let n_pert = blocks.len() * controls.len();
    let wlen = window.len();
    // Each perturbed rollout: its exogenous sequence, its step, and the first step it differs at
    // (`steps` when its block lies past the horizon).
    let mut exo_of: Vec<Vec<f32>> = vec![exogenous.to_vec(); n_pert];
    let mut h = vec![0.0f32; n_pert];
    let mut first_step = vec![steps; n_pert];
    for (b, range) in blocks.iter().enumerate() {
        let rows = range.start.min(future_rows)..range.end.min(future_rows);
        for (k, &ctrl) in controls.iter().enumerate() {
            let i = b * controls.len() + k;
            let base = rows
                .clone()
                .map(|r| exogenous[r * n_exo + ctrl].abs())
                .fold(0.0f32, f32::max);
            h[i] = FD_STEP * base.max(1.0);
            for r in rows.clone() {
                exo_of[i][r * n_exo + ctrl] += h[i];
            }
            if !rows.is_empty() {
                first_step[i] = rows.start + 1;
            }
        }
    }
    let shift_in = |w: &mut [f32], row: &[f32]| {
        w.copy_within(c.., 0);
        w[wlen - c..].copy_from_slice(row);
    };
    let mut nominal_window = window.to_vec();
    let mut windows = vec![Vec::new(); n_pert];
    let mut nominal = Vec::with_capacity(steps * n_out);
    let mut outs = vec![Vec::with_capacity(steps * n_out); n_pert];
    let mut batch = Vec::with_capacity((1 + n_pert) * wlen);
    for k in 0..steps {
        // The batch: the nominal window, then every perturbed rollout that has joined, in order.
        batch.clear();
        batch.extend_from_slice(&nominal_window);
        let mut joined = 0;
        for i in (0..n_pert).filter(|&i| first_step[i] <= k) {
            batch.extend_from_slice(&windows[i]);
            joined += 1;
        }
        let v = model.predict_batch(&batch, 1 + joined)?;
        let v0 = &v[..n_out];
        nominal.extend_from_slice(v0);
        let mut slot = 0;
        for i in 0..n_pert {
            let vi = if first_step[i] <= k {
                slot += 1;
                &v[slot * n_out..(slot + 1) * n_out]
            } else {
                v0
            };
            outs[i].extend_from_slice(vi);
            if k + 1 < steps && first_step[i] <= k + 1 {
                if first_step[i] == k + 1 {
                    windows[i] = nominal_window.clone();
                }
                let row = next_row(&feedback, vi, &exo_of[i][k * n_exo..(k + 1) * n_exo]);
                shift_in(&mut windows[i], &row);
            }
        }
        if k + 1 < steps {
            let row = next_row(&feedback, v0, &exogenous[k * n_exo..(k + 1) * n_exo]);
            shift_in(&mut nominal_window, &row);
        }
    }
    let rows = steps * n_out;
    let mut jacobian = vec![0.0f32; rows * n_pert];
    for (i, hi) in h.iter().enumerate() {
        for r in first_step[i] * n_out..rows {
            jacobian[r * n_pert + i] = (outs[i][r] - nominal[r]) / hi;
        }
    }
    Ok(Sensitivity { nominal, jacobian })
}
