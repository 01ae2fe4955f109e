//! `bvip-predictor`: Runs the Human Motion Predictor (HMP) and the Robot Dynamics Model (RDM) on ONNX models and publishes their forecasts.

use clap::Parser;

/// Runs the Human Motion Predictor (HMP) and the Robot Dynamics Model (RDM) on ONNX models and publishes their forecasts.
#[derive(Debug, Parser)]
#[command(name = "bvip-predictor", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, _config) = bvip_node::start::<bvip_predictor::Config>(
        bvip_predictor::SERVICE,
        env!("CARGO_PKG_VERSION"),
        &cli.node,
    )
    .await?;
    node.run_until_shutdown().await
}
