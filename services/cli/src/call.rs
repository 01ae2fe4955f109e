//! `bvip call`: query a bvip service with a request written as JSON, print the reply as JSON.

use std::time::Duration;

use anyhow::Context;
use bvip_bus::{Bus, BusConfig, EntryKind};
use bvip_cli::JsonCodec;
use zenoh::bytes::{Encoding, ZBytes};

/// Flags of `bvip call`.
#[derive(Debug, clap::Args)]
pub struct CallArgs {
    /// Service relative to the robot, e.g. `srv/map`.
    pub service: String,
    /// The request as JSON (protobuf JSON mapping).
    #[arg(default_value = "{}")]
    pub json: String,
    /// Seconds to wait for the service to appear and answer.
    #[arg(long, default_value_t = 5.0, value_name = "SECONDS")]
    pub timeout: f64,
}

/// Sends the request and prints the first reply; an error reply is an error exit.
pub async fn run(args: CallArgs, config: &BusConfig) -> anyhow::Result<()> {
    let codec = JsonCodec::new()?;
    let entry = bvip_bus::CatalogEntry::find(codec.catalog(), &args.service)
        .filter(|e| e.kind == EntryKind::Service)
        .with_context(|| format!("`{}` is not a bvip service", args.service))?
        .clone();
    let reply_type = entry.reply.clone().context("a service has a reply type")?;
    let request = codec.from_json(&entry.message, &args.json, None)?;
    let bus = Bus::open(config).await?;
    let key = crate::resolve_key(bus.keys(), &args.service);
    let timeout = Duration::from_secs_f64(args.timeout.max(0.1));
    let querier = bus
        .session()
        .declare_querier(key.clone())
        .timeout(timeout)
        .await
        .map_err(|e| anyhow::anyhow!("cannot query `{key}`: {e}"))?;
    // A query sent before the service's declaration reaches us gets no answer: wait for it first.
    let deadline = tokio::time::Instant::now() + timeout;
    while !querier.matching_status().await.is_ok_and(|s| s.matching()) {
        anyhow::ensure!(
            tokio::time::Instant::now() < deadline,
            "no `{key}` service is running"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let replies = querier
        .get()
        .payload(ZBytes::from(request))
        .encoding(Encoding::APPLICATION_PROTOBUF.with_schema(entry.message.clone()))
        .await
        .map_err(|e| anyhow::anyhow!("query `{key}` failed: {e}"))?;
    let reply = replies
        .recv_async()
        .await
        .map_err(|_| anyhow::anyhow!("no reply from `{key}` within {timeout:?}"))?;
    let outcome = match reply.result() {
        Ok(sample) => {
            let json = codec.to_json(&reply_type, &sample.payload().to_bytes())?;
            println!("{json}");
            Ok(())
        }
        Err(err) => Err(anyhow::anyhow!(
            "`{key}` answered with an error: {}",
            String::from_utf8_lossy(&err.payload().to_bytes())
        )),
    };
    drop(querier);
    bus.close().await?;
    outcome
}
