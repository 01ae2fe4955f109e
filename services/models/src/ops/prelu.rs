//! The ONNX `PRelu` (x for x > 0, slope · x otherwise) in one pass when its slope is constant: tract's
//! leaky ReLU for a single slope, [`ChannelPrelu`] for a slope per channel (as `nn.PReLU(channels)`
//! exports it), instead of tract's multiplication, comparison and select, three passes over the tensor
//! and two intermediates. A slope that is not constant, or varies along more than one axis, is wired as
//! that general form.

use tract_onnx::model::ParsingContext;
use tract_onnx::pb::NodeProto;
use tract_onnx::tract_hir::internal::*;
use tract_onnx::tract_hir::tract_core;

/// The `PRelu` builder.
pub fn build(
    _ctx: &ParsingContext,
    _pb: &NodeProto,
) -> TractResult<(Box<dyn InferenceOp>, Vec<String>)> {
    Ok((expand(Prelu), vec![]))
}

/// The ONNX `PRelu`: input 0 is X, input 1 the slope, broadcast to X (unidirectionally).
#[derive(Debug, Clone)]
pub struct Prelu;

impl Expansion for Prelu {
    fn name(&self) -> StaticName {
        "Prelu".into()
    }

    fn rules<'r, 'p: 'r, 's: 'r>(
        &'s self,
        s: &mut Solver<'r>,
        inputs: &'p [TensorProxy],
        outputs: &'p [TensorProxy],
    ) -> InferenceResult {
        check_input_arity(inputs, 2)?;
        check_output_arity(outputs, 1)?;
        s.equals(&inputs[0].datum_type, &outputs[0].datum_type)?;
        s.equals(&inputs[0].shape, &outputs[0].shape)?;
        Ok(())
    }

    fn wire(
        &self,
        name: &str,
        model: &mut TypedModel,
        inputs: &[OutletId],
    ) -> TractResult<TVec<OutletId>> {
        let (x, mut slope) = (inputs[0], inputs[1]);
        let x_fact = model.outlet_fact(x)?.clone();
        let single = model
            .outlet_fact(slope)?
            .konst
            .as_ref()
            .filter(|k| k.len() == 1 && k.datum_type() == f32::datum_type())
            .map(|k| k.try_as_plain_ram()?.as_slice::<f32>().map(|v| v[0]))
            .transpose()?;
        if let Some(alpha) = single.filter(|_| x_fact.datum_type == f32::datum_type()) {
            return model.wire_node(name, tract_core::ops::nn::leaky_relu(alpha), &[x]);
        }
        if let Some(op) = channel_prelu(model.outlet_fact(slope)?, &x_fact)? {
            return model.wire_node(name, op, &[x]);
        }
        // The general form: slope · x where 0 > x, else x.
        let rank = x_fact.rank();
        while model.outlet_fact(slope)?.rank() < rank {
            let r = model.outlet_fact(slope)?.rank();
            slope = model.wire_node(format!("{name}.add-axis-{r}"), AxisOp::Add(0), &[slope])?[0];
        }
        let zero = tensor0(0.0f32)
            .cast_to_dt(x_fact.datum_type)?
            .into_owned()
            .broadcast_into_rank(rank)?;
        let scaled = model.wire_node(
            format!("{name}.mul"),
            tract_onnx::tract_hir::ops::math::mul(),
            &[x, slope],
        )?[0];
        let zero = model.add_const(format!("{name}.zero"), zero)?;
        let negative = model.wire_node(
            format!("{name}.test"),
            tract_core::ops::binary::TypedBinOp(tract_core::ops::logic::comp_gt(), None),
            &[zero, x],
        )?[0];
        model.wire_node(
            format!("{name}.iff"),
            tract_core::ops::logic::Iff,
            &[negative, scaled, x],
        )
    }
}

/// [`ChannelPrelu`] for a constant f32 slope that varies along one axis of X only, after ONNX's
/// unidirectional broadcasting (the slope's shape aligned to X's last axes).
fn channel_prelu(slope: &TypedFact, x: &TypedFact) -> TractResult<Option<ChannelPrelu>> {
    let Some(k) = slope.konst.as_ref() else {
        return Ok(None);
    };
    if k.datum_type() != f32::datum_type()
        || x.datum_type != f32::datum_type()
        || k.rank() > x.rank()
    {
        return Ok(None);
    }
    let offset = x.rank() - k.rank();
    let varying: Vec<usize> = (0..k.rank()).filter(|&i| k.shape()[i] != 1).collect();
    let [axis] = varying[..] else {
        return Ok(None);
    };
    if x.shape[offset + axis] != k.shape()[axis].to_dim() {
        return Ok(None);
    }
    Ok(Some(ChannelPrelu {
        axis: offset + axis,
        slopes: k.try_as_plain_ram()?.as_slice::<f32>()?.to_vec(),
    }))
}

/// PReLU with a slope per index of one axis of X ("channel"): x where x > 0, else slope[c] · x.
#[derive(Debug, Clone)]
pub struct ChannelPrelu {
    /// The axis the slope varies along.
    pub axis: usize,
    /// One slope per index of that axis.
    pub slopes: Vec<f32>,
}

/// Compared by the slopes' bits, which keeps equality reflexive, as tract's `Eq` needs.
impl PartialEq for ChannelPrelu {
    fn eq(&self, other: &Self) -> bool {
        self.axis == other.axis && super::same_bits(&self.slopes, &other.slopes)
    }
}

impl Eq for ChannelPrelu {}

impl Op for ChannelPrelu {
    fn name(&self) -> StaticName {
        "ChannelPrelu".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!(
            "axis={} channels={}",
            self.axis,
            self.slopes.len()
        )])
    }

    op_as_typed_op!();
}

impl EvalOp for ChannelPrelu {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, mut inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let mut x = inputs.remove(0).into_tensor();
        let shape = x.shape().to_vec();
        ensure!(
            shape.get(self.axis) == Some(&self.slopes.len()),
            "ChannelPrelu: X {shape:?} has no axis {} of {} channels",
            self.axis,
            self.slopes.len()
        );
        let inner: usize = shape[self.axis + 1..].iter().product();
        if x.len() == 0 {
            return Ok(tvec![x.into_tvalue()]);
        }
        let mut view = x.try_as_plain_ram_mut()?;
        let values = view.as_slice_mut::<f32>()?;
        let prelu = |v: &mut f32, slope: f32| *v = if *v > 0.0 { *v } else { slope * *v };
        if inner == 1 {
            // Channels last: each row runs along the slopes (what tract's layout moves often leave).
            for row in values.chunks_exact_mut(self.slopes.len()) {
                row.iter_mut()
                    .zip(&self.slopes)
                    .for_each(|(v, &s)| prelu(v, s));
            }
        } else if inner > 0 {
            for (i, run) in values.chunks_exact_mut(inner).enumerate() {
                let slope = self.slopes[i % self.slopes.len()];
                run.iter_mut().for_each(|v| prelu(v, slope));
            }
        }
        Ok(tvec![x.into_tvalue()])
    }
}

impl TypedOp for ChannelPrelu {
    as_op!();

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let shape = &inputs[0].shape;
        ensure!(
            self.axis < shape.rank()
                && shape[self.axis]
                    .to_usize()
                    .ok()
                    .is_none_or(|n| n == self.slopes.len()),
            "ChannelPrelu: X {shape:?} has no axis {} of {} channels",
            self.axis,
            self.slopes.len()
        );
        Ok(tvec![inputs[0].datum_type.fact(shape.clone())])
    }

    // Every axis maps to itself but the channel axis, which carries the slopes: an optimisation that
    // slices or resamples along an axis (tract-pulse's streaming among them) may do so along any other.
    fn axes_mapping(
        &self,
        inputs: &[&TypedFact],
        _outputs: &[&TypedFact],
    ) -> TractResult<AxesMapping> {
        let labels: String = ('a'..='z').take(inputs[0].rank()).collect();
        let mark = |label: char| -> String {
            labels
                .chars()
                .enumerate()
                .map(|(i, c)| if i == self.axis { label } else { c })
                .collect()
        };
        AxesMapping::from_strs(&[mark('X')], &[mark('Y')])
    }

    // An axis change passes through, the channel axis following it.
    fn change_axes(
        &self,
        model: &TypedModel,
        node: &TypedNode,
        _io: InOut,
        change: &AxisOp,
    ) -> TractResult<Option<AxisChangeConsequence>> {
        let Some(axis) = change.transform_axis(self.axis) else {
            return Ok(None);
        };
        let op = Self {
            axis,
            slopes: self.slopes.clone(),
        };
        Ok(Some(AxisChangeConsequence::new(
            model,
            node,
            Some(Box::new(op)),
            change,
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `Prelu` wired into a typed model on X [1, 3, 4] with `slope`, run on `x`.
    fn run(slope: Tensor, x: &[f32]) -> (Vec<f32>, Vec<String>) {
        let mut model = TypedModel::default();
        let source = model.add_source("x", f32::fact([1, 3, 4])).unwrap();
        let slope = model.add_const("slope", slope).unwrap();
        let out = Prelu.wire("prelu", &mut model, &[source, slope]).unwrap();
        model.select_output_outlets(&out).unwrap();
        let plan = model.into_optimized().unwrap();
        let ops = plan
            .nodes()
            .iter()
            .map(|n| n.op().name().to_string())
            .collect();
        let result = plan
            .into_runnable()
            .unwrap()
            .run(tvec![
                Tensor::from_shape(&[1, 3, 4], x).unwrap().into_tvalue()
            ])
            .unwrap();
        let values = crate::ops::floats(&result[0]);
        (values, ops)
    }

    #[test]
    fn constant_slopes_take_one_pass_and_other_slopes_the_general_form() {
        let x: Vec<f32> = (0..12).map(|i| i as f32 - 5.5).collect();
        let expect = |slope: &dyn Fn(usize) -> f32| -> Vec<f32> {
            x.iter()
                .enumerate()
                .map(|(i, v)| if *v > 0.0 { *v } else { slope(i) * v })
                .collect()
        };
        // One slope: a leaky ReLU.
        let (single, ops) = run(tensor1(&[0.25f32]), &x);
        assert!(
            ops.iter().any(|o| o == "LeakyRelu") && !ops.iter().any(|o| o == "Iff"),
            "{ops:?}"
        );
        assert_eq!(single, expect(&|_| 0.25));
        // A slope per channel (axis 1 of [1, 3, 4]), as nn.PReLU(3) exports it: one op.
        let (per_channel, ops) = run(tensor2(&[[0.1f32], [0.2], [0.3]]), &x);
        assert!(
            ops.iter().any(|o| o == "ChannelPrelu") && !ops.iter().any(|o| o == "Iff"),
            "{ops:?}"
        );
        assert_eq!(per_channel, expect(&|i| [0.1, 0.2, 0.3][i / 4]));
        // A slope per time step (the last axis): one op along that axis.
        let (per_step, ops) = run(tensor1(&[0.1f32, 0.2, 0.3, 0.4]), &x);
        assert!(ops.iter().any(|o| o == "ChannelPrelu"), "{ops:?}");
        assert_eq!(per_step, expect(&|i| [0.1, 0.2, 0.3, 0.4][i % 4]));
        // A slope varying along two axes: the general form.
        let both: Vec<f32> = (0..12).map(|i| 0.01 * i as f32).collect();
        let (general, ops) = run(Tensor::from_shape(&[3, 4], &both).unwrap(), &x);
        assert!(ops.iter().any(|o| o == "Iff"), "{ops:?}");
        assert_eq!(general, expect(&|i| both[i]));
    }
}
