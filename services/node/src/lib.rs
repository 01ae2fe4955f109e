//! The thin shell every bvip service binary shares.
//!
//! - [`NodeArgs`]: the flags every binary has (`--config`, `--robot-id`, `--connect`, ...).
//! - [`load_config`]: built-in defaults < TOML file < `BVIP_*` environment < flags, with unknown keys
//!   refused and the source of a bad value named.
//! - [`init_tracing`]: logs to stderr, filtered by `RUST_LOG` (default `info`).
//! - [`Node`]: joins the bus, declares the service's liveliness token and publishes its [`Heartbeat`]
//!   at 1 Hz, until [`shutdown_signal`] (Ctrl-C or SIGTERM).
//! - [`Runtime`]: the one event loop of every service: inputs and timers in, handlers on the core, outputs
//!   out, one shutdown path.
//!
//! [`Heartbeat`]: bvip_msgs::Heartbeat

mod config;
pub mod runtime;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bvip_bus::{Bus, topics};
use bvip_msgs::{HeaderStamper, Heartbeat};
use tokio::task::JoinHandle;

pub use config::{
    ConfigError, ENV_PREFIX, NodeArgs, NodeConfig, Sources, load_config, load_config_with_sources,
};
pub use runtime::{Ctx, Output, Runtime};

/// Everything a service binary does before its own work: logging, configuration, joining the bus.
/// Returns the running node and the loaded configuration.
pub async fn start<S>(
    service: &'static str,
    version: &'static str,
    args: &NodeArgs,
) -> anyhow::Result<(Node, NodeConfig<S>)>
where
    S: serde::Serialize + serde::de::DeserializeOwned + Default,
{
    init_tracing();
    let config = load_config::<S>(service, args).map_err(|e| anyhow::anyhow!("{service}: {e}"))?;
    let node = Node::start(service, version, &config)
        .await
        .map_err(|e| anyhow::anyhow!("{service}: cannot join the bus: {e}"))?;
    Ok((node, config))
}

/// Status word a running service reports in its heartbeat.
pub const STATUS_RUNNING: &str = "running";

/// Log filter when `RUST_LOG` is unset: our logs at info, Zenoh's only from warnings up.
pub const DEFAULT_LOG_FILTER: &str = "info,zenoh=warn";

/// Sets up logging to stderr, filtered by `RUST_LOG` (default [`DEFAULT_LOG_FILTER`]), coloured only on
/// a terminal (a log file or `docker logs` gets plain text).
pub fn init_tracing() {
    init_tracing_with(DEFAULT_LOG_FILTER);
}

/// As [`init_tracing`], with `default_filter` where `RUST_LOG` is unset: a tool that runs the cores
/// many times in process (`bvip eval`) keeps their per-load lines out of its progress display.
pub fn init_tracing_with(default_filter: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter));
    // A second call (tests) keeps the first subscriber.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}

/// Resolves on Ctrl-C or SIGTERM (what `docker stop` and `bvip up` send).
pub async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = match tokio::signal::unix::signal(
            tokio::signal::unix::SignalKind::terminate(),
        ) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(error = %e, "cannot listen for SIGTERM; only Ctrl-C stops this process");
                let _ = ctrl_c.await;
                return;
            }
        };
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

/// The status a service reports in its heartbeat: a word and, when not running, why.
#[derive(Debug, Clone)]
pub struct NodeStatus {
    inner: Arc<Mutex<(String, String)>>,
}

impl NodeStatus {
    fn new() -> Self {
        Self {
            inner: Arc::new(Mutex::new((STATUS_RUNNING.to_owned(), String::new()))),
        }
    }

    /// Sets the status word and its detail, reported from the next heartbeat on.
    pub fn set(&self, status: &str, detail: &str) {
        let mut guard = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        *guard = (status.to_owned(), detail.to_owned());
    }

    fn get(&self) -> (String, String) {
        self.inner.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

/// A running service: its bus, liveliness token and heartbeat.
pub struct Node {
    bus: Arc<Bus>,
    service: &'static str,
    status: NodeStatus,
    heartbeat: JoinHandle<()>,
    _token: bvip_bus::LivelinessToken,
}

impl Node {
    /// Joins the bus as `service` (version `version`): declares `bvip/<robot_id>/@alive/<service>` and
    /// starts the heartbeat on `bvip/<robot_id>/heartbeat/<service>`.
    pub async fn start<S>(
        service: &'static str,
        version: &'static str,
        config: &NodeConfig<S>,
    ) -> Result<Self, bvip_bus::BusError> {
        let bus = Arc::new(Bus::open(&config.bus).await?);
        let token = bus.liveliness_token(service).await?;
        let publisher = bus.publisher_instance(topics::HEARTBEAT, service).await?;
        let status = NodeStatus::new();
        let period = Duration::from_secs_f64(config.heartbeat_period_s);
        let heartbeat = {
            let bus = bus.clone();
            let status = status.clone();
            let mut stamper = HeaderStamper::new(bus.keys().robot_id(), "");
            let started = Instant::now();
            tokio::spawn(async move {
                let mut tick = tokio::time::interval(period);
                tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                loop {
                    tick.tick().await;
                    let (status, detail) = status.get();
                    let beat = Heartbeat {
                        header: Some(stamper.stamp()),
                        service: service.to_owned(),
                        version: version.to_owned(),
                        uptime_s: started.elapsed().as_secs_f64(),
                        bus: Some(bus.metrics().snapshot().into()),
                        status,
                        detail,
                    };
                    if let Err(e) = publisher.put(&beat).await {
                        tracing::warn!(error = %e, "heartbeat not published");
                    }
                }
            })
        };
        tracing::info!(
            service,
            version,
            robot_id = bus.keys().robot_id(),
            "joined the bus"
        );
        Ok(Self {
            bus,
            service,
            status,
            heartbeat,
            _token: token,
        })
    }

    /// The bus, shared with the service's tasks.
    pub fn bus(&self) -> &Arc<Bus> {
        &self.bus
    }

    /// The handle to set the status reported in the heartbeat.
    pub fn status(&self) -> &NodeStatus {
        &self.status
    }

    /// Waits for Ctrl-C or SIGTERM, then leaves the bus.
    pub async fn run_until_shutdown(self) -> anyhow::Result<()> {
        shutdown_signal().await;
        tracing::info!(service = self.service, "shutting down");
        self.stop().await
    }

    /// Stops the heartbeat, withdraws the liveliness token and closes the session.
    pub async fn stop(self) -> anyhow::Result<()> {
        self.heartbeat.abort();
        let _ = self.heartbeat.await;
        drop(self._token);
        match Arc::try_unwrap(self.bus) {
            Ok(bus) => bus.close().await?,
            Err(shared) => shared.session().close().await.map_err(anyhow::Error::msg)?,
        }
        Ok(())
    }
}

/// How long a map query may take before it is sent again.
const MAP_QUERY_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

/// Asks the mapping service (`srv/map`) for the occupancy map until it answers: how a late joiner gets
/// the map (updates then come on the `map` topic).
pub async fn fetch_map(bus: Arc<Bus>) -> anyhow::Result<bvip_msgs::OccupancyGrid> {
    let querier = bus
        .querier(bvip_bus::topics::MAP_SERVICE, MAP_QUERY_TIMEOUT)
        .await?;
    loop {
        if querier.wait_for_queryables(MAP_QUERY_TIMEOUT).await {
            let request = bvip_msgs::MapRequest {
                layer: "occupancy".into(),
            };
            match querier.get(&request).await {
                Ok(map) => return Ok(map),
                Err(e) => tracing::warn!(error = %e, "map query failed; asking again"),
            }
        } else {
            tracing::info!("waiting for the mapping service's map");
        }
        tokio::time::sleep(std::time::Duration::from_secs(1)).await;
    }
}
