//! The live view: Foxglove's WebSocket protocol served on a local port (Foxglove's SDK server), with
//! every contract topic (protobuf, the contract's descriptors as schemas) and the scene drawn from
//! them. `bvip view` taps a running system; `bvip up --view` and `bvip guide --view` serve the run.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context as _;
use bvip_bus::{Bus, BusConfig};
use foxglove::{
    ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServerHandle,
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::record::{Outputs, Tap};

/// Foxglove's default port, which its "Open connection" dialog proposes.
pub const DEFAULT_PORT: u16 = 8765;

/// Flags of `bvip view`.
#[derive(Debug, clap::Args)]
pub struct ViewArgs {
    /// Topics to serve, relative to the robot (`state/leash`, `status`: everything under it); none:
    /// every topic of the catalog and the whole scene.
    pub topics: Vec<String>,
    #[command(flatten)]
    pub at: ViewAt,
}

/// Where the live view listens.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct ViewAt {
    /// The port of the live view (0: any free port, printed).
    #[arg(long, default_value_t = DEFAULT_PORT, value_name = "PORT")]
    pub view_port: u16,
    /// The address the live view listens on: loopback by default; `0.0.0.0` serves other hosts too
    /// (the protocol has no authentication: only on a trusted network).
    #[arg(long, default_value = "127.0.0.1", value_name = "ADDR")]
    pub view_host: String,
}

/// Serves the live view until Ctrl-C.
pub async fn run(args: ViewArgs, config: &BusConfig) -> anyhow::Result<()> {
    let bus = Bus::open(config).await?;
    let outputs = Outputs {
        file: None,
        view: Some(args.at.clone()),
    };
    let tap = Tap::start(&bus, outputs, args.topics.clone()).await?;
    let progress = ProgressBar::new_spinner();
    progress.set_style(ProgressStyle::with_template(
        "{spinner} {elapsed:>4} {msg}",
    )?);
    progress.set_message(format!(
        "live view at ws://{}:{} (Foxglove: Open connection; Ctrl-C stops)",
        args.at.view_host,
        tap.view_port().unwrap_or(args.at.view_port)
    ));
    progress.enable_steady_tick(Duration::from_millis(200));
    bvip_node::shutdown_signal().await;
    progress.finish_and_clear();
    let stats = tap.stop().await?;
    eprintln!("served {} messages", stats.view_messages);
    bus.close().await?;
    Ok(())
}

/// A running WebSocket server and its channels, one per contract key or scene topic.
pub struct LiveView {
    context: Arc<Context>,
    server: WebSocketServerHandle,
    channels: HashMap<String, Arc<RawChannel>>,
    /// The last message of the channels that change rarely (the map, the path), resent whenever a
    /// viewer subscribes to a channel after it was published: the protocol keeps nothing.
    latched: HashMap<String, (Vec<u8>, u64)>,
    /// Set by the server when a viewer subscribed.
    subscribed: Arc<AtomicBool>,
    logged: u64,
}

/// Raises a flag when a viewer subscribes to a channel (called on the server's task).
struct OnSubscribe(Arc<AtomicBool>);

impl foxglove::websocket::ServerListener for OnSubscribe {
    fn on_subscribe(
        &self,
        _client: foxglove::websocket::Client,
        _channel: foxglove::websocket::ChannelView,
    ) {
        self.0.store(true, Ordering::Relaxed);
    }
}

impl LiveView {
    /// Starts the server at `at`, named after the robot.
    pub async fn start(at: &ViewAt, robot_id: &str) -> anyhow::Result<Self> {
        let context = Context::new();
        let subscribed = Arc::new(AtomicBool::new(false));
        let server = foxglove::WebSocketServer::new()
            .name(format!("bvip {robot_id}"))
            .listener(Arc::new(OnSubscribe(subscribed.clone())))
            .bind(at.view_host.clone(), at.view_port)
            .context(&context)
            .start()
            .await
            .with_context(|| {
                format!(
                    "cannot serve the live view on {}:{}",
                    at.view_host, at.view_port
                )
            })?;
        Ok(Self {
            context,
            server,
            channels: HashMap::new(),
            latched: HashMap::new(),
            subscribed,
            logged: 0,
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.server.port()
    }

    /// Messages logged so far (each sent to the viewers subscribed to its channel, if any).
    pub fn logged(&self) -> u64 {
        self.logged
    }

    /// Logs `payload` on the channel `key` (created with `schema` on first use) at `log_time_ns`;
    /// `latch` keeps it to resend to late viewers.
    pub fn log(
        &mut self,
        key: &str,
        schema: impl FnOnce() -> Schema,
        payload: &[u8],
        log_time_ns: u64,
        latch: bool,
    ) -> anyhow::Result<()> {
        let channel = match self.channels.get(key) {
            Some(c) => c,
            None => {
                let channel = ChannelBuilder::new(key)
                    .context(&self.context)
                    .message_encoding("protobuf")
                    .schema(schema())
                    .build_raw()
                    .with_context(|| format!("cannot open the live view's channel `{key}`"))?;
                self.channels.entry(key.to_owned()).or_insert(channel)
            }
        };
        channel.log_with_meta(payload, PartialMetadata::with_log_time(log_time_ns));
        self.logged += 1;
        if latch {
            self.latched
                .insert(key.to_owned(), (payload.to_vec(), log_time_ns));
        }
        // On the next message after a subscription, when the server has it in place.
        if self.subscribed.swap(false, Ordering::Relaxed) {
            for (key, (payload, log_time_ns)) in &self.latched {
                if let Some(c) = self.channels.get(key) {
                    c.log_with_meta(payload, PartialMetadata::with_log_time(*log_time_ns));
                }
            }
        }
        Ok(())
    }

    /// Stops the server, closing its connections.
    pub async fn stop(self) {
        self.server.stop().wait().await;
    }
}
