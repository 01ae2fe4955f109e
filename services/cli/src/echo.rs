//! `bvip echo`: any bvip topic as JSON lines.

use std::io::Write;
use std::time::Duration;

use anyhow::Context;
use bvip_bus::{Bus, BusConfig};
use bvip_cli::JsonCodec;

/// Flags of `bvip echo`.
#[derive(Debug, clap::Args)]
pub struct EchoArgs {
    /// Topic relative to the robot (`state/leash`, `heartbeat/*`) or a full key expression (`bvip/...`).
    pub topic: String,
    /// Exit after this many messages.
    #[arg(long, short = 'n')]
    pub count: Option<u64>,
    /// Exit after this many seconds.
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Print {"key", "type", "message"} objects instead of the bare message.
    #[arg(long)]
    pub envelope: bool,
}

/// Subscribes and prints until the count or duration is reached, or Ctrl-C.
pub async fn run(args: EchoArgs, config: &BusConfig) -> anyhow::Result<()> {
    let codec = JsonCodec::new()?;
    let bus = Bus::open(config).await?;
    let key = crate::resolve_key(bus.keys(), &args.topic);
    let subscriber = bus
        .session()
        .declare_subscriber(key.clone())
        .await
        .map_err(|e| anyhow::anyhow!("cannot subscribe to `{key}`: {e}"))?;
    tracing::info!(%key, "echoing");
    let deadline = args
        .duration
        .map(|s| tokio::time::Instant::now() + Duration::from_secs_f64(s.max(0.0)));
    let mut printed = 0u64;
    let stdout = std::io::stdout();
    while args.count.is_none_or(|n| printed < n) {
        let next = subscriber.recv_async();
        let sample = match deadline {
            Some(d) => match tokio::time::timeout_at(d, next).await {
                Ok(s) => s,
                Err(_) => break,
            },
            None => tokio::select! {
                s = next => s,
                _ = bvip_node::shutdown_signal() => break,
            },
        };
        let Ok(sample) = sample else { break };
        let sample_key = sample.key_expr().as_str();
        let encoding = sample.encoding().to_string();
        let Some(message_type) = codec.message_type(&encoding, bus.keys().relative(sample_key))
        else {
            tracing::warn!(key = sample_key, %encoding, "unknown message type; skipped");
            continue;
        };
        match codec.to_json(&message_type, &sample.payload().to_bytes()) {
            Ok(message) => {
                let line = if args.envelope {
                    serde_json::json!({"key": sample_key, "type": message_type, "message": message})
                } else {
                    message
                };
                let mut out = stdout.lock();
                writeln!(out, "{line}").context("writing to stdout")?;
                out.flush().context("writing to stdout")?;
                printed += 1;
            }
            Err(e) => tracing::warn!(key = sample_key, error = %e, "undecodable payload; skipped"),
        }
    }
    drop(subscriber);
    bus.close().await?;
    Ok(())
}
