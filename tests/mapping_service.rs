//! The mapping service as a process: serves its map layers and turns odometry and leash readings into
//! the robot's and the person's states.

use std::process::Command;
use std::time::Duration;

use bvip_system_tests::{Proc, bin, echo_once, publish, router};

#[test]
fn serves_the_map_and_locates_the_person_over_the_bus() {
    let Some(data) =
        bvip_bench::shared_data_or_skip("serves_the_map_and_locates_the_person_over_the_bus")
    else {
        return;
    };
    let map = data.join("maps/ros/nav2_tb3_sandbox/tb3_sandbox.yaml");
    let (_router, endpoint) = router();
    let _mapping = Proc::start(
        "bvip-mapping",
        &["--connect", &endpoint, "--map", map.to_str().unwrap()],
    );
    // Map queries: the robot layer and a refused unknown layer.
    let call = |json: &str| {
        Command::new(bin("bvip"))
            .args([
                "call",
                "srv/map",
                json,
                "--timeout",
                "20",
                "--connect",
                &endpoint,
            ])
            .env("RUST_LOG", "warn")
            .output()
            .unwrap()
    };
    let out = call(r#"{"layer": "robot"}"#);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let grid: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (grid["width"].as_u64(), grid["height"].as_u64()),
        (Some(384), Some(384))
    );
    assert_eq!(grid["origin"]["x"], -10.0);
    let out = call(r#"{"layer": "sky"}"#);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no layer `sky`"));

    // The person: odometry and a taut leash straight behind the robot.
    let human = echo_once(&endpoint, "state/human", 30);
    let publish = |topic: &str, json: &str| publish(&endpoint, topic, json, 400, 50);
    let _odom = publish(
        "state/robot/odom",
        r#"{"pose": {"x": 0.0, "y": 0.0, "yaw": 0.0}}"#,
    );
    std::thread::sleep(Duration::from_millis(300));
    let _leash = publish(
        "state/leash",
        r#"{"tension_n": 5.0, "length_m": 1.5, "yaw_rad": 3.141592653589793, "pitch_rad": 0.0}"#,
    );
    let line = human
        .line(Duration::from_secs(30))
        .expect("a HumanState within 30 s");
    let state: serde_json::Value = serde_json::from_str(&line).unwrap();
    let x = state["position"]["x"].as_f64().unwrap();
    assert!((x - (-1.75)).abs() < 0.05, "person at x = {x}: {state}");
    assert_eq!(state["source"], "HUMAN_SOURCE_LEASH");
}
