//! `bvip plan scen` as a user runs it, on the shared MovingAI arena benchmark.

use std::process::Command;

use bvip_system_tests::{bin, json_output};

#[test]
fn bvip_plan_scen_reports_zero_mismatches_and_fails_on_a_bad_file() {
    let Some(data) = bvip_bench::shared_data_or_skip("bvip_plan_scen_reports_zero_mismatches")
    else {
        return;
    };
    let scen = data.join("maps/movingai/arena.map.scen");
    let report = json_output(
        Command::new(bin("bvip"))
            .args(["plan", "scen", "--json"])
            .arg(&scen),
    );
    assert_eq!(report["mismatches"], 0);
    assert_eq!(report["solved"], 130);
    let bad = std::env::temp_dir().join(format!("bvip-bad-{}.scen", std::process::id()));
    std::fs::write(&bad, "version 9\n").unwrap();
    let out = Command::new(bin("bvip"))
        .args(["plan", "scen"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("version 1"));
    std::fs::remove_file(&bad).ok();
}

#[test]
fn bvip_plan_prints_one_path_as_json_or_fails_clearly() {
    let Some(data) = bvip_bench::shared_data_or_skip("bvip_plan_prints_one_path_as_json") else {
        return;
    };
    let map = data.join("maps/ros/willow_garage/willow-2010-02-18-0.10.yaml");
    let plan = json_output(Command::new(bin("bvip")).args([
        "plan",
        "--map",
        map.to_str().unwrap(),
        "--from",
        "28.5,12.7",
        "--to",
        "40.9,49.1",
    ]));
    let (raw, smooth) = (
        plan["raw_length_m"].as_f64().unwrap(),
        plan["smoothed_length_m"].as_f64().unwrap(),
    );
    assert!(smooth > 30.0 && smooth <= raw * 1.01, "{smooth} vs {raw}");
    assert!(plan["times_ms"]["dijkstra"].as_f64().unwrap() > 0.0);
    assert_eq!(plan["inflation_radius"], 0.3);
    let path = plan["path"].as_array().unwrap();
    // Sampled every 0.05 m from start to goal.
    assert!(
        ((path.len() - 1) as f64 * 0.05 - smooth).abs() < 0.06,
        "{}",
        path.len()
    );
    assert!((path[0][0].as_f64().unwrap() - 28.55).abs() < 0.06);
    // A goal inside a wall: an error naming it, non-zero exit.
    let out = Command::new(bin("bvip"))
        .args([
            "plan",
            "--map",
            map.to_str().unwrap(),
            "--from",
            "28.5,12.7",
            "--to",
            "0,0",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("goal (0.00, 0.00) m"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
