//! `bvip-mapping`: serves the occupancy map and its inflated layers, localizes the robot and locates the
//! person from the leash and the torso tag.

use std::sync::Arc;

use anyhow::Context;
use bvip_bus::topics;
use bvip_mapping::locator::Locator;
use bvip_mapping::{Config, MapLayers, SERVICE, load_map, to_message};
use bvip_msgs::HeaderStamper;
use bvip_node::Runtime;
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

/// The map's layers, the locator and the stamp of the map replies.
struct Mapping {
    layers: Option<Arc<MapLayers>>,
    locator: Locator,
    map_stamper: HeaderStamper,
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
    let robot_id = node.bus().keys().robot_id().to_owned();
    let mut map_stamper = HeaderStamper::new(robot_id.clone(), "map");
    let mut rt = Runtime::new(node);
    let robot_out = rt.output(topics::ROBOT_STATE).await?;
    let human_out = rt.output(topics::HUMAN_STATE).await?;
    rt.serve(topics::MAP_SERVICE, |m: &mut Mapping, request, _| {
        let layers = m.layers.as_deref().ok_or_else(|| {
            "no map is loaded: start bvip-mapping with --map FILE or [mapping].map".to_string()
        })?;
        let grid = layers.layer(&request.layer).ok_or_else(|| {
            format!(
                "no layer `{}`: use occupancy, robot or person",
                request.layer
            )
        })?;
        Ok(to_message(grid, &layers.source, m.map_stamper.stamp()))
    })
    .await?;
    rt.on(topics::ROBOT_ODOM, move |m: &mut Mapping, odom, ctx| {
        let state = m.locator.on_odometry(&odom).context("odometry not used")?;
        ctx.put(&robot_out, state);
        Ok(())
    })
    .await?;
    rt.on(topics::LEASH_STATE, move |m: &mut Mapping, leash, ctx| {
        match m.locator.on_leash(&leash) {
            Ok(state) => ctx.put(&human_out, state),
            Err(e) => tracing::debug!(error = %e, "leash reading not used"),
        }
        Ok(())
    })
    .await?;
    rt.on(topics::TORSO_DETECTION, |m: &mut Mapping, torso, _| {
        if let Err(e) = m.locator.on_torso(&torso) {
            tracing::debug!(error = %e, "torso detection not used");
        }
        Ok(())
    })
    .await?;
    // Published once; late joiners ask `srv/map`.
    if let Some(l) = &layers {
        let map = rt.output(topics::MAP).await?;
        let message = to_message(&l.occupancy, &l.source, map_stamper.stamp());
        map.publish_now(&message).await?;
    }
    let mapping = Mapping {
        locator: Locator::new(settings, layers.clone(), &robot_id),
        layers,
        map_stamper,
    };
    rt.run(mapping).await
}
