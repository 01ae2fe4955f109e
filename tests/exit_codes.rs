//! `bvip`'s exit statuses as a script sees them, one per kind of ending (`bvip --help` lists them):
//! 2 usage, 3 configuration, 4 a service failed, 5 the goal not reached, 130 interrupted; and
//! `bvip config`, the effective configuration with each value's source. The runs that start the
//! services use the release binaries and run alone (`.config/nextest.toml`). Every figure is simulated.

use std::io::{BufRead, BufReader};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use bvip_system_tests::{models, release_bin, scratch};

fn bvip(args: &[&str]) -> Output {
    Command::new(release_bin("bvip"))
        .args(args)
        .env("RUST_LOG", "warn")
        .env_remove("BVIP_CONFIG")
        .stdin(Stdio::null())
        .output()
        .expect("bvip runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn help_lists_every_subcommand_and_the_exit_statuses() {
    let out = bvip(&["--help"]);
    assert_eq!(out.status.code(), Some(0));
    let help = String::from_utf8_lossy(&out.stdout);
    for sub in [
        "router", "topics", "echo", "pub", "call", "plan", "sim", "up", "guide", "alive", "config",
        "eval", "record", "view", "plot", "estop",
    ] {
        assert!(
            help.lines()
                .any(|l| l.trim_start().starts_with(&format!("{sub} "))),
            "`{sub}` missing from:\n{help}"
        );
    }
    for status in [
        "2 usage",
        "3 configuration",
        "4 a service failed",
        "5 a check failed",
        "130 interrupted",
    ] {
        assert!(help.contains(status), "`{status}` missing from:\n{help}");
    }
}

#[test]
fn usage_and_configuration_errors_have_their_own_statuses() {
    // Usage: clap's status 2.
    assert_eq!(bvip(&["up", "--no-such-flag"]).status.code(), Some(2));
    assert_eq!(bvip(&["up", "--start", "3"]).status.code(), Some(2));
    // A config file that is missing or malformed: 3, naming it.
    let out = bvip(&["--config", "/nonexistent/bvip.toml", "topics"]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("/nonexistent/bvip.toml"),
        "{}",
        stderr(&out)
    );
    let dir = scratch("config");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[mpc\nmax_iter = 40\n").unwrap();
    let out = bvip(&["--config", bad.to_str().unwrap(), "config"]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    // A value a service would refuse: 3, naming the key.
    std::fs::write(&bad, "[mpc.models]\nhmp = \"tcn\"\n").unwrap();
    let out = bvip(&["--config", bad.to_str().unwrap(), "config", "mpc"]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(stderr(&out).contains("mpc.models.hmp"), "{}", stderr(&out));
    // A start inside the default hall's cabinet: 3, before any service starts.
    let out = bvip(&[
        "up",
        "--start",
        "6.7,0.7",
        "--log-dir",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(stderr(&out).contains("not free"), "{}", stderr(&out));
    // A check that failed: `alive` of a service nobody runs (and no router either).
    let out = bvip(&[
        "--connect",
        "tcp/127.0.0.1:9",
        "alive",
        "--wait",
        "0.5",
        "mpc",
    ]);
    assert_eq!(out.status.code(), Some(5), "{}", stderr(&out));
    assert!(stderr(&out).contains("not alive"), "{}", stderr(&out));
}

#[test]
fn config_prints_every_value_with_its_source() {
    let dir = scratch("sources");
    let file = dir.join("bvip.toml");
    std::fs::write(
        &file,
        "[mpc]\nmax_iter = 40\n[gateway.sim]\nperson = \"v09\"\n",
    )
    .unwrap();
    let out = Command::new(release_bin("bvip"))
        .args([
            "--config",
            file.to_str().unwrap(),
            "--robot-id",
            "guide7",
            "config",
        ])
        .env("BVIP_PLANNER__ROBOT_RADIUS_M", "0.35")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    // The line of `key` in table `[table]`.
    let line = |table: &str, key: &str| {
        text.lines()
            .skip_while(|l| *l != format!("[{table}]"))
            .skip(1)
            .take_while(|l| !l.starts_with('['))
            .find(|l| l.starts_with(&format!("{key} = ")))
            .unwrap_or_else(|| panic!("no `{key}` in [{table}] of:\n{text}"))
            .to_owned()
    };
    let from_file = format!("# file {}", file.display());
    assert!(
        line("mpc", "max_iter").contains("40") && line("mpc", "max_iter").ends_with(&from_file),
        "{text}"
    );
    assert!(
        line("gateway.sim", "person").contains("\"v09\"")
            && line("gateway.sim", "person").ends_with(&from_file),
        "{text}"
    );
    assert!(
        line("planner", "robot_radius_m").ends_with("# env BVIP_PLANNER__ROBOT_RADIUS_M"),
        "{text}"
    );
    assert!(
        line("bus", "robot_id").contains("guide7")
            && line("bus", "robot_id").ends_with("# flag --robot-id")
    );
    assert!(
        line("node", "heartbeat_period_s").ends_with("# default"),
        "{text}"
    );
    // Every service's table, and the text is TOML each service can read back.
    for table in [
        "[bus]",
        "[gateway]",
        "[gateway.sim]",
        "[mapping]",
        "[planner]",
        "[predictor]",
        "[mpc]",
    ] {
        assert!(text.lines().any(|l| l == table), "no {table} in:\n{text}");
    }
    let parsed: toml::Table = toml::from_str(&text).expect("bvip config prints TOML");
    assert_eq!(parsed["mpc"]["max_iter"].as_integer(), Some(40));
}

/// How a `bvip up` run ended: its exit status, what it printed, the summary it wrote and, when it was
/// interrupted, the services' pids just before.
struct Ended {
    code: Option<i32>,
    text: String,
    summary: serde_json::Value,
    pids: Vec<(String, i32)>,
}

/// `bvip up` with `extra` flags, stopped with SIGINT when `interrupt_when` appears on its stderr.
fn up(name: &str, extra: &[&str], interrupt_when: Option<&str>) -> Ended {
    let dir = scratch(name);
    let summary = dir.join("summary.json");
    let mut child = Command::new(release_bin("bvip"))
        .args([
            "up",
            "--log-dir",
            dir.to_str().unwrap(),
            "--summary",
            summary.to_str().unwrap(),
        ])
        .args(extra)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("bvip up starts");
    let mut text = String::new();
    let mut pids = Vec::new();
    let lines = BufReader::new(child.stderr.take().unwrap());
    let started = Instant::now();
    for line in lines.lines().map_while(Result::ok) {
        text.push_str(&line);
        text.push('\n');
        if let Some(marker) = interrupt_when
            && line.contains(marker)
        {
            // A moment of guiding, then Ctrl-C as a terminal sends it (to bvip alone here).
            std::thread::sleep(Duration::from_secs(2));
            let recorded: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join("pids.json")).unwrap())
                    .unwrap();
            pids = recorded
                .as_object()
                .unwrap()
                .iter()
                .map(|(name, pid)| (name.clone(), pid.as_i64().unwrap() as i32))
                .collect();
            let pid = rustix::process::Pid::from_child(&child);
            rustix::process::kill_process(pid, rustix::process::Signal::INT).unwrap();
        }
        assert!(
            started.elapsed() < Duration::from_secs(240),
            "bvip up hangs:\n{text}"
        );
    }
    let status = child.wait().unwrap();
    let mut out = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut out).unwrap();
    let s = std::fs::read_to_string(&summary)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    eprintln!("bvip up {extra:?}: {status}\n{text}{out}");
    Ended {
        code: status.code(),
        text: text + &out,
        summary: s,
        pids,
    }
}

#[test]
fn a_walk_that_ends_short_of_the_goal_exits_5_with_its_summary() {
    let run = up("short", &["--models", &models(), "--timeout", "3"], None);
    assert_eq!(run.code, Some(5), "{}", run.text);
    assert_eq!(run.summary["reached_goal"], false, "{}", run.text);
    assert!(run.text.contains("did not reach the goal"), "{}", run.text);
}

#[test]
fn a_service_that_cannot_start_exits_4_naming_it() {
    // An empty models folder: the predictor and the MPC find no model and exit.
    let empty = scratch("no-models");
    let run = up(
        "service",
        &["--models", empty.to_str().unwrap(), "--no-restart"],
        None,
    );
    assert_eq!(run.code, Some(4), "{}", run.text);
    assert!(
        run.text.contains("predictor exited") || run.text.contains("mpc exited"),
        "{}",
        run.text
    );
}

#[test]
fn ctrl_c_exits_130_after_the_summary_and_stops_every_service() {
    let run = up(
        "interrupted",
        &["--models", &models()],
        Some("all five services are up"),
    );
    assert_eq!(run.code, Some(130), "{}", run.text);
    assert!(run.text.contains("interrupted"), "{}", run.text);
    assert_eq!(run.summary["reached_goal"], false, "{}", run.text);
    assert!(
        run.text.contains("summary (simulated run"),
        "the summary is printed: {}",
        run.text
    );
    // The router and the five services were running, and none is once bvip up has exited.
    assert_eq!(run.pids.len(), 6, "{:?}", run.pids);
    for (name, pid) in &run.pids {
        let alive =
            rustix::process::test_kill_process(rustix::process::Pid::from_raw(*pid).unwrap());
        assert!(
            alive.is_err(),
            "{name} (pid {pid}) still runs after bvip up exited"
        );
    }
}
