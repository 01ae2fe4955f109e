//! `bvip-predictor`: runs the Human Motion Predictor (HMP) and the Robot Dynamics Model (RDM) on ONNX
//! models and publishes their forecasts every model step. Subscribes to the person, the robot, the
//! leash and the velocity commands; answers `srv/predictor/reload` and reloads on SIGHUP. The models
//! and the row logic live in bvip-models; this file only wires them to the bus.

use std::time::{Duration, Instant};

use anyhow::Context;
use bvip_bus::topics;
use bvip_models::contract::STEP_S;
use bvip_models::{Architecture, Predictors};
use bvip_msgs::{self as msgs, HeaderStamper};
use bvip_predictor::{Config, SERVICE};
use clap::Parser;

/// Runs the Human Motion Predictor (HMP) and the Robot Dynamics Model (RDM) on ONNX models and
/// publishes their forecasts.
#[derive(Debug, Parser)]
#[command(name = "bvip-predictor", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
    /// Folder of the ONNX models and sidecars; overrides [predictor.models].dir.
    #[arg(long, value_name = "DIR")]
    models: Option<std::path::PathBuf>,
    /// HMP architecture (tcn, lstm, cnn, linear, geoc); overrides [predictor.models].hmp.
    #[arg(long, value_name = "ARCH")]
    hmp_model: Option<Architecture>,
    /// RDM architecture (tcn, lstm, cnn, vdcm); overrides [predictor.models].rdm.
    #[arg(long, value_name = "ARCH")]
    rdm_model: Option<Architecture>,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, config) =
        bvip_node::start::<Config>(SERVICE, env!("CARGO_PKG_VERSION"), &cli.node).await?;
    let mut settings = config.service;
    let m = &mut settings.models;
    m.dir = cli.models.unwrap_or(m.dir.clone());
    m.hmp = cli.hmp_model.unwrap_or(m.hmp);
    m.rdm = cli.rdm_model.unwrap_or(m.rdm);
    settings.validate()?;
    let core = Predictors::new(settings.models.clone()).context("loading the models")?;
    let result = tokio::select! {
        r = run(node.bus().clone(), core, &settings, node.status().clone()) => r,
        _ = bvip_node::shutdown_signal() => Ok(()),
    };
    node.stop().await?;
    result
}

async fn run(
    bus: std::sync::Arc<bvip_bus::Bus>,
    mut core: Predictors,
    settings: &Config,
    status: bvip_node::NodeStatus,
) -> anyhow::Result<()> {
    let robots = bus.subscriber(topics::ROBOT_STATE).await?;
    let people = bus.subscriber(topics::HUMAN_STATE).await?;
    let leashes = bus.subscriber(topics::LEASH_STATE).await?;
    let commands = bus.subscriber(topics::VELOCITY_COMMAND).await?;
    let reloads = bus.queryable(topics::RELOAD_MODELS_SERVICE).await?;
    let human_out = bus.publisher(topics::HUMAN_FORECAST).await?;
    let robot_out = bus.publisher(topics::ROBOT_FORECAST).await?;
    let robot_id = bus.keys().robot_id().to_owned();
    let mut human_stamper = HeaderStamper::new(robot_id.clone(), "map");
    let mut robot_stamper = HeaderStamper::new(robot_id.clone(), "base_link");
    let mut reply_stamper = HeaderStamper::new(robot_id, "");
    let mut hangups = hangup_signal()?;
    let epoch = Instant::now();
    let now_s = || epoch.elapsed().as_secs_f64();
    let mut tick = tokio::time::interval(Duration::from_secs_f64(STEP_S));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut announced_ready = false;
    loop {
        let outcome: anyhow::Result<()> = tokio::select! {
            r = robots.recv() => core.on_robot(&r?.message, now_s()).map_err(Into::into),
            r = people.recv() => core.on_human(&r?.message, now_s()).map_err(Into::into),
            r = leashes.recv() => core.on_leash(&r?.message, now_s()).map_err(Into::into),
            r = commands.recv() => core.on_command(&r?.message, now_s()).map_err(Into::into),
            r = reloads.recv() => {
                let request = r?;
                let mut answer = core.reload(&request.message);
                report_reload(&answer);
                answer.header = Some(reply_stamper.stamp());
                request.reply(&answer).await.context("reload reply")
            }
            _ = hangups.recv() => {
                report_reload(&core.reload(&msgs::ReloadModelsRequest::default()));
                Ok(())
            }
            _ = tick.tick() => {
                // A TCN rollout takes milliseconds: tell the runtime this worker is busy.
                let forecasts = tokio::task::block_in_place(|| core.tick(now_s(), settings.horizon_steps, settings.guide_tension_n))?;
                let ready = forecasts.human.is_some() && forecasts.robot.is_some();
                if ready != announced_ready {
                    announced_ready = ready;
                    let (state, detail) = if ready {
                        ("ok", "forecasting".to_owned())
                    } else {
                        ("starting", format!(
                            "history: HMP {}/{}, RDM {}/{} steps",
                            core.hmp().rows(), core.hmp().needed(),
                            core.rdm().rows(), core.rdm().needed()
                        ))
                    };
                    status.set(state, &detail);
                    tracing::info!(ready, "{detail}");
                }
                if let Some(mut f) = forecasts.human {
                    let mut header = human_stamper.stamp();
                    header.source_stamp_ns = forecasts.source_stamp_ns;
                    f.header = Some(header);
                    human_out.put(&f).await.context("publish the human forecast")?;
                }
                if let Some(mut f) = forecasts.robot {
                    let mut header = robot_stamper.stamp();
                    header.source_stamp_ns = forecasts.source_stamp_ns;
                    f.header = Some(header);
                    robot_out.put(&f).await.context("publish the robot forecast")?;
                }
                Ok(())
            }
        };
        if let Err(e) = outcome {
            tracing::warn!(error = %e, "predictor");
        }
    }
}

fn report_reload(answer: &msgs::ReloadModelsResponse) {
    if answer.error.is_empty() {
        tracing::info!(
            hmp = %answer.hmp_model, rdm = %answer.rdm_model, "reload done"
        );
    } else {
        tracing::warn!(error = %answer.error, "reload refused; the previous models stay");
    }
}

/// SIGHUP: reload the models, as daemons reload their configuration.
fn hangup_signal() -> anyhow::Result<tokio::signal::unix::Signal> {
    tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup())
        .context("installing the SIGHUP handler")
}
