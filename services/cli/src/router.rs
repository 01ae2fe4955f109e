//! `bvip router`: a Zenoh router in this process.

use bvip_bus::{Mode, config::DEFAULT_ROUTER_ENDPOINT};
use bvip_node::NodeConfig;

/// Flags of `bvip router` (the common --listen, --connect, --tls and --zenoh-config apply).
#[derive(Debug, clap::Args)]
pub struct RouterArgs {
    /// Enforce the access control (bus.access_control; needs --tls): each role's certificate may publish
    /// only its own topics (only the mpc's commands the robot), serve its own services and ask those it
    /// needs; anything else is denied.
    #[arg(long)]
    pub access_control: bool,
}

/// Runs the router until Ctrl-C or SIGTERM.
pub async fn run<S>(args: RouterArgs, mut config: NodeConfig<S>) -> anyhow::Result<()> {
    let bus = &mut config.bus;
    if args.access_control {
        bus.access_control.enabled = true;
    }
    if bus.mode.is_none() {
        bus.mode = Some(Mode::Router);
    }
    if bus.listen.is_none() {
        bus.listen = Some(vec![DEFAULT_ROUTER_ENDPOINT.to_owned()]);
    }
    if bus.connect.is_none() {
        bus.connect = Some(Vec::new());
    }
    let listen = bus.listen.clone().unwrap_or_default().join(",");
    let node = bvip_node::Node::start("router", env!("CARGO_PKG_VERSION"), &config).await?;
    tracing::info!(%listen, "router running; Ctrl-C to stop");
    node.run_until_shutdown().await
}
