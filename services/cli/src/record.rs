//! `bvip record`: every topic of the catalog (or the ones named) and the scene drawn from them into an
//! MCAP file, until Ctrl-C or `--duration`; and the one tap of the bus behind `bvip up --record`,
//! `bvip view` and `bvip up --view`, which records and serves the same messages.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use bvip_bus::{Bus, BusConfig, CatalogEntry, EntryKind, Keys};
use bvip_cli::recording::{LogStamp, McapRecorder};
use bvip_cli::scene::{Scene, SceneSettings};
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
    let outputs = Outputs {
        file: Some(args.file.clone()),
        view: None,
    };
    let recording = Tap::start(&bus, outputs, args.topics.clone()).await?;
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
        "recorded {} messages on {} channels to {} ({} missed)",
        stats.recorded.messages,
        stats.recorded.channels,
        args.file.display(),
        stats.missed
    );
    bus.close().await?;
    Ok(())
}

/// How long a recorder waits for the mapping service's map.
const MAP_QUERY_TIMEOUT: Duration = Duration::from_secs(5);

/// Where a tap of the bus goes: a file, a live view, or both.
#[derive(Debug, Clone, Default)]
pub struct Outputs {
    /// The MCAP file to write.
    pub file: Option<PathBuf>,
    /// Where to serve the live view.
    pub view: Option<crate::view::ViewAt>,
}

/// What a tap did.
#[derive(Debug, Clone, Default)]
pub struct TapStats {
    /// What the file holds (zero without a file).
    pub recorded: bvip_cli::recording::RecordStats,
    /// Messages handed to the live view.
    pub view_messages: u64,
    /// Contract messages the scene could not draw (malformed payloads; recorded as they came).
    pub undrawable: u64,
    /// Messages the tap never received: gaps in their publishers' sequence numbers (each publisher
    /// numbers its messages from 1 per key; a restart starts again).
    pub missed: u64,
}

/// A tap running beside other work on the bus, until [`Tap::stop`].
pub struct Tap {
    stop: oneshot::Sender<()>,
    task: tokio::task::JoinHandle<anyhow::Result<TapStats>>,
    view_port: Option<u16>,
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

/// The tap's outputs, fed each message in turn.
struct Sinks {
    prefix: String,
    recorder: Option<McapRecorder>,
    view: Option<crate::view::LiveView>,
    scene: Scene,
    undrawable: u64,
    /// The last sequence number seen on each key.
    last_seq: HashMap<String, u32>,
    missed: u64,
}

impl Sinks {
    /// Records and serves `payload`, a `message_type` on `key`, and the scene drawn from it.
    fn take(
        &mut self,
        key: &str,
        relative: &str,
        message_type: &str,
        payload: &[u8],
    ) -> anyhow::Result<()> {
        let received_ns = bvip_msgs::clock::utc_ns();
        let stamp = LogStamp::of(payload, received_ns);
        if stamp.sequence != 0 {
            match self.last_seq.insert(key.to_owned(), stamp.sequence) {
                Some(last) if stamp.sequence > last => {
                    self.missed += u64::from(stamp.sequence - last - 1);
                }
                _ => {}
            }
        }
        let log_time_ns = stamp.log_time_ns;
        if let Some(r) = &mut self.recorder {
            r.write(key, message_type, payload, stamp, received_ns)?;
        }
        let latch =
            relative == bvip_bus::topics::MAP.name || relative == bvip_bus::topics::PATH.name;
        if let Some(v) = &mut self.view {
            let schema = || {
                foxglove::Schema::new(message_type, "protobuf", bvip_msgs::SCHEMA_DESCRIPTOR_SET)
            };
            v.log(key, schema, payload, log_time_ns, latch)?;
        }
        let drawn = match self.scene.on_message(relative, payload, log_time_ns) {
            Ok(drawn) => drawn,
            Err(e) => {
                if self.undrawable == 0 {
                    tracing::warn!(error = %e, "a message the scene cannot draw (recorded as it came)");
                }
                self.undrawable += 1;
                Vec::new()
            }
        };
        for m in drawn {
            let scene_key = format!("{}/{}", self.prefix, m.topic.name);
            if let Some(r) = &mut self.recorder {
                r.write_scene(&scene_key, &m, log_time_ns, received_ns)?;
            }
            if let Some(v) = &mut self.view {
                v.log(
                    &scene_key,
                    || m.topic.schema.schema(),
                    &m.data,
                    log_time_ns,
                    latch,
                )?;
            }
        }
        Ok(())
    }

    async fn finish(self) -> anyhow::Result<TapStats> {
        let mut stats = TapStats {
            undrawable: self.undrawable,
            missed: self.missed,
            ..TapStats::default()
        };
        if let Some(v) = self.view {
            stats.view_messages = v.logged();
            v.stop().await;
        }
        if let Some(r) = self.recorder {
            stats.recorded = r.finish()?;
        }
        Ok(stats)
    }
}

impl Tap {
    /// Starts tapping the catalog topics `filter` selects (all when empty) of `bus`'s robot into
    /// `outputs`.
    pub async fn start(bus: &Bus, outputs: Outputs, filter: Vec<String>) -> anyhow::Result<Self> {
        let keys = bus.keys().clone();
        let recorder = match &outputs.file {
            Some(path) => Some(McapRecorder::create(path, keys.robot_id())?),
            None => None,
        };
        let view = match &outputs.view {
            Some(at) => Some(crate::view::LiveView::start(at, keys.robot_id()).await?),
            None => None,
        };
        let view_port = view.as_ref().map(|v| v.port());
        let mut sinks = Sinks {
            prefix: keys.prefix(),
            recorder,
            view,
            scene: Scene::new(SceneSettings::default()),
            undrawable: 0,
            last_seq: HashMap::new(),
            missed: 0,
        };
        let subscriber = bus.every_topic().await?;
        let catalog = bvip_bus::catalog();
        // The map is published when it changes, most likely before the tap began: it is asked for
        // once, as late joiners do, and taken as the map topic's message.
        let map_key = keys.topic(&bvip_bus::topics::MAP);
        if let Some(message_type) = recorded_type(&keys, &catalog, &filter, &map_key) {
            match Self::current_map(bus).await {
                Ok(map) => sinks.take(
                    &map_key,
                    bvip_bus::topics::MAP.name,
                    &message_type,
                    &prost::Message::encode_to_vec(&map),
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
                        let relative = keys.relative(key).unwrap_or(key);
                        let payload = sample.payload().to_bytes();
                        sinks.take(key, relative, &message_type, &payload)?;
                    }
                    _ = &mut stopped => break,
                }
            }
            sinks.finish().await
        });
        Ok(Self {
            stop,
            task,
            view_port,
        })
    }

    /// The port the live view listens on, when it serves one.
    pub fn view_port(&self) -> Option<u16> {
        self.view_port
    }

    async fn current_map(bus: &Bus) -> anyhow::Result<bvip_msgs::OccupancyGrid> {
        let querier = bus
            .querier(bvip_bus::topics::MAP_SERVICE, MAP_QUERY_TIMEOUT)
            .await?;
        querier.wait_for_queryables(MAP_QUERY_TIMEOUT).await;
        Ok(querier.get(&bvip_msgs::MapRequest::default()).await?)
    }

    /// Stops, closes the file and the live view; what was done.
    pub async fn stop(self) -> anyhow::Result<TapStats> {
        let _ = self.stop.send(());
        self.task.await.context("the recorder's task failed")?
    }
}
