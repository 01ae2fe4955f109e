//! Configuration: built-in defaults < TOML file < `BVIP_*` environment < flags.
//!
//! A file has a `[bus]` table ([`BusConfig`]), a `[node]` table ([`NodeSettings`]) and one table named after
//! the service with the service's own settings; one file may hold the tables of every service
//! ([`KNOWN_TABLES`]). In the environment, `__` separates levels:
//! `BVIP_BUS__ROBOT_ID=guide2`, `BVIP_MAPPING__INFLATION_RADIUS_M=0.3`. `BVIP_CONFIG` names the file.

use std::collections::BTreeMap;
use std::path::PathBuf;

use bvip_bus::{BusConfig, Mode};
use figment::Figment;
use figment::providers::{Env, Format, Serialized, Toml};
use serde::{Deserialize, Serialize, de::DeserializeOwned};

/// Prefix of the environment variables that override the config.
pub const ENV_PREFIX: &str = "BVIP_";
/// Config tables of every bvip process. One file can hold them all: each process reads `bus`, `node` and
/// its own table, and leaves the other processes' tables to them; any other table is an error.
pub const KNOWN_TABLES: &[&str] = &[
    "bus",
    "node",
    "router",
    "cli",
    "mapping",
    "planner",
    "predictor",
    "mpc",
    "gateway",
];

/// Default heartbeat period, s.
pub const DEFAULT_HEARTBEAT_PERIOD_S: f64 = 1.0;

/// Flags every bvip binary has; set ones override the file and the environment.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct NodeArgs {
    /// Configuration file (TOML) with [bus], [node] and a table named after the service.
    #[arg(
        long,
        short = 'c',
        env = "BVIP_CONFIG",
        value_name = "FILE",
        global = true
    )]
    pub config: Option<PathBuf>,
    /// Robot id: the <robot_id> chunk of every key [default: guide1].
    #[arg(long, value_name = "ID", global = true)]
    pub robot_id: Option<String>,
    /// Zenoh JSON5 configuration file; without it, local defaults apply.
    #[arg(long, value_name = "FILE", global = true)]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh session mode: peer, client or router.
    #[arg(long, global = true)]
    pub mode: Option<Mode>,
    /// Endpoint(s) to connect to, comma separated [default: tcp/127.0.0.1:7447].
    #[arg(long, value_delimiter = ',', value_name = "ENDPOINT", global = true)]
    pub connect: Vec<String>,
    /// Endpoint(s) to listen on, comma separated [default: tcp/127.0.0.1:0].
    #[arg(long, value_delimiter = ',', value_name = "ENDPOINT", global = true)]
    pub listen: Vec<String>,
    /// Enable or disable UDP multicast scouting [default: false].
    #[arg(long, value_name = "BOOL", global = true)]
    pub multicast_scouting: Option<bool>,
    /// Mutual TLS on quic/ (and tls/) endpoints with this host's bundle (ca.pem, cert.pem, key.pem), as
    /// deploy/tls/make-certs.sh makes them.
    #[arg(long, value_name = "DIR", global = true)]
    pub tls: Option<PathBuf>,
}

/// Settings of the shell itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NodeSettings {
    /// Heartbeat period, s.
    pub heartbeat_period_s: f64,
}

impl Default for NodeSettings {
    fn default() -> Self {
        Self {
            heartbeat_period_s: DEFAULT_HEARTBEAT_PERIOD_S,
        }
    }
}

/// A service's whole configuration: the bus, the shell and the service's own settings `S`.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeConfig<S = ()> {
    /// How to join the bus.
    pub bus: BusConfig,
    /// Heartbeat period, s.
    pub heartbeat_period_s: f64,
    /// The service's own settings (its table in the file).
    pub service: S,
}

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The named config file does not exist or cannot be read.
    #[error("config file {path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A value is malformed, of the wrong type or unknown; figment's message names its source.
    #[error("configuration: {0}")]
    Invalid(String),
}

impl From<figment::Error> for ConfigError {
    fn from(e: figment::Error) -> Self {
        // figment's Display names the key and the provider (file or env var) it came from.
        let mut text = e.to_string();
        for more in e.into_iter().skip(1) {
            text.push_str("; ");
            text.push_str(&more.to_string());
        }
        ConfigError::Invalid(text)
    }
}

/// Loads the configuration of `service` from defaults, the file (`--config` or `BVIP_CONFIG`), the
/// `BVIP_*` environment and the flags, in that order of precedence.
pub fn load_config<S>(service: &str, args: &NodeArgs) -> Result<NodeConfig<S>, ConfigError>
where
    S: Serialize + DeserializeOwned + Default,
{
    load_config_with_sources(service, args).map(|(config, _)| config)
}

/// [`load_config`], and where each value came from ([`Sources`]), for `bvip config`.
pub fn load_config_with_sources<S>(
    service: &str,
    args: &NodeArgs,
) -> Result<(NodeConfig<S>, Sources), ConfigError>
where
    S: Serialize + DeserializeOwned + Default,
{
    let mut figment = Figment::new()
        .merge(Named::new(
            DEFAULT,
            Serialized::default("bus", BusConfig::default()),
        ))
        .merge(Named::new(
            DEFAULT,
            Serialized::default("node", NodeSettings::default()),
        ))
        .merge(Named::new(
            DEFAULT,
            Serialized::default(service, S::default()),
        ));
    if let Some(path) = &args.config {
        if !path.is_file() {
            return Err(ConfigError::File {
                path: path.clone(),
                reason: "no such file".into(),
            });
        }
        figment = figment.merge(Toml::file_exact(path));
    }
    figment = figment.merge(Env::prefixed(ENV_PREFIX).ignore(&["config"]).split("__"));
    figment = figment.merge(Named::new(
        FLAG,
        Serialized::default("bus", flag_overrides(args)),
    ));

    let top: BTreeMap<String, figment::value::Value> = figment.extract()?;
    if let Some(unknown) = top
        .keys()
        .find(|k| k.as_str() != service && !KNOWN_TABLES.contains(&k.as_str()))
    {
        return Err(ConfigError::Invalid(format!(
            "unknown table `{unknown}` (expected one of {})",
            KNOWN_TABLES.join(", ")
        )));
    }
    let bus: BusConfig = figment.extract_inner("bus")?;
    let node: NodeSettings = figment.extract_inner("node")?;
    let service_settings: S = figment.extract_inner(service)?;
    if !(node.heartbeat_period_s.is_finite() && node.heartbeat_period_s > 0.0) {
        return Err(ConfigError::Invalid(format!(
            "node.heartbeat_period_s must be a positive number of seconds, got {}",
            node.heartbeat_period_s
        )));
    }
    bvip_bus::Keys::new(&bus.robot_id).map_err(|e| ConfigError::Invalid(format!("bus.{e}")))?;
    let config = NodeConfig {
        bus,
        heartbeat_period_s: node.heartbeat_period_s,
        service: service_settings,
    };
    Ok((config, Sources { figment }))
}

/// The names `bvip config` gives the built-in defaults and the flags as sources.
const DEFAULT: &str = "default";
const FLAG: &str = "flag";

/// A provider under a name of ours, so that a value's source reads as `default` or `flag`.
struct Named<P> {
    name: &'static str,
    provider: P,
}

impl<P> Named<P> {
    fn new(name: &'static str, provider: P) -> Self {
        Self { name, provider }
    }
}

impl<P: figment::Provider> figment::Provider for Named<P> {
    fn metadata(&self) -> figment::Metadata {
        figment::Metadata::named(self.name)
    }

    fn data(
        &self,
    ) -> Result<figment::value::Map<figment::Profile, figment::value::Dict>, figment::Error> {
        self.provider.data()
    }
}

/// Where each value of a loaded configuration came from.
pub struct Sources {
    figment: Figment,
}

impl Sources {
    /// The source of the value at `key` (dotted, `mpc.models.hmp`): `default`, `file PATH`,
    /// `env BVIP_MPC__MODELS__HMP` or `flag --robot-id`. A value the file or the environment left out
    /// of a table they gave is the default's.
    pub fn of(&self, key: &str) -> String {
        let Some(md) = self.figment.find_metadata(key) else {
            return DEFAULT.to_owned();
        };
        match (&md.source, md.name.as_ref()) {
            (Some(figment::Source::File(path)), _) => format!("file {}", path.display()),
            (_, FLAG) => format!(
                "flag --{}",
                key.rsplit('.').next().unwrap_or(key).replace('_', "-")
            ),
            (_, DEFAULT) => DEFAULT.to_owned(),
            (_, name) if name.contains("environment") => format!(
                "env {ENV_PREFIX}{}",
                key.split('.')
                    .map(str::to_ascii_uppercase)
                    .collect::<Vec<_>>()
                    .join("__")
            ),
            (_, name) => name.to_owned(),
        }
    }
}

/// The bus settings given as flags, as a partial table (unset flags are absent).
fn flag_overrides(args: &NodeArgs) -> BTreeMap<&'static str, figment::value::Value> {
    use figment::value::Value;
    let mut map = BTreeMap::new();
    let list = |v: &[String]| Value::from(v.to_vec());
    if let Some(id) = &args.robot_id {
        map.insert("robot_id", Value::from(id.clone()));
    }
    if let Some(path) = &args.zenoh_config {
        map.insert("zenoh_config", Value::from(path.display().to_string()));
    }
    if let Some(mode) = args.mode {
        map.insert(
            "mode",
            Value::serialize(mode).expect("a unit enum always serializes"),
        );
    }
    if !args.connect.is_empty() {
        map.insert("connect", list(&args.connect));
    }
    if !args.listen.is_empty() {
        map.insert("listen", list(&args.listen));
    }
    if let Some(m) = args.multicast_scouting {
        map.insert("multicast_scouting", Value::from(m));
    }
    if let Some(dir) = &args.tls {
        map.insert("tls", Value::from(dir.display().to_string()));
    }
    map
}

#[cfg(test)]
#[allow(clippy::result_large_err)] // figment::Jail closures return figment::Error.
mod tests {
    use super::*;
    use std::io::Write;

    #[derive(Debug, Default, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    struct Demo {
        radius_m: f64,
    }

    fn file(text: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::Builder::new().suffix(".toml").tempfile().unwrap();
        f.write_all(text.as_bytes()).unwrap();
        f
    }

    #[test]
    fn every_value_names_its_source() {
        figment::Jail::expect_with(|jail| {
            let f = file("[bus]\nrobot_id = \"filebot\"\n[demo]\nradius_m = 0.4\n");
            jail.set_env("BVIP_NODE__HEARTBEAT_PERIOD_S", "0.25");
            let args = NodeArgs {
                config: Some(f.path().to_owned()),
                connect: vec!["tcp/10.0.0.2:7447".into()],
                ..Default::default()
            };
            let (c, sources) = load_config_with_sources::<Demo>("demo", &args).unwrap();
            assert_eq!(c.heartbeat_period_s, 0.25);
            assert_eq!(
                sources.of("demo.radius_m"),
                format!("file {}", f.path().display())
            );
            assert_eq!(
                sources.of("bus.robot_id"),
                format!("file {}", f.path().display())
            );
            assert_eq!(
                sources.of("node.heartbeat_period_s"),
                "env BVIP_NODE__HEARTBEAT_PERIOD_S"
            );
            assert_eq!(sources.of("bus.connect"), "flag --connect");
            assert_eq!(sources.of("bus.mode"), "default");
            Ok(())
        });
    }

    #[test]
    fn defaults_then_file_then_flags() {
        // Jail serialises tests that read the process environment.
        figment::Jail::expect_with(|_jail| {
            let f = file(
                "[bus]\nrobot_id = \"filebot\"\n[demo]\nradius_m = 0.4\n[node]\nheartbeat_period_s = 0.5\n",
            );
            let args = NodeArgs {
                config: Some(f.path().into()),
                ..NodeArgs::default()
            };
            let c: NodeConfig<Demo> = load_config("demo", &args).unwrap();
            assert_eq!(c.bus.robot_id, "filebot");
            assert_eq!(c.service.radius_m, 0.4);
            assert_eq!(c.heartbeat_period_s, 0.5);

            let args = NodeArgs {
                robot_id: Some("flagbot".into()),
                connect: vec!["tcp/127.0.0.1:9".into()],
                ..args
            };
            let c: NodeConfig<Demo> = load_config("demo", &args).unwrap();
            assert_eq!(c.bus.robot_id, "flagbot");
            assert_eq!(c.bus.connect, Some(vec!["tcp/127.0.0.1:9".to_owned()]));

            let c: NodeConfig<Demo> = load_config("demo", &NodeArgs::default()).unwrap();
            assert_eq!(c.bus, BusConfig::default());
            Ok(())
        });
    }

    #[test]
    fn environment_overrides_file_and_flags_override_environment() {
        figment::Jail::expect_with(|jail| {
            jail.create_file(
                "c.toml",
                "[bus]\nrobot_id = \"filebot\"\n[demo]\nradius_m = 0.4\n",
            )?;
            jail.set_env("BVIP_BUS__ROBOT_ID", "envbot");
            jail.set_env("BVIP_DEMO__RADIUS_M", "0.7");
            jail.set_env("BVIP_CONFIG", "ignored-by-figment.toml");
            let args = NodeArgs {
                config: Some("c.toml".into()),
                ..NodeArgs::default()
            };
            let c: NodeConfig<Demo> = load_config("demo", &args).unwrap();
            assert_eq!(c.bus.robot_id, "envbot");
            assert_eq!(c.service.radius_m, 0.7);
            let args = NodeArgs {
                robot_id: Some("flagbot".into()),
                ..args
            };
            let c: NodeConfig<Demo> = load_config("demo", &args).unwrap();
            assert_eq!(c.bus.robot_id, "flagbot");
            jail.set_env("BVIP_DEMO__RADIUS_M", "wide");
            let err = load_config::<Demo>("demo", &args).unwrap_err().to_string();
            let lower = err.to_lowercase();
            assert!(
                lower.contains("bvip_") && lower.contains("radius_m"),
                "{err}"
            );
            Ok(())
        });
    }

    #[test]
    fn a_deployment_sets_the_link_from_the_environment() {
        // The compose files set the bus this way (a list as TOML, a folder, a nested table).
        figment::Jail::expect_with(|jail| {
            jail.set_env("BVIP_BUS__MODE", "client");
            jail.set_env("BVIP_BUS__CONNECT", r#"["quic/router:7447"]"#);
            jail.set_env("BVIP_BUS__TLS", "/opt/bvip/tls");
            jail.set_env("BVIP_BUS__ACCESS_CONTROL__ENABLED", "true");
            jail.set_env(
                "BVIP_BUS__ACCESS_CONTROL__IDENTITIES__OPERATOR",
                r#"["ops-desk", "ops-tablet"]"#,
            );
            let c: NodeConfig<Demo> = load_config("demo", &NodeArgs::default()).unwrap();
            assert_eq!(c.bus.mode, Some(Mode::Client));
            assert_eq!(c.bus.connect, Some(vec!["quic/router:7447".to_owned()]));
            assert_eq!(
                c.bus.tls.as_deref(),
                Some(std::path::Path::new("/opt/bvip/tls"))
            );
            assert!(c.bus.access_control.enabled);
            let ids = &c.bus.access_control.identities;
            assert_eq!(ids.gateway, ["bvip-gateway"]);
            assert_eq!(ids.operator, ["ops-desk", "ops-tablet"]);
            let args = NodeArgs {
                tls: Some("robot-bundle".into()),
                ..NodeArgs::default()
            };
            let c: NodeConfig<Demo> = load_config("demo", &args).unwrap();
            assert_eq!(
                c.bus.tls.as_deref(),
                Some(std::path::Path::new("robot-bundle"))
            );
            Ok(())
        });
    }

    #[test]
    fn bad_files_name_the_problem() {
        // Jail serialises tests that read the process environment.
        figment::Jail::expect_with(|_jail| {
            let missing = NodeArgs {
                config: Some("/nonexistent/x.toml".into()),
                ..NodeArgs::default()
            };
            let err = load_config::<Demo>("demo", &missing)
                .unwrap_err()
                .to_string();
            assert!(err.contains("/nonexistent/x.toml"), "{err}");

            for (text, needle) in [
                ("[demo]\nradius = 1.0\n", "radius"),
                ("[demo]\nradius_m = \"far\"\n", "radius_m"),
                ("[other]\nx = 1\n", "other"),
                ("[gateway]\nx = 1\n[demo]\nradius = 1\n", "radius"),
                ("[bus]\nrobot_id = \"a/b\"\n", "robot_id"),
                ("[node]\nheartbeat_period_s = -1.0\n", "heartbeat_period_s"),
                ("[bus\n", "toml"),
            ] {
                let f = file(text);
                let args = NodeArgs {
                    config: Some(f.path().into()),
                    ..NodeArgs::default()
                };
                let err = load_config::<Demo>("demo", &args).unwrap_err().to_string();
                assert!(
                    err.to_lowercase().contains(needle),
                    "{text:?}: {err} lacks {needle}"
                );
            }
            Ok(())
        });
    }
}
