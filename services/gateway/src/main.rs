//! `bvip-gateway`: the only service on the robot. Runs the control loop (safety layer, drivers, tension
//! loop) on its own thread at 500 Hz and exchanges commands and sensor states with the bus.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use bvip_bus::{Bus, topics};
use bvip_gateway::control::{ControlLoop, Incoming, Outgoing, Rates, SafetyEvent};
use bvip_gateway::sim::SimBackend;
use bvip_gateway::{Config, SERVICE};
use bvip_msgs::clock::monotonic_ns;
use clap::Parser;

/// The robot's gateway: drives the quadruped and the leash motor, and is the last line of safety.
#[derive(Debug, Parser)]
#[command(name = "bvip-gateway", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, config) =
        bvip_node::start::<Config>(SERVICE, env!("CARGO_PKG_VERSION"), &cli.node).await?;
    let settings: Config = config.service;
    let backend = settings
        .sim
        .backend()
        .context("gateway: cannot start the simulation backend")?;
    let rates = Rates::default();
    let control = ControlLoop::new(
        backend,
        settings.limits.clone(),
        settings.tension,
        rates,
        node.bus().keys().robot_id(),
    );
    let (cmd_tx, cmd_rx) = std::sync::mpsc::channel::<(Incoming, u64)>();
    let (out_tx, out_rx) = tokio::sync::mpsc::unbounded_channel::<Outgoing>();
    let stop = Arc::new(AtomicBool::new(false));
    let worker = {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("gateway-control".into())
            .spawn(move || run_loop(control, rates, cmd_rx, out_tx, stop))
            .context("gateway: cannot start the control thread")?
    };
    let bus = node.bus().clone();
    tracing::info!(backend = "sim", person = %settings.sim.person, "control loop running at 500 Hz");
    let result = tokio::select! {
        r = receive(bus.clone(), cmd_tx) => r,
        r = publish(bus.clone(), out_rx) => r,
        _ = bvip_node::shutdown_signal() => Ok(()),
    };
    stop.store(true, Ordering::Relaxed);
    let _ = worker.join();
    node.stop().await?;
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

/// Forwards the command topics to the control thread, stamped with their arrival time.
async fn receive(
    bus: Arc<Bus>,
    tx: std::sync::mpsc::Sender<(Incoming, u64)>,
) -> anyhow::Result<()> {
    let velocity = bus.subscriber(topics::VELOCITY_COMMAND).await?;
    let leash = bus.subscriber(topics::LEASH_COMMAND).await?;
    let estop = bus.subscriber(topics::ESTOP).await?;
    loop {
        let incoming = tokio::select! {
            r = velocity.recv() => Incoming::Velocity(r?.message),
            r = leash.recv() => Incoming::Leash(r?.message),
            r = estop.recv() => Incoming::EStop(r?.message),
        };
        if tx.send((incoming, monotonic_ns())).is_err() {
            anyhow::bail!("the control thread stopped");
        }
    }
}

/// Publishes what the control thread produces.
async fn publish(
    bus: Arc<Bus>,
    mut rx: tokio::sync::mpsc::UnboundedReceiver<Outgoing>,
) -> anyhow::Result<()> {
    let odom = bus.publisher(topics::ROBOT_ODOM).await?;
    let leash = bus.publisher(topics::LEASH_STATE).await?;
    let scan = bus.publisher(topics::LASER_SCAN).await?;
    let torso = bus.publisher(topics::TORSO_DETECTION).await?;
    let status = bus.publisher(topics::GATEWAY_STATUS).await?;
    let truth_robot = bus.publisher(topics::SIM_TRUTH_ROBOT).await?;
    let truth_human = bus.publisher(topics::SIM_TRUTH_HUMAN).await?;
    let sim_status = bus.publisher(topics::SIM_STATUS).await?;
    while let Some(m) = rx.recv().await {
        match &m {
            Outgoing::Odometry(x) => odom.put(x).await?,
            Outgoing::Leash(x) => leash.put(x).await?,
            Outgoing::Scan(x) => scan.put(x).await?,
            Outgoing::Torso(x) => torso.put(x).await?,
            Outgoing::Status(x) => status.put(x).await?,
            Outgoing::TruthRobot(x) => truth_robot.put(x).await?,
            Outgoing::TruthHuman(x) => truth_human.put(x).await?,
            Outgoing::SimStatus(x) => sim_status.put(x).await?,
        }
    }
    anyhow::bail!("the control thread stopped")
}

/// One log line per stage of a deadman stop (what the operator and the partition test read).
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
    }
}
