//! `bvip record`: every topic of the catalog (or the ones named) into an MCAP file, until Ctrl-C or
//! `--duration`; and the same recorder behind `bvip up --record`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use bvip_bus::{Bus, BusConfig, CatalogEntry, EntryKind, Keys};
use bvip_cli::recording::{McapRecorder, RecordStats};
use indicatif::{ProgressBar, ProgressStyle};
use tokio::sync::oneshot;

/// Flags of `bvip record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// The MCAP file to write (replaced if it exists).
    pub file: PathBuf,
    /// Topics to record, relative to the robot (`state/leash`, `status`: everything under it);
    /// none: every topic of the catalog.
    pub topics: Vec<String>,
    /// Stop after this many seconds (0: at Ctrl-C).
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub duration: f64,
}

/// Records until Ctrl-C or the duration.
pub async fn run(args: RecordArgs, config: &BusConfig) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.duration.is_finite() && args.duration >= 0.0,
        "--duration must be 0 or more seconds, got {}",
        args.duration
    );
    let bus = Bus::open(config).await?;
    let recording = Recording::start(&bus, &args.file, args.topics.clone()).await?;
    let progress = ProgressBar::new_spinner();
    progress.set_style(ProgressStyle::with_template(
        "{spinner} {elapsed:>4} {msg}",
    )?);
    progress.set_message(format!("recording to {}", args.file.display()));
    progress.enable_steady_tick(Duration::from_millis(200));
    let shutdown = bvip_node::shutdown_signal();
    tokio::pin!(shutdown);
    if args.duration > 0.0 {
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_secs_f64(args.duration)) => {}
            _ = &mut shutdown => {}
        }
    } else {
        shutdown.await;
    }
    progress.finish_and_clear();
    let stats = recording.stop().await?;
    eprintln!(
        "recorded {} messages on {} channels to {}",
        stats.messages,
        stats.channels,
        args.file.display()
    );
    bus.close().await?;
    Ok(())
}

/// How long a recorder waits for the mapping service's map.
const MAP_QUERY_TIMEOUT: Duration = Duration::from_secs(5);

/// A recorder running beside other work on the bus, until [`Recording::stop`].
pub struct Recording {
    stop: oneshot::Sender<()>,
    task: tokio::task::JoinHandle<anyhow::Result<RecordStats>>,
}

/// The message type recorded for `key`, when it is a catalog topic `filter` selects.
fn recorded_type(
    keys: &Keys,
    catalog: &[CatalogEntry],
    filter: &[String],
    key: &str,
) -> Option<String> {
    let relative = keys.relative(key)?;
    let entry = CatalogEntry::find(catalog, relative)?;
    if !matches!(entry.kind, EntryKind::Topic { .. }) {
        return None;
    }
    let selected = filter.is_empty()
        || filter.iter().any(|f| {
            relative == f
                || relative
                    .strip_prefix(f.as_str())
                    .is_some_and(|rest| rest.starts_with('/'))
        });
    selected.then(|| entry.message.clone())
}

impl Recording {
    /// Starts recording the catalog topics `filter` selects (all when empty) of `bus`'s robot to
    /// `path`.
    pub async fn start(bus: &Bus, path: &Path, filter: Vec<String>) -> anyhow::Result<Self> {
        let keys = bus.keys().clone();
        let mut recorder = McapRecorder::create(path, keys.robot_id())?;
        let all = format!("{}/{}/**", bvip_bus::keys::ROOT, keys.robot_id());
        let subscriber = bus
            .session()
            .declare_subscriber(all.clone())
            .await
            .map_err(|e| anyhow::anyhow!("cannot subscribe to `{all}`: {e}"))?;
        let catalog = bvip_bus::catalog();
        // The map is published when it changes, most likely before the recording began: it is asked
        // for once, as late joiners do, and recorded as the map topic's message.
        let map_key = keys.topic(&bvip_bus::topics::MAP);
        if recorded_type(&keys, &catalog, &filter, &map_key).is_some() {
            match Self::current_map(bus).await {
                Ok(map) => recorder.write(
                    &map_key,
                    <bvip_msgs::OccupancyGrid as prost::Name>::full_name().as_str(),
                    &prost::Message::encode_to_vec(&map),
                    bvip_msgs::clock::utc_ns(),
                )?,
                Err(e) => {
                    tracing::warn!(error = %e, "no map to record yet (srv/map did not answer)")
                }
            }
        }
        let (stop, mut stopped) = oneshot::channel();
        let task = tokio::spawn(async move {
            loop {
                tokio::select! {
                    sample = subscriber.recv_async() => {
                        let Ok(sample) = sample else { break };
                        let key = sample.key_expr().as_str();
                        let Some(message_type) = recorded_type(&keys, &catalog, &filter, key) else {
                            continue;
                        };
                        let payload = sample.payload().to_bytes();
                        recorder.write(key, &message_type, &payload, bvip_msgs::clock::utc_ns())?;
                    }
                    _ = &mut stopped => break,
                }
            }
            Ok(recorder.finish()?)
        });
        Ok(Self { stop, task })
    }

    async fn current_map(bus: &Bus) -> anyhow::Result<bvip_msgs::OccupancyGrid> {
        let querier = bus
            .querier(bvip_bus::topics::MAP_SERVICE, MAP_QUERY_TIMEOUT)
            .await?;
        querier.wait_for_queryables(MAP_QUERY_TIMEOUT).await;
        Ok(querier.get(&bvip_msgs::MapRequest::default()).await?)
    }

    /// Stops and closes the file; what was written.
    pub async fn stop(self) -> anyhow::Result<RecordStats> {
        let _ = self.stop.send(());
        self.task.await.context("the recorder's task failed")?
    }
}
