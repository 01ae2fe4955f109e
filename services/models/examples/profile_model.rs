//! Where a model's time goes, node by node: a window model of the contract run as the predictor loads
//! it (or through tract's own lowering, `--tract`), its nodes timed over many calls, the costliest
//! first. A `stream` model (its sidecar says) is timed one pulse at a time, its state kept across calls.
//! `cargo run --release -p bvip-models --example profile_model -- onnx/models/hmp_tcn.onnx`

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use tract_onnx::prelude::*;

use bvip_models::contract::Task;
use bvip_models::sidecar::Sidecar;

/// Profiles one window model of the contract, node by node.
#[derive(Parser)]
struct Args {
    /// The ONNX file (its sidecar `<file>.json` gives the window and the task).
    model: PathBuf,
    /// Load it with tract's own ONNX framework instead of the predictor's (window models only).
    #[arg(long)]
    tract: bool,
    /// Timed calls (after 20 untimed ones).
    #[arg(long, default_value_t = 200)]
    calls: usize,
    /// A stream model: profile its plan with the Jacobian output instead of the velocity alone.
    #[arg(long)]
    jacobian: bool,
    /// How many of the costliest nodes to print.
    #[arg(long, default_value_t = 25)]
    top: usize,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let name = args
        .model
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("");
    let task = if name.starts_with("rdm") {
        Task::Rdm
    } else {
        Task::Hmp
    };
    let sidecar = Sidecar::load(&Sidecar::path_for(&args.model), task)?;
    let (w, c) = (sidecar.window, task.inputs().len());
    // A stream model is profiled one pulse (one new row) at a time, its state carried across calls as the
    // predictor carries it; a window model one full window per call, each from a fresh state.
    let stream = sidecar.variant == "stream";
    if args.jacobian && !stream {
        anyhow::bail!(
            "{}: --jacobian applies to stream models only",
            args.model.display()
        );
    }
    if stream && args.tract {
        anyhow::bail!(
            "{}: --tract applies to window models only (a stream model is pulsed by the predictor)",
            args.model.display()
        );
    }
    let (plan, x) = if stream {
        let model = bvip_models::model::StreamModel::load(&args.model, task)?;
        let x = Tensor::from_shape(&[1, 1, c], &vec![0.1f32; c])?;
        let plan = if args.jacobian {
            model.jacobian_plan().cloned().ok_or_else(|| {
                anyhow::anyhow!("{}: has no Jacobian output", args.model.display())
            })?
        } else {
            model.plan().clone()
        };
        (plan, x)
    } else {
        let framework = if args.tract {
            tract_onnx::onnx()
        } else {
            bvip_models::ops::onnx()
        };
        let plan = bvip_models::model::load_plan(&framework, &args.model, 1, w, c)?;
        (plan, Tensor::from_shape(&[1, w, c], &vec![0.1f32; w * c])?)
    };
    let mut per_node: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    let mut total_us = 0.0;
    const WARMUP: usize = 20;
    let mut state = TypedSimpleState::new(&plan)?;
    for call in 0..WARMUP + args.calls {
        let timed = call >= WARMUP;
        if !stream {
            state = TypedSimpleState::new(&plan)?;
        }
        let start = Instant::now();
        state.run_plan_with_eval(
            tvec![x.clone().into_tvalue()],
            |ctx, op_state, node, input| {
                let t = Instant::now();
                let out = tract_onnx::tract_core::plan::eval(ctx, op_state, node, input);
                if timed {
                    let key = format!(
                        "{} {}",
                        node.op().name(),
                        node.op().info().unwrap_or_default().join(" ")
                    );
                    let entry = per_node.entry(key).or_default();
                    entry.0 += t.elapsed().as_secs_f64() * 1e6;
                    entry.1 += 1;
                }
                out
            },
        )?;
        if timed {
            total_us += start.elapsed().as_secs_f64() * 1e6;
        }
    }
    let calls = args.calls as f64;
    let mut rows: Vec<_> = per_node.into_iter().collect();
    rows.sort_by(|a, b| b.1.0.total_cmp(&a.1.0));
    println!(
        "{}: {:.1} µs per call (mean of {}; {}, {} framework)",
        args.model.display(),
        total_us / calls,
        args.calls,
        if stream {
            "one pulse of 1 step".to_string()
        } else {
            format!("W = {w}")
        },
        if args.tract {
            "tract's"
        } else {
            "the predictor's"
        }
    );
    for (op, (us, n)) in rows.iter().take(args.top) {
        let op: String = op.chars().take(140).collect();
        println!("{:10.1} µs {:4} × {op}", us / calls, n / args.calls);
    }
    Ok(())
}
