//! `bvip guide`: guides the simulated person to a goal through services that are already running
//! (`docker compose up`, a robot and a laptop): waits for the five services on the bus, sends the goal,
//! shows the run live and prints the same summary as `bvip up`. Exit status 5 when the person did not
//! reach the goal, 130 when interrupted.
//!
//! Every number it reports comes from the simulation and is simulated.

use std::time::Duration;

use bvip_bus::BusConfig;
use bvip_cli::exit::Exit;

use crate::parse_xy;
use crate::watch::{RunArgs, open_bus_retrying, report, wait_for_services, watch};
use bvip_cli::DEFAULT_GOAL;

/// Flags of `bvip guide` (the common --connect, --mode and --config say where the bus is).
#[derive(Debug, clap::Args)]
pub struct GuideArgs {
    /// Where to guide the person, m [default: the default map's goal, 17.5,5.0].
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, allow_hyphen_values = true)]
    pub goal: Option<(f64, f64)>,
    /// How long to wait for the router and the five services, s.
    #[arg(long, default_value_t = 120.0, value_name = "SECONDS")]
    pub wait: f64,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Runs `bvip guide`.
pub async fn run(args: GuideArgs, bus_config: &BusConfig) -> anyhow::Result<()> {
    if !(args.wait.is_finite() && args.wait > 0.0) {
        return Err(Exit::Config.error(format!(
            "--wait must be a positive number, not {}",
            args.wait
        )));
    }
    let wait = Duration::from_secs_f64(args.wait);
    let run = args
        .run
        .run_to(args.goal.unwrap_or(DEFAULT_GOAL), "bvip guide")?;
    let bus = open_bus_retrying(bus_config, wait).await?;
    wait_for_services(&bus, wait, None).await?;
    eprintln!(
        "bvip guide: all five services are up; guiding to ({:.2}, {:.2})",
        run.goal.0, run.goal.1
    );
    let watched = watch(&bus, &run, None).await;
    bus.close().await?;
    report(&watched?, &run, "see the services' logs")
}

/// Flags of `bvip alive`.
#[derive(Debug, clap::Args)]
pub struct AliveArgs {
    /// Services that must be alive (e.g. mapping); none: only the router must answer.
    pub services: Vec<String>,
    /// How long to wait for the router, s.
    #[arg(long, default_value_t = 3.0, value_name = "SECONDS")]
    pub wait: f64,
}

/// Runs `bvip alive`: prints the services holding a liveliness token; fails when a named one does not
/// (a container healthcheck).
pub async fn alive(args: AliveArgs, bus_config: &BusConfig) -> anyhow::Result<()> {
    if !(args.wait.is_finite() && args.wait > 0.0) {
        return Err(Exit::Config.error("--wait must be a positive number of seconds"));
    }
    let bus = open_bus_retrying(bus_config, Duration::from_secs_f64(args.wait)).await?;
    let alive = bus.alive_services(Duration::from_millis(500)).await;
    bus.close().await?;
    let alive = alive?;
    println!("{}", alive.join(" "));
    let missing: Vec<&String> = args
        .services
        .iter()
        .filter(|s| !alive.contains(s))
        .collect();
    if !missing.is_empty() {
        return Err(Exit::CheckFailed.error(format!("not alive: {missing:?}")));
    }
    Ok(())
}
