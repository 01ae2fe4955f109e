//! `bvip-mapping`: Serves the occupancy map, inflates it, localizes the robot and locates the person (x_h = x_r + l e_l).

use clap::Parser;

/// Serves the occupancy map, inflates it, localizes the robot and locates the person (x_h = x_r + l e_l).
#[derive(Debug, Parser)]
#[command(name = "bvip-mapping", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, _config) = bvip_node::start::<bvip_mapping::Config>(
        bvip_mapping::SERVICE,
        env!("CARGO_PKG_VERSION"),
        &cli.node,
    )
    .await?;
    node.run_until_shutdown().await
}
