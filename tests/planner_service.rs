//! The planner service as a process: gets the map from the mapping service, answers `srv/plan`, and
//! publishes the path and the person's waypoints for a goal.

use std::process::Command;
use std::time::{Duration, Instant};

use bvip_system_tests::{Proc, bin, echo_once, json_output, router};

#[test]
fn plans_over_the_bus_and_publishes_path_and_waypoints() {
    let Some(data) =
        bvip_bench::shared_data_or_skip("plans_over_the_bus_and_publishes_path_and_waypoints")
    else {
        return;
    };
    let map = data.join("maps/ros/nav2_tb3_sandbox/tb3_sandbox.yaml");
    let (_router, endpoint) = router();
    let _mapping = Proc::start(
        "bvip-mapping",
        &["--connect", &endpoint, "--map", map.to_str().unwrap()],
    );
    let _planner = Proc::start("bvip-planner", &["--connect", &endpoint]);
    let call = |json: &str| -> serde_json::Value {
        json_output(
            Command::new(bin("bvip"))
                .args([
                    "call",
                    "srv/plan",
                    json,
                    "--timeout",
                    "10",
                    "--connect",
                    &endpoint,
                ])
                .env("RUST_LOG", "warn"),
        )
    };
    let request = r#"{"start": {"x": 1.725, "y": -0.725}, "goal": {"x": -0.675, "y": 1.975}}"#;
    // The planner answers "no map yet" until its map query is served.
    let deadline = Instant::now() + Duration::from_secs(30);
    let reply = loop {
        let reply = call(request);
        let error = reply["error"].as_str().unwrap_or("");
        if !error.starts_with("no map yet") || Instant::now() > deadline {
            break reply;
        }
        std::thread::sleep(Duration::from_millis(300));
    };
    assert_eq!(reply["error"].as_str().unwrap_or(""), "", "{reply}");
    let smoothed = reply["smoothed_length_m"].as_f64().unwrap();
    let raw = reply["raw_length_m"].as_f64().unwrap();
    assert!(
        smoothed > 1.0 && smoothed <= raw * 1.01,
        "{smoothed} vs {raw}"
    );
    assert!(reply["path"]["samples"].as_array().unwrap().len() > 20);
    // An occupied (off-map) goal gets a clear error, not silence.
    let refused = call(r#"{"start": {"x": 1.725, "y": -0.725}, "goal": {"x": 50.0, "y": 50.0}}"#);
    assert!(
        refused["error"]
            .as_str()
            .unwrap()
            .contains("goal (50.00, 50.00) m"),
        "{refused}"
    );

    // A goal for the person: the path once, then waypoints at the control rate.
    let echo = |topic: &str| echo_once(&endpoint, topic, 30);
    let path = echo("plan/path");
    let waypoints = echo("plan/waypoints");
    std::thread::sleep(Duration::from_millis(500));
    let _person = Proc::start(
        "bvip",
        &[
            "pub",
            "state/human",
            r#"{"position": {"x": 1.725, "y": -0.725}, "velocity": {"x": 0.0, "y": 0.0}}"#,
            "--count",
            "1500",
            "--rate",
            "50",
            "--connect",
            &endpoint,
        ],
    );
    let _goal = Proc::start(
        "bvip",
        &[
            "pub",
            "goal",
            r#"{"position": {"x": -0.675, "y": 1.975}, "goal_id": "g1"}"#,
            "--count",
            "30",
            "--rate",
            "1",
            "--connect",
            &endpoint,
        ],
    );
    let line = path
        .line(Duration::from_secs(30))
        .expect("a path within 30 s");
    let path: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(path["goal_id"], "g1");
    assert!(path["length_m"].as_f64().unwrap() > 1.0, "{path}");
    let line = waypoints
        .line(Duration::from_secs(30))
        .expect("waypoints within 30 s");
    let w: serde_json::Value = serde_json::from_str(&line).unwrap();
    let targets = w["waypoints"].as_array().unwrap();
    // No forecast yet: the configured horizon (the human motion planner's M_h) at the lead speed,
    // spaced along the path.
    let m = bvip_msgs::defaults::HUMAN_HORIZON_STEPS;
    assert_eq!(targets.len(), m, "{w}");
    let s_last = targets.last().unwrap()["s_m"].as_f64().unwrap();
    assert!((s_last - m as f64 * 0.02 * 0.3).abs() < 0.02, "{w}");
}
