//! `bvip topics`: who is alive and what is being said.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use bvip_bus::{Bus, BusConfig};
use bvip_cli::JsonCodec;

/// Flags of `bvip topics`.
#[derive(Debug, clap::Args)]
pub struct TopicsArgs {
    /// How long to listen for traffic, s.
    #[arg(long, default_value_t = 2.0, value_name = "SECONDS")]
    pub duration: f64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Default)]
struct Seen {
    count: u64,
    bytes: u64,
    message_type: String,
}

/// Listens for `duration` and prints the live services and the topics seen.
pub async fn run(args: TopicsArgs, config: &BusConfig) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.duration.is_finite() && args.duration > 0.0,
        "--duration must be a positive number of seconds"
    );
    let codec = JsonCodec::new()?;
    let bus = Bus::open(config).await?;
    let subscriber = bus.every_topic().await?;
    let window = Duration::from_secs_f64(args.duration);
    let started = Instant::now();
    let mut seen: BTreeMap<String, Seen> = BTreeMap::new();
    let deadline = tokio::time::Instant::now() + window;
    while let Ok(Ok(sample)) = tokio::time::timeout_at(deadline, subscriber.recv_async()).await {
        let k = sample.key_expr().as_str().to_owned();
        let entry = seen.entry(k.clone()).or_default();
        entry.count += 1;
        entry.bytes += sample.payload().len() as u64;
        if entry.message_type.is_empty() {
            entry.message_type = codec
                .message_type(&sample.encoding().to_string(), bus.keys().relative(&k))
                .unwrap_or_else(|| "?".into());
        }
    }
    let elapsed = started.elapsed().as_secs_f64();
    let services = bus.alive_services(Duration::from_secs(1)).await?;
    drop(subscriber);

    if args.json {
        let topics: Vec<_> = seen
            .iter()
            .map(|(k, s)| {
                serde_json::json!({
                    "key": k, "type": s.message_type, "count": s.count,
                    "rate_hz": s.count as f64 / elapsed, "bytes": s.bytes,
                })
            })
            .collect();
        let out = serde_json::json!({
            "robot_id": bus.keys().robot_id(), "services": services,
            "window_s": elapsed, "topics": topics,
        });
        println!("{out}");
    } else {
        println!(
            "robot {}: {} live service(s)",
            bus.keys().robot_id(),
            services.len()
        );
        for s in &services {
            println!("  {s}");
        }
        println!("topics seen in {elapsed:.1} s:");
        println!(
            "  {:<40} {:<28} {:>8} {:>9}",
            "KEY", "TYPE", "COUNT", "RATE Hz"
        );
        for (k, s) in &seen {
            println!(
                "  {:<40} {:<28} {:>8} {:>9.1}",
                k,
                s.message_type,
                s.count,
                s.count as f64 / elapsed
            );
        }
    }
    bus.close().await?;
    Ok(())
}
