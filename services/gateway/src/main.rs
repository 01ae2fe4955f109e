//! `bvip-gateway`: the only service on the robot. Runs the control loop (safety layer, drivers, tension
//! loop) on its own thread at 500 Hz and exchanges commands and sensor states with the bus.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use bvip_bus::topics;
use bvip_gateway::control::{ControlLoop, Incoming, Outgoing, Rates, SafetyEvent};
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

/// Hands commands to the control thread, each stamped with its arrival time.
fn to_control<M: 'static>(
    commands: &std::sync::mpsc::Sender<(Incoming, u64)>,
    wrap: fn(M) -> Incoming,
) -> impl Fn(M) -> anyhow::Result<()> + Send + Sync + 'static {
    let commands = commands.clone();
    move |c| {
        commands
            .send((wrap(c), monotonic_ns()))
            .map_err(|_| anyhow::anyhow!("the control thread stopped"))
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
        .context("gateway: cannot start the simulation backend")?;
    let rates = Rates::default();
    let control = ControlLoop::new(
        backend,
        settings.limits.clone(),
        settings.tension,
        settings.collision.clone(),
        rates,
        node.bus().keys().robot_id(),
    );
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
    let (cmd_tx, cmd_rx) = std::sync::mpsc::channel::<(Incoming, u64)>();
    rt.forward(
        topics::VELOCITY_COMMAND,
        to_control(&cmd_tx, Incoming::Velocity),
    )
    .await?;
    rt.forward(topics::LEASH_COMMAND, to_control(&cmd_tx, Incoming::Leash))
        .await?;
    rt.forward(topics::ESTOP, to_control(&cmd_tx, Incoming::EStop))
        .await?;
    drop(cmd_tx);
    let (out_tx, out_rx) = tokio::sync::mpsc::unbounded_channel::<Outgoing>();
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
            .spawn(move || run_loop(control, rates, cmd_rx, out_tx, stop))
            .context("gateway: cannot start the control thread")?
    };
    tracing::info!(backend = "sim", person = %settings.sim.person, "control loop running at 500 Hz");
    let result = rt.run(outputs).await;
    stop.store(true, Ordering::Relaxed);
    let _ = worker.join();
    result
}

/// The control thread: one tick every period, commands drained before each tick.
fn run_loop(
    mut control: ControlLoop<SimBackend>,
    rates: Rates,
    commands: std::sync::mpsc::Receiver<(Incoming, u64)>,
    out: tokio::sync::mpsc::UnboundedSender<Outgoing>,
    stop: Arc<AtomicBool>,
) {
    let period = Duration::from_secs_f64(rates.tick_s);
    let mut next = Instant::now();
    let mut messages = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else if now - next > 20 * period {
            // Far behind (the machine stalled): resynchronise instead of bursting ticks.
            next = now;
        }
        while let Ok((incoming, at)) = commands.try_recv() {
            control.command(&incoming, at);
        }
        control.tick(monotonic_ns(), &mut messages);
        // Logged here, not by the publishing task: a bus blocked by a lost link must not delay them.
        for e in control.take_events() {
            log_safety_event(&e);
        }
        for m in messages.drain(..) {
            if out.send(m).is_err() {
                return;
            }
        }
    }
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
