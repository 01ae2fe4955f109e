//! The predictor service as a process: fed states over Zenoh, it publishes the HMP and RDM forecasts at
//! the model step, and `srv/predictor/reload` switches its model while it runs.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use bvip_system_tests::{Proc, bin, echo_once, json_output, publish, router};

#[test]
fn publishes_forecasts_from_states_on_the_bus_and_reloads_on_request() {
    let (_router, endpoint) = router();
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("onnx/models");
    let _predictor = Proc::start(
        "bvip-predictor",
        // The streamed TCN (the default is the CNN the MPC uses): the path a window model does not take.
        &[
            "--connect",
            &endpoint,
            "--models",
            models.to_str().unwrap(),
            "--hmp-model",
            "tcn",
        ],
    );
    let echo = |topic: &str| echo_once(&endpoint, topic, 60);
    let human = echo("forecast/human");
    let robot = echo("forecast/robot");
    std::thread::sleep(Duration::from_millis(500));
    // Recorded states of a robot walking at 0.8 m/s leading a person on a 6 N leash, at 50 Hz.
    let publish = |topic: &str, json: &str| publish(&endpoint, topic, json, 3000, 50);
    let _states = [
        publish(
            "state/robot",
            r#"{"pose": {"x": 1.0, "y": 0.0, "yaw": 0.0}, "twist": {"vx": 0.8}}"#,
        ),
        publish(
            "state/human",
            r#"{"position": {"x": -0.2, "y": 0.0}, "velocity": {"x": 0.8, "y": 0.0}}"#,
        ),
        publish(
            "state/leash",
            r#"{"tension_n": 6.0, "length_m": 1.2, "yaw_rad": 3.14159}"#,
        ),
    ];
    let line = human
        .line(Duration::from_secs(60))
        .expect("a human forecast within 60 s (the TCN needs 253 rows)");
    let forecast: serde_json::Value = serde_json::from_str(&line).unwrap();
    let velocities = forecast["velocities"].as_array().unwrap();
    assert_eq!(velocities.len(), 25, "{forecast}");
    assert_eq!(forecast["model"], "tcn");
    assert!((forecast["step_s"].as_f64().unwrap() - 0.02).abs() < 1e-12);
    let line = robot
        .line(Duration::from_secs(60))
        .expect("a robot forecast");
    let forecast: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(
        forecast["twists"].as_array().unwrap().len(),
        25,
        "{forecast}"
    );
    assert_eq!(forecast["model"], "cnn");

    let reply = json_output(
        Command::new(bin("bvip"))
            .args([
                "call",
                "srv/predictor/reload",
                r#"{"hmp_model": "lstm"}"#,
                "--timeout",
                "10",
                "--connect",
                &endpoint,
            ])
            .env("RUST_LOG", "warn"),
    );
    assert_eq!(reply["error"].as_str().unwrap_or(""), "", "{reply}");
    assert_eq!(reply["hmp_model"], "lstm");
    let after = echo("forecast/human");
    let line = after
        .line(Duration::from_secs(30))
        .expect("forecasts go on");
    let forecast: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(forecast["model"], "lstm", "{forecast}");
}
