//! The gateway as a process with its simulation backend: a command publisher in another process is
//! killed mid-run, and the gateway's own status shows the controlled stop; SIGTERM brakes the robot to
//! rest before the gateway exits, and an e-stop latched before the gateway was killed (SIGKILL) holds
//! after its restart (simulated robot).

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use bvip_system_tests::{Proc, bin, config_file, echo, publish, router, scratch};

#[test]
fn the_robot_stops_safely_when_its_commander_dies() {
    let (_router, endpoint) = router();
    // The robot cruises at the person's own comfortable pace, as a guide does. An open-loop command
    // faster than that drags them: the slowest volunteer's fastest is 1.2-1.5 times their 0.42 m/s, so at
    // 0.6 m/s the leash runs out to full length and the tension is set by how hard the person must be
    // pulled, not by the gateway (20.3 N measured so, before any braking, 2026-12-20).
    let person = bvip_sim::population::volunteers()
        .into_iter()
        .find(|p| p.id == "v01")
        .expect("volunteer v01");
    // Rounded to the centimetre per second the JSON command carries exactly.
    let cruise_mps = (person.comfortable_speed_mps * 100.0).round() / 100.0;
    let config = bvip_gateway::Config {
        sim: bvip_gateway::SimSettings {
            person: person.id.clone(),
            ..Default::default()
        },
        ..Default::default()
    };
    let _gateway = Proc::start_configured(
        "bvip-gateway",
        &["--connect", &endpoint],
        bvip_gateway::SERVICE,
        &config,
    );
    let status = Proc::start(
        "bvip",
        &[
            "echo",
            "status/gateway",
            "--duration",
            "60",
            "--connect",
            &endpoint,
        ],
    );
    let mut commander = Proc::start(
        "bvip",
        &[
            "pub",
            "cmd/velocity",
            &format!(r#"{{"twist": {{"vx": {cruise_mps}}}}}"#),
            "--rate",
            "50",
            "--count",
            "100000",
            "--commander",
            "open-loop",
            "--connect",
            &endpoint,
        ],
    );
    let _leash = Proc::start(
        "bvip",
        &[
            "pub",
            "cmd/leash",
            r#"{"target_tension_n": 6.0}"#,
            "--rate",
            "50",
            "--count",
            "100000",
            "--commander",
            "open-loop",
            "--connect",
            &endpoint,
        ],
    );
    let parse =
        |line: String| serde_json::from_str::<serde_json::Value>(&line).expect("JSON status");
    let vx = |s: &serde_json::Value| s["applied_twist"]["vx"].as_f64().unwrap_or(0.0);
    let stamp = |s: &serde_json::Value| {
        s["header"]["stamp_ns"]
            .as_str()
            .unwrap()
            .parse::<u64>()
            .unwrap()
    };
    // Until the robot has cruised at the commanded speed for 5 s: the person has picked up their pace
    // and the leash its guiding pull.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut cruising_since: Option<u64> = None;
    let cruise_tension = loop {
        let s = parse(status.line(Duration::from_secs(40)).expect("status"));
        if s["mode"] == "GATEWAY_MODE_ACTIVE" && (vx(&s) - cruise_mps).abs() < 1e-6 {
            let since = *cruising_since.get_or_insert(stamp(&s));
            if stamp(&s) - since >= 5_000_000_000 {
                break s["measured_tension_n"].as_f64().unwrap_or(0.0);
            }
        } else {
            cruising_since = None;
        }
        assert!(
            Instant::now() < deadline,
            "the gateway never cruised at {cruise_mps} m/s for 5 s: {s}"
        );
    };
    commander.kill();
    let mut braking: Option<serde_json::Value> = None;
    let mut stopped: Option<serde_json::Value> = None;
    let mut max_tension: f64 = 0.0;
    let deadline = Instant::now() + Duration::from_secs(20);
    while stopped.is_none() && Instant::now() < deadline {
        let Some(line) = status.line(Duration::from_secs(5)) else {
            break;
        };
        let s = parse(line);
        max_tension = max_tension
            .max(s["applied_tension_n"].as_f64().unwrap_or(0.0))
            .max(s["measured_tension_n"].as_f64().unwrap_or(0.0));
        if braking.is_none() && s["mode"] == "GATEWAY_MODE_DEADMAN_STOP" {
            braking = Some(s.clone());
        }
        if braking.is_some() && vx(&s) == 0.0 {
            stopped = Some(s);
        }
    }
    let braking = braking.expect("the gateway entered a deadman stop");
    let stopped = stopped.expect("the robot stopped");
    let age = braking["last_velocity_command_age_s"].as_f64().unwrap();
    let stop_s = (stamp(&stopped) - stamp(&braking)) as f64 * 1e-9;
    eprintln!(
        "deadman (simulated robot, cruising at {cruise_mps} m/s with the leash at {cruise_tension:.1} N): \
         braking began {:.0} ms after the last command, stopped {:.2} s later (status at 10 Hz: ±0.1 s), \
         tension at most {:.1} N",
        age * 1e3,
        stop_s,
        max_tension
    );
    assert!(age <= 0.170, "braking began {age} s after the last command");
    assert!(
        stop_s <= 1.0 + 0.1,
        "stopped {stop_s} s after braking began"
    );
    assert!(max_tension <= 20.0, "tension reached {max_tension} N");
    let hold = stopped["applied_tension_n"].as_f64().unwrap();
    assert!(
        (hold - 1.0).abs() < 1e-6,
        "leash held at the gentle minimum: {hold} N"
    );
}

#[test]
fn garbage_on_every_command_topic_does_not_stop_the_gateway() {
    let (_router, endpoint) = router();
    let _gateway = Proc::start("bvip-gateway", &["--connect", &endpoint]);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", r#""client""#).unwrap();
        config
            .insert_json5("connect/endpoints", &format!(r#"["{endpoint}"]"#))
            .unwrap();
        config
            .insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        let session = zenoh::open(config).await.unwrap();
        // Wait until the gateway is up: its status arrives.
        let status = session
            .declare_subscriber("bvip/guide1/status/gateway")
            .await
            .unwrap();
        tokio::time::timeout(Duration::from_secs(30), status.recv_async())
            .await
            .expect("gateway status")
            .unwrap();
        let garbage: [&[u8]; 4] = [
            &[0xff; 32],
            b"not a command",
            &[],
            &[0x0a, 0xff, 0xff, 0xff],
        ];
        for topic in ["cmd/velocity", "cmd/leash", "cmd/estop"] {
            let key = format!("bvip/guide1/{topic}");
            for bytes in garbage {
                for encoding in [
                    "application/protobuf;bvip.v1.VelocityCommand",
                    "zenoh/bytes",
                    "text/plain",
                ] {
                    session
                        .put(&key, bytes.to_vec())
                        .encoding(encoding)
                        .await
                        .unwrap();
                }
            }
        }
        // The gateway keeps publishing its status, and its heartbeat counts what it dropped.
        let heartbeat = session
            .declare_subscriber("bvip/guide1/heartbeat/gateway")
            .await
            .unwrap();
        let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
        let mut dropped = 0;
        while dropped == 0 && tokio::time::Instant::now() < deadline {
            let beat = tokio::time::timeout(Duration::from_secs(3), heartbeat.recv_async())
                .await
                .expect("heartbeat")
                .unwrap();
            let beat = <bvip_msgs::Heartbeat as prost::Message>::decode(
                beat.payload().to_bytes().as_ref(),
            )
            .unwrap();
            dropped = beat.bus.map_or(0, |b| b.decode_errors);
        }
        assert!(dropped > 0, "the gateway counted the garbage it dropped");
        for _ in 0..5 {
            tokio::time::timeout(Duration::from_secs(3), status.recv_async())
                .await
                .expect("status after the garbage")
                .unwrap();
        }
        session.close().await.unwrap();
    });
}

#[test]
fn a_limit_the_gateway_cannot_enforce_stops_it_at_start_by_name() {
    let (_router, endpoint) = router();
    for (var, value, key) in [
        (
            "BVIP_GATEWAY__LIMITS__MAX_VX_MPS",
            "-1.0",
            "gateway.limits.max_vx_mps",
        ),
        (
            "BVIP_GATEWAY__LIMITS__HOLD_TENSION_N",
            "30.0",
            "gateway.limits.hold_tension_n",
        ),
    ] {
        let mut child = std::process::Command::new(bin("bvip-gateway"))
            .args(["--connect", &endpoint])
            .env("RUST_LOG", "warn")
            .env(var, value)
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("bvip-gateway starts");
        let deadline = Instant::now() + Duration::from_secs(30);
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                panic!("{var}={value}: the gateway kept running");
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let mut stderr = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
        assert!(!status.success(), "{var}={value}: {status}");
        assert!(stderr.contains(key), "{var}={value}: {stderr}");
    }
}

/// The gateway with `config`, its log (stderr, at info) kept to read after it exits.
#[test]
fn an_estop_no_gateway_confirms_fails_even_after_its_hold() {
    // No gateway on the bus: whatever --for says, the tool keeps sending until its timeout and says
    // the robot may not be stopped.
    let (_router, endpoint) = router();
    let started = Instant::now();
    let out = Command::new(bin("bvip"))
        .args([
            "estop",
            "--for",
            "0.2",
            "--timeout",
            "1",
            "--connect",
            &endpoint,
        ])
        .output()
        .expect("bvip estop runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "bvip estop succeeded unconfirmed: {stderr}"
    );
    assert!(stderr.contains("may not be stopped"), "{stderr}");
    assert!(
        started.elapsed() >= Duration::from_secs(1),
        "it gave up before its timeout"
    );
}

fn gateway_logged(endpoint: &str, config: &bvip_gateway::Config) -> std::process::Child {
    let path = config_file(bvip_gateway::SERVICE, config);
    Command::new(bin("bvip-gateway"))
        .args(["--connect", endpoint, "--config", path.to_str().unwrap()])
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the gateway starts")
}

/// Sends SIGTERM to `child` and returns its log once it has exited (at most 10 s).
fn terminate_logged(mut child: std::process::Child) -> String {
    let pid = rustix::process::Pid::from_raw(child.id() as i32).unwrap();
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while child.try_wait().unwrap().is_none() {
        assert!(
            Instant::now() < deadline,
            "the gateway did not exit on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut log = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut log)
        .unwrap();
    log
}

/// How often the gateway status `s` counts intervention `reason`.
fn count(s: &serde_json::Value, reason: &str) -> u64 {
    s["interventions"]
        .as_array()
        .into_iter()
        .flatten()
        .find(|c| c["reason"] == reason)
        .and_then(|c| {
            c["count"]
                .as_str()
                .and_then(|n| n.parse().ok())
                .or(c["count"].as_u64())
        })
        .unwrap_or(0)
}

/// The next gateway status in mode `mode` on `status`, within `timeout`.
fn status_in(status: &Proc, mode: &str, timeout: Duration) -> Option<serde_json::Value> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        let line = status.line(Duration::from_secs(5))?;
        let s: serde_json::Value = serde_json::from_str(&line).expect("JSON status");
        if s["mode"] == mode {
            return Some(s);
        }
    }
    None
}

#[test]
fn sigterm_brakes_the_robot_to_rest_and_an_estop_survives_a_killed_gateway() {
    let (_router, endpoint) = router();
    let dir = scratch("gateway-latch");
    let latch = dir.join("estop-latched");
    let config = bvip_gateway::Config {
        estop_latch_file: Some(latch.clone()),
        ..Default::default()
    };
    let status = echo(&endpoint, "status/gateway", 100_000, 120);
    let _commander = publish(
        &endpoint,
        "cmd/velocity",
        r#"{"twist": {"vx": 0.4}}"#,
        100_000,
        50,
    );

    // Cruising, then SIGTERM: the gateway brakes to rest before it goes, and says so.
    let gateway = gateway_logged(&endpoint, &config);
    let cruising = (|| loop {
        let s = status_in(&status, "GATEWAY_MODE_ACTIVE", Duration::from_secs(40))?;
        if s["applied_twist"]["vx"].as_f64() == Some(0.4) {
            return Some(s);
        }
    })();
    assert!(cruising.is_some(), "the gateway never cruised");
    let log = terminate_logged(gateway);
    let line = log
        .lines()
        .find(|l| l.contains("braked to rest"))
        .unwrap_or_else(|| panic!("no braking on exit in the log:\n{log}"));
    eprintln!("on SIGTERM: {line}");
    assert!(line.contains("at_rest=true"), "{line}");

    // An e-stop, then a crash and a restart: the latch holds while commands keep coming, until a
    // reset.
    let gateway = gateway_logged(&endpoint, &config);
    assert!(
        status_in(&status, "GATEWAY_MODE_ACTIVE", Duration::from_secs(40)).is_some(),
        "the restarted gateway never followed the commands"
    );
    // `bvip estop` holds the stop for a second and returns once the gateway reported it.
    let engaged = Command::new(bin("bvip"))
        .args([
            "estop",
            "--for",
            "1",
            "--reason",
            "test",
            "--connect",
            &endpoint,
        ])
        .output()
        .expect("bvip estop runs");
    assert!(
        engaged.status.success(),
        "bvip estop: {}",
        String::from_utf8_lossy(&engaged.stderr)
    );
    assert!(
        status_in(&status, "GATEWAY_MODE_ESTOP", Duration::from_secs(20)).is_some(),
        "no e-stop"
    );
    let deadline = Instant::now() + Duration::from_secs(5);
    while !latch.exists() {
        assert!(
            Instant::now() < deadline,
            "the latch file was never written"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // Killed outright (a crash: no braking, no clean exit), then restarted.
    let mut gateway = gateway;
    gateway.kill().unwrap();
    gateway.wait().unwrap();
    let gateway = gateway_logged(&endpoint, &config);
    let held = status_in(&status, "GATEWAY_MODE_ESTOP", Duration::from_secs(40));
    assert!(held.is_some(), "the restarted gateway forgot the e-stop");
    // Commands keep coming for two seconds more: it stays stopped.
    let until = Instant::now() + Duration::from_secs(2);
    while Instant::now() < until {
        let line = status.line(Duration::from_secs(5)).expect("status");
        let s: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(s["mode"], "GATEWAY_MODE_ESTOP", "{s}");
    }
    // A reset that saw no status of now releases nothing; `bvip estop --reset` quotes one and does.
    let _blind = publish(&endpoint, "cmd/estop", r#"{"reset": true}"#, 3, 10);
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        let line = status.line(Duration::from_secs(5)).expect("status");
        let s: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(
            s["mode"], "GATEWAY_MODE_ESTOP",
            "a blind reset released: {s}"
        );
        if count(&s, "INTERVENTION_REASON_RESET_REFUSED") == 3 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the blind resets were not refused: {s}"
        );
    }
    let reset = Command::new(bin("bvip"))
        .args(["estop", "--reset", "--connect", &endpoint])
        .output()
        .expect("bvip estop --reset runs");
    assert!(
        reset.status.success(),
        "bvip estop --reset: {}",
        String::from_utf8_lossy(&reset.stderr)
    );
    assert!(
        status_in(&status, "GATEWAY_MODE_ACTIVE", Duration::from_secs(20)).is_some(),
        "the reset did not release it"
    );
    assert!(!latch.exists(), "the reset left the latch file");
    terminate_logged(gateway);
}

#[test]
fn a_second_commander_is_refused_until_the_first_falls_silent() {
    let (_router, endpoint) = router();
    let status = echo(&endpoint, "status/gateway", 100_000, 120);
    let _gateway = Proc::start("bvip-gateway", &["--connect", &endpoint]);
    let commander = |name: &str, vx: f64| {
        Proc::start(
            "bvip",
            &[
                "pub",
                "cmd/velocity",
                &format!(r#"{{"twist": {{"vx": {vx}}}}}"#),
                "--rate",
                "50",
                "--count",
                "100000",
                "--commander",
                name,
                "--connect",
                &endpoint,
            ],
        )
    };
    let mut first = commander("first", 0.3);
    let parse = |line: String| serde_json::from_str::<serde_json::Value>(&line).expect("JSON");
    let deadline = Instant::now() + Duration::from_secs(40);
    loop {
        let s = parse(status.line(Duration::from_secs(30)).expect("status"));
        if s["commander_id"] == "first" && s["applied_twist"]["vx"].as_f64() == Some(0.3) {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the first commander never drove: {s}"
        );
    }
    // A second commander backing up: refused and counted; the robot follows the first only.
    let _second = commander("second", -0.3);
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let s = parse(status.line(Duration::from_secs(5)).expect("status"));
        assert_eq!(s["commander_id"], "first", "{s}");
        assert!(
            s["applied_twist"]["vx"].as_f64().unwrap_or(0.0) >= 0.0,
            "the second commander's command reached the robot: {s}"
        );
        if count(&s, "INTERVENTION_REASON_OTHER_COMMANDER_REJECTED") >= 50 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the second commander was not refused: {s}"
        );
    }
    // The first falls silent: the deadman stops the robot, and once the lock has timed out the
    // second commander drives.
    first.kill();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let s = parse(status.line(Duration::from_secs(5)).expect("status"));
        if s["commander_id"] == "second" && s["applied_twist"]["vx"].as_f64().unwrap_or(0.0) < 0.0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the second commander never took over: {s}"
        );
    }
}
