//! `bvip eval --grid quick`: the files it writes and the invariants of its metrics (simulated).

use std::process::Command;

use bvip_system_tests::{models, release_bin, scratch};

#[test]
fn the_quick_grid_writes_rows_traces_figures_and_a_report() {
    let out = scratch("eval");
    // The quick grid, as CI runs it: the slowest, middle and fastest held-out person on the three
    // fixed routes under adaptive, fixed-pace and fixed-tension: 27 walks.
    let status = Command::new(release_bin("bvip"))
        .args([
            "eval",
            "--grid",
            "quick",
            "--jobs",
            "2",
            "--models",
            &models(),
            "--out",
        ])
        .arg(&out)
        .status()
        .expect("bvip eval runs");
    assert!(status.success(), "bvip eval: {status}");

    let csv = std::fs::read_to_string(out.join("walks.csv")).expect("walks.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    for column in [
        "condition",
        "person",
        "route",
        "reached",
        "pace_ratio",
        "distance_std_m",
    ] {
        assert!(header.contains(&column), "{column} missing: {header:?}");
    }
    assert_eq!(lines.count(), 27, "{csv}");

    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("walks.json")).expect("walks.json"))
            .unwrap();
    assert_eq!(json["run"]["walks"], 27);
    assert_eq!(json["run"]["failed"].as_array().map(Vec::len), Some(0));
    let walks = json["walks"].as_array().expect("walks");
    assert_eq!(walks.len(), 27);
    let num = |w: &serde_json::Value, k: &str| w[k].as_f64().unwrap_or_else(|| panic!("{k}: {w}"));
    for w in walks {
        assert_eq!(w["group"], "held-out");
        assert!(w["reached"].is_boolean());
        assert!(num(w, "time_s") <= num(w, "simulated_s") + 1e-9, "{w}");
        assert!(
            num(w, "distance_std_m") >= 0.0 && num(w, "distance_mean_m") > 0.0,
            "{w}"
        );
        assert!(
            (0.0..=25.0).contains(&num(w, "tension_p99_n")),
            "within the motor's 25 N: {w}"
        );
        if let Some(p) = w["pace_ratio"].as_f64() {
            assert!(p > 0.0 && p < 2.0, "{w}");
        }
        if w["reached"] == true {
            assert!(num(w, "final_distance_to_goal_m") <= 0.5, "{w}");
        }
        assert!(w["robot_contacts"].is_u64() && w["stalls"].is_u64(), "{w}");
    }
    let conditions: Vec<&str> = walks
        .iter()
        .filter_map(|w| w["condition"].as_str())
        .collect();
    assert_eq!(
        conditions.iter().filter(|c| **c == "adaptive").count(),
        9,
        "{conditions:?}"
    );

    let traces: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("traces.json")).expect("traces.json"))
            .unwrap();
    let traces = traces.as_array().expect("traces");
    assert_eq!(traces.len(), 27, "held-out people on the fixed routes");
    for t in traces {
        let samples = t["trace"].as_array().expect("samples");
        assert!(samples.len() > 10, "{t}");
        let times: Vec<f64> = samples.iter().map(|s| num(s, "t_s")).collect();
        assert!(times.windows(2).all(|w| w[1] > w[0]), "time runs forward");
        for s in samples {
            assert!((0.0..4.0).contains(&num(s, "distance_m")), "{s}");
        }
    }

    for png in ["fig5.png", "per_person.png", "paths.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{png} is a PNG");
        assert!(
            bytes.len() > 5_000,
            "{png} has a picture: {} bytes",
            bytes.len()
        );
    }

    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(report.contains("![fig5.png](fig5.png)"), "{report}");
    assert!(report.contains("simulated"), "{report}");
    // One table per route, three walks per condition in each.
    for needle in [
        "## Straight hall",
        "## L corridor",
        "## The default map's route",
    ] {
        assert!(report.contains(needle), "{needle} missing:\n{report}");
    }
    for condition in ["adaptive", "fixed-pace", "fixed-tension"] {
        let row = format!("| {condition} | held-out | 3 |");
        assert_eq!(report.matches(&row).count(), 3, "{row}:\n{report}");
    }
}
