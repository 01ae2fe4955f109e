//! Session configuration: an optional Zenoh JSON5 file plus the overrides a deployment needs.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::BusError;

/// Default robot id when none is configured.
pub const DEFAULT_ROBOT_ID: &str = "guide1";
/// Where `bvip router` listens by default, and where the other processes connect by default.
pub const DEFAULT_ROUTER_ENDPOINT: &str = "tcp/127.0.0.1:7447";
/// Where a peer listens by default when no Zenoh file is given: loopback, any free port, so processes on one
/// machine can talk directly once the router has introduced them.
pub const DEFAULT_PEER_LISTEN: &str = "tcp/127.0.0.1:0";

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Talks to peers directly and through routers.
    Peer,
    /// Talks only through the router it connects to.
    Client,
    /// Routes for others (what `bvip router` runs).
    Router,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

impl std::str::FromStr for Mode {
    type Err = BusError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "peer" => Ok(Mode::Peer),
            "client" => Ok(Mode::Client),
            "router" => Ok(Mode::Router),
            other => Err(BusError::Config(format!(
                "mode `{other}` is not one of peer, client, router"
            ))),
        }
    }
}

/// How a process joins the bus. Without `zenoh_config`, the built-in local defaults apply (peer, connect to
/// [`DEFAULT_ROUTER_ENDPOINT`], listen on [`DEFAULT_PEER_LISTEN`], no multicast scouting); with it, the file's
/// settings apply. Every field set here overrides either.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BusConfig {
    /// Robot id: the `<robot_id>` chunk of every key.
    pub robot_id: String,
    /// A Zenoh JSON5 configuration file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh_config: Option<PathBuf>,
    /// Session mode.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mode: Option<Mode>,
    /// Endpoints to connect to, e.g. `tcp/192.168.1.10:7447`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub connect: Option<Vec<String>>,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub listen: Option<Vec<String>>,
    /// Multicast scouting (discovering peers on the LAN by UDP multicast).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub multicast_scouting: Option<bool>,
    /// Send control-class samples without batching (lower latency, a little more CPU and packets).
    pub express: bool,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            robot_id: DEFAULT_ROBOT_ID.to_owned(),
            zenoh_config: None,
            mode: None,
            connect: None,
            listen: None,
            multicast_scouting: None,
            express: true,
        }
    }
}

impl BusConfig {
    /// A config for tests and tools: this robot id, peer mode, the given endpoints, nothing else.
    pub fn local(robot_id: &str, connect: Vec<String>, listen: Vec<String>) -> Self {
        Self {
            robot_id: robot_id.to_owned(),
            mode: Some(Mode::Peer),
            connect: Some(connect),
            listen: Some(listen),
            multicast_scouting: Some(false),
            ..Self::default()
        }
    }

    /// The Zenoh configuration this describes.
    pub fn to_zenoh(&self) -> Result<zenoh::Config, BusError> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                BusError::Config(format!("zenoh config file {}: {e}", path.display()))
            })?,
            None => {
                let mut c = zenoh::Config::default();
                set(&mut c, "mode", &json_str(Mode::Peer.as_str()))?;
                set(
                    &mut c,
                    "connect/endpoints",
                    &json_list(&[DEFAULT_ROUTER_ENDPOINT.to_owned()]),
                )?;
                set(
                    &mut c,
                    "listen/endpoints",
                    &json_list(&[DEFAULT_PEER_LISTEN.to_owned()]),
                )?;
                set(&mut c, "scouting/multicast/enabled", "false")?;
                c
            }
        };
        if let Some(mode) = self.mode {
            set(&mut config, "mode", &json_str(mode.as_str()))?;
        }
        if let Some(connect) = &self.connect {
            set(&mut config, "connect/endpoints", &json_list(connect))?;
        }
        if let Some(listen) = &self.listen {
            set(&mut config, "listen/endpoints", &json_list(listen))?;
        }
        if let Some(multicast) = self.multicast_scouting {
            set(
                &mut config,
                "scouting/multicast/enabled",
                if multicast { "true" } else { "false" },
            )?;
        }
        Ok(config)
    }
}

fn set(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), BusError> {
    config
        .insert_json5(key, value)
        .map_err(|e| BusError::Config(format!("zenoh setting `{key}` = {value}: {e}")))
}

fn json_str(s: &str) -> String {
    serde_json::Value::String(s.to_owned()).to_string()
}

fn json_list(items: &[String]) -> String {
    serde_json::Value::from(items.to_vec()).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_build_a_zenoh_config() {
        BusConfig::default().to_zenoh().unwrap();
        BusConfig::local("r", vec!["tcp/127.0.0.1:1".into()], vec![])
            .to_zenoh()
            .unwrap();
    }

    #[test]
    fn bad_endpoint_and_missing_file_name_the_culprit() {
        let bad = BusConfig {
            connect: Some(vec!["nonsense".into()]),
            ..BusConfig::default()
        };
        let err = bad.to_zenoh().unwrap_err().to_string();
        assert!(err.contains("connect/endpoints"), "{err}");

        let missing = BusConfig {
            zenoh_config: Some("/nonexistent/zenoh.json5".into()),
            ..BusConfig::default()
        };
        let err = missing.to_zenoh().unwrap_err().to_string();
        assert!(err.contains("/nonexistent/zenoh.json5"), "{err}");
    }

    #[test]
    fn mode_parses() {
        assert_eq!("client".parse::<Mode>().unwrap(), Mode::Client);
        assert!("server".parse::<Mode>().is_err());
    }
}
