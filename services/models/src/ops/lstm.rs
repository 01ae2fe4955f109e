//! The ONNX LSTM as one whole-sequence tract op.
//!
//! tract-onnx 0.23 lowers an ONNX `LSTM` to a `Scan` whose body (the input and recurrent matmuls, the
//! bias, the fused gate epilogue and a few axis ops) is dispatched once per timestep: for our 3 × 16
//! LSTM over a 50-step window that is 150 body runs and about ten times onnxruntime's latency. tract
//! already fuses the GRU into one op (`GruSeq`), but its fused path excludes cells with an extra state,
//! so the LSTM keeps the `Scan`. [`build`] replaces tract's `LSTM` builder (see [`crate::framework`]):
//! the standard forward cell (sigmoid/tanh, no peepholes, no clip, no sequence lengths, constant
//! weights) becomes [`LstmSequence`], which takes the input projection for every timestep in one pass
//! and then runs the recurrence in a tight loop with tract's own sigmoid and tanh fits (inlinable copies,
//! [`crate::fit`], so that the loop vectorises). A bidirectional
//! LSTM goes to tract's own lowering; attributes that lowering would ignore (reverse direction, other
//! activations, clip, input_forget) are refused at load. The model is still loaded, optimised and run by
//! tract.

use tract_onnx::model::ParsingContext;

use super::fit::{sigmoid, tanh};
use super::same_bits;
use tract_onnx::ops::rec::common::CommonRec;
use tract_onnx::ops::rec::lstm::LSTM;
use tract_onnx::pb::NodeProto;
use tract_onnx::tract_hir::internal::*;

/// The `LSTM` builder: [`LstmSequence`] where it can be, tract's own lowering for a bidirectional LSTM,
/// and an error naming the node and the attribute for what neither computes.
pub fn build(
    ctx: &ParsingContext,
    pb: &NodeProto,
) -> TractResult<(Box<dyn InferenceOp>, Vec<String>)> {
    let direction = pb
        .get_attr_opt::<String>("direction")?
        .unwrap_or_else(|| "forward".into());
    let activations = pb.get_attr_opt_tvec::<String>("activations")?;
    let clipped = pb.get_attr_opt::<f32>("clip")?.is_some();
    let input_forget = pb.get_attr_opt::<i64>("input_forget")?.unwrap_or(0);
    if let Some(why) = unsupported(&direction, activations.as_deref(), clipped, input_forget) {
        bail!("LSTM node {:?}: {why}", pb.name);
    }
    if direction == "bidirectional" {
        // tract's lowering runs the second direction backwards (from W's shape).
        return tract_onnx::ops::rec::lstm::lstm(ctx, pb);
    }
    let hidden_size = pb.get_attr_opt::<usize>("hidden_size")?;
    let cell = LSTM {
        f: Box::new(tract_onnx::tract_hir::ops::nn::sigmoid()),
        g: Box::new(tract_onnx::tract_hir::ops::math::tanh()),
        h: Box::new(tract_onnx::tract_hir::ops::math::tanh()),
    };
    let common = CommonRec::from_node_and_options(pb, 3, 0, Box::new(cell))?;
    Ok((
        expand(SequenceLstmExpansion {
            common,
            hidden_size,
        }),
        vec![],
    ))
}

/// Why an LSTM with these attributes cannot be run, if it cannot: tract's lowering reads none of them,
/// so it would silently compute a forward, unclipped LSTM with the standard activations instead.
fn unsupported(
    direction: &str,
    activations: Option<&[String]>,
    clipped: bool,
    input_forget: i64,
) -> Option<String> {
    let standard = |names: &[String]| {
        names.len().is_multiple_of(3)
            && names.chunks(3).all(|cell| {
                cell.iter()
                    .map(|n| n.to_ascii_lowercase())
                    .eq(["sigmoid", "tanh", "tanh"])
            })
    };
    if !matches!(direction, "forward" | "bidirectional") {
        Some(format!(
            "direction {direction:?} is not supported (forward or bidirectional)"
        ))
    } else if let Some(names) = activations.filter(|n| !standard(n)) {
        Some(format!(
            "activations {names:?} are not supported (Sigmoid, Tanh, Tanh per direction)"
        ))
    } else if clipped {
        Some("clip is not supported".into())
    } else if input_forget != 0 {
        Some("input_forget is not supported".into())
    } else {
        None
    }
}

/// The ONNX LSTM at inference time: tract's shape rules, wired as [`LstmSequence`] when the weights
/// are constant and the cell is plain, else as tract's `Scan`.
#[derive(Debug, Clone)]
struct SequenceLstmExpansion {
    common: CommonRec,
    /// The node's `hidden_size` attribute, checked against R.
    hidden_size: Option<usize>,
}

impl Expansion for SequenceLstmExpansion {
    fn name(&self) -> StaticName {
        "LSTM".into()
    }

    fn validation(&self) -> Validation {
        Validation::Rounding
    }

    fn nboutputs(&self) -> TractResult<usize> {
        self.common.nboutputs()
    }

    fn rules<'r, 'p: 'r, 's: 'r>(
        &'s self,
        s: &mut Solver<'r>,
        inputs: &'p [TensorProxy],
        outputs: &'p [TensorProxy],
    ) -> TractResult<()> {
        self.common.rules(s, inputs, outputs)
    }

    fn wire(
        &self,
        prefix: &str,
        target: &mut TypedModel,
        inputs: &[OutletId],
    ) -> TractResult<TVec<OutletId>> {
        match self.sequence_op(target, inputs)? {
            Some((op, op_inputs)) => target.wire_node(prefix, op, &op_inputs),
            None => self.common.wire(prefix, target, inputs),
        }
    }
}

impl SequenceLstmExpansion {
    /// The whole-sequence op and its inputs (X, then initial h and c when given), or `None` when the
    /// node needs tract's general lowering.
    fn sequence_op(
        &self,
        target: &TypedModel,
        inputs: &[OutletId],
    ) -> TractResult<Option<(LstmSequence, TVec<OutletId>)>> {
        let c = &self.common;
        if c.optional_sequence_lens_input.is_some() || c.optional_p_input.is_some() {
            return Ok(None);
        }
        let x = target.outlet_fact(inputs[0])?;
        let konst = |slot: usize| target.outlet_fact(inputs[slot]).map(|f| f.konst.clone());
        let (Some(w), Some(r)) = (konst(1)?, konst(2)?) else {
            return Ok(None);
        };
        let bias = match c.optional_bias_input {
            Some(slot) => match konst(slot)? {
                Some(b) => Some(b),
                None => return Ok(None),
            },
            None => None,
        };
        if x.datum_type != f32::datum_type()
            || w.datum_type() != f32::datum_type()
            || r.datum_type() != f32::datum_type()
            || w.rank() != 3
            || r.rank() != 3
            || w.shape()[0] != 1
        {
            return Ok(None);
        }
        let hidden = r.shape()[2];
        if let Some(attr) = self.hidden_size {
            ensure!(
                attr == hidden,
                "LSTM: hidden_size {attr} disagrees with R's shape {:?}",
                r.shape()
            );
        }
        let input = w.shape()[2];
        if w.shape()[1] != 4 * hidden || r.shape()[1] != 4 * hidden {
            return Ok(None);
        }
        let w = w.try_as_plain_ram()?.as_slice::<f32>()?;
        let r = r.try_as_plain_ram()?.as_slice::<f32>()?;
        let mut bias_4h = vec![0f32; 4 * hidden];
        if let Some(b) = &bias {
            let b = b.try_as_plain_ram()?.as_slice::<f32>()?;
            ensure!(
                b.len() == 8 * hidden,
                "LSTM bias: expected {} values",
                8 * hidden
            );
            for (j, v) in bias_4h.iter_mut().enumerate() {
                *v = b[j] + b[4 * hidden + j];
            }
        }
        let mut op_inputs = tvec![inputs[0]];
        let initial_h = c.optional_initial_h_input.map(|slot| inputs[slot]);
        let initial_c = c.optional_initial_c_input.map(|slot| inputs[slot]);
        op_inputs.extend(initial_h);
        op_inputs.extend(initial_c);
        Ok(Some((
            LstmSequence {
                hidden,
                input,
                batch_first: c.batch_first,
                w_t: transposed(w, input),
                r_t: transposed(r, hidden),
                bias: bias_4h,
                has_initial_h: initial_h.is_some(),
                has_initial_c: initial_c.is_some(),
                emit: [
                    c.optional_y_output.is_some(),
                    c.optional_y_h_output.is_some(),
                    c.optional_y_c_output.is_some(),
                ],
            },
            op_inputs,
        )))
    }
}

/// A forward ONNX LSTM over a whole sequence in one op: gate order i, o, f, c; standard activations;
/// state re-seeded from the initial h and c (or zeros) on every call, as ONNX defines it.
///
/// Inputs: X (`[seq, batch, input]`, or `[batch, seq, input]` when `batch_first`), then initial h
/// and initial c when present (`[1, batch, hidden]` or `[batch, 1, hidden]`). Outputs, those the node
/// has of Y (`[seq, 1, batch, hidden]` or `[batch, seq, 1, hidden]`), Y_h and Y_c (shaped as the initial
/// states).
#[derive(Debug, Clone)]
pub struct LstmSequence {
    /// Hidden size H.
    pub hidden: usize,
    /// Input size I.
    pub input: usize,
    /// ONNX `layout = 1`.
    pub batch_first: bool,
    /// Wᵀ, `[I, 4H]`.
    pub w_t: Vec<f32>,
    /// Rᵀ, `[H, 4H]`.
    pub r_t: Vec<f32>,
    /// Wb + Rb, `[4H]`.
    pub bias: Vec<f32>,
    /// Input 1 is the initial h.
    pub has_initial_h: bool,
    /// The next input is the initial c.
    pub has_initial_c: bool,
    /// Which of Y, Y_h, Y_c the node outputs.
    pub emit: [bool; 3],
}

/// Ops are compared by their weights' bits, which makes equality reflexive, as tract's `Eq` needs.
impl PartialEq for LstmSequence {
    fn eq(&self, other: &Self) -> bool {
        (
            self.hidden,
            self.input,
            self.batch_first,
            self.has_initial_h,
            self.has_initial_c,
            self.emit,
        ) == (
            other.hidden,
            other.input,
            other.batch_first,
            other.has_initial_h,
            other.has_initial_c,
            other.emit,
        ) && same_bits(&self.w_t, &other.w_t)
            && same_bits(&self.r_t, &other.r_t)
            && same_bits(&self.bias, &other.bias)
    }
}

impl Eq for LstmSequence {}

impl Op for LstmSequence {
    fn name(&self) -> StaticName {
        "LstmSequence".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!(
            "input={} hidden={} batch_first={}",
            self.input, self.hidden, self.batch_first
        )])
    }

    fn validation(&self) -> Validation {
        Validation::Rounding
    }

    op_as_typed_op!();
}

impl EvalOp for LstmSequence {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let shape = inputs[0].shape();
        ensure!(
            shape.len() == 3 && shape[2] == self.input,
            "LstmSequence: X must be [.., .., {}], got {shape:?}",
            self.input
        );
        let (seq, batch) = if self.batch_first {
            (shape[1], shape[0])
        } else {
            (shape[0], shape[1])
        };
        let x = inputs[0].try_as_plain_ram()?.as_slice::<f32>()?;
        let hid = self.hidden;
        let state = |slot: Option<usize>| -> TractResult<Vec<f32>> {
            match slot {
                Some(i) => {
                    let s = inputs[i].try_as_plain_ram()?.as_slice::<f32>()?;
                    ensure!(
                        s.len() == batch * hid,
                        "LstmSequence: initial state input {i} has {} values, expected {}",
                        s.len(),
                        batch * hid
                    );
                    Ok(s.to_vec())
                }
                None => Ok(vec![0f32; batch * hid]),
            }
        };
        let mut h = state(self.has_initial_h.then_some(1))?;
        let mut c = state(
            self.has_initial_c
                .then_some(1 + self.has_initial_h as usize),
        )?;
        let mut y = vec![0f32; if self.emit[0] { seq * batch * hid } else { 0 }];
        let dims = Dims { seq, batch };
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features the function is compiled for (checked just above).
            unsafe { self.run_avx512(dims, x, &mut h, &mut c, &mut y) };
            return self.outputs(dims, y, h, c);
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features the function is compiled for (checked just above).
            unsafe { self.run_avx2(dims, x, &mut h, &mut c, &mut y) };
            return self.outputs(dims, y, h, c);
        }
        self.run(dims, x, &mut h, &mut c, &mut y);
        self.outputs(dims, y, h, c)
    }
}

/// Sequence length and batch size of one call.
#[derive(Debug, Clone, Copy)]
struct Dims {
    seq: usize,
    batch: usize,
}

impl LstmSequence {
    /// The row of X (and of Y) holding timestep `t` of batch item `b`.
    fn row(&self, d: Dims, t: usize, b: usize) -> usize {
        if self.batch_first {
            b * d.seq + t
        } else {
            t * d.batch + b
        }
    }

    /// [`LstmSequence::run`] compiled for AVX2 and FMA (the default x86-64 target has only SSE2).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn run_avx2(&self, d: Dims, x: &[f32], h: &mut [f32], c: &mut [f32], y: &mut [f32]) {
        self.run(d, x, h, c, y)
    }

    /// [`LstmSequence::run`] compiled for AVX-512 and FMA (16 lanes).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,fma")]
    unsafe fn run_avx512(&self, d: Dims, x: &[f32], h: &mut [f32], c: &mut [f32], y: &mut [f32]) {
        self.run(d, x, h, c, y)
    }

    /// The whole sequence: h and c are the initial states in and the final ones out; Y is filled
    /// when the node outputs it.
    #[inline(always)]
    fn run(&self, d: Dims, x: &[f32], h: &mut [f32], c: &mut [f32], y: &mut [f32]) {
        let (h4, hid) = (4 * self.hidden, self.hidden);
        // X·Wᵀ + b for every timestep at once: it does not depend on the recurrence.
        let mut gates = vec![0f32; d.seq * d.batch * h4];
        for t in 0..d.seq {
            for b in 0..d.batch {
                let out = &mut gates[(t * d.batch + b) * h4..][..h4];
                out.copy_from_slice(&self.bias);
                let xr = &x[self.row(d, t, b) * self.input..][..self.input];
                for (k, &xv) in xr.iter().enumerate() {
                    axpy(out, xv, &self.w_t[k * h4..][..h4]);
                }
            }
        }
        for t in 0..d.seq {
            for b in 0..d.batch {
                let g = &mut gates[(t * d.batch + b) * h4..][..h4];
                let hb = &mut h[b * hid..][..hid];
                for (k, &hv) in hb.iter().enumerate() {
                    axpy(g, hv, &self.r_t[k * h4..][..h4]);
                }
                // Element by element in plain loops rather than through tract's kernel objects: at 16
                // units a kernel call (an aligned copy in and out) costs more than the arithmetic.
                for v in &mut g[..3 * hid] {
                    *v = sigmoid(*v);
                }
                for v in &mut g[3 * hid..] {
                    *v = tanh(*v);
                }
                // ONNX's gate order is i, o, f, c.
                let (gi, rest) = g.split_at(hid);
                let (go, rest) = rest.split_at(hid);
                let (gf, gc) = rest.split_at(hid);
                let cb = &mut c[b * hid..][..hid];
                for (j, (cj, hj)) in cb.iter_mut().zip(hb.iter_mut()).enumerate() {
                    *cj = gf[j] * *cj + gi[j] * gc[j];
                    *hj = go[j] * tanh(*cj);
                }
                if self.emit[0] {
                    y[self.row(d, t, b) * hid..][..hid].copy_from_slice(hb);
                }
            }
        }
    }

    /// The outputs the node has, shaped as ONNX defines them.
    fn outputs(&self, d: Dims, y: Vec<f32>, h: Vec<f32>, c: Vec<f32>) -> TractResult<TVec<TValue>> {
        let (seq, batch, hid) = (d.seq, d.batch, self.hidden);
        let state_shape: [usize; 3] = if self.batch_first {
            [batch, 1, hid]
        } else {
            [1, batch, hid]
        };
        let mut out = tvec![];
        if self.emit[0] {
            let y_shape: [usize; 4] = if self.batch_first {
                [batch, seq, 1, hid]
            } else {
                [seq, 1, batch, hid]
            };
            out.push(Tensor::from_shape(&y_shape, &y)?.into_tvalue());
        }
        if self.emit[1] {
            out.push(Tensor::from_shape(&state_shape, &h)?.into_tvalue());
        }
        if self.emit[2] {
            out.push(Tensor::from_shape(&state_shape, &c)?.into_tvalue());
        }
        Ok(out)
    }
}

/// A `[rows, cols]` weight matrix as `[cols, rows]`, so that each product with it is a run of contiguous
/// multiply-adds over the 4H gates.
fn transposed(m: &[f32], cols: usize) -> Vec<f32> {
    let rows = m.len() / cols.max(1);
    let mut t = vec![0f32; m.len()];
    for g in 0..rows {
        for k in 0..cols {
            t[k * rows + g] = m[g * cols + k];
        }
    }
    t
}

/// `out += a · v`, element by element (the compiler vectorises it).
#[inline(always)]
fn axpy(out: &mut [f32], a: f32, v: &[f32]) {
    for (o, &x) in out.iter_mut().zip(v) {
        *o += a * x;
    }
}

impl TypedOp for LstmSequence {
    as_op!();

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let x = &inputs[0].shape;
        ensure!(x.rank() == 3, "LstmSequence: X must have rank 3");
        let (seq, batch) = if self.batch_first {
            (x[1].clone(), x[0].clone())
        } else {
            (x[0].clone(), x[1].clone())
        };
        let hid = self.hidden.to_dim();
        let mut facts = tvec![];
        if self.emit[0] {
            let y = if self.batch_first {
                tvec![batch.clone(), seq, 1.to_dim(), hid.clone()]
            } else {
                tvec![seq, 1.to_dim(), batch.clone(), hid.clone()]
            };
            facts.push(f32::fact(y));
        }
        let state = if self.batch_first {
            tvec![batch, 1.to_dim(), hid]
        } else {
            tvec![1.to_dim(), batch, hid]
        };
        for _ in 0..(self.emit[1] as usize + self.emit[2] as usize) {
            facts.push(f32::fact(state.clone()));
        }
        Ok(facts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::floats;

    /// A small deterministic pseudo-random sequence in [-1, 1).
    fn values(n: usize, seed: u32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(2_654_435_761).max(1);
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s as f32 / u32::MAX as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// The ONNX LSTM equations, one scalar at a time, with exact activations; batch-major X
    /// `[batch][seq][input]`; returns Y `[batch][seq][hidden]` and the final c `[batch][hidden]`.
    #[allow(clippy::too_many_arguments)]
    fn reference(
        x: &[f32],
        w: &[f32],
        r: &[f32],
        b: &[f32],
        h0: &[f32],
        c0: &[f32],
        (batch, seq, input, hid): (usize, usize, usize, usize),
    ) -> (Vec<f32>, Vec<f32>) {
        let sig = |v: f32| 1.0 / (1.0 + (-v).exp());
        let mut y = vec![0f32; batch * seq * hid];
        let mut c_out = vec![0f32; batch * hid];
        for bi in 0..batch {
            let mut h = h0[bi * hid..][..hid].to_vec();
            let mut c = c0[bi * hid..][..hid].to_vec();
            for t in 0..seq {
                let xt = &x[(bi * seq + t) * input..][..input];
                let pre: Vec<f32> = (0..4 * hid)
                    .map(|g| {
                        let wx: f32 = (0..input).map(|k| w[g * input + k] * xt[k]).sum();
                        let rh: f32 = (0..hid).map(|k| r[g * hid + k] * h[k]).sum();
                        wx + rh + b[g] + b[4 * hid + g]
                    })
                    .collect();
                for j in 0..hid {
                    let (i, o, f, g) = (
                        sig(pre[j]),
                        sig(pre[hid + j]),
                        sig(pre[2 * hid + j]),
                        pre[3 * hid + j].tanh(),
                    );
                    c[j] = f * c[j] + i * g;
                    h[j] = o * c[j].tanh();
                }
                y[(bi * seq + t) * hid..][..hid].copy_from_slice(&h);
            }
            c_out[bi * hid..][..hid].copy_from_slice(&c);
        }
        (y, c_out)
    }

    #[test]
    fn attributes_tract_would_ignore_are_refused_by_name() {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let standard = names(&["Sigmoid", "Tanh", "Tanh"]);
        assert_eq!(unsupported("forward", None, false, 0), None);
        assert_eq!(unsupported("forward", Some(&standard), false, 0), None);
        let both = names(&["Sigmoid", "Tanh", "Tanh", "sigmoid", "tanh", "tanh"]);
        assert_eq!(unsupported("bidirectional", Some(&both), false, 0), None);
        let reverse = unsupported("reverse", None, false, 0).unwrap();
        assert!(reverse.contains("direction \"reverse\""), "{reverse}");
        let relu = unsupported("forward", Some(&names(&["Relu", "Tanh", "Tanh"])), false, 0);
        assert!(relu.unwrap().contains("Relu"));
        assert!(
            unsupported("forward", None, true, 0)
                .unwrap()
                .contains("clip")
        );
        assert!(
            unsupported("forward", None, false, 1)
                .unwrap()
                .contains("input_forget")
        );
    }

    #[test]
    fn the_whole_sequence_op_follows_the_onnx_lstm_equations_in_both_layouts() {
        let (batch, seq, input, hid) = (3, 7, 4, 5);
        let w = values(4 * hid * input, 1);
        let r = values(4 * hid * hid, 2);
        let b = values(8 * hid, 3);
        let x = values(batch * seq * input, 4);
        let h0 = values(batch * hid, 5);
        let c0 = values(batch * hid, 6);
        let bias: Vec<f32> = (0..4 * hid).map(|g| b[g] + b[4 * hid + g]).collect();
        for batch_first in [false, true] {
            for with_states in [false, true] {
                let op = LstmSequence {
                    hidden: hid,
                    input,
                    batch_first,
                    w_t: transposed(&w, input),
                    r_t: transposed(&r, hid),
                    bias: bias.clone(),
                    has_initial_h: with_states,
                    has_initial_c: with_states,
                    emit: [true, true, true],
                };
                // Rows of X and Y in the op's layout.
                let op_row = |bi: usize, t: usize| {
                    if batch_first {
                        bi * seq + t
                    } else {
                        t * batch + bi
                    }
                };
                let mut x_in = vec![0f32; x.len()];
                for bi in 0..batch {
                    for t in 0..seq {
                        let to = op_row(bi, t);
                        x_in[to * input..][..input]
                            .copy_from_slice(&x[(bi * seq + t) * input..][..input]);
                    }
                }
                let x_shape = if batch_first {
                    [batch, seq, input]
                } else {
                    [seq, batch, input]
                };
                let state_shape = if batch_first {
                    [batch, 1, hid]
                } else {
                    [1, batch, hid]
                };
                let mut inputs = tvec![Tensor::from_shape(&x_shape, &x_in).unwrap().into_tvalue()];
                if with_states {
                    inputs.push(Tensor::from_shape(&state_shape, &h0).unwrap().into_tvalue());
                    inputs.push(Tensor::from_shape(&state_shape, &c0).unwrap().into_tvalue());
                }
                let zeros = vec![0f32; batch * hid];
                let (h_init, c_init) = if with_states {
                    (&h0, &c0)
                } else {
                    (&zeros, &zeros)
                };
                let (y_ref, c_ref) =
                    reference(&x, &w, &r, &b, h_init, c_init, (batch, seq, input, hid));
                let out = op.eval(&EvalContext::out_of_plan(), inputs).unwrap();
                let y = floats(&out[0]);
                let h_last = floats(&out[1]);
                let c_last = floats(&out[2]);
                let case = format!("batch_first {batch_first}, initial states {with_states}");
                for bi in 0..batch {
                    for t in 0..seq {
                        let at = op_row(bi, t);
                        for j in 0..hid {
                            let (got, want) = (y[at * hid + j], y_ref[(bi * seq + t) * hid + j]);
                            assert!(
                                (got - want).abs() < 1e-5,
                                "{case}: Y[b {bi}, t {t}, {j}] {got} vs {want}"
                            );
                        }
                    }
                    for j in 0..hid {
                        let want_h = y_ref[(bi * seq + seq - 1) * hid + j];
                        assert!((h_last[bi * hid + j] - want_h).abs() < 1e-5, "{case}: Y_h");
                        assert!(
                            (c_last[bi * hid + j] - c_ref[bi * hid + j]).abs() < 1e-5,
                            "{case}: Y_c"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_committed_lstms_run_as_sequence_ops_and_agree_with_tracts_scan_lowering() {
        let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../onnx/models");
        let plan = |framework: &tract_onnx::Onnx, file: &str, n: usize, c: usize| {
            crate::model::load_plan(framework, &models.join(file), n, 50, c).unwrap()
        };
        for (file, c, n) in [("hmp_lstm.onnx", 4, 1), ("rdm_lstm.batch.onnx", 8, 5)] {
            let ours = plan(&crate::ops::onnx(), file, n, c);
            let names: Vec<String> = ours
                .model()
                .nodes()
                .iter()
                .map(|node| node.op().name().to_string())
                .collect();
            assert_eq!(
                names.iter().filter(|n| *n == "LstmSequence").count(),
                3,
                "{file}: {names:?}"
            );
            assert!(
                !names.iter().any(|n| n == "Scan"),
                "{file} still has a Scan: {names:?}"
            );
            let tracts = plan(&tract_onnx::onnx(), file, n, c);
            let x = values(n * 50 * c, 11);
            let run = |m: &std::sync::Arc<TypedRunnableModel>| {
                let input = Tensor::from_shape(&[n, 50, c], &x).unwrap();
                floats(&m.run(tvec![input.into_tvalue()]).unwrap()[0])
            };
            let (a, b) = (run(&ours), run(&tracts));
            assert_eq!(a.len(), b.len());
            for (i, (p, q)) in a.iter().zip(&b).enumerate() {
                assert!(
                    (p - q).abs() < 1e-5,
                    "{file} output {i}: {p} vs tract's Scan {q}"
                );
            }
        }
    }
}
