//! `bvip config`: the effective configuration of the services, as each would load it here (defaults <
//! the `--config` file < `BVIP_*` environment < flags), printed as TOML with each value's source, and
//! checked as each service checks it at start.

use std::fmt::Write as _;

use anyhow::Context;
use bvip_cli::exit::Exit;
use bvip_node::{NodeArgs, NodeConfig, Sources};
use serde::{Serialize, de::DeserializeOwned};

use crate::watch::SERVICES;

/// Flags of `bvip config`.
#[derive(Debug, clap::Args)]
pub struct ConfigArgs {
    /// The services to show [default: all five].
    #[arg(value_parser = clap::builder::PossibleValuesParser::new(SERVICES))]
    pub services: Vec<String>,
}

/// Runs `bvip config`: a configuration a service would refuse is an error naming the key (exit 3).
pub fn run(args: ConfigArgs, node: &NodeArgs) -> anyhow::Result<()> {
    let services: Vec<&str> = if args.services.is_empty() {
        SERVICES.to_vec()
    } else {
        args.services.iter().map(String::as_str).collect()
    };
    let mut out = String::from(
        "# The effective configuration: defaults < file (--config, BVIP_CONFIG) < BVIP_* environment <\n\
         # flags. After each value, where it came from. Options left unset are not printed.\n",
    );
    for (i, service) in services.iter().enumerate() {
        let shared = i == 0;
        match *service {
            "gateway" => show::<bvip_gateway::Config>(&mut out, service, node, shared, |_| Ok(()))?,
            "mapping" => show::<bvip_mapping::Config>(&mut out, service, node, shared, |_| Ok(()))?,
            "planner" => {
                show::<bvip_planner::Config>(&mut out, service, node, shared, |c| c.validate())?
            }
            "predictor" => {
                show::<bvip_predictor::Config>(&mut out, service, node, shared, |c| c.validate())?
            }
            "mpc" => show::<bvip_mpc::Config>(&mut out, service, node, shared, |c| c.validate())?,
            other => unreachable!("clap admits only the services, not {other}"),
        }
    }
    print!("{out}");
    Ok(())
}

/// Appends `service`'s table (and, when `shared`, the `[bus]` and `[node]` tables every service reads).
fn show<S>(
    out: &mut String,
    service: &str,
    node: &NodeArgs,
    shared: bool,
    validate: impl FnOnce(&S) -> Result<(), bvip_types::InvalidSetting>,
) -> anyhow::Result<()>
where
    S: Serialize + DeserializeOwned + Default,
{
    let (config, sources): (NodeConfig<S>, Sources) =
        bvip_node::load_config_with_sources(service, node)
            .context(Exit::Config)
            .with_context(|| format!("the {service} configuration"))?;
    validate(&config.service)
        .context(Exit::Config)
        .with_context(|| format!("the {service} configuration"))?;
    if shared {
        emit(out, "bus", &toml::Table::try_from(&config.bus)?, &sources);
        let mut table = toml::Table::new();
        table.insert(
            "heartbeat_period_s".into(),
            config.heartbeat_period_s.into(),
        );
        emit(out, "node", &table, &sources);
    }
    emit(
        out,
        service,
        &toml::Table::try_from(&config.service)?,
        &sources,
    );
    Ok(())
}

/// Appends `[path]` with its values, each followed by its source, then its sub-tables.
fn emit(out: &mut String, path: &str, table: &toml::Table, sources: &Sources) {
    let _ = writeln!(out, "\n[{path}]");
    for (key, value) in table.iter().filter(|(_, v)| !v.is_table()) {
        let line = format!("{key} = {value}");
        let _ = writeln!(out, "{line:<48} # {}", sources.of(&format!("{path}.{key}")));
    }
    for (key, value) in table {
        if let toml::Value::Table(sub) = value {
            emit(out, &format!("{path}.{key}"), sub, sources);
        }
    }
}
