//! `deploy/bvip.toml` documents every service's settings with their built-in defaults: keep it so.

use std::fmt::Debug;

use serde::de::DeserializeOwned;

fn table() -> toml::Table {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/bvip.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The `[name]` table equals `T::default()`.
fn holds_defaults<T: DeserializeOwned + Default + PartialEq + Debug>(name: &str) -> T {
    let config: T = table()[name]
        .clone()
        .try_into()
        .unwrap_or_else(|e| panic!("deploy/bvip.toml [{name}]: {e}"));
    assert_eq!(config, T::default(), "deploy/bvip.toml [{name}]");
    config
}

#[test]
fn the_deploy_config_holds_every_documented_default() {
    holds_defaults::<bvip_bus::BusConfig>("bus");
    holds_defaults::<bvip_planner::Config>("planner")
        .validate()
        .unwrap();
    holds_defaults::<bvip_predictor::Config>("predictor")
        .validate()
        .unwrap();
    holds_defaults::<bvip_mpc::Config>("mpc")
        .validate()
        .unwrap();
    holds_defaults::<bvip_gateway::Config>("gateway")
        .validate()
        .unwrap();
}
