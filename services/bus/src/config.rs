//! Session configuration: an optional Zenoh JSON5 file plus the overrides a deployment needs.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::BusError;
use crate::keys::Role;

/// Default robot id when none is configured.
pub const DEFAULT_ROBOT_ID: &str = "guide1";
/// Where `bvip router` listens by default, and where the other processes connect by default.
pub const DEFAULT_ROUTER_ENDPOINT: &str = "tcp/127.0.0.1:7447";
/// Where a peer listens by default when no Zenoh file is given: loopback, any free port, so processes on one
/// machine can talk directly once the router has introduced them.
pub const DEFAULT_PEER_LISTEN: &str = "tcp/127.0.0.1:0";
/// In a TLS bundle folder ([`BusConfig::tls`]): the certificate of the CA that signs every host's.
pub const TLS_CA_FILE: &str = "ca.pem";
/// In a TLS bundle folder: this host's certificate (its common name is its identity for access control).
pub const TLS_CERT_FILE: &str = "cert.pem";
/// In a TLS bundle folder: this host's private key (unencrypted PKCS#8 PEM).
pub const TLS_KEY_FILE: &str = "key.pem";
/// The common name `deploy/tls/make-certs.sh` gives a role's certificate: `bvip-<role>`.
pub fn default_identity(role: Role) -> String {
    format!("bvip-{}", role.name())
}

/// The most batches Zenoh lets a link queue per priority ([`BusConfig::express_queue_batches`]).
pub const EXPRESS_QUEUE_BATCHES_MAX: u8 = 16;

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
    /// Batches a link may hold queued per priority for the express classes (control and safety), 1-16.
    /// An express sample is a batch of its own, so Zenoh's default of 2 drops the third sample of a
    /// burst whenever the sending task is a millisecond late (on a loaded machine, about 1 % of the
    /// control samples); 16, Zenoh's maximum, keeps every one.
    pub express_queue_batches: u8,
    /// Mutual TLS on `quic/` (and `tls/`) endpoints: a folder holding [`TLS_CA_FILE`], [`TLS_CERT_FILE`]
    /// and [`TLS_KEY_FILE`] (one host's bundle from `deploy/tls/make-certs.sh`). Both ends present a
    /// certificate signed by the CA, and a client checks that the router's certificate names the host
    /// it connects to. Use `quic/`: Zenoh 1.10's `tls/` (TCP) link reads and writes one rustls stream
    /// from two tasks at once (eclipse-zenoh/zenoh#2557) and crashed our loop within minutes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tls: Option<PathBuf>,
    /// Access control, enforced by a router ([`crate::acl`]): which identity may publish what.
    pub access_control: AccessControlConfig,
}

/// Who may do what on a router's connections ([`crate::acl`]); identities are the common names of the
/// roles' TLS certificates, so it needs [`BusConfig::tls`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AccessControlConfig {
    /// Enforce it (router mode only); everything it does not allow is denied.
    pub enabled: bool,
    /// The certificates' common names of each role.
    pub identities: Identities,
}

/// The common names of each role's certificates (default: the one `bvip-<role>` that
/// `deploy/tls/make-certs.sh` issues). A name belongs to one role at most.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Identities {
    /// The gateway's.
    pub gateway: Vec<String>,
    /// The mapping service's.
    pub mapping: Vec<String>,
    /// The planner's.
    pub planner: Vec<String>,
    /// The predictor's.
    pub predictor: Vec<String>,
    /// The MPC's.
    pub mpc: Vec<String>,
    /// The operator's tools' (goal, e-stop and reset, queries).
    pub operator: Vec<String>,
}

impl Default for Identities {
    fn default() -> Self {
        let one = |role| vec![default_identity(role)];
        Self {
            gateway: one(Role::Gateway),
            mapping: one(Role::Mapping),
            planner: one(Role::Planner),
            predictor: one(Role::Predictor),
            mpc: one(Role::Mpc),
            operator: one(Role::Operator),
        }
    }
}

impl Identities {
    /// The common names of `role`.
    pub fn of(&self, role: Role) -> &[String] {
        match role {
            Role::Gateway => &self.gateway,
            Role::Mapping => &self.mapping,
            Role::Planner => &self.planner,
            Role::Predictor => &self.predictor,
            Role::Mpc => &self.mpc,
            Role::Operator => &self.operator,
        }
    }

    /// An error naming the first empty name or a name given to two roles (which would hold the rights
    /// of both).
    pub fn validate(&self) -> Result<(), BusError> {
        let mut seen: Vec<(&str, Role)> = Vec::new();
        for role in Role::ALL {
            for name in self.of(role) {
                if name.trim().is_empty() {
                    return Err(BusError::Config(format!(
                        "bus.access_control.identities.{role}: an empty common name"
                    )));
                }
                if let Some((_, other)) = seen.iter().find(|(n, _)| *n == name) {
                    return Err(BusError::Config(format!(
                        "bus.access_control.identities: {name:?} is both {other}'s and {role}'s: \
                         a certificate would hold the rights of both"
                    )));
                }
                seen.push((name, role));
            }
        }
        Ok(())
    }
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
            express_queue_batches: EXPRESS_QUEUE_BATCHES_MAX,
            tls: None,
            access_control: AccessControlConfig::default(),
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
        if !(1..=EXPRESS_QUEUE_BATCHES_MAX).contains(&self.express_queue_batches) {
            return Err(BusError::Config(format!(
                "bus.express_queue_batches = {}: must be between 1 and {EXPRESS_QUEUE_BATCHES_MAX}",
                self.express_queue_batches
            )));
        }
        // The control class is Zenoh's interactive-high priority, the safety class its real-time one.
        for priority in ["interactive_high", "real_time"] {
            set(
                &mut config,
                &format!("transport/link/tx/queue/size/{priority}"),
                &self.express_queue_batches.to_string(),
            )?;
        }
        if let Some(dir) = &self.tls {
            let file = |name: &str| -> Result<String, BusError> {
                let path = dir.join(name);
                if path.is_file() {
                    Ok(json_str(&path.display().to_string()))
                } else {
                    Err(BusError::Config(format!(
                        "bus.tls: no {name} in {} (make the bundles with deploy/tls/make-certs.sh)",
                        dir.display()
                    )))
                }
            };
            let (ca, cert, key) = (
                file(TLS_CA_FILE)?,
                file(TLS_CERT_FILE)?,
                file(TLS_KEY_FILE)?,
            );
            let mut endpoints = self.connect.iter().chain(&self.listen).flatten();
            if let Some(e) = endpoints.find(|e| e.starts_with("tls/")) {
                tracing::warn!(
                    endpoint = %e,
                    "Zenoh's tls/ link is unsound under concurrent traffic (eclipse-zenoh/zenoh#2557): \
                     use quic/ with the same certificates"
                );
            }
            let tls = "transport/link/tls";
            set(&mut config, &format!("{tls}/root_ca_certificate"), &ca)?;
            set(&mut config, &format!("{tls}/listen_certificate"), &cert)?;
            set(&mut config, &format!("{tls}/listen_private_key"), &key)?;
            set(&mut config, &format!("{tls}/connect_certificate"), &cert)?;
            set(&mut config, &format!("{tls}/connect_private_key"), &key)?;
            set(&mut config, &format!("{tls}/enable_mtls"), "true")?;
            set(
                &mut config,
                &format!("{tls}/verify_name_on_connect"),
                "true",
            )?;
        }
        if self.access_control.enabled {
            if self.tls.is_none() {
                return Err(BusError::Config(
                    "bus.access_control needs bus.tls: identities are the certificates' names"
                        .into(),
                ));
            }
            let keys = crate::Keys::new(&self.robot_id)?;
            let acl = crate::acl::access_control(&keys, &self.access_control)?;
            set(&mut config, "access_control", &acl.to_string())?;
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
    fn express_samples_get_a_deep_queue_and_a_queue_zenoh_cannot_have_is_refused() {
        let config = BusConfig::default().to_zenoh().unwrap();
        for priority in ["interactive_high", "real_time"] {
            let key = format!("transport/link/tx/queue/size/{priority}");
            assert_eq!(config.get_json(&key).unwrap(), "16", "{key}");
        }
        // Zenoh's other priorities keep its own default.
        let data = config
            .get_json("transport/link/tx/queue/size/data")
            .unwrap();
        assert_eq!(data, "2");
        for batches in [0, EXPRESS_QUEUE_BATCHES_MAX + 1] {
            let err = BusConfig {
                express_queue_batches: batches,
                ..BusConfig::default()
            }
            .to_zenoh()
            .unwrap_err()
            .to_string();
            assert!(err.contains("bus.express_queue_batches"), "{err}");
        }
    }

    #[test]
    fn mode_parses() {
        assert_eq!("client".parse::<Mode>().unwrap(), Mode::Client);
        assert!("server".parse::<Mode>().is_err());
    }
}
