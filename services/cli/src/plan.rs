//! `bvip plan`: the planner's algorithms from the command line.

use std::path::PathBuf;

use anyhow::Context;
use bvip_cli::exit::Exit;
use bvip_planner::plan::GlobalPlanner;
use bvip_planner::{run_scenarios, scen};

use crate::parse_xy;

/// `bvip plan`: plan one path on a map file, or run a benchmark subcommand.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct PlanArgs {
    /// A benchmark subcommand instead of one path.
    #[command(subcommand)]
    pub command: Option<PlanCommand>,
    /// Map file: ROS `.yaml` (positions in map-frame metres) or MovingAI `.map` (positions in cells,
    /// x = column, y = row from the top, as in `.scen` files).
    #[arg(long, required = true)]
    pub map: Option<PathBuf>,
    /// Start position X,Y.
    #[arg(long, value_parser = parse_xy, required = true, allow_hyphen_values = true)]
    pub from: Option<(f64, f64)>,
    /// Goal position X,Y.
    #[arg(long, value_parser = parse_xy, required = true, allow_hyphen_values = true)]
    pub to: Option<(f64, f64)>,
    /// Inflation radius, m (default: the configured `[planner].robot_radius_m`; cells for `.map`).
    #[arg(long)]
    pub inflate: Option<f64>,
    /// Spacing of the printed path's samples, m (cells for `.map`).
    #[arg(long, default_value_t = 0.05)]
    pub step: f64,
}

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

/// Runs `bvip plan`; an error or a mismatch is a non-zero exit. `settings` is the `[planner]` table.
pub fn run(args: PlanArgs, settings: &bvip_planner::Config) -> anyhow::Result<()> {
    let Some(command) = args.command else {
        return plan_one(&args, settings);
    };
    scenarios(command)
}

/// Plans one path and prints it as JSON.
fn plan_one(args: &PlanArgs, settings: &bvip_planner::Config) -> anyhow::Result<()> {
    let (Some(map), Some(from), Some(to)) = (&args.map, args.from, args.to) else {
        anyhow::bail!("--map, --from and --to are required");
    };
    if !(args.step.is_finite() && args.step > 0.0) {
        return Err(Exit::Config.error("--step must be positive"));
    }
    let grid = bvip_grid::load(map).context(Exit::Config)?;
    let movingai = map.extension().is_some_and(|e| e == "map");
    let h = grid.height() as f64;
    // MovingAI cells (row 0 at the top) to the grid's frame (row 0 at the bottom), and back.
    let to_map = |(x, y): (f64, f64)| {
        if movingai {
            (x + 0.5, h - y - 0.5)
        } else {
            (x, y)
        }
    };
    let from_map = |(x, y): (f64, f64)| {
        if movingai {
            (x - 0.5, h - y - 0.5)
        } else {
            (x, y)
        }
    };
    let radius_m = args.inflate.unwrap_or(settings.robot_radius_m);
    if !(radius_m.is_finite() && radius_m >= 0.0) {
        return Err(Exit::Config.error("--inflate must be zero or positive"));
    }
    let params = bvip_planner::plan::PlanParams {
        radius_m,
        ..settings.plan_params()
    };
    let started = std::time::Instant::now();
    let mut planner = GlobalPlanner::new(&grid, &params);
    let inflate_ms = started.elapsed().as_secs_f64() * 1e3;
    let plan = planner.plan(to_map(from), to_map(to)).with_context(|| {
        let unit = if movingai { "cells" } else { "m" };
        format!(
            "{}: planning from {},{} to {},{} ({unit})",
            map.display(),
            from.0,
            from.1,
            to.0,
            to.1
        )
    })?;
    let t = plan.times;
    let path: Vec<[f64; 2]> = plan
        .samples(args.step)
        .iter()
        .map(|p| {
            let (x, y) = from_map((p.x, p.y));
            [x, y]
        })
        .collect();
    let out = serde_json::json!({
        "map": map.display().to_string(),
        "unit": if movingai { "cell" } else { "m" },
        "inflation_radius": radius_m,
        "raw_length_m": plan.raw_length_m,
        "smoothed_length_m": plan.length_m(),
        "expanded": plan.expanded,
        "kept_after_lops": plan.kept_after_lops,
        "kept_after_wrps": plan.kept_after_wrps,
        "reinserted": plan.reinserted,
        "polyline": plan.polyline,
        "times_ms": {
            "inflate": inflate_ms, "dijkstra": t.dijkstra_ms, "smooth": t.smooth_ms,
            "spline": t.spline_ms, "plan": t.dijkstra_ms + t.smooth_ms + t.spline_ms,
        },
        "path": path,
    });
    // A closed pipe (`| head`) ends the output quietly instead of panicking.
    use std::io::Write;
    let _ = writeln!(std::io::stdout().lock(), "{out}");
    Ok(())
}

/// Runs a benchmark subcommand.
fn scenarios(command: PlanCommand) -> anyhow::Result<()> {
    let PlanCommand::Scen {
        file,
        map,
        json,
        every,
    } = command;
    let scenarios = scen::load(&file).context(Exit::Config)?;
    if scenarios.is_empty() {
        return Err(Exit::Config.error(format!("{}: no scenario rows", file.display())));
    }
    let map = map.unwrap_or_else(|| {
        let beside = file.with_extension("");
        if beside.extension().is_some_and(|e| e == "map") {
            beside
        } else {
            file.with_file_name(&scenarios[0].map)
        }
    });
    let grid = bvip_grid::movingai::load(&map)
        .context(Exit::Config)
        .with_context(|| format!("the map of {}", file.display()))?;
    let reports = run_scenarios(&grid, &scenarios, every);
    let mismatches: usize = reports.iter().map(|r| r.mismatches).sum();
    let solved: usize = reports.iter().map(|r| r.solved).sum();
    let time_ms: f64 = reports.iter().map(|r| r.time_ms).sum();
    if json {
        let out = serde_json::json!({
            "scen": file.display().to_string(), "map": map.display().to_string(),
            "scenarios": solved, "solved": solved, "mismatches": mismatches, "time_ms": time_ms, "buckets": reports,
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
        for r in &reports {
            for m in &r.mismatched {
                let found = m
                    .found
                    .map_or_else(|| "no path".to_owned(), |f| format!("{f:.6}"));
                println!(
                    "  mismatch: bucket {} start {:?} goal {:?}: expected {} (± {}), found {found}",
                    r.bucket, m.start, m.goal, m.expected, m.tolerance
                );
            }
        }
    }
    if mismatches > 0 {
        return Err(Exit::CheckFailed.error(format!(
            "{mismatches} of {solved} lengths differ from the optimum"
        )));
    }
    Ok(())
}
