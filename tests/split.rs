//! The split deployment as plain processes, as a user starts it on two machines (here both on this one):
//! `deploy/laptop/run.sh` (router with access control, mapping, planner, predictor, mpc) and
//! `deploy/robot/run.sh` (the gateway) over mutual TLS (QUIC) with bundles from `deploy/tls/make-certs.sh`, then
//! `bvip guide` with the operator's bundle: the simulated person reaches the goal. Every figure here is
//! simulated. Runs the release binaries, alone (see `.config/nextest.toml`). Needs openssl; without it
//! the test says so and skips.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use bvip_system_tests::{Proc, SafetyLedger, ca_dir, have_openssl, make_certs, release_bin};

fn project_root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn the_split_halves_as_plain_processes_guide_the_person_over_the_secured_link() {
    if !have_openssl() {
        return;
    }
    let safety = SafetyLedger::open("split");
    release_bin("bvip-gateway");
    let dir = std::env::temp_dir().join(format!("bvip-split-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let certs = dir.join("certs");
    make_certs(&certs, &[]);
    // QUIC: a free UDP port.
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .unwrap()
        .port()
        .to_string();
    let certs_s = certs.display().to_string();
    let env = [
        ("BVIP_CERTS", certs_s.as_str()),
        ("BVIP_PORT", port.as_str()),
    ];
    let _laptop = Proc::start_program(
        "deploy/laptop/run.sh",
        &project_root().join("deploy/laptop/run.sh"),
        &[],
        &env,
    );
    let _robot = Proc::start_program(
        "deploy/robot/run.sh",
        &project_root().join("deploy/robot/run.sh"),
        &[],
        &[env[0], env[1], ("BVIP_LAPTOP", "localhost")],
    );
    let summary = dir.join("summary.json");
    let started = Instant::now();
    let out = Command::new(release_bin("bvip"))
        .arg("--tls")
        .arg(certs.join("operator"))
        .args(["--mode", "client", "--connect"])
        .arg(format!("quic/localhost:{port}"))
        .args([
            "guide",
            "--goal",
            "17.5,5.0",
            "--timeout",
            "150",
            "--summary",
        ])
        .arg(&summary)
        .output()
        .expect("run bvip guide");
    let printed = String::from_utf8_lossy(&out.stderr);
    let tail: Vec<&str> = printed.lines().rev().take(30).collect();
    let tail = tail.into_iter().rev().collect::<Vec<_>>().join("\n");
    // `bvip guide` writes its summary also when the goal is not reached: the safety property first.
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&summary)
            .unwrap_or_else(|e| panic!("no summary ({e}); bvip guide printed:\n{tail}")),
    )
    .unwrap();
    eprintln!(
        "split over mutual TLS (QUIC, simulated), {:.1} s: {}",
        started.elapsed().as_secs_f64(),
        summary
    );
    safety.check(summary["collisions"] == 0, || {
        format!("contacts: {summary}")
    });
    assert!(out.status.success(), "bvip guide failed:\n{tail}");
    assert_eq!(summary["reached_goal"], true);
    let _ = std::fs::remove_dir_all(ca_dir(&certs));
    let _ = std::fs::remove_dir_all(&dir);
}
