//! `cargo bench --bench predictor`: every committed model through tract — full-window latency, streaming
//! step, batched throughput, one local linearisation (next velocity and its Jacobian) and one forecast
//! over the default horizon — and onnxruntime's full-window latency on the same files in the same run
//! (`python3 -m bvip_models.ort_latency`, single-threaded sessions, as tract runs), with the ratios.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use bvip_bench::{Report, Summary, summarize};
use bvip_predictor::contract::Task;
use bvip_predictor::model::{StreamModel, WindowModel};
use bvip_predictor::rollout::{
    exogenous_channels, linearise_stream, linearise_window, rollout_stream, rollout_window,
};
use bvip_predictor::sidecar::Sidecar;

/// Batch size of the throughput figure (the linearisation's C + 1 is at most 9).
const BATCH: usize = 32;
const HORIZON: usize = bvip_msgs::defaults::HORIZON_STEPS;

fn models_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../onnx/models")
}

/// Times `f` `n` times after a few warm-up calls; microseconds.
fn time_us(n: usize, mut f: impl FnMut()) -> Summary {
    for _ in 0..n.min(10) {
        f();
    }
    let samples: Vec<f64> = (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    summarize(&samples).expect("samples")
}

/// A smooth random-walk input, as the reference cases use (deterministic LCG noise).
fn inputs(rows: usize, c: usize, seed: u64) -> Vec<f32> {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
    let mut walk = vec![0.0f32; c];
    let mut out = Vec::with_capacity(rows * c);
    for _ in 0..rows {
        for w in walk.iter_mut() {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
            *w += 0.2 * u;
            out.push(w.tanh());
        }
    }
    out
}

/// Repeats appropriate to a call of roughly `us` microseconds: about half a second each.
fn repeats(us: f64) -> usize {
    ((5e5 / us.max(1.0)) as usize).clamp(30, 2000)
}

fn task_of(sidecar: &Sidecar) -> Task {
    if sidecar.task == "hmp" {
        Task::Hmp
    } else {
        Task::Rdm
    }
}

fn onnxruntime(dir: &Path) -> Option<serde_json::Value> {
    let onnx = dir.join("../");
    let out = Command::new("python3")
        .args(["-m", "bvip_models.ort_latency", "--models"])
        .arg(dir)
        .args(["--repeats", "300", "--threads", "1"])
        .current_dir(&onnx)
        .output();
    match out {
        Ok(o) if o.status.success() => serde_json::from_slice(&o.stdout).ok(),
        Ok(o) => {
            eprintln!(
                "!! onnxruntime comparison SKIPPED: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            );
            None
        }
        Err(e) => {
            eprintln!("!! onnxruntime comparison SKIPPED: cannot run python3: {e}");
            None
        }
    }
}

/// The same LSTM file through tract's own lowering (a `Scan` per layer, its body run once per
/// timestep), timed in the same run as the whole-sequence op the predictor uses.
fn scan_lowering_peer(
    path: &std::path::Path,
    window: &[f32],
    c: usize,
    ours_p50: f64,
    report: &mut Report,
    key: &str,
) {
    use tract_onnx::prelude::*;
    let w = window.len() / c;
    let plan = bvip_predictor::model::load_plan(&tract_onnx::onnx(), path, 1, w, c)
        .expect("the LSTM through tract's Scan lowering");
    let x = Tensor::from_shape(&[1, w, c], window).unwrap();
    let run = || {
        plan.run(tvec![x.clone().into_tvalue()]).unwrap();
    };
    let probe = time_us(5, run);
    let s = time_us(repeats(probe.p50), run);
    report.set_summary(&format!("{key}_scan_lowering_window_us"), &s);
    report.set(
        &format!("{key}_sequence_op_over_scan_p50"),
        ours_p50 / s.p50,
    );
    println!(
        "{key:12}   peer: tract's Scan lowering p50 {:8.1} p99 {:8.1} | sequence op / Scan {:5.2}x",
        s.p50,
        s.p99,
        ours_p50 / s.p50
    );
}

fn main() {
    let dir = models_dir();
    let mut report = Report::new("predictor");
    let mut sidecars: Vec<(PathBuf, Sidecar)> = std::fs::read_dir(&dir)
        .expect("onnx/models")
        .filter_map(|e| {
            let path = e.ok()?.path();
            let name = path.file_name()?.to_str()?.to_owned();
            if !name.ends_with(".json") || name == "reference.json" {
                return None;
            }
            let onnx = path.with_extension("onnx");
            let task = if name.starts_with("hmp") {
                Task::Hmp
            } else {
                Task::Rdm
            };
            Some((onnx, Sidecar::load(&path, task).expect("a valid sidecar")))
        })
        .collect();
    sidecars.sort_by(|a, b| a.0.cmp(&b.0));

    let ort = onnxruntime(&dir);
    println!(
        "predictor benchmark (tract, one thread; times in µs; inputs are smooth random walks)"
    );
    for (path, sidecar) in &sidecars {
        let task = task_of(sidecar);
        let c = task.inputs().len();
        let key = format!("{}_{}", sidecar.task, sidecar.architecture);
        match sidecar.variant.as_str() {
            "fixed" => {
                let model = WindowModel::load(path, task).expect("model");
                let window = inputs(model.window(), c, 1);
                let probe = time_us(5, || {
                    model.predict(&window).unwrap();
                });
                let s = time_us(repeats(probe.p50), || {
                    model.predict(&window).unwrap();
                });
                report.set_summary(&format!("{key}_window_us"), &s);
                let mut line = format!(
                    "{key:12} full window (W={:3})    p50 {:8.1} p99 {:8.1}",
                    model.window(),
                    s.p50,
                    s.p99
                );
                let name = path.file_name().unwrap().to_str().unwrap();
                if let Some(o) = ort.as_ref().and_then(|o| o["models"].get(name)) {
                    let (p50, p99) = (o["p50_us"].as_f64().unwrap(), o["p99_us"].as_f64().unwrap());
                    report.set(&format!("{key}_ort_window_us_p50"), p50);
                    report.set(&format!("{key}_ort_window_us_p99"), p99);
                    report.set(&format!("{key}_tract_over_ort_p50"), s.p50 / p50);
                    line += &format!(
                        " | onnxruntime p50 {p50:8.1} p99 {p99:8.1} | tract/ort {:5.2}x",
                        s.p50 / p50
                    );
                }
                println!("{line}");
                if sidecar.architecture == "lstm" {
                    scan_lowering_peer(path, &window, c, s.p50, &mut report, &key);
                }
            }
            "batch" => {
                let model = WindowModel::load(path, task).expect("model");
                let w = model.window();
                let batch = inputs(BATCH * w, c, 2);
                model.predict_batch(&batch, BATCH).unwrap(); // plan made outside the timing
                let probe = time_us(3, || {
                    model.predict_batch(&batch, BATCH).unwrap();
                });
                let s = time_us(repeats(probe.p50), || {
                    model.predict_batch(&batch, BATCH).unwrap();
                });
                let throughput = BATCH as f64 / (s.p50 * 1e-6);
                report.set(&format!("{key}_batch{BATCH}_windows_per_s"), throughput);
                let window = inputs(w, c, 3);
                linearise_window(&model, &window).unwrap();
                let lin = time_us(repeats(probe.p50 / 3.0), || {
                    linearise_window(&model, &window).unwrap();
                });
                report.set_summary(&format!("{key}_linearise_us"), &lin);
                let n_exo = exogenous_channels(task).len();
                let exo = vec![0.3f32; (HORIZON - 1) * n_exo];
                let one = time_us(3, || {
                    rollout_window(&model, &window, &exo, HORIZON).unwrap();
                });
                let f = time_us(repeats(one.p50), || {
                    rollout_window(&model, &window, &exo, HORIZON).unwrap();
                });
                report.set_summary(&format!("{key}_forecast_us"), &f);
                println!(
                    "{key:12} batch of {BATCH}: {throughput:10.0} windows/s | linearise p50 {:8.1} p99 {:8.1} | forecast {HORIZON} steps p50 {:8.1} p99 {:8.1}",
                    lin.p50, lin.p99, f.p50, f.p99
                );
            }
            "stream" => {
                let model = StreamModel::load(path, task).expect("model");
                let rows = inputs(model.receptive_field() + 2000, c, 4);
                let mut state = model.start().unwrap();
                let rf = model.receptive_field();
                let mut last = Vec::new();
                for row in rows.chunks(c).take(rf) {
                    last = state.step(row).unwrap();
                }
                let mut feed = rows.chunks(c).skip(rf).cycle();
                let s = time_us(2000, || {
                    last = state.step(feed.next().unwrap()).unwrap();
                });
                report.set_summary(&format!("{key}_stream_step_us"), &s);
                let row = feed.next().unwrap().to_vec();
                let lin = time_us(300, || {
                    linearise_stream(&state, &row).unwrap();
                });
                report.set_summary(&format!("{key}_stream_linearise_us"), &lin);
                let n_exo = exogenous_channels(task).len();
                let exo = vec![0.3f32; (HORIZON - 1) * n_exo];
                let f = time_us(100, || {
                    rollout_stream(&state, task, &last, &exo, HORIZON).unwrap();
                });
                report.set_summary(&format!("{key}_stream_forecast_us"), &f);
                println!(
                    "{key:12} stream step p50 {:8.1} p99 {:8.1} | linearise p50 {:8.1} p99 {:8.1} | forecast {HORIZON} steps p50 {:8.1} p99 {:8.1}",
                    s.p50, s.p99, lin.p50, lin.p99, f.p50, f.p99
                );
            }
            other => panic!("{}: unknown variant {other}", path.display()),
        }
    }
    if let Some(o) = &ort {
        report.set("ort_threads", o["threads"].clone());
    }
    report.set("tract_threads", 1);
    let path = report.write().expect("report");
    println!("wrote {}", path.display());
}
