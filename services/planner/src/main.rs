//! `bvip-planner`: Global path planning: Dijkstra on the grid, LOPS/WRPS smoothing, spline interpolation (IPS) and the speed-adaptive waypoint selector.

use clap::Parser;

/// Global path planning: Dijkstra on the grid, LOPS/WRPS smoothing, spline interpolation (IPS) and the speed-adaptive waypoint selector.
#[derive(Debug, Parser)]
#[command(name = "bvip-planner", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, _config) = bvip_node::start::<bvip_planner::Config>(
        bvip_planner::SERVICE,
        env!("CARGO_PKG_VERSION"),
        &cli.node,
    )
    .await?;
    node.run_until_shutdown().await
}
