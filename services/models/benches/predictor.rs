//! `cargo bench --bench predictor`: every committed model through tract — full-window latency, streaming
//! step, batched throughput, one local linearisation (next velocity and its Jacobian) and one forecast
//! over the default horizon — and onnxruntime's full-window latency on the same files in the same run
//! (`python3 -m bvip_models.ort_latency --serve`, single-threaded sessions, as tract runs), its batches
//! of calls interleaved with tract's round by round, with the ratios.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use bvip_bench::{Report, samples_us, summarize, time_us};
use bvip_models::contract::Task;
use bvip_models::model::{StreamModel, WindowModel};
use bvip_models::rollout::{
    exogenous_channels, linearise_stream, linearise_stream_by_differences, linearise_window,
    rollout_stream, rollout_window,
};
use bvip_models::sidecar::Sidecar;

/// Batch size of the throughput figure (the linearisation's C + 1 is at most 9).
const BATCH: usize = 32;
const HORIZON: usize = bvip_msgs::defaults::HORIZON_STEPS;

fn models_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../onnx/models")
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

/// onnxruntime's timing server (`python -m bvip_models.ort_latency --serve`, in the
/// environment `onnx/venv.sh` makes): one process for the
/// whole run, its sessions single-threaded, asked for a batch of timed calls at a time so that its
/// batches interleave with tract's.
struct OrtServer {
    child: Child,
    requests: ChildStdin,
    replies: BufReader<ChildStdout>,
}

impl OrtServer {
    /// Starts the server on `dir`, or says loudly why the comparison is skipped.
    fn start(dir: &Path) -> Option<Self> {
        let python = bvip_bench::model_python();
        let spawned = Command::new(&python)
            .args([
                "-m",
                "bvip_models.ort_latency",
                "--threads",
                "1",
                "--serve",
                "--models",
            ])
            .arg(dir)
            .current_dir(dir.join("../"))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            // Its errors go straight to the terminal: a pipe nobody reads during the run could fill.
            .stderr(Stdio::inherit())
            .spawn();
        let mut child = match spawned {
            Ok(c) => c,
            Err(e) => {
                eprintln!(
                    "!! onnxruntime comparison SKIPPED: cannot run {}: {e}",
                    python.display()
                );
                return None;
            }
        };
        let requests = child.stdin.take()?;
        let replies = BufReader::new(child.stdout.take()?);
        let mut server = Self {
            child,
            requests,
            replies,
        };
        // A first request tells whether onnxruntime is there at all.
        match server.samples_us("hmp_cnn.onnx", 1) {
            Ok(_) => Some(server),
            Err(e) => {
                eprintln!(
                    "!! onnxruntime comparison SKIPPED: {e} (its own error is printed above)"
                );
                None
            }
        }
    }

    /// `repeats` timed full-window calls of the model file `name`, µs each.
    fn samples_us(&mut self, name: &str, repeats: usize) -> Result<Vec<f64>, String> {
        let request = serde_json::json!({ "model": name, "repeats": repeats });
        writeln!(self.requests, "{request}").map_err(|e| format!("writing to the server: {e}"))?;
        self.requests
            .flush()
            .map_err(|e| format!("writing to the server: {e}"))?;
        let mut line = String::new();
        match self.replies.read_line(&mut line) {
            Ok(0) | Err(_) => return Err("the server closed its output".into()),
            Ok(_) => {}
        }
        let reply: serde_json::Value =
            serde_json::from_str(&line).map_err(|e| format!("reply {line:?}: {e}"))?;
        if let Some(error) = reply["error"].as_str() {
            return Err(error.to_owned());
        }
        serde_json::from_value(reply["samples_us"].clone())
            .map_err(|e| format!("reply {line:?}: {e}"))
    }
}

impl Drop for OrtServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Rounds of the interleaved comparison: onnxruntime's batch, then tract's, this many times.
const ROUNDS: usize = 7;

/// tract against onnxruntime on one fixed-window model, in [`ROUNDS`] interleaved rounds; the ratio
/// is the median of the rounds' p50 ratios, so a slow moment of the machine hits both sides alike.
fn against_onnxruntime(
    server: &mut OrtServer,
    name: &str,
    mut tract_call: impl FnMut(),
    n: usize,
    report: &mut Report,
    key: &str,
) -> Result<String, String> {
    let (mut ort_all, mut tract_all, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        let ort = server.samples_us(name, n)?;
        let tract = samples_us(n, &mut tract_call);
        let (o, t) = (summarize(&ort).unwrap(), summarize(&tract).unwrap());
        ratios.push(t.p50 / o.p50);
        ort_all.extend(ort);
        tract_all.extend(tract);
    }
    ratios.sort_by(f64::total_cmp);
    let (o, t) = (summarize(&ort_all).unwrap(), summarize(&tract_all).unwrap());
    let ratio = ratios[ROUNDS / 2];
    report.set(&format!("{key}_ort_window_us_p50"), o.p50);
    report.set(&format!("{key}_ort_window_us_p99"), o.p99);
    report.set(&format!("{key}_interleaved_tract_window_us_p50"), t.p50);
    report.set(&format!("{key}_tract_over_ort_p50"), ratio);
    report.set(&format!("{key}_tract_over_ort_p50_min"), ratios[0]);
    report.set(&format!("{key}_tract_over_ort_p50_max"), ratios[ROUNDS - 1]);
    Ok(format!(
        "{key:12}   interleaved, {ROUNDS} rounds of {n}: tract p50 {:8.1} | onnxruntime p50 {:8.1} p99 {:8.1} | tract/ort {ratio:5.2}x (rounds {:.2}..{:.2})",
        t.p50,
        o.p50,
        o.p99,
        ratios[0],
        ratios[ROUNDS - 1]
    ))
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
    let plan = bvip_models::model::load_plan(&tract_onnx::onnx(), path, 1, w, c)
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

    let mut ort = OrtServer::start(&dir);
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
                let line = format!(
                    "{key:12} full window (W={:3})    p50 {:8.1} p99 {:8.1}",
                    model.window(),
                    s.p50,
                    s.p99
                );
                // The interleaved rounds take about as long as this figure's own timing.
                let n = (repeats(probe.p50) / ROUNDS).max(20);
                println!("{line}");
                let name = path.file_name().unwrap().to_str().unwrap();
                if let Some(server) = ort.as_mut() {
                    let call = || {
                        model.predict(&window).unwrap();
                    };
                    match against_onnxruntime(server, name, call, n, &mut report, &key) {
                        Ok(text) => println!("{text}"),
                        Err(e) => eprintln!("!! {name}: onnxruntime comparison failed: {e}"),
                    }
                }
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
                // The online predictor has the output after the newest row from its own step.
                let value = state.clone().step(&row).unwrap();
                // The exact Jacobian (the file's Jacobian output) and its peer, forward differences
                // on C branches, interleaved in rounds so that both see the same machine.
                assert!(
                    model.has_jacobian(),
                    "{}: no Jacobian output",
                    path.display()
                );
                let (mut lin, mut fd) = (Vec::new(), Vec::new());
                for _ in 0..10 {
                    lin.extend(samples_us(30, || {
                        linearise_stream(&state, &row, &value).unwrap();
                    }));
                    fd.extend(samples_us(30, || {
                        linearise_stream_by_differences(&state, &row, &value).unwrap();
                    }));
                }
                let (lin, fd) = (
                    summarize(&lin).expect("samples"),
                    summarize(&fd).expect("samples"),
                );
                report.set_summary(&format!("{key}_stream_linearise_us"), &lin);
                report.set_summary(&format!("{key}_stream_linearise_differences_us"), &fd);
                report.set(
                    &format!("{key}_stream_linearise_speedup_p50"),
                    fd.p50 / lin.p50,
                );
                let with_jacobian = time_us(2000, || {
                    state.clone().step_with_jacobian(&row).unwrap();
                });
                let plain = time_us(2000, || {
                    state.clone().step(&row).unwrap();
                });
                report.set(
                    &format!("{key}_stream_step_with_jacobian_ratio_p50"),
                    with_jacobian.p50 / plain.p50,
                );
                println!(
                    "{key:12} linearise: exact p50 {:8.1} p99 {:8.1} | forward differences p50 {:8.1} p99 {:8.1} | {:.2}x faster; a step with the Jacobian costs {:.2}x a plain step (branch included)",
                    lin.p50,
                    lin.p99,
                    fd.p50,
                    fd.p99,
                    fd.p50 / lin.p50,
                    with_jacobian.p50 / plain.p50
                );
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
    if ort.is_some() {
        report.set("ort_threads", 1);
    }
    report.set("tract_threads", 1);
    let path = report.write().expect("report");
    println!("wrote {}", path.display());
}
