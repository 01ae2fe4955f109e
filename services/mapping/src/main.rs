//! `bvip-mapping`: serves the occupancy map and its inflated layers, localizes the robot and locates the
//! person from the leash and the torso tag.

use std::sync::Arc;

use anyhow::Context;
use bvip_bus::{Bus, topics};
use bvip_mapping::locator::Locator;
use bvip_mapping::{Config, MapLayers, SERVICE, load_map, to_message};
use bvip_msgs::HeaderStamper;
use clap::Parser;

/// Serves the occupancy map, localizes the robot and locates the person (x_h = x_r + l e_l).
#[derive(Debug, Parser)]
#[command(name = "bvip-mapping", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
    /// Map file (ROS .yaml or MovingAI .map); overrides [mapping].map.
    #[arg(long, value_name = "FILE")]
    map: Option<std::path::PathBuf>,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, config) =
        bvip_node::start::<Config>(SERVICE, env!("CARGO_PKG_VERSION"), &cli.node).await?;
    let mut settings = config.service;
    if cli.map.is_some() {
        settings.map = cli.map;
    }
    let layers = match &settings.map {
        Some(path) => {
            let grid =
                load_map(path).with_context(|| "mapping: cannot load the map".to_string())?;
            tracing::info!(map = %path.display(), width = grid.width(), height = grid.height(), "map loaded");
            Some(Arc::new(MapLayers::new(
                grid,
                path.display().to_string(),
                settings.robot_radius_m,
                settings.person_radius_m,
            )))
        }
        None => {
            tracing::warn!(
                "no map configured ([mapping].map or --map): serving states without a map"
            );
            None
        }
    };
    let bus = node.bus().clone();
    let server = tokio::spawn(serve_map(bus.clone(), layers.clone()));
    let locator = tokio::spawn(localize(bus.clone(), settings, layers));
    let result = tokio::select! {
        r = server => r.context("map server task")?,
        r = locator => r.context("locator task")?,
        _ = bvip_node::shutdown_signal() => Ok(()),
    };
    node.stop().await?;
    result
}

/// Publishes the map once and answers `srv/map` queries for its layers.
async fn serve_map(bus: Arc<Bus>, layers: Option<Arc<MapLayers>>) -> anyhow::Result<()> {
    let queryable = bus.queryable(topics::MAP_SERVICE).await?;
    let mut stamper = HeaderStamper::new(bus.keys().robot_id(), "map");
    if let Some(l) = &layers {
        let publisher = bus.publisher(topics::MAP).await?;
        publisher
            .put(&to_message(&l.occupancy, &l.source, stamper.stamp()))
            .await?;
    }
    loop {
        let request = queryable.recv().await?;
        let layer = request.message.layer.clone();
        let answer = match layers.as_deref() {
            None => Err(
                "no map is loaded: start bvip-mapping with --map FILE or [mapping].map".to_string(),
            ),
            Some(l) => l
                .layer(&layer)
                .map(|g| to_message(g, &l.source, stamper.stamp()))
                .ok_or_else(|| format!("no layer `{layer}`: use occupancy, robot or person")),
        };
        let sent = match answer {
            Ok(grid) => request.reply(&grid).await,
            Err(text) => request.reply_error(&text).await,
        };
        if let Err(e) = sent {
            tracing::warn!(error = %e, "map reply not sent");
        }
    }
}

/// Turns odometry, leash and torso messages into the robot's and the person's states.
async fn localize(
    bus: Arc<Bus>,
    settings: Config,
    layers: Option<Arc<MapLayers>>,
) -> anyhow::Result<()> {
    let odom = bus.subscriber(topics::ROBOT_ODOM).await?;
    let leash = bus.subscriber(topics::LEASH_STATE).await?;
    let torso = bus.subscriber(topics::TORSO_DETECTION).await?;
    let robot_out = bus.publisher(topics::ROBOT_STATE).await?;
    let human_out = bus.publisher(topics::HUMAN_STATE).await?;
    let mut locator = Locator::new(settings, layers, bus.keys().robot_id());
    loop {
        tokio::select! {
            r = odom.recv() => match locator.on_odometry(&r?.message) {
                Ok(state) => robot_out.put(&state).await?,
                Err(e) => tracing::warn!(error = %e, "odometry not used"),
            },
            r = leash.recv() => match locator.on_leash(&r?.message) {
                Ok(state) => human_out.put(&state).await?,
                Err(e) => tracing::debug!(error = %e, "leash reading not used"),
            },
            r = torso.recv() => if let Err(e) = locator.on_torso(&r?.message) {
                tracing::debug!(error = %e, "torso detection not used");
            },
        }
    }
}
