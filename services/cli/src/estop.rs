//! `bvip estop`: engage the e-stop and hold it, or reset it.
//!
//! Engaging publishes the stop at the bus's real-time priority and keeps republishing it while the tool
//! runs, as a held e-stop button does: one lost sample changes nothing. The gateway latches it, so it
//! holds after the tool exits too. A reset must prove it saw the robot as it is now: the tool waits for
//! a `status/gateway`, quotes its stamp in the reset, and reports whether the gateway released.

use std::time::Duration;

use anyhow::Context;
use bvip_bus::{Bus, BusConfig, topics};
use bvip_msgs::{self as msgs, GatewayMode, HeaderStamper};

/// Flags of `bvip estop`.
#[derive(Debug, clap::Args)]
pub struct EstopArgs {
    /// Release a latched e-stop (and a fault or protective stop) instead of engaging one.
    #[arg(long)]
    pub reset: bool,
    /// Why, carried in the message and the gateway's log.
    #[arg(long, default_value = "bvip estop")]
    pub reason: String,
    /// Republish the engaged stop this many times a second while the tool runs.
    #[arg(long, default_value_t = 10.0, value_name = "HZ")]
    pub rate: f64,
    /// Hold the stop for this long, s (and at least until the gateway confirms it), then exit (it
    /// stays latched in the gateway); 0: until Ctrl-C.
    #[arg(long = "for", default_value_t = 0.0, value_name = "SECONDS")]
    pub hold_s: f64,
    /// How long to wait for the gateway's status, s.
    #[arg(long, default_value_t = 5.0, value_name = "SECONDS")]
    pub timeout: f64,
}

/// Modes a reset releases.
fn latched(mode: i32) -> bool {
    [
        GatewayMode::Estop,
        GatewayMode::Fault,
        GatewayMode::ProtectiveStop,
    ]
    .iter()
    .any(|m| *m as i32 == mode)
}

fn mode_name(mode: i32) -> &'static str {
    GatewayMode::try_from(mode).map_or("an unknown mode", |m| m.as_str_name())
}

/// Engages and holds, or resets.
pub async fn run(args: EstopArgs, config: &BusConfig) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.rate.is_finite() && args.rate > 0.0,
        "--rate must be a positive number, got {}",
        args.rate
    );
    anyhow::ensure!(
        args.hold_s.is_finite() && args.hold_s >= 0.0,
        "--for must be 0 or more seconds, got {}",
        args.hold_s
    );
    anyhow::ensure!(
        args.timeout.is_finite() && args.timeout > 0.0,
        "--timeout must be a positive number of seconds, got {}",
        args.timeout
    );
    let bus = Bus::open(config).await?;
    let sender = format!("bvip-estop/{}", bus.session().zid());
    let mut link = Link {
        stamper: HeaderStamper::new(bus.keys().robot_id(), "").with_sender(sender),
        status: bus.subscriber(topics::GATEWAY_STATUS).await?,
        publisher: bus.publisher(topics::ESTOP).await?,
        timeout: Duration::from_secs_f64(args.timeout),
    };
    let result = if args.reset {
        reset(&args, &mut link).await
    } else {
        engage(&args, &mut link).await
    };
    drop(link);
    bus.close().await?;
    result
}

/// The tool's side of the e-stop: what it sends with, what it watches, how long it waits.
struct Link {
    stamper: HeaderStamper,
    status: bvip_bus::Subscriber<msgs::GatewayStatus>,
    publisher: bvip_bus::Publisher<msgs::EStop>,
    timeout: Duration,
}

async fn next_status(
    status: &bvip_bus::Subscriber<msgs::GatewayStatus>,
    timeout: Duration,
) -> anyhow::Result<msgs::GatewayStatus> {
    let received = tokio::time::timeout(timeout, status.recv())
        .await
        .with_context(|| {
            format!(
                "no status/gateway within {:.1} s: is the gateway running and connected?",
                timeout.as_secs_f64()
            )
        })??;
    Ok(received.message)
}

async fn engage(args: &EstopArgs, link: &mut Link) -> anyhow::Result<()> {
    let stop = |header| msgs::EStop {
        header: Some(header),
        engage: true,
        reason: args.reason.clone(),
        ..Default::default()
    };
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / args.rate));
    let shutdown = bvip_node::shutdown_signal();
    tokio::pin!(shutdown);
    let hold = (args.hold_s > 0.0).then(|| Duration::from_secs_f64(args.hold_s));
    let started = tokio::time::Instant::now();
    let mut confirmed = false;
    let mut interrupted = false;
    let mut sent = 0u64;
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = &mut shutdown => { interrupted = true; break }
        }
        // The hold ends only once the gateway has confirmed: until then the stop keeps going out
        // (at most until the timeout below).
        if confirmed && hold.is_some_and(|h| started.elapsed() >= h) {
            break;
        }
        link.publisher.put(&stop(link.stamper.stamp())).await?;
        sent += 1;
        while let Some(s) = link.status.try_recv()? {
            if !confirmed && s.message.mode == GatewayMode::Estop as i32 {
                confirmed = true;
                eprintln!(
                    "e-stop engaged: the gateway reports GATEWAY_MODE_ESTOP {:.0} ms after the first \
                     stop; republishing at {} Hz (Ctrl-C leaves it latched)",
                    started.elapsed().as_secs_f64() * 1e3,
                    args.rate
                );
            }
        }
        if !confirmed && started.elapsed() > link.timeout {
            anyhow::bail!(
                "sent {sent} e-stops but no status/gateway reported GATEWAY_MODE_ESTOP within {:.1} s: \
                 the robot may not be stopped",
                link.timeout.as_secs_f64()
            );
        }
    }
    if !confirmed {
        anyhow::bail!(
            "sent {sent} e-stops but was interrupted before any status/gateway reported \
             GATEWAY_MODE_ESTOP: the robot may not be stopped"
        );
    }
    tracing::info!(
        sent,
        interrupted,
        "e-stop held; it stays latched in the gateway until `bvip estop --reset`"
    );
    Ok(())
}

async fn reset(args: &EstopArgs, link: &mut Link) -> anyhow::Result<()> {
    let refused = |s: &msgs::GatewayStatus| {
        s.interventions
            .iter()
            .find(|c| c.reason == msgs::InterventionReason::ResetRefused as i32)
            .map_or(0, |c| c.count)
    };
    let deadline = tokio::time::Instant::now() + link.timeout;
    let seen = next_status(&link.status, link.timeout).await?;
    if !latched(seen.mode) {
        eprintln!(
            "nothing to reset: the gateway is in {}",
            mode_name(seen.mode)
        );
        return Ok(());
    }
    let refused_before = refused(&seen);
    let seen_ns = seen.header.as_ref().map_or(0, |h| h.stamp_ns);
    link.publisher
        .put(&msgs::EStop {
            header: Some(link.stamper.stamp()),
            reset: true,
            reason: args.reason.clone(),
            seen_status_stamp_ns: seen_ns,
            ..Default::default()
        })
        .await?;
    loop {
        let left = deadline.saturating_duration_since(tokio::time::Instant::now());
        let s = next_status(&link.status, left).await.with_context(|| {
            format!(
                "the reset was sent while the gateway was in {}; no answer came",
                mode_name(seen.mode)
            )
        })?;
        if !latched(s.mode) {
            eprintln!(
                "released: the gateway is in {} (it moves again on fresh commands)",
                mode_name(s.mode)
            );
            return Ok(());
        }
        if refused(&s) > refused_before {
            anyhow::bail!(
                "the gateway refused the reset (stale: the status it quoted was too old by the time \
                 it arrived) and stays in {}",
                mode_name(s.mode)
            );
        }
    }
}
