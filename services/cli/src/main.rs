//! `bvip`: the project's command-line tool.
//!
//! - `bvip router`: a Zenoh router in-process, so local runs need nothing else installed.
//! - `bvip topics`: live services (liveliness) and the topics seen, with their rates.
//! - `bvip echo <topic>`: any bvip topic decoded and printed as JSON, one line per message.
//! - `bvip pub <topic> <json>`: a message given as JSON, published once or at a rate.
//! - `bvip call <service> [json]`: a query service asked, its reply printed as JSON.
//! - `bvip sim people` / `bvip sim dataset`: the simulated volunteers and the paper's data protocols.
//! - `bvip plan scen`: Dijkstra on a MovingAI benchmark, checked against its optimal lengths.
//! - `bvip record FILE.mcap` / `bvip view`: every topic and its Foxglove scene, to a file or served
//!   live to Foxglove; `bvip plot`: a recording's figures.
//! - `bvip up`: the whole guiding loop, every service as its own process, with a simulated person.
//! - `bvip guide` / `bvip alive`: guide through services already running; check who is alive.
//! - `bvip config`: the services' effective configuration, each value with its source.
//!
//! Each kind of ending has its own exit status ([`bvip_cli::exit`]).

mod call;
mod config;
mod echo;
mod estop;
mod evaluate;
mod fleet;
mod guide;
mod plan;
mod publish;
mod record;
mod router;
mod sim;
mod soak_loop;
mod topics;
mod up;
mod view;
mod watch;

use std::process::ExitCode;

use anyhow::Context;
use bvip_cli::exit::{self, Exit};
use clap::{Parser, Subcommand};

/// The bvip guide's command-line tool: the whole guiding loop with a simulated person (`up`), guiding
/// through running services (`guide`), a router, the bus's topics, messages and services, the
/// simulation, the planner's benchmarks and the effective configuration.
#[derive(Debug, Parser)]
#[command(name = "bvip", version, after_help = exit::HELP)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a Zenoh router in this process (listens on tcp/127.0.0.1:7447 unless --listen says otherwise).
    Router(router::RouterArgs),
    /// List the live services and the topics seen, with their rates.
    Topics(topics::TopicsArgs),
    /// Print every message of a topic as one line of JSON.
    Echo(echo::EchoArgs),
    /// Publish a message given as JSON.
    Pub(publish::PubArgs),
    /// Record every topic (or those named) into an MCAP file until Ctrl-C or --duration.
    Record(record::RecordArgs),
    /// Serve every topic (or those named) and the scene drawn from them live to Foxglove, over its
    /// WebSocket protocol, until Ctrl-C.
    View(view::ViewArgs),
    /// Draw a recorded simulated run as PNGs: the Fig. 5 panel, the leash, the timing, the paths.
    Plot(PlotArgs),
    /// Engage the e-stop and hold it (republished while this runs), or release it with `--reset`.
    Estop(estop::EstopArgs),
    /// Query a service (e.g. srv/map) with a JSON request and print the reply as JSON.
    Call(call::CallArgs),
    /// Plan a path on a map file (`--map --from --to`, JSON out), or run MovingAI benchmarks (`scen`).
    Plan(plan::PlanArgs),
    /// The simulation: simulated people and the paper's data-collection protocols.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// The whole guiding loop: a router and the five services as processes guide a simulated person
    /// to a goal, live progress, a summary at the end.
    Up(up::UpArgs),
    /// The whole loop for an hour (or --minutes): the person guided round a loop, people taking
    /// turns, each process's memory and CPU, message rates and control latency sampled every minute,
    /// and the verdict on memory growth and latency drift.
    Soak(soak_loop::SoakArgs),
    /// Guide the simulated person to a goal through services already running (docker compose, a robot
    /// and a laptop): live progress and the same summary as `up`.
    Guide(guide::GuideArgs),
    /// Guided walks over a grid of people x routes x conditions, the whole loop in process on simulated
    /// time on every core: walks.csv, walks.json and report.md.
    Eval(evaluate::EvalArgs),
    /// Print the live services; fail when a named one is not alive (a container healthcheck).
    Alive(guide::AliveArgs),
    /// Print the services' effective configuration (defaults < file < environment < flags), each
    /// value with where it came from; fail on a setting a service would refuse.
    Config(config::ConfigArgs),
}

/// Flags of `bvip plot`.
#[derive(Debug, clap::Args)]
struct PlotArgs {
    /// The MCAP recording (`bvip up --record`, `bvip record`).
    recording: std::path::PathBuf,
    /// Folder to write the PNGs into (made if missing).
    #[arg(long, default_value = "plots", value_name = "DIR")]
    out: std::path::PathBuf,
}

/// Settings of the tools: only `[bus]` and `[node]` apply, so the tools' own table is empty.
#[derive(Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ToolSettings {}

/// Name of the tools' config table and their liveliness identity when they run a node.
const TOOL: &str = "cli";

fn main() -> ExitCode {
    // Usage errors exit here with clap's status 2 (Exit::Usage); --help and --version with 0.
    let cli = Cli::parse();
    if matches!(cli.command, Command::Eval(_)) {
        // Each walk loads its models: one line per load would bury the progress bar.
        bvip_node::init_tracing_with("warn");
    } else {
        bvip_node::init_tracing();
    }
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("Error: cannot start the async runtime: {e}");
            return ExitCode::from(Exit::Failed.code());
        }
    };
    match runtime.block_on(run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:?}");
            ExitCode::from(Exit::of(&e).code())
        }
    }
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    let config = bvip_node::load_config::<ToolSettings>(TOOL, &cli.node).context(Exit::Config)?;
    match cli.command {
        Command::Router(args) => router::run(args, config).await,
        Command::Topics(args) => topics::run(args, &config.bus).await,
        Command::Echo(args) => echo::run(args, &config.bus).await,
        Command::Pub(args) => publish::run(args, &config.bus).await,
        Command::Estop(args) => estop::run(args, &config.bus).await,
        Command::Record(args) => record::run(args, &config.bus).await,
        Command::View(args) => view::run(args, &config.bus).await,
        Command::Call(args) => call::run(args, &config.bus).await,
        Command::Up(args) => up::run(args, &cli.node, &config.bus).await,
        Command::Soak(args) => soak_loop::run(args, &cli.node, &config.bus).await,
        Command::Guide(args) => guide::run(args, &config.bus).await,
        Command::Alive(args) => guide::alive(args, &config.bus).await,
        // Offline: the simulation, the planner's tools and the configuration need no bus.
        Command::Sim(command) => sim::run(command),
        Command::Config(args) => config::run(args, &cli.node),
        Command::Plot(args) => {
            for file in bvip_cli::plot::plot_run(&args.recording, &args.out)? {
                println!("{}", file.display());
            }
            Ok(())
        }
        Command::Eval(args) => evaluate::run(args),
        Command::Plan(args) => {
            let planner =
                bvip_node::load_config::<bvip_planner::Config>(bvip_planner::SERVICE, &cli.node)
                    .context(Exit::Config)?;
            plan::run(args, &planner.service)
        }
    }
}

/// A point given as `X,Y` in metres (`--from`, `--start`, `--goal`), with an error naming what is wrong.
fn parse_xy(s: &str) -> Result<(f64, f64), String> {
    let (x, y) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}`: expected X,Y in metres, e.g. 3.2,3.0"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{v}` in `{s}` is not a finite number of metres"))
    };
    Ok((parse(x)?, parse(y)?))
}

/// The key expression a topic argument names: a full key (`bvip/...`) as is, else relative to the robot.
fn resolve_key(keys: &bvip_bus::Keys, topic: &str) -> String {
    if topic.starts_with(&format!("{}/", bvip_bus::keys::ROOT)) {
        topic.to_owned()
    } else {
        format!("{}/{}", keys.prefix(), topic.trim_matches('/'))
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use clap::CommandFactory;

    /// Every argument of `command` and its subcommands has its own id and its own long flag (clap
    /// checks this only in debug builds; the suite runs release ones).
    fn assert_unique_arguments(command: &clap::Command, path: &str) {
        let mut ids = HashSet::new();
        let mut longs = HashSet::new();
        for arg in command.get_arguments() {
            assert!(
                ids.insert(arg.get_id().clone()),
                "{path}: argument id `{}` twice",
                arg.get_id()
            );
            if let Some(long) = arg.get_long() {
                assert!(longs.insert(long.to_owned()), "{path}: --{long} twice");
            }
        }
        for sub in command.get_subcommands() {
            assert_unique_arguments(sub, &format!("{path} {}", sub.get_name()));
        }
    }

    #[test]
    fn the_command_line_has_no_clashing_arguments() {
        assert_unique_arguments(&super::Cli::command(), "bvip");
    }
}
