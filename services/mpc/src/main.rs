//! `bvip-mpc`: Model predictive control: the human motion planner (tension, leash length and angle) and the robot motion planner (velocity commands).

use clap::Parser;

/// Model predictive control: the human motion planner (tension, leash length and angle) and the robot motion planner (velocity commands).
#[derive(Debug, Parser)]
#[command(name = "bvip-mpc", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, _config) = bvip_node::start::<bvip_mpc::Config>(
        bvip_mpc::SERVICE,
        env!("CARGO_PKG_VERSION"),
        &cli.node,
    )
    .await?;
    node.run_until_shutdown().await
}
