//! `bvip plan scen` as a user runs it, on the shared MovingAI arena benchmark.

use std::process::Command;

use bvip_system_tests::bin;

#[test]
fn bvip_plan_scen_reports_zero_mismatches_and_fails_on_a_bad_file() {
    let Some(data) = bvip_bench::shared_data_or_skip("bvip_plan_scen_reports_zero_mismatches")
    else {
        return;
    };
    let scen = data.join("maps/movingai/arena.map.scen");
    let out = Command::new(bin("bvip"))
        .args(["plan", "scen", "--json"])
        .arg(&scen)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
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
