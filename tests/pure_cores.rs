//! The services' algorithms compile without the bus: each core's normal dependency tree, with the
//! binary's `service` feature off, names none of the I/O crates. `cargo tree` reads only the lock file and
//! the manifests.

use std::process::Command;

/// Crates a core must not depend on: the bus, the async runtime, the command line, the service shell.
const IO_CRATES: &[&str] = &["zenoh", "tokio", "clap", "bvip-node", "bvip-bus"];

/// The cores, each with the features its pure build keeps.
const CORES: &[(&str, &[&str])] = &[
    ("bvip-models", &[]),
    ("bvip-grid", &[]),
    ("bvip-sim", &[]),
    ("bvip-mapping", &[]),
    ("bvip-planner", &[]),
    ("bvip-predictor", &[]),
    ("bvip-mpc", &[]),
    ("bvip-gateway", &["sim"]),
];

fn tree(package: &str, features: &[&str]) -> String {
    let mut cargo = Command::new(env!("CARGO"));
    cargo
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "tree",
            "--offline",
            "--locked",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .args(["--format", "{p}", "--no-default-features", "-p", package]);
    if !features.is_empty() {
        cargo.args(["--features", &features.join(",")]);
    }
    let out = cargo.output().expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree -p {package}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("cargo tree prints UTF-8")
}

#[test]
fn no_core_depends_on_the_bus_the_runtime_or_the_command_line() {
    let mut found = Vec::new();
    for (core, features) in CORES {
        let tree = tree(core, features);
        let names: Vec<&str> = tree
            .lines()
            .filter_map(|l| l.split_whitespace().next())
            .collect();
        assert!(names.contains(core), "cargo tree -p {core} lists {core}");
        for io in IO_CRATES {
            if names.contains(io) {
                found.push(format!("{core} depends on {io}"));
            }
        }
    }
    assert!(found.is_empty(), "{}", found.join("\n"));
}
