//! Both models fed by bus messages, on the committed models: forecasts once the history is full, bad
//! messages refused by name, stale inputs clearing the history, reloads that switch architecture
//! without losing the history, and a broken model file refused with the old models kept.

use std::path::{Path, PathBuf};

use bvip_models::Predictors;
use bvip_models::contract::STEP_S;
use bvip_models::{Architecture, ModelsConfig};
use bvip_msgs as msgs;

fn models_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../onnx/models")
}

/// The predictor service's models: the streamed TCN for the HMP, the CNN for the RDM.
fn config(dir: &Path) -> ModelsConfig {
    ModelsConfig {
        dir: dir.to_path_buf(),
        hmp: Architecture::Tcn,
        rdm: Architecture::Cnn,
        ..ModelsConfig::default()
    }
}

/// One step with the predictor service's forecast settings.
fn tick(core: &mut Predictors, t: f64) -> bvip_models::predictors::Forecasts {
    core.tick(
        t,
        msgs::defaults::HORIZON_STEPS,
        msgs::defaults::GUIDE_TENSION_N,
    )
    .unwrap()
}

/// A robot walking at 0.8 m/s along +x leading a person 1.2 m behind on a 6 N leash.
fn feed(core: &mut Predictors, t: f64) {
    let x = 0.8 * t;
    core.on_robot(
        &msgs::RobotState {
            pose: Some(msgs::Pose2D {
                x,
                y: 0.0,
                yaw: 0.0,
            }),
            twist: Some(msgs::Twist2D {
                vx: 0.8,
                vy: 0.0,
                wz: 0.0,
            }),
            ..Default::default()
        },
        t,
    )
    .unwrap();
    core.on_human(
        &msgs::HumanState {
            position: Some(msgs::Vec2 { x: x - 1.2, y: 0.0 }),
            velocity: Some(msgs::Vec2 { x: 0.8, y: 0.0 }),
            ..Default::default()
        },
        t,
    )
    .unwrap();
    core.on_leash(
        &msgs::LeashState {
            tension_n: 6.0,
            length_m: 1.2,
            yaw_rad: std::f64::consts::PI,
            ..Default::default()
        },
        t,
    )
    .unwrap();
    core.on_command(
        &msgs::VelocityCommand {
            twist: Some(msgs::Twist2D {
                vx: 0.8,
                vy: 0.0,
                wz: 0.0,
            }),
            valid_for_s: 0.2,
            ..Default::default()
        },
        t,
    )
    .unwrap();
}

/// Feeds and ticks `steps` steps from step `from`; returns the last tick's forecasts.
fn run(core: &mut Predictors, from: usize, steps: usize) -> bvip_models::predictors::Forecasts {
    let mut last = Default::default();
    for k in from..from + steps {
        let t = k as f64 * STEP_S;
        feed(core, t);
        last = tick(core, t);
    }
    last
}

#[test]
fn forecasts_once_the_history_is_full_and_recovers_from_gaps() {
    let mut core = Predictors::new(config(&models_dir())).unwrap();
    let need = core.hmp().needed();
    assert_eq!(core.hmp().architecture(), Architecture::Tcn);
    let early = run(&mut core, 0, need - 1);
    assert!(early.human.is_none(), "no HMP forecast before {need} rows");
    let full = run(&mut core, need - 1, 1);
    let human = full
        .human
        .expect("an HMP forecast once the history is full");
    assert_eq!(human.velocities.len(), 25);
    assert_eq!(human.model, "tcn");
    assert_eq!(human.step_s, STEP_S);
    for v in &human.velocities {
        assert!(
            v.x.is_finite() && v.y.is_finite() && v.x.hypot(v.y) < 3.0,
            "{v:?}"
        );
    }
    let robot = full
        .robot
        .expect("the CNN RDM needs fewer rows than the TCN");
    assert_eq!(robot.twists.len(), 25);
    assert_eq!(robot.model, "cnn");

    // A leash message with a NaN is refused by name and the previous one kept.
    let bad = msgs::LeashState {
        tension_n: f64::NAN,
        ..Default::default()
    };
    let e = core.on_leash(&bad, need as f64 * STEP_S).unwrap_err();
    assert!(e.to_string().contains("LeashState.tension_n"), "{e}");
    assert_eq!(core.counters().refused, 1);

    // No input for longer than the timeout: the histories are cleared, forecasts stop.
    let later = (need + 30) as f64 * STEP_S;
    let gap = tick(&mut core, later);
    assert!(gap.human.is_none() && gap.robot.is_none());
    assert_eq!(core.hmp().rows(), 0);
    assert_eq!(core.counters().gaps, 2);
    // And they resume once refilled.
    let back = run(&mut core, need + 31, need);
    assert!(back.human.is_some() && back.robot.is_some());
}

#[test]
fn reloads_switch_architecture_without_losing_the_history() {
    let mut core = Predictors::new(config(&models_dir())).unwrap();
    let need = core.hmp().needed();
    run(&mut core, 0, need + 10);
    let tcn_version = core.hmp().version().to_owned();
    let answer = core.reload(&msgs::ReloadModelsRequest {
        hmp_model: "lstm".into(),
        rdm_model: "vdcm".into(),
    });
    assert_eq!(answer.error, "", "{answer:?}");
    assert_eq!(
        (answer.hmp_model.as_str(), answer.rdm_model.as_str()),
        ("lstm", "vdcm")
    );
    assert_ne!(answer.hmp_version, tcn_version);
    // Warmed from the kept history: the very next tick forecasts with the new models.
    let next = run(&mut core, need + 10, 1);
    assert_eq!(next.human.unwrap().model, "lstm");
    assert_eq!(next.robot.unwrap().model, "vdcm");
    // And back to the TCN, whose receptive field is longer than the LSTM's window.
    let answer = core.reload(&msgs::ReloadModelsRequest {
        hmp_model: "tcn".into(),
        ..Default::default()
    });
    assert_eq!(answer.error, "");
    assert_eq!(answer.hmp_version, tcn_version);
    assert_eq!(run(&mut core, need + 11, 1).human.unwrap().model, "tcn");

    // A model that is not one of the task's is refused by name; nothing changes.
    let refused = core.reload(&msgs::ReloadModelsRequest {
        rdm_model: "linear".into(),
        ..Default::default()
    });
    assert!(
        refused.error.contains("rdm_model = \"linear\""),
        "{}",
        refused.error
    );
    assert_eq!(refused.rdm_model, "vdcm");
    assert_eq!(core.counters().reloads, 2);
}

#[test]
fn a_corrupt_model_on_disk_is_refused_and_the_old_models_kept() {
    let dir = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(models_dir()).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, dir.path().join(path.file_name().unwrap())).unwrap();
    }
    let mut core = Predictors::new(config(dir.path())).unwrap();
    run(&mut core, 0, 300);
    let file = dir.path().join("hmp_tcn.stream.onnx");
    std::fs::write(&file, b"not an onnx model").unwrap();
    let answer = core.reload(&msgs::ReloadModelsRequest::default());
    assert!(
        answer.error.contains("hmp_tcn.stream.onnx"),
        "{}",
        answer.error
    );
    assert_eq!(answer.hmp_model, "tcn");
    assert!(
        run(&mut core, 300, 1).human.is_some(),
        "the old model still runs"
    );
    // Missing models dir at start: a clear error naming the file.
    let missing = ModelsConfig {
        dir: dir.path().join("nowhere"),
        ..config(dir.path())
    };
    let e = Predictors::new(missing).err().expect("no models there");
    assert!(e.to_string().contains("nowhere/hmp_tcn.stream.onnx"), "{e}");
}
