//! `bvip-gateway`: The only service on the robot: drives the quadruped and the leash motor and is the last line of safety.

use clap::Parser;

/// The only service on the robot: drives the quadruped and the leash motor and is the last line of safety.
#[derive(Debug, Parser)]
#[command(name = "bvip-gateway", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, _config) = bvip_node::start::<bvip_gateway::Config>(
        bvip_gateway::SERVICE,
        env!("CARGO_PKG_VERSION"),
        &cli.node,
    )
    .await?;
    node.run_until_shutdown().await
}
