//! `bvip-predictor`: runs the Human Motion Predictor (HMP) and the Robot Dynamics Model (RDM) on ONNX
//! models and publishes their forecasts every model step. Subscribes to the person, the robot, the
//! leash and the velocity commands; answers `srv/predictor/reload` and reloads on SIGHUP. The models
//! and the row logic live in bvip-models; this file only wires them to the bus.

use std::time::Duration;

use anyhow::Context;
use bvip_bus::topics;
use bvip_models::contract::STEP_S;
use bvip_models::{Architecture, Predictors};
use bvip_msgs::{self as msgs, HeaderStamper};
use bvip_node::Runtime;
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

/// The models, the forecast settings and the stamps of what the service publishes.
struct Predictor {
    models: Predictors,
    settings: Config,
    ready: bool,
    human_stamper: HeaderStamper,
    robot_stamper: HeaderStamper,
    reply_stamper: HeaderStamper,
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
    let models = Predictors::new(settings.models.clone()).context("loading the models")?;
    let robot_id = node.bus().keys().robot_id().to_owned();
    let mut rt = Runtime::new(node);
    let human_out = rt.output(topics::HUMAN_FORECAST).await?;
    let robot_out = rt.output(topics::ROBOT_FORECAST).await?;
    rt.on(topics::ROBOT_STATE, |p: &mut Predictor, m, ctx| {
        Ok(p.models.on_robot(&m, ctx.now_s())?)
    })
    .await?;
    rt.on(topics::HUMAN_STATE, |p: &mut Predictor, m, ctx| {
        Ok(p.models.on_human(&m, ctx.now_s())?)
    })
    .await?;
    rt.on(topics::LEASH_STATE, |p: &mut Predictor, m, ctx| {
        Ok(p.models.on_leash(&m, ctx.now_s())?)
    })
    .await?;
    rt.on(topics::VELOCITY_COMMAND, |p: &mut Predictor, m, ctx| {
        Ok(p.models.on_command(&m, ctx.now_s())?)
    })
    .await?;
    rt.serve(
        topics::RELOAD_MODELS_SERVICE,
        |p: &mut Predictor, request, _| {
            let mut answer = p.models.reload(request);
            report_reload(&answer);
            answer.header = Some(p.reply_stamper.stamp());
            Ok(answer)
        },
    )
    .await?;
    rt.on_channel(hangups()?, |p: &mut Predictor, (), _| {
        report_reload(&p.models.reload(&msgs::ReloadModelsRequest::default()));
        Ok(())
    });
    rt.every(
        Duration::from_secs_f64(STEP_S),
        move |p: &mut Predictor, ctx| {
            let (steps, guide_n) = (p.settings.horizon_steps, p.settings.guide_tension_n);
            let forecasts = p.models.tick(ctx.now_s(), steps, guide_n)?;
            let ready = forecasts.human.is_some() && forecasts.robot.is_some();
            if ready != p.ready {
                p.ready = ready;
                let (state, detail) = if ready {
                    ("ok", "forecasting".to_owned())
                } else {
                    let (h, r) = (p.models.hmp(), p.models.rdm());
                    let detail = format!(
                        "history: HMP {}/{}, RDM {}/{} steps",
                        h.rows(),
                        h.needed(),
                        r.rows(),
                        r.needed()
                    );
                    ("starting", detail)
                };
                ctx.status().set(state, &detail);
                tracing::info!(ready, "{detail}");
            }
            if let Some(mut f) = forecasts.human {
                let mut header = p.human_stamper.stamp();
                header.source_stamp_ns = forecasts.source_stamp_ns;
                f.header = Some(header);
                ctx.put(&human_out, f);
            }
            if let Some(mut f) = forecasts.robot {
                let mut header = p.robot_stamper.stamp();
                header.source_stamp_ns = forecasts.source_stamp_ns;
                f.header = Some(header);
                ctx.put(&robot_out, f);
            }
            Ok(())
        },
    );
    let predictor = Predictor {
        models,
        settings,
        ready: false,
        human_stamper: HeaderStamper::new(robot_id.clone(), "map"),
        robot_stamper: HeaderStamper::new(robot_id.clone(), "base_link"),
        reply_stamper: HeaderStamper::new(robot_id, ""),
    };
    rt.run(predictor).await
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

/// SIGHUP, as daemons reload their configuration: one item per signal (or per burst of them).
fn hangups() -> anyhow::Result<tokio::sync::mpsc::Receiver<()>> {
    let mut signal = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup())
        .context("installing the SIGHUP handler")?;
    // One reload pending is enough: hangups while it waits are the same request.
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    tokio::spawn(async move {
        while signal.recv().await.is_some() {
            if let Err(tokio::sync::mpsc::error::TrySendError::Closed(())) = tx.try_send(()) {
                break;
            }
        }
    });
    Ok(rx)
}
