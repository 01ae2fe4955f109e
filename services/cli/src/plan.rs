//! `bvip plan`: the planner's algorithms from the command line.

use std::path::PathBuf;

use anyhow::Context;
use bvip_planner::{run_scenarios, scen};

/// `bvip plan` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum PlanCommand {
    /// Run a MovingAI scenario file on its map's raw grid (no inflation, as the benchmark defines it)
    /// and report, per bucket, the scenarios solved, the mismatches against the optimal length and the time.
    Scen {
        /// The `.map.scen` file (current or older versions).
        file: PathBuf,
        /// The `.map` file; default: the scenario file without `.scen`, or the map its rows name.
        #[arg(long)]
        map: Option<PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Run one scenario in this many (1: all).
        #[arg(long, default_value_t = 1)]
        every: usize,
    },
}

/// Runs a `bvip plan` subcommand; an error or a mismatch is a non-zero exit.
pub fn run(command: PlanCommand) -> anyhow::Result<()> {
    let PlanCommand::Scen {
        file,
        map,
        json,
        every,
    } = command;
    let scenarios = scen::load(&file)?;
    anyhow::ensure!(
        !scenarios.is_empty(),
        "{}: no scenario rows",
        file.display()
    );
    let map = map.unwrap_or_else(|| {
        let beside = file.with_extension("");
        if beside.extension().is_some_and(|e| e == "map") {
            beside
        } else {
            file.with_file_name(&scenarios[0].map)
        }
    });
    let grid = bvip_grid::movingai::load(&map)
        .with_context(|| format!("the map of {}", file.display()))?;
    let reports = run_scenarios(&grid, &scenarios, every);
    let mismatches: usize = reports.iter().map(|r| r.mismatches).sum();
    let solved: usize = reports.iter().map(|r| r.solved).sum();
    let time_ms: f64 = reports.iter().map(|r| r.time_ms).sum();
    if json {
        let out = serde_json::json!({
            "scen": file.display().to_string(), "map": map.display().to_string(),
            "solved": solved, "mismatches": mismatches, "time_ms": time_ms, "buckets": reports,
        });
        println!("{out}");
    } else {
        println!(
            "{} on {} ({} x {}):",
            file.display(),
            map.display(),
            grid.width(),
            grid.height()
        );
        println!(
            "  {:>6} {:>7} {:>10} {:>10}",
            "BUCKET", "SOLVED", "MISMATCHES", "TIME ms"
        );
        for r in &reports {
            println!(
                "  {:>6} {:>7} {:>10} {:>10.1}",
                r.bucket, r.solved, r.mismatches, r.time_ms
            );
        }
        println!("  total  {solved:>7} {mismatches:>10} {time_ms:>10.1}");
    }
    anyhow::ensure!(
        mismatches == 0,
        "{mismatches} of {solved} lengths differ from the optimum"
    );
    Ok(())
}
