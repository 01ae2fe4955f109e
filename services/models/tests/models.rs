//! Every committed model in `onnx/models` through tract: outputs equal to onnxruntime's on the recorded
//! inputs (`onnx/models/reference.json`, written by `python -m bvip_models reference`), streaming equal
//! to the full window, and bad models refused with their file named.

use std::path::{Path, PathBuf};

use bvip_models::contract::Task;
use bvip_models::model::{PredictError, StreamModel, WindowModel};
use bvip_models::rollout::{
    linearise_stream, linearise_stream_by_differences, linearise_window, rollout_stream,
    rollout_window,
};
use bvip_models::sidecar::ModelError;

fn models_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../onnx/models")
}

fn task_of(name: &str) -> Task {
    match name {
        "hmp" => Task::Hmp,
        "rdm" => Task::Rdm,
        other => panic!("unknown task {other}"),
    }
}

fn close(a: &[f32], b: &[f32], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= 1e-5 * y.abs().max(1.0),
            "{what}: value {i}: tract {x} vs onnxruntime {y}"
        );
    }
}

#[test]
fn tract_matches_onnxruntime_on_every_committed_model() {
    let text = std::fs::read_to_string(models_dir().join("reference.json"))
        .expect("onnx/models/reference.json (python -m bvip_models reference)");
    let reference: serde_json::Value = serde_json::from_str(&text).unwrap();
    let cases = reference["cases"].as_array().unwrap();
    assert!(
        cases.len() >= 10,
        "every committed model has a reference case"
    );
    let floats = |v: &serde_json::Value| -> Vec<f32> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect()
    };
    for case in cases {
        let file = models_dir().join(case["model"].as_str().unwrap());
        let task = task_of(case["task"].as_str().unwrap());
        let (inputs, want) = (floats(&case["inputs"]), floats(&case["outputs"]));
        let shape: Vec<usize> = case["input_shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        let got = if case["variant"] == "stream" {
            let model = StreamModel::load(&file, task).unwrap();
            let c = task.inputs().len();
            // The committed stream files carry their Jacobian: tract's equals onnxruntime's too.
            assert!(
                model.has_jacobian(),
                "{}: no Jacobian output",
                file.display()
            );
            let mut with_jacobian = model.start().unwrap();
            let (mut values, mut jacobians) = (Vec::new(), Vec::new());
            for row in inputs.chunks(c) {
                let l = with_jacobian.step_with_jacobian(row).unwrap().unwrap();
                values.extend(l.value);
                jacobians.extend(l.jacobian);
            }
            let name = format!("{} jacobian", file.display());
            close(&jacobians, &floats(&case["jacobian"]), &name);
            let mut state = model.start().unwrap();
            let plain: Vec<f32> = inputs
                .chunks(c)
                .flat_map(|row| state.step(row).unwrap())
                .collect();
            assert_eq!(
                plain,
                values,
                "{}: the two plans' velocities",
                file.display()
            );
            plain
        } else {
            let model = WindowModel::load(&file, task).unwrap();
            model.predict_batch(&inputs, shape[0]).unwrap()
        };
        close(&got, &want, &file.display().to_string());
    }
}

#[test]
fn streaming_equals_the_full_window_and_rollouts_agree() {
    for task in [Task::Hmp, Task::Rdm] {
        let dir = models_dir();
        let fixed =
            WindowModel::load(&dir.join(format!("{}_tcn.onnx", task.name())), task).unwrap();
        let stream =
            StreamModel::load(&dir.join(format!("{}_tcn.stream.onnx", task.name())), task).unwrap();
        let w = fixed.window();
        assert_eq!(stream.receptive_field(), w);
        let c = task.inputs().len();
        // A smooth input sequence of 2 W steps.
        let rows: Vec<f32> = (0..2 * w)
            .flat_map(|k| (0..c).map(move |i| (0.05 * k as f32 + i as f32).sin() * 0.8))
            .collect();
        let mut state = stream.start().unwrap();
        let mut before = state.clone();
        let mut last = Vec::new();
        for k in 0..2 * w {
            before = state.clone();
            last = state.step(&rows[k * c..(k + 1) * c]).unwrap();
            if k + 1 >= w {
                let window = &rows[(k + 1 - w) * c..(k + 1) * c];
                close(&last, &fixed.predict(window).unwrap(), "stream vs window");
            }
        }
        // A rollout on a branch of the stream equals the window model's rollout; the state is untouched.
        let n_exo = bvip_models::rollout::exogenous_channels(task).len();
        let steps = 10;
        let exo: Vec<f32> = (0..(steps - 1) * n_exo)
            .map(|i| (i as f32 * 0.3).cos())
            .collect();
        let window = &rows[w * c..];
        let a = rollout_window(&fixed, window, &exo, steps).unwrap();
        let b = rollout_stream(&state, task, &last, &exo, steps).unwrap();
        close(&b, &a, "stream rollout vs window rollout");
        assert_eq!(state.steps(), 2 * w);
        // Linearisations agree too: the stream's forward differences with the window's (the same
        // perturbations), and the stream's exact Jacobian with both within the differences' own error
        // (a perturbation of 1 % crosses some PReLU kinks).
        let newest = &rows[(2 * w - 1) * c..];
        let lw = linearise_window(&fixed, window).unwrap();
        let ld = linearise_stream_by_differences(&before, newest, &last).unwrap();
        let ls = linearise_stream(&before, newest, &last).unwrap();
        close(&ls.value, &lw.value, "linearisation value");
        for ((x, d), y) in ls.jacobian.iter().zip(&ld.jacobian).zip(&lw.jacobian) {
            let scale = y.abs().max(1.0);
            assert!((d - y).abs() < 1e-3 * scale, "differences {d} vs {y}");
            assert!((x - y).abs() < 2e-2 * scale, "exact {x} vs differences {y}");
        }
        assert_ne!(
            ls.jacobian, ld.jacobian,
            "the exact Jacobian is not the differences'"
        );
    }
}

#[test]
fn a_state_steps_alike_with_and_without_the_jacobian_and_a_file_without_it_falls_back() {
    let dir = tempfile::tempdir().unwrap();
    for task in [Task::Hmp, Task::Rdm] {
        let name = format!("{}_tcn.stream", task.name());
        let src = models_dir().join(format!("{name}.onnx"));
        let stream = StreamModel::load(&src, task).unwrap();
        let c = task.inputs().len();
        let n = stream.receptive_field() + 40;
        let rows: Vec<f32> = (0..n)
            .flat_map(|k| (0..c).map(move |i| (0.07 * k as f32 + 1.3 * i as f32).sin() * 0.9))
            .collect();
        // Every third step through the Jacobian's plan: the node states are shared, so the velocities
        // are the plain plan's, bit for bit.
        let (mut plain, mut mixed) = (stream.start().unwrap(), stream.start().unwrap());
        for (k, row) in rows.chunks(c).enumerate() {
            let want = plain.step(row).unwrap();
            let got = if k % 3 == 0 {
                mixed.step_with_jacobian(row).unwrap().unwrap().value
            } else {
                mixed.step(row).unwrap()
            };
            assert_eq!(got, want, "{name}: step {k}");
        }
        assert_eq!(mixed.steps(), plain.steps());
        // The same file with a sidecar that names no Jacobian output: the linearisation falls back to
        // finite differences and agrees with the exact one.
        let onnx = dir.path().join(format!("{name}.onnx"));
        std::fs::copy(&src, &onnx).unwrap();
        let mut side: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(src.with_extension("json")).unwrap())
                .unwrap();
        side.as_object_mut().unwrap().remove("jacobian_output");
        std::fs::write(onnx.with_extension("json"), side.to_string()).unwrap();
        let bare = StreamModel::load(&onnx, task).unwrap();
        assert!(!bare.has_jacobian());
        let mut before = bare.start().unwrap();
        let last_row = &rows[(n - 1) * c..];
        for row in rows[..(n - 1) * c].chunks(c) {
            before.step(row).unwrap();
        }
        assert!(
            before
                .clone()
                .step_with_jacobian(last_row)
                .unwrap()
                .is_none()
        );
        let value = before.clone().step(last_row).unwrap();
        let fd = linearise_stream(&before, last_row, &value).unwrap();
        let mut exact_before = stream.start().unwrap();
        for row in rows[..(n - 1) * c].chunks(c) {
            exact_before.step(row).unwrap();
        }
        let exact = linearise_stream(&exact_before, last_row, &value).unwrap();
        assert!(exact.jacobian.iter().any(|j| j.abs() > 1e-3), "{name}");
        for (x, y) in fd.jacobian.iter().zip(&exact.jacobian) {
            assert!(
                (x - y).abs() < 2e-2 * y.abs().max(1.0),
                "{name}: {x} vs {y}"
            );
        }
        // A sidecar naming an output the graph lacks is refused, naming the file and the outputs.
        side["jacobian_output"] = "tangent".into();
        std::fs::write(onnx.with_extension("json"), side.to_string()).unwrap();
        let e = StreamModel::load(&onnx, task).err().unwrap();
        assert!(
            matches!(&e, ModelError::Mismatch { field, .. } if field.contains("tangent")),
            "{e}"
        );
        assert!(
            e.to_string().contains(&name) && e.to_string().contains("jacobian"),
            "{e}"
        );
    }
}

#[test]
fn bad_models_and_inputs_are_refused_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let src = models_dir();
    let copy = |name: &str| {
        for ext in ["onnx", "json"] {
            std::fs::copy(
                src.join(format!("{name}.{ext}")),
                dir.path().join(format!("{name}.{ext}")),
            )
            .unwrap();
        }
        dir.path().join(format!("{name}.onnx"))
    };
    // The wrong task: an HMP loaded as an RDM.
    let cnn = copy("hmp_cnn");
    let e = WindowModel::load(&cnn, Task::Rdm).err().unwrap();
    assert!(
        matches!(&e, ModelError::Mismatch { field, .. } if field == "task"),
        "{e}"
    );
    assert!(e.to_string().contains("hmp_cnn.json"), "{e}");
    // A sidecar whose window disagrees with the graph: tract refuses the shape, naming the file.
    let side = dir.path().join("hmp_cnn.json");
    let text = std::fs::read_to_string(&side).unwrap();
    std::fs::write(&side, text.replace("\"window\": 50", "\"window\": 60")).unwrap();
    let e = WindowModel::load(&cnn, Task::Hmp).err().unwrap();
    assert!(matches!(e, ModelError::Onnx { .. }), "{e}");
    assert!(e.to_string().contains("hmp_cnn.onnx"), "{e}");
    // Units in another order.
    std::fs::write(&side, text.replace("\"unit\": \"N\"", "\"unit\": \"kgf\"")).unwrap();
    let e = WindowModel::load(&cnn, Task::Hmp).err().unwrap();
    assert!(e.to_string().contains("inputs: expected"), "{e}");
    // Missing sidecar.
    std::fs::remove_file(&side).unwrap();
    let e = WindowModel::load(&cnn, Task::Hmp).err().unwrap();
    assert!(
        matches!(e, ModelError::Io { .. }) && e.to_string().contains("hmp_cnn.json"),
        "{e}"
    );
    // A corrupt model file.
    let lstm = copy("hmp_lstm");
    std::fs::write(&lstm, b"not an onnx file").unwrap();
    let e = WindowModel::load(&lstm, Task::Hmp).err().unwrap();
    assert!(
        matches!(e, ModelError::Onnx { .. }) && e.to_string().contains("hmp_lstm.onnx"),
        "{e}"
    );
    // NaN inputs name the channel and step; the wrong length is refused.
    let model = WindowModel::load(&src.join("hmp_linear.onnx"), Task::Hmp).unwrap();
    let mut window = vec![0.5; model.window() * 4];
    window[4 * 7 + 2] = f32::NAN;
    let e = model.predict(&window).unwrap_err();
    assert!(
        matches!(
            e,
            PredictError::NotFinite {
                channel: "force_hx",
                step: 7,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        model
            .predict(&window)
            .unwrap_err()
            .to_string()
            .contains("force_hx is NaN at step 7")
    );
    assert!(matches!(
        model.predict(&[0.0; 3]),
        Err(PredictError::WrongLength { .. })
    ));
}

#[test]
fn warmed_batch_plans_are_made_at_load_and_predict_as_cold_ones() {
    let path = models_dir().join("rdm_cnn.batch.onnx");
    let (warm, cold) = (
        WindowModel::load(&path, Task::Rdm).unwrap(),
        WindowModel::load(&path, Task::Rdm).unwrap(),
    );
    warm.warm_batch_plans(4).unwrap();
    assert!((1..=4).all(|n| warm.has_batch_plan(n)));
    assert!(!warm.has_batch_plan(5) && !cold.has_batch_plan(3));
    let windows: Vec<f32> = (0..3 * warm.window() * Task::Rdm.inputs().len())
        .map(|i| ((i as f32) * 0.21).cos())
        .collect();
    close(
        &warm.predict_batch(&windows, 3).unwrap(),
        &cold.predict_batch(&windows, 3).unwrap(),
        "a batch of 3, warmed against made on use",
    );
    assert!(cold.has_batch_plan(3), "made on first use");
}

#[test]
fn rollout_sensitivities_match_separate_rollouts() {
    use bvip_models::rollout::sensitivity_window;
    let model = WindowModel::load(&models_dir().join("hmp_cnn.batch.onnx"), Task::Hmp).unwrap();
    let c = 4;
    let window: Vec<f32> = (0..model.window() * c)
        .map(|i| ((i as f32) * 0.37).sin() * if i % c < 2 { 1.0 } else { 8.0 })
        .collect();
    let steps = 10;
    let exo: Vec<f32> = (0..(steps - 1) * 2).map(|i| 3.0 + i as f32 * 0.1).collect();
    let blocks = [0..3, 3..9];
    let s = sensitivity_window(&model, &window, &exo, steps, &[0, 1], &blocks).unwrap();
    let nominal = rollout_window(&model, &window, &exo, steps).unwrap();
    close(&s.nominal, &nominal, "nominal rollout");
    // Column 3 = block 1, control 1 (force_hy on future rows 3..9): a separate perturbed rollout.
    let h = 0.5f32;
    let mut moved = exo.clone();
    for r in 3..9 {
        moved[r * 2 + 1] += h;
    }
    let perturbed = rollout_window(&model, &window, &moved, steps).unwrap();
    let n_cols = 4;
    for r in 0..steps * 2 {
        let predicted = nominal[r] + h * s.jacobian[r * n_cols + 3];
        assert!(
            (predicted - perturbed[r]).abs() < 0.05 + 0.2 * (perturbed[r] - nominal[r]).abs(),
            "row {r}: linear {predicted} vs rollout {}",
            perturbed[r]
        );
    }
    // Rows before the block starts affect nothing before them: the first 4 velocities (v_1 needs no
    // future row; v_2..v_4 read rows 0..2) do not depend on block 1.
    for r in 0..4 * 2 {
        assert_eq!(s.jacobian[r * n_cols + 3], 0.0, "row {r} is causal");
    }
}

#[test]
fn every_sensitivity_column_is_the_difference_of_its_own_perturbed_rollout() {
    // The lockstep batch lets a perturbed rollout join only where its block starts; each column must
    // still be exactly what a separate rollout perturbed by the same step gives, on both tasks.
    use bvip_models::rollout::{FD_STEP, exogenous_channels, sensitivity_window};
    for (file, task, controls) in [
        ("hmp_cnn.batch.onnx", Task::Hmp, vec![0, 1]),
        ("rdm_cnn.batch.onnx", Task::Rdm, vec![0, 1, 2]),
    ] {
        let model = WindowModel::load(&models_dir().join(file), task).unwrap();
        let c = task.inputs().len();
        let n_exo = exogenous_channels(task).len();
        let window: Vec<f32> = (0..model.window() * c)
            .map(|i| ((i as f32) * 0.37).sin() * if i % c < 2 { 1.0 } else { 4.0 })
            .collect();
        let steps = 12;
        let exo: Vec<f32> = (0..(steps - 1) * n_exo)
            .map(|i| 1.5 + ((i as f32) * 0.21).cos())
            .collect();
        let blocks = [0..2, 2..5, 5..11, 11..20];
        let s = sensitivity_window(&model, &window, &exo, steps, &controls, &blocks).unwrap();
        let nominal = rollout_window(&model, &window, &exo, steps).unwrap();
        let n_cols = blocks.len() * controls.len();
        let n_out = task.outputs().len();
        for (b, block) in blocks.iter().enumerate() {
            let rows: Vec<usize> = block.clone().filter(|&r| r < steps - 1).collect();
            for (k, &ctrl) in controls.iter().enumerate() {
                let col = b * controls.len() + k;
                let base = rows
                    .iter()
                    .map(|&r| exo[r * n_exo + ctrl].abs())
                    .fold(0.0f32, f32::max);
                let h = FD_STEP * base.max(1.0);
                let mut moved = exo.clone();
                for &r in &rows {
                    moved[r * n_exo + ctrl] += h;
                }
                let perturbed = rollout_window(&model, &window, &moved, steps).unwrap();
                for r in 0..steps * n_out {
                    let expected = (perturbed[r] - nominal[r]) / h;
                    let found = s.jacobian[r * n_cols + col];
                    assert!(
                        (found - expected).abs() <= 2e-3 * expected.abs().max(1.0),
                        "{file}: block {b} control {ctrl}, output {r}: {found} vs {expected}"
                    );
                }
            }
        }
    }
}
