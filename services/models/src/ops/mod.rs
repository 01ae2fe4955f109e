//! The ONNX framework every model is loaded with: tract-onnx's, with the builders of two operators
//! replaced by faster lowerings of the same mathematics. Measured with tract 0.23.10 on the committed
//! models (`cargo bench --bench predictor`; `cargo run --release -p bvip-models --example
//! profile_model` shows where a model's time goes, node by node):
//! - `LSTM` ([`lstm`]): tract runs it as a `Scan`, its body dispatched once per timestep; one
//!   whole-sequence op instead.
//! - `PRelu` ([`prelu`]): tract decomposes it into a multiplication, a comparison and a select,
//!   three passes and two intermediate tensors; with a single constant slope it is a leaky ReLU, one
//!   element-wise kernel.
//!
//! Anything these do not cover keeps tract's own lowering, and the model is still loaded, optimised and
//! run by tract.

pub mod fit;
pub mod lstm;
pub mod prelu;

/// tract's ONNX framework with the `LSTM` and `PRelu` builders replaced.
pub fn onnx() -> tract_onnx::Onnx {
    let mut onnx = tract_onnx::onnx();
    onnx.op_register.insert("LSTM", lstm::build);
    onnx.op_register.insert("PRelu", prelu::build);
    onnx
}

/// Whether two weight vectors are the same bits: the equality tract's ops need (`Eq`, so reflexive even
/// for NaN), which our ops holding f32 weights implement with this.
pub(crate) fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// The f32 values of a tensor output, for tests.
#[cfg(test)]
pub(crate) fn floats(v: &tract_onnx::prelude::TValue) -> Vec<f32> {
    v.try_as_plain_ram()
        .unwrap()
        .as_slice::<f32>()
        .unwrap()
        .to_vec()
}
