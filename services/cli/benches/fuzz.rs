//! `cargo bench --bench fuzz`: every fuzz target (`bvip_cli::fuzz::targets`) for 10^6 inputs each, on
//! every core (one target per thread at a time), with a progress bar per target. Prints and writes
//! to `target/bench/fuzz.json` each target's inputs, accepted and refused counts, findings, slowest
//! input and rate; every finding's input goes to `target/fuzz/<target>/`, to be fixed and kept as a
//! regression case. Exits non-zero on any finding.
//!
//! `BVIP_FUZZ_INPUTS` sets the inputs per target (default 1000000), `BVIP_FUZZ_TARGETS` a
//! comma-separated subset, `BVIP_FUZZ_SEED` the seed (default 1).

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use bvip_bench::Report;
use bvip_cli::fuzz::{self, Options, targets};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

fn env_u64(key: &str, default: u64) -> u64 {
    match std::env::var(key) {
        Ok(v) => v
            .parse()
            .unwrap_or_else(|_| panic!("{key}={v} is not a whole number")),
        Err(_) => default,
    }
}

fn main() {
    let inputs = env_u64("BVIP_FUZZ_INPUTS", 1_000_000);
    let seed = env_u64("BVIP_FUZZ_SEED", 1);
    let names: Vec<String> = match std::env::var("BVIP_FUZZ_TARGETS") {
        Ok(list) => list.split(',').map(|s| s.trim().to_owned()).collect(),
        Err(_) => targets::NAMES.iter().map(|s| s.to_string()).collect(),
    };
    let project = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let bars = MultiProgress::new();
    let style = ProgressStyle::with_template(
        "{prefix:>14} [{elapsed_precise}] {bar:30} {pos}/{len} inputs ({per_sec}, eta {eta})",
    )
    .expect("a valid template");
    let next = AtomicUsize::new(0);
    let reports = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..threads.min(names.len()) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(name) = names.get(i) else { break };
                    let bar = bars.add(ProgressBar::new(inputs));
                    bar.set_style(style.clone());
                    bar.set_prefix(name.clone());
                    let mut target = match targets::make(name, &project) {
                        Ok(t) => t,
                        Err(e) => {
                            bar.abandon_with_message(e.to_string());
                            reports
                                .lock()
                                .expect("no panics")
                                .push(Err((name.clone(), e)));
                            continue;
                        }
                    };
                    let options = Options {
                        inputs,
                        seed,
                        reset_every: targets::REPLAY_INPUTS,
                    };
                    let report = fuzz::run(target.as_mut(), &options, &mut |n| bar.set_position(n));
                    bar.finish();
                    // The bars draw on a terminal only: a line per target for logs and CI.
                    if bars.is_hidden() {
                        eprintln!(
                            "fuzz {name}: {} inputs in {:.0} s, {} findings",
                            report.inputs, report.elapsed_s, report.finding_count
                        );
                    }
                    reports.lock().expect("no panics").push(Ok(report));
                }
            });
        }
    });
    let mut reports = reports.into_inner().expect("no panics");
    reports.sort_by_key(|r| match r {
        Ok(r) => names.iter().position(|n| *n == r.target),
        Err((n, _)) => names.iter().position(|x| x == n),
    });
    let mut bench = Report::new("fuzz");
    bench.set("inputs_per_target", inputs);
    bench.set("seed", seed);
    bench.set("threads", threads as u64);
    let out_dir = bvip_bench::target_dir().join("fuzz");
    let mut failed = false;
    let mut total_findings = 0;
    for r in &reports {
        let r = match r {
            Ok(r) => r,
            Err((name, e)) => {
                eprintln!("fuzz {name}: cannot start: {e}");
                failed = true;
                continue;
            }
        };
        let key = r.target.replace('.', "_");
        let rate = r.inputs as f64 / r.elapsed_s.max(1e-9);
        println!(
            "fuzz {:<14} {} inputs ({} accepted, {} refused), {} findings, slowest {:.1} ms, \
             {rate:.0} inputs/s, corpus {}",
            r.target,
            r.inputs,
            r.accepted,
            r.refused,
            r.finding_count,
            r.slowest_s * 1e3,
            r.corpus
        );
        bench.set(&format!("{key}_inputs"), r.inputs);
        bench.set(&format!("{key}_accepted"), r.accepted);
        bench.set(&format!("{key}_refused"), r.refused);
        bench.set(&format!("{key}_findings"), r.finding_count);
        bench.set(&format!("{key}_slowest_ms"), r.slowest_s * 1e3);
        bench.set(&format!("{key}_inputs_per_s"), rate);
        total_findings += r.finding_count;
        if !r.findings.is_empty() {
            failed = true;
            let dir = out_dir.join(&r.target);
            if let Err(e) = std::fs::create_dir_all(&dir) {
                eprintln!("fuzz: cannot create {}: {e}", dir.display());
            }
            for (i, f) in r.findings.iter().enumerate() {
                let path = dir.join(format!("{:?}-{i}.bin", f.kind).to_lowercase());
                match std::fs::write(&path, &f.input) {
                    Ok(()) => eprintln!(
                        "fuzz {}: {:?}: {} (input in {}, {} inputs after a reset)",
                        r.target,
                        f.kind,
                        f.message,
                        path.display(),
                        f.since_reset
                    ),
                    Err(e) => eprintln!("fuzz: cannot write {}: {e}", path.display()),
                }
            }
        }
    }
    bench.set("findings", total_findings);
    match bench.write() {
        Ok(path) => println!("wrote {}", path.display()),
        Err(e) => eprintln!("fuzz bench: {e}"),
    }
    if failed {
        std::process::exit(1);
    }
}
