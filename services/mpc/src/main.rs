//! `bvip-mpc`: the human and robot motion planners every control period. Subscribes to the waypoints,
//! the person, the robot, the leash and the map (fetched from `srv/map` at start); publishes
//! `cmd/velocity` and `cmd/leash` with the planned horizons, and `status/mpc`. A period runs as soon as
//! a fresh sensor sample has come in (`schedule::PeriodTrigger`, kept by the core). The planners live in the library;
//! this file only wires them to the bus.

use std::time::{Duration, Instant};

use anyhow::Context;
use bvip_bus::topics;
use bvip_mpc::service::MpcCore;
use bvip_mpc::{Config, SERVICE};
use bvip_msgs::HeaderStamper;
use clap::Parser;

/// Model predictive control: the human motion planner (tension, leash length and angle) and the robot
/// motion planner (velocity commands) on the learned HMP and RDM, solved with Clarabel.
#[derive(Debug, Parser)]
#[command(name = "bvip-mpc", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
    /// Folder of the ONNX models and sidecars; overrides [mpc.models].dir.
    #[arg(long, value_name = "DIR")]
    models: Option<std::path::PathBuf>,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, config) =
        bvip_node::start::<Config>(SERVICE, env!("CARGO_PKG_VERSION"), &cli.node).await?;
    let mut settings = config.service;
    settings.models.dir = cli.models.unwrap_or(settings.models.dir);
    settings.validate()?;
    let core = MpcCore::new(settings).context("loading the models")?;
    let result = tokio::select! {
        r = run(node.bus().clone(), core) => r,
        _ = bvip_node::shutdown_signal() => Ok(()),
    };
    node.stop().await?;
    result
}

async fn run(bus: std::sync::Arc<bvip_bus::Bus>, mut core: MpcCore) -> anyhow::Result<()> {
    let waypoints = bus.subscriber(topics::WAYPOINTS).await?;
    let people = bus.subscriber(topics::HUMAN_STATE).await?;
    let robots = bus.subscriber(topics::ROBOT_STATE).await?;
    let leashes = bus.subscriber(topics::LEASH_STATE).await?;
    let maps = bus.subscriber(topics::MAP).await?;
    let velocity_out = bus.publisher(topics::VELOCITY_COMMAND).await?;
    let leash_out = bus.publisher(topics::LEASH_COMMAND).await?;
    let status_out = bus.publisher(topics::MPC_STATUS).await?;
    let robot_id = bus.keys().robot_id().to_owned();
    let mut velocity_stamper = HeaderStamper::new(robot_id.clone(), "base_link");
    let mut leash_stamper = HeaderStamper::new(robot_id.clone(), "leash");
    let mut status_stamper = HeaderStamper::new(robot_id, "");
    let mut fetched = tokio::spawn(bvip_node::fetch_map(bus.clone()));
    let mut map_pending = true;
    let epoch = Instant::now();
    let now_s = || epoch.elapsed().as_secs_f64();
    let mut last_outcome = bvip_msgs::MpcOutcome::Unspecified;
    loop {
        let deadline_s = core.period_deadline_s();
        let deadline = tokio::time::Instant::from_std(epoch) + Duration::from_secs_f64(deadline_s);
        let outcome: anyhow::Result<()> = tokio::select! {
            r = &mut fetched, if map_pending => {
                map_pending = false;
                match r {
                    Ok(Ok(map)) => core.on_map(&map).map_err(Into::into),
                    Ok(Err(e)) => Err(e.context("fetching the map")),
                    Err(e) => Err(anyhow::anyhow!("map fetch task: {e}")),
                }
            }
            r = maps.recv() => core.on_map(&r?.message).map_err(Into::into),
            r = waypoints.recv() => core.on_waypoints(&r?.message, now_s()).map_err(Into::into),
            r = people.recv() => core.on_human(&r?.message, now_s()).map_err(Into::into),
            r = robots.recv() => core.on_robot(&r?.message, now_s()).map_err(Into::into),
            r = leashes.recv() => core.on_leash(&r?.message, now_s()).map_err(Into::into),
            _ = tokio::time::sleep_until(deadline), if deadline_s > 0.0 => Ok(()),
        };
        if let Err(e) = outcome {
            tracing::warn!(error = %e, "mpc");
        }
        // Everything already received goes in before a period: a period that takes longer than the
        // samples' interval must not let a backlog build up (the states would go stale in the queue).
        if let Err(e) = drain(&mut core, now_s(), &waypoints, &people, &robots, &leashes) {
            tracing::warn!(error = %e, "mpc");
        }
        if core.period_due(now_s()) {
            let outcome: anyhow::Result<()> = async {
                // Both planners take milliseconds: tell the runtime this worker is busy.
                let mut period = tokio::task::block_in_place(|| core.step(now_s()));
                let outcome = period.status.outcome();
                if outcome != last_outcome {
                    tracing::info!(
                        outcome = outcome.as_str_name(),
                        detail = %period.status.detail,
                        "mpc outcome changed"
                    );
                    last_outcome = outcome;
                }
                let mut header = velocity_stamper.stamp();
                header.source_stamp_ns = period.source_stamp_ns;
                period.velocity.header = Some(header);
                let mut header = leash_stamper.stamp();
                header.source_stamp_ns = period.source_stamp_ns;
                period.leash.header = Some(header);
                period.status.header = Some(status_stamper.stamp());
                velocity_out
                    .put(&period.velocity)
                    .await
                    .context("publish the velocity command")?;
                leash_out
                    .put(&period.leash)
                    .await
                    .context("publish the leash command")?;
                status_out
                    .put(&period.status)
                    .await
                    .context("publish the mpc status")?;
                // The next period's linearisation, now that the commands are out: the period then
                // only solves on its fresh sample, which keeps the control loop's latency short.
                tokio::task::block_in_place(|| core.prepare(now_s()));
                Ok(())
            }
            .await;
            if let Err(e) = outcome {
                tracing::warn!(error = %e, "mpc");
            }
        }
    }
}

/// Takes every message already waiting on the input topics, newest last.
fn drain(
    core: &mut MpcCore,
    now_s: f64,
    waypoints: &bvip_bus::Subscriber<bvip_msgs::Waypoints>,
    people: &bvip_bus::Subscriber<bvip_msgs::HumanState>,
    robots: &bvip_bus::Subscriber<bvip_msgs::RobotState>,
    leashes: &bvip_bus::Subscriber<bvip_msgs::LeashState>,
) -> anyhow::Result<()> {
    let mut errors = Vec::new();
    while let Some(r) = waypoints.try_recv()? {
        errors.extend(core.on_waypoints(&r.message, now_s).err());
    }
    while let Some(r) = people.try_recv()? {
        errors.extend(core.on_human(&r.message, now_s).err());
    }
    while let Some(r) = robots.try_recv()? {
        errors.extend(core.on_robot(&r.message, now_s).err());
    }
    while let Some(r) = leashes.try_recv()? {
        errors.extend(core.on_leash(&r.message, now_s).err());
    }
    match errors.pop() {
        Some(e) => Err(e.into()),
        None => Ok(()),
    }
}
