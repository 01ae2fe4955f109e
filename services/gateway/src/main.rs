//! `bvip-gateway`: the only service on the robot. Runs the control loop (safety layer, drivers, tension
//! loop) on its own thread at 500 Hz and exchanges commands and sensor states with the bus.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use bvip_bus::topics;
use bvip_gateway::control::{ControlLoop, Incoming, Outgoing, Rates, SafetyEvent};
use bvip_gateway::mailbox::{Mailbox, Posted};
use bvip_gateway::sim::SimBackend;
use bvip_gateway::{Config, SERVICE};
use bvip_msgs::{self as msgs, clock::monotonic_ns};
use bvip_node::{Output, Runtime};
use clap::Parser;

/// The robot's gateway: drives the quadruped and the leash motor, and is the last line of safety.
#[derive(Debug, Parser)]
#[command(name = "bvip-gateway", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
}

/// What the runtime drives: every topic the gateway publishes, fed by the control thread. Commands go
/// to the control thread straight from their inputs ([`Runtime::forward`]), never through the loop.
struct Outputs {
    odom: Output<msgs::RobotState>,
    leash: Output<msgs::LeashState>,
    scan: Output<msgs::LaserScan>,
    torso: Output<msgs::TorsoDetection>,
    status: Output<msgs::GatewayStatus>,
    truth_robot: Output<msgs::RobotState>,
    truth_human: Output<msgs::HumanState>,
    sim_status: Output<msgs::SimStatus>,
}

/// Messages the control thread may have waiting for the bus: two seconds of its output. Past it, the
/// bus is stalled (a lost link, say) and the newest messages are dropped and counted: the control loop
/// never waits for the bus, and the process does not grow with the stall.
const OUTGOING_CAPACITY: usize = 4096;

/// Hands commands to the control thread, each stamped with its arrival time.
fn to_control<M: 'static>(
    mailbox: &Arc<Mailbox>,
    wrap: fn(M) -> Incoming,
) -> impl Fn(M) -> anyhow::Result<()> + Send + Sync + 'static {
    let mailbox = mailbox.clone();
    move |c| {
        match mailbox.post(wrap(c), monotonic_ns()) {
            Posted::Queued | Posted::Superseded => {}
            Posted::EngageOverflowed => {
                tracing::warn!(
                    "e-stops arrive faster than the control loop takes them: engaging once for them"
                )
            }
            Posted::ResetDropped => {
                tracing::warn!(
                    "e-stop reset dropped: e-stops arrive faster than the control loop takes them"
                )
            }
        }
        Ok(())
    }
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, config) =
        bvip_node::start::<Config>(SERVICE, env!("CARGO_PKG_VERSION"), &cli.node).await?;
    let settings: Config = config.service;
    settings.validate()?;
    let backend = settings
        .sim
        .backend()
        .context("gateway: cannot start the simulation backend")?
        .with_robot_id(node.bus().keys().robot_id());
    let rates = Rates::default();
    let mut control = ControlLoop::new(backend, &settings, rates, node.bus().keys().robot_id());
    let latch = settings.estop_latch_file.clone();
    if let Some(dir) = latch
        .as_deref()
        .and_then(std::path::Path::parent)
        .filter(|d| !d.as_os_str().is_empty())
    {
        std::fs::create_dir_all(dir).with_context(|| {
            format!(
                "gateway.estop_latch_file: cannot make its folder {}",
                dir.display()
            )
        })?;
    }
    if let Some(path) = &latch
        && path.exists()
    {
        tracing::warn!(file = %path.display(), "an e-stop latched before the restart holds: reset it to move");
        control.command(
            &Incoming::EStop(msgs::EStop {
                engage: true,
                reason: format!("latched before a restart ({})", path.display()),
                ..Default::default()
            }),
            monotonic_ns(),
        );
    }
    let mut rt = Runtime::new(node);
    let outputs = Outputs {
        odom: rt.output(topics::ROBOT_ODOM).await?,
        leash: rt.output(topics::LEASH_STATE).await?,
        scan: rt.output(topics::LASER_SCAN).await?,
        torso: rt.output(topics::TORSO_DETECTION).await?,
        status: rt.output(topics::GATEWAY_STATUS).await?,
        truth_robot: rt.output(topics::SIM_TRUTH_ROBOT).await?,
        truth_human: rt.output(topics::SIM_TRUTH_HUMAN).await?,
        sim_status: rt.output(topics::SIM_STATUS).await?,
    };
    let mailbox = Arc::new(Mailbox::default());
    rt.forward(
        topics::VELOCITY_COMMAND,
        to_control(&mailbox, Incoming::Velocity),
    )
    .await?;
    rt.forward(topics::LEASH_COMMAND, to_control(&mailbox, Incoming::Leash))
        .await?;
    rt.forward(topics::ESTOP, to_control(&mailbox, Incoming::EStop))
        .await?;
    let (out_tx, out_rx) = tokio::sync::mpsc::channel::<Outgoing>(OUTGOING_CAPACITY);
    rt.on_channel(out_rx, |o: &mut Outputs, m, ctx| {
        match m {
            Outgoing::Odometry(x) => ctx.put(&o.odom, x),
            Outgoing::Leash(x) => ctx.put(&o.leash, x),
            Outgoing::Scan(x) => ctx.put(&o.scan, x),
            Outgoing::Torso(x) => ctx.put(&o.torso, x),
            Outgoing::Status(x) => ctx.put(&o.status, x),
            Outgoing::TruthRobot(x) => ctx.put(&o.truth_robot, x),
            Outgoing::TruthHuman(x) => ctx.put(&o.truth_human, x),
            Outgoing::SimStatus(x) => ctx.put(&o.sim_status, x),
        }
        Ok(())
    });
    let stop = Arc::new(AtomicBool::new(false));
    let worker = {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("gateway-control".into())
            .spawn(move || run_loop(control, rates, &mailbox, out_tx, stop, latch))
            .context("gateway: cannot start the control thread")?
    };
    tracing::info!(backend = "sim", person = %settings.sim.person, "control loop running at 500 Hz");
    let result = rt.run(outputs).await;
    stop.store(true, Ordering::Relaxed);
    // The control thread brakes the robot to rest before it ends; a panic there has already stopped
    // the drivers through the loop's drop guard.
    if worker.join().is_err() {
        tracing::error!("the control thread panicked; its drop guard stopped the drivers");
    }
    result
}

/// The control thread: one tick every period, commands drained before each tick.
fn run_loop(
    mut control: ControlLoop<SimBackend>,
    rates: Rates,
    mailbox: &Mailbox,
    out: tokio::sync::mpsc::Sender<Outgoing>,
    stop: Arc<AtomicBool>,
    latch: Option<std::path::PathBuf>,
) {
    let period = Duration::from_secs_f64(rates.tick_s);
    let mut next = Instant::now();
    let mut messages = Vec::new();
    let mut commands = Vec::new();
    let mut dropped: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else if now - next > 20 * period {
            // Far behind (the machine stalled): resynchronise instead of bursting ticks.
            next = now;
        }
        mailbox.take(&mut commands);
        for (incoming, at) in commands.drain(..) {
            let was = control.estop_latched();
            control.command(&incoming, at);
            if let Some(path) = &latch
                && control.estop_latched() != was
            {
                persist_latch(path, control.estop_latched());
            }
        }
        control.tick(monotonic_ns(), &mut messages);
        // Logged here, not by the publishing task: a bus blocked by a lost link must not delay them.
        for e in control.take_events() {
            log_safety_event(&e);
        }
        for m in messages.drain(..) {
            match out.try_send(m) {
                Ok(()) => {}
                Err(tokio::sync::mpsc::error::TrySendError::Full(_)) => {
                    dropped += 1;
                    // The first, then every thousandth: a stalled bus is one line a second or so.
                    if dropped % 1000 == 1 {
                        tracing::warn!(
                            dropped,
                            "the bus is not taking the gateway's messages: the newest are dropped"
                        );
                    }
                }
                Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) => {
                    // The publishing side is gone: the process is ending. Brake first.
                    brake_to_rest(&mut control, period);
                    return;
                }
            }
        }
    }
    brake_to_rest(&mut control, period);
}

/// Keeps the e-stop latch in `path` across restarts: the file exists exactly while it is latched,
/// written through to the disk (file and folder fsynced) before the loop goes on.
fn persist_latch(path: &std::path::Path, latched: bool) {
    let result = (|| -> std::io::Result<()> {
        if latched {
            let mut f = std::fs::File::create(path)?;
            std::io::Write::write_all(&mut f, b"e-stop latched; reset it with an e-stop reset\n")?;
            f.sync_all()?;
        } else if path.exists() {
            std::fs::remove_file(path)?;
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::File::open(dir)?.sync_all()?;
        }
        Ok(())
    })();
    if let Err(e) = result {
        tracing::error!(file = %path.display(), error = %e, latched, "cannot keep the e-stop latch on disk");
    }
}

/// The longest a gateway that exits keeps braking, s: from the top speed at the e-stop's deceleration
/// with room to spare.
const SHUTDOWN_BRAKING_S: f64 = 3.0;

/// Brakes the robot to rest before the gateway exits, ticking at the loop's period (the bus may be
/// gone: nothing is published); the drop guard then leaves no motion and the hold tension.
fn brake_to_rest(control: &mut ControlLoop<SimBackend>, period: Duration) {
    control.begin_shutdown();
    let started = Instant::now();
    let mut messages = Vec::new();
    while !control.at_rest() && started.elapsed().as_secs_f64() < SHUTDOWN_BRAKING_S {
        control.tick(monotonic_ns(), &mut messages);
        messages.clear();
        std::thread::sleep(period);
    }
    tracing::info!(
        braking_ms = started.elapsed().as_secs_f64() * 1e3,
        at_rest = control.at_rest(),
        "exiting: the robot braked to rest, the leash at its hold"
    );
}

/// One log line per stage of a deadman stop (what the operator and the partition test read) and per
/// fault stop.
fn log_safety_event(event: &SafetyEvent) {
    match *event {
        SafetyEvent::DeadmanBraking {
            command_age_s,
            speed_mps,
            yaw_rate_radps,
        } => tracing::warn!(
            command_age_ms = command_age_s * 1e3,
            speed_mps,
            yaw_rate_radps,
            "deadman: no fresh command, braking"
        ),
        SafetyEvent::AtRest { command_age_s } => tracing::warn!(
            command_age_ms = command_age_s * 1e3,
            "deadman: robot at rest"
        ),
        SafetyEvent::Resumed { stopped_s } => {
            tracing::info!(stopped_s, "deadman: fresh commands, resuming")
        }
        SafetyEvent::FaultStop { failing_for_s } => tracing::error!(
            failing_for_ms = failing_for_s * 1e3,
            "fault stop: a driver or sensor kept failing; braking, latched until an e-stop reset"
        ),
        SafetyEvent::OdometryFault { alarm } => tracing::error!(
            fault = %alarm.describe(),
            "fault stop: the odometry says what the robot cannot do, or a stop did not brake; \
             latched until an e-stop reset"
        ),
        SafetyEvent::ProtectiveStop { alarm } => tracing::error!(
            ?alarm,
            "protective stop: the leash measured what no guide may do; braking, leash at its hold, \
             latched until an e-stop reset"
        ),
        SafetyEvent::Collision {
            action,
            nearest_m,
            time_to_collision_s,
        } => tracing::warn!(
            ?action,
            nearest_m,
            time_to_collision_s,
            "collision monitor: holding the robot back"
        ),
    }
}
