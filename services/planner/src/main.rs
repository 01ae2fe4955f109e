//! `bvip-planner`: the global path planning service. Gets the map from the mapping service (a query,
//! then map updates), plans from the person's position to each goal (Dijkstra → LOPS → WRPS → spline),
//! publishes the path when it changes and the person's waypoints at the control rate, and answers
//! `srv/plan` queries. The algorithms live in the library; this file only wires them to the bus.

use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use bvip_bus::{Bus, topics};
use bvip_msgs::{self as msgs, HeaderStamper};
use bvip_planner::service::PlannerCore;
use bvip_planner::{Config, SERVICE};
use clap::Parser;
use tokio::sync::mpsc;

/// Global path planning: Dijkstra on the grid, LOPS/WRPS smoothing, spline interpolation (IPS) and the
/// speed-adaptive waypoint selector.
#[derive(Debug, Parser)]
#[command(name = "bvip-planner", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, config) =
        bvip_node::start::<Config>(SERVICE, env!("CARGO_PKG_VERSION"), &cli.node).await?;
    let settings = config.service;
    settings
        .validate()
        .map_err(|e| anyhow::anyhow!("planner: {e}"))?;
    let bus = node.bus().clone();
    let (map_tx, map_rx) = mpsc::channel(1);
    let fetch = tokio::spawn(fetch_map(bus.clone(), map_tx));
    let result = tokio::select! {
        r = run(bus, settings, map_rx) => r,
        _ = bvip_node::shutdown_signal() => Ok(()),
    };
    fetch.abort();
    node.stop().await?;
    result
}

/// Sends the map once the mapping service answers (late joiners get it this way).
async fn fetch_map(bus: Arc<Bus>, out: mpsc::Sender<msgs::OccupancyGrid>) -> anyhow::Result<()> {
    let map = bvip_node::fetch_map(bus).await?;
    out.send(map).await.ok();
    Ok(())
}

async fn run(
    bus: Arc<Bus>,
    settings: Config,
    mut fetched: mpsc::Receiver<msgs::OccupancyGrid>,
) -> anyhow::Result<()> {
    let maps = bus.subscriber(topics::MAP).await?;
    let goals = bus.subscriber(topics::GOAL).await?;
    let people = bus.subscriber(topics::HUMAN_STATE).await?;
    let forecasts = bus.subscriber(topics::HUMAN_FORECAST).await?;
    let requests = bus.queryable(topics::PLAN_SERVICE).await?;
    let path_out = bus.publisher(topics::PATH).await?;
    let waypoints_out = bus.publisher(topics::WAYPOINTS).await?;
    let robot_id = bus.keys().robot_id().to_owned();
    let mut path_stamper = HeaderStamper::new(robot_id.clone(), "map");
    let mut waypoint_stamper = HeaderStamper::new(robot_id.clone(), "map");
    let mut reply_stamper = HeaderStamper::new(robot_id, "map");
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / settings.waypoint_rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut core = PlannerCore::new(settings);
    let epoch = std::time::Instant::now();
    let now_s = || epoch.elapsed().as_secs_f64();
    loop {
        let outcome = tokio::select! {
            Some(map) = fetched.recv() => core.on_map(&map).map(|()| tracing::info!(
                width = map.width, height = map.height, source = %map.source, "map received")),
            r = maps.recv() => core.on_map(&r?.message),
            r = goals.recv() => {
                let goal = r?.message;
                tracing::info!(goal_id = %goal.goal_id, "new goal");
                core.on_goal(&goal)
            }
            r = people.recv() => core.on_person(&r?.message),
            r = forecasts.recv() => core.on_forecast(&r?.message, now_s()),
            r = requests.recv() => {
                let request = r?;
                let mut answer = core.answer(&request.message);
                answer.header = Some(reply_stamper.stamp());
                if let Err(e) = request.reply(&answer).await {
                    tracing::warn!(error = %e, "plan reply not sent");
                }
                Ok(())
            }
            _ = tick.tick() => match core.waypoints(now_s()) {
                Some(Ok(mut w)) => {
                    w.header = Some(waypoint_stamper.stamp());
                    waypoints_out.put(&w).await.context("publish waypoints")?;
                    Ok(())
                }
                Some(Err(e)) => Err(e),
                None => Ok(()),
            },
        };
        if let Err(e) = outcome {
            tracing::warn!(error = %e, "planner");
        }
        if let Some(mut path) = core.take_path() {
            path.header = Some(path_stamper.stamp());
            tracing::info!(
                length_m = path.length_m,
                samples = path.samples.len(),
                "new path"
            );
            path_out.put(&path).await.context("publish the path")?;
        }
    }
}
