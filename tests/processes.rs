//! The bus across real OS processes: `bvip router`, publishers and subscribers each in their own process.

use std::time::{Duration, Instant};

use bvip_system_tests::{Proc, router};

const SERVICES: [&str; 5] = ["mapping", "planner", "predictor", "mpc", "gateway"];

#[test]
fn a_message_crosses_from_one_process_to_another_through_the_router() {
    let (_router, endpoint) = router();
    let echo = Proc::start(
        "bvip",
        &[
            "echo",
            "state/leash",
            "--count",
            "3",
            "--duration",
            "30",
            "--connect",
            &endpoint,
        ],
    );
    // Published at 20 Hz for up to 10 s: the echo process only has to join within that window.
    let mut publisher = Proc::start(
        "bvip",
        &[
            "pub",
            "state/leash",
            r#"{"tension_n": 12.5, "length_m": 1.25, "slack": true}"#,
            "--count",
            "200",
            "--rate",
            "20",
            "--connect",
            &endpoint,
        ],
    );
    let mut lines = Vec::new();
    while lines.len() < 3 {
        let line = echo
            .line(Duration::from_secs(20))
            .expect("bvip echo printed a message within 20 s");
        lines.push(line);
    }
    let mut last_seq = 0;
    for line in &lines {
        let v: serde_json::Value = serde_json::from_str(line).expect("one JSON object per line");
        assert_eq!(v["tension_n"], 12.5);
        assert_eq!(v["length_m"], 1.25);
        assert_eq!(v["slack"], true);
        assert_eq!(v["header"]["robot_id"], "guide1");
        // uint64 fields are strings in protobuf's JSON mapping.
        let seq: u64 = v["header"]["seq"].as_str().unwrap().parse().unwrap();
        assert!(seq > last_seq, "sequence numbers increase: {lines:?}");
        last_seq = seq;
    }
    assert!(publisher.terminate(Duration::from_secs(5)));
}

#[test]
fn every_service_runs_as_a_process_and_shows_up_in_bvip_topics() {
    let (_router, endpoint) = router();
    let mut services: Vec<Proc> = SERVICES
        .iter()
        .map(|s| Proc::start(&format!("bvip-{s}"), &["--connect", &endpoint]))
        .collect();
    let deadline = Instant::now() + Duration::from_secs(30);
    let report = loop {
        let topics = Proc::start(
            "bvip",
            &[
                "topics",
                "--json",
                "--duration",
                "2.5",
                "--connect",
                &endpoint,
            ],
        );
        let line = topics
            .line(Duration::from_secs(20))
            .expect("bvip topics prints JSON");
        let report: serde_json::Value = serde_json::from_str(&line).unwrap();
        let alive: Vec<&str> = report["services"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|s| s.as_str())
            .collect();
        let beating = report["topics"].as_array().unwrap().len();
        if SERVICES.iter().all(|s| alive.contains(s)) && beating >= SERVICES.len() {
            break report;
        }
        assert!(Instant::now() < deadline, "services not all seen: {report}");
    };
    for s in SERVICES {
        let key = format!("bvip/guide1/heartbeat/{s}");
        let topic = report["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["key"] == key.as_str())
            .unwrap_or_else(|| panic!("no heartbeat from {s}: {report}"));
        assert_eq!(topic["type"], "bvip.v1.Heartbeat");
    }
    for s in &mut services {
        assert!(
            s.terminate(Duration::from_secs(5)),
            "a service exits cleanly on SIGTERM"
        );
    }
}

#[test]
fn a_service_refuses_a_bad_config_file_with_its_name() {
    let dir = std::env::temp_dir().join(format!("bvip-bad-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("mapping.toml");
    std::fs::write(&path, "[mapping]\nno_such_setting = 1\n").unwrap();
    let out = std::process::Command::new(bvip_system_tests::bin("bvip-mapping"))
        .args(["--config", path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no_such_setting"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
