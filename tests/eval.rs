//! `bvip eval --grid quick`: the files it writes and the invariants of its metrics (simulated).

use std::process::Command;

use bvip_system_tests::{eval_walks, models, num, release_bin, scratch};

#[test]
fn the_quick_grid_writes_rows_traces_figures_and_a_report() {
    let out = scratch("eval");
    // The quick grid, as CI runs it: the slowest, middle and fastest held-out person on the three
    // fixed routes under adaptive, fixed-pace and fixed-tension: 27 walks.
    let json = eval_walks(&out, &["--grid", "quick"]);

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

    assert_eq!(json["run"]["walks"], 27);
    assert_eq!(json["run"]["failed"].as_array().map(Vec::len), Some(0));
    let walks = json["walks"].as_array().expect("walks");
    assert_eq!(walks.len(), 27);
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
    // The walks fig5.png draws: three people under adaptive and under the best baseline.
    assert_eq!(traces.len(), 6, "the drawn walks");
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

    assert!(
        !out.join("walks.partial.jsonl").exists(),
        "the journal goes once the outputs are written"
    );
    for w in walks {
        let ended = w["ended"].as_str().expect("ended");
        assert_eq!(ended == "goal", w["reached"] == true, "{w}");
        assert!(
            ["goal", "time-limit", "stalled", "guide-stopped"].contains(&ended),
            "{w}"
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

fn eval(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    eval_with(out, &models(), extra)
}

fn eval_with(out: &std::path::Path, models: &str, extra: &[&str]) -> std::process::Output {
    Command::new(release_bin("bvip"))
        .args([
            "eval",
            "--grid",
            "quick",
            "--conditions",
            "fixed-tension",
            "--people",
            "h10",
            "--jobs",
            "1",
            "--models",
            models,
            "--out",
        ])
        .arg(out)
        .args(extra)
        .output()
        .expect("bvip eval runs")
}

fn rows(out: &std::path::Path) -> Vec<serde_json::Value> {
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("walks.json")).expect("walks.json"))
            .unwrap();
    json["walks"].as_array().expect("walks").clone()
}

#[test]
fn a_run_cut_short_resumes_from_its_journal_and_runs_only_the_rest() {
    // The follower's walks take a fraction of a second: h10 on the three fixed routes.
    let whole = scratch("eval-whole");
    let done = eval(&whole, &[]);
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    let all = rows(&whole);
    assert_eq!(all.len(), 3);

    // A run cut short after two walks leaves their lines in the journal (and half of a third).
    let cut = scratch("eval-cut");
    std::fs::create_dir_all(&cut).unwrap();
    let mut journal = String::new();
    for row in &all[..2] {
        journal.push_str(&serde_json::json!({ "row": row, "trace": [] }).to_string());
        journal.push('\n');
    }
    journal.push_str("{\"row\": {\"condition\": \"fix");
    std::fs::write(cut.join("walks.partial.jsonl"), journal).unwrap();

    let refused = eval(&cut, &[]);
    assert!(!refused.status.success(), "a journal is never overwritten");
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("--resume"), "{stderr}");

    let resumed = eval(&cut, &["--resume"]);
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(resumed.status.success(), "{stderr}");
    assert!(
        stderr.contains("1 walks on 1 threads"),
        "only the rest runs: {stderr}"
    );
    let rows = rows(&cut);
    assert_eq!(rows.len(), 3);
    let simulated = |r: &serde_json::Value| {
        let mut r = r.clone();
        for k in ["wall_s", "mpc_period_p50_ms"] {
            r[k] = serde_json::Value::Null;
        }
        r
    };
    for (a, b) in all.iter().zip(&rows) {
        assert_eq!(
            simulated(a),
            simulated(b),
            "the same walks in the same order"
        );
    }
    assert_eq!(rows[0]["wall_s"], all[0]["wall_s"], "kept, not run again");
    let report = std::fs::read_to_string(cut.join("report.md")).unwrap();
    assert!(report.contains("2 of the walks were kept"), "{report}");
    assert!(!cut.join("walks.partial.jsonl").exists());
}

#[test]
fn walks_that_could_not_run_keep_the_journal_and_a_resume_runs_only_them() {
    let out = scratch("eval-failed");
    let failed = eval_with(&out, "/nonexistent/models", &[]);
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert_eq!(failed.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("could not run"), "{stderr}");
    assert!(out.join("walks.partial.jsonl").exists(), "{stderr}");
    assert!(stderr.contains("--resume"), "{stderr}");
    let resumed = eval(&out, &["--resume"]);
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(resumed.status.success(), "{stderr}");
    assert!(stderr.contains("3 walks on 1 threads"), "{stderr}");
    assert_eq!(rows(&out).len(), 3);
    assert!(!out.join("walks.partial.jsonl").exists());
}
