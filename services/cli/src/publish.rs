//! `bvip pub`: publish a message written as JSON.

use std::time::Duration;

use anyhow::Context;
use bvip_bus::{Bus, BusConfig};
use bvip_cli::JsonCodec;
use bvip_msgs::HeaderStamper;
use zenoh::bytes::{Encoding, ZBytes};

/// Flags of `bvip pub`.
#[derive(Debug, clap::Args)]
pub struct PubArgs {
    /// Topic relative to the robot (`goal`, `cmd/estop`) or a full key (`bvip/guide1/goal`).
    pub topic: String,
    /// The message as JSON (protobuf JSON mapping; proto field names). A missing `header` is filled in.
    pub json: String,
    /// Message type when the catalog does not know the topic, e.g. `bvip.v1.Goal`.
    #[arg(long = "type", value_name = "FULL_NAME")]
    pub message_type: Option<String>,
    /// How many times to publish.
    #[arg(long, short = 'n', default_value_t = 1)]
    pub count: u64,
    /// Messages per second when publishing more than once.
    #[arg(long, default_value_t = 10.0)]
    pub rate: f64,
    /// Seconds to wait for a subscriber before the first message (0: publish at once).
    #[arg(long, default_value_t = 2.0, value_name = "SECONDS")]
    pub wait: f64,
    /// The sender named in the filled-in header: on a command, the commander the gateway follows (one
    /// at a time). Default: `bvip-pub/<this session's Zenoh id>`, a commander of its own.
    #[arg(long, value_name = "ID")]
    pub commander: Option<String>,
}

/// Publishes and exits.
pub async fn run(args: PubArgs, config: &BusConfig) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.rate.is_finite() && args.rate > 0.0,
        "--rate must be a positive number, got {}",
        args.rate
    );
    let codec = JsonCodec::new()?;
    let bus = Bus::open(config).await?;
    let key = crate::resolve_key(bus.keys(), &args.topic);
    let message_type = match args.message_type.clone() {
        Some(t) => t,
        None => codec
            .message_type("", bus.keys().relative(&key))
            .with_context(|| format!("no known message type for `{key}`: pass --type"))?,
    };
    let sender = args
        .commander
        .clone()
        .unwrap_or_else(|| format!("bvip-pub/{}", bus.session().zid()));
    let mut stamper = HeaderStamper::new(bus.keys().robot_id(), "").with_sender(sender);
    // Check the JSON once before touching the bus, so a typo fails fast.
    codec.from_json(&message_type, &args.json, None)?;

    // Sent as the system sends the topic: the e-stop at the real-time priority, never dropped.
    let qos = bus
        .keys()
        .relative(&key)
        .and_then(|relative| {
            bvip_bus::CatalogEntry::find(&bvip_bus::catalog(), relative).map(|e| e.qos)
        })
        .unwrap_or(bvip_bus::TopicQos::Control);
    let publisher = bus
        .raw_publisher(
            key.clone(),
            Encoding::APPLICATION_PROTOBUF.with_schema(message_type.clone()),
            qos,
        )
        .await
        .with_context(|| format!("cannot publish on `{key}`"))?;
    wait_for_subscriber(&publisher, Duration::from_secs_f64(args.wait.max(0.0))).await;

    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / args.rate));
    let shutdown = bvip_node::shutdown_signal();
    tokio::pin!(shutdown);
    let mut sent = 0u64;
    while sent < args.count {
        tokio::select! {
            _ = tick.tick() => {}
            _ = &mut shutdown => break,
        }
        let header = stamper.stamp();
        let payload = codec.from_json(&message_type, &args.json, Some(&header))?;
        publisher
            .put(ZBytes::from(payload))
            .await
            .map_err(|e| anyhow::anyhow!("publishing on `{key}` failed: {e}"))?;
        sent += 1;
    }
    tracing::info!(%key, count = sent, "published");
    drop(publisher);
    bus.close().await?;
    Ok(())
}

/// Waits until some subscriber matches the publisher, at most `limit`.
async fn wait_for_subscriber(publisher: &zenoh::pubsub::Publisher<'_>, limit: Duration) {
    let deadline = tokio::time::Instant::now() + limit;
    while tokio::time::Instant::now() < deadline {
        if publisher
            .matching_status()
            .await
            .is_ok_and(|s| s.matching())
        {
            return;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    if !limit.is_zero() {
        tracing::warn!("no subscriber matched within {limit:?}; publishing anyway");
    }
}
