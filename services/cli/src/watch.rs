//! Watching a guiding run on the bus: waits for the five services, sends the goal, shows the run live,
//! measures it ([`RunMetrics`]) and ends at the goal, at the time limit or on Ctrl-C. `bvip up` watches
//! the processes it started (and restarts those that exit); `bvip guide` watches services started by
//! someone else (docker compose, a robot and a laptop).
//!
//! Every number it reports comes from the simulation and is simulated.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use bvip_bus::{Bus, BusConfig, topics};
use bvip_cli::exit::Exit;
use bvip_cli::run_metrics::{RunMetrics, Summary};
use bvip_msgs as msgs;
use bvip_msgs::defaults::PLANNING_STEP_S;
use indicatif::{ProgressBar, ProgressStyle};

use crate::fleet::Fleet;

/// The services of the guiding loop, in start order: the gateway first so the states flow when the
/// others come up.
pub const SERVICES: [&str; 5] = ["gateway", "mapping", "planner", "predictor", "mpc"];
/// How often the goal is re-sent until the planner has a path (a late planner still gets it).
const GOAL_RESEND: Duration = Duration::from_secs(2);
/// How often exited services are looked for and the progress line is refreshed.
const SUPERVISE_EVERY: Duration = Duration::from_millis(250);
/// How often the progress line is logged when there is no terminal.
const HEADLESS_PROGRESS_EVERY: Duration = Duration::from_secs(5);
/// The summary warns of a machine too busy for the loop when more than this share of the MPC's solved
/// periods outlasted the sample interval (a few stalls of a shared machine are not worth a warning).
const OVERRUN_WARN_SHARE: f64 = 0.05;

/// What a run is asked to do.
#[derive(Debug, Clone)]
pub struct Run {
    /// Where to guide the person, m.
    pub goal: (f64, f64),
    /// The goal counts as reached this close, m.
    pub tolerance_m: f64,
    /// Give up after this long, s.
    pub timeout_s: f64,
    /// Record every topic of the catalog into this MCAP file.
    pub record: Option<PathBuf>,
    /// Serve the run live to Foxglove here.
    pub view: Option<crate::view::ViewAt>,
    /// Write the summary as JSON here.
    pub summary: Option<PathBuf>,
    /// Name of the tool, for its log lines.
    pub tool: &'static str,
    /// The goal's id on the bus (the planner names it in its status).
    pub goal_id: String,
}

/// The flags `bvip up` and `bvip guide` share: when the goal counts as reached, how long to try, and
/// what to write.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// The goal counts as reached when the person is this close, m.
    #[arg(long, default_value_t = 0.5, value_name = "M")]
    pub tolerance: f64,
    /// Give up after this many seconds of guiding.
    #[arg(long, default_value_t = 180.0, value_name = "SECONDS")]
    pub timeout: f64,
    /// Write the summary as JSON to this file.
    #[arg(long, value_name = "FILE.json")]
    pub summary: Option<PathBuf>,
    /// Record every topic of the run (the contract's protobuf messages with their schemas) into this
    /// MCAP file, for Foxglove or any MCAP reader.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve the run live to Foxglove (its WebSocket protocol, "Open connection" in the app) on
    /// --view-port: every topic and the scene drawn from them.
    #[arg(long)]
    pub view: bool,
    #[command(flatten)]
    pub view_at: crate::view::ViewAt,
}

impl RunArgs {
    /// These flags with `tolerance_m` and `timeout_s`, nothing written and no live view.
    pub fn plain(tolerance_m: f64, timeout_s: f64) -> Self {
        Self {
            tolerance: tolerance_m,
            timeout: timeout_s,
            summary: None,
            record: None,
            view: false,
            view_at: crate::view::ViewAt {
                view_port: crate::view::DEFAULT_PORT,
                view_host: "127.0.0.1".into(),
            },
        }
    }

    /// The run to `goal` by `tool`; an error naming the flag when --tolerance or --timeout is not a
    /// positive number.
    pub fn run_to(&self, goal: (f64, f64), tool: &'static str) -> anyhow::Result<Run> {
        for (name, value) in [("--tolerance", self.tolerance), ("--timeout", self.timeout)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(
                    Exit::Config.error(format!("{name} must be a positive number, not {value}"))
                );
            }
        }
        Ok(Run {
            goal,
            tolerance_m: self.tolerance,
            timeout_s: self.timeout,
            record: self.record.clone(),
            view: self.view.then(|| self.view_at.clone()),
            summary: self.summary.clone(),
            tool,
            goal_id: tool.replace(' ', "-"),
        })
    }
}

/// The processes a run supervises, when it started them.
pub struct Supervised<'a> {
    /// The processes.
    pub fleet: &'a mut Fleet,
    /// End the run when one exits instead of restarting it.
    pub no_restart: bool,
}

/// Opens a session with `config`, retrying for up to `timeout` while the router comes up.
pub async fn open_bus_retrying(config: &BusConfig, timeout: Duration) -> anyhow::Result<Bus> {
    let deadline = Instant::now() + timeout;
    loop {
        match Bus::open(config).await {
            Ok(bus) => return Ok(bus),
            Err(e) if Instant::now() > deadline => {
                return Err(e).context(Exit::ServiceFailed).context(format!(
                    "cannot reach the router at {:?} within {timeout:?}",
                    config.connect
                ));
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
        }
    }
}

fn exited_error(fleet: &Fleet, name: &str, status: &str) -> anyhow::Error {
    let log = fleet.log_path(name);
    let tail = std::fs::read_to_string(&log)
        .map(|s| {
            let lines: Vec<&str> = s.lines().collect();
            lines[lines.len().saturating_sub(15)..].join("\n")
        })
        .unwrap_or_default();
    Exit::ServiceFailed.error(format!(
        "{name} exited ({status}); its log {}:\n{tail}",
        log.display()
    ))
}

/// Waits until every service of [`SERVICES`] holds its liveliness token, at most `timeout`; when the
/// processes are supervised, the first one to exit ends the wait with its log's tail.
pub async fn wait_for_services(
    bus: &Bus,
    timeout: Duration,
    mut fleet: Option<&mut Fleet>,
) -> anyhow::Result<()> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(fleet) = fleet.as_deref_mut()
            && let Some((name, status)) = fleet.first_exited()?
        {
            return Err(exited_error(fleet, &name, &status));
        }
        let alive = bus.alive_services(Duration::from_millis(500)).await?;
        let missing: Vec<&str> = SERVICES
            .iter()
            .copied()
            .filter(|s| !alive.iter().any(|a| a == s))
            .collect();
        if missing.is_empty() {
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(Exit::ServiceFailed.error(format!(
                "{missing:?} not up within {timeout:?}{}",
                fleet
                    .as_deref()
                    .map(|f| format!(
                        "; see their logs in {}",
                        f.log_path("").parent().unwrap_or(Path::new(".")).display()
                    ))
                    .unwrap_or_default()
            )));
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

/// How a watched run ended.
#[derive(Debug)]
pub struct Watched {
    /// The run's summary, up to its end.
    pub summary: Summary,
    /// Ended by Ctrl-C or SIGTERM rather than at the goal or the time limit.
    pub interrupted: bool,
}

/// Sends the goal and watches the run until the person is there, the time is up or Ctrl-C; returns the
/// run's summary.
pub async fn watch(
    bus: &Bus,
    run: &Run,
    mut supervised: Option<Supervised<'_>>,
) -> anyhow::Result<Watched> {
    let tool = run.tool;
    let truth_human = bus.subscriber(topics::SIM_TRUTH_HUMAN).await?;
    let truth_robot = bus.subscriber(topics::SIM_TRUTH_ROBOT).await?;
    let robot_forecast = bus.subscriber(topics::ROBOT_FORECAST).await?;
    let leash = bus.subscriber(topics::LEASH_STATE).await?;
    let path = bus.subscriber(topics::PATH).await?;
    let gateway = bus.subscriber(topics::GATEWAY_STATUS).await?;
    let mpc = bus.subscriber(topics::MPC_STATUS).await?;
    let guide_status = bus.subscriber(topics::GUIDE_STATUS).await?;
    let sim = bus.subscriber(topics::SIM_STATUS).await?;
    let goal_pub = bus.publisher(topics::GOAL).await?;
    let goal = msgs::Goal {
        position: Some(msgs::Vec2 {
            x: run.goal.0,
            y: run.goal.1,
        }),
        tolerance_m: run.tolerance_m,
        goal_id: run.goal_id.clone(),
        ..Default::default()
    };
    let recording = if run.record.is_some() || run.view.is_some() {
        let outputs = crate::record::Outputs {
            file: run.record.clone(),
            view: run.view.clone(),
        };
        let tap = crate::record::Tap::start(bus, outputs, Vec::new()).await?;
        if let (Some(at), Some(port)) = (&run.view, tap.view_port()) {
            eprintln!(
                "{tool}: live view at ws://{}:{port} (Foxglove: Open connection; layout in \
                 deploy/foxglove/bvip.json)",
                at.view_host
            );
        }
        Some(tap)
    } else {
        None
    };
    let mut metrics = RunMetrics::new(run.goal, run.tolerance_m);
    let progress = ProgressBar::new_spinner();
    progress.set_style(ProgressStyle::with_template(
        "{spinner} {elapsed:>4} {msg}",
    )?);
    let mut live = Live::default();
    let started = Instant::now();
    let run_until = started + Duration::from_secs_f64(run.timeout_s);
    let mut have_path = false;
    let mut last_goal: Option<Instant> = None;
    let mut last_supervise = Instant::now();
    let mut last_headless = Instant::now();
    let mut tick = tokio::time::interval(SUPERVISE_EVERY);
    let shutdown = bvip_node::shutdown_signal();
    tokio::pin!(shutdown);
    let mut interrupted = false;
    loop {
        if !have_path && last_goal.is_none_or(|t| t.elapsed() >= GOAL_RESEND) {
            goal_pub.put(&goal).await?;
            last_goal = Some(Instant::now());
        }
        tokio::select! {
            r = truth_human.recv() => {
                let m = r?.message;
                if have_path { metrics.on_person(&m); }
                live.person_speed_mps = m.velocity.map_or(0.0, |v| v.x.hypot(v.y));
            }
            r = truth_robot.recv() => {
                let m = r?.message;
                metrics.on_robot(&m);
                live.robot_speed_mps = m.twist.map_or(0.0, |v| v.vx.hypot(v.vy));
            }
            r = robot_forecast.recv() => metrics.on_robot_forecast(&r?.message),
            r = leash.recv() => {
                let m = r?.message;
                metrics.on_leash(&m);
                live.leash = (m.length_m, m.tension_n);
            }
            r = path.recv() => {
                let m = r?.message;
                metrics.on_path(&m);
                have_path = true;
            }
            r = gateway.recv() => {
                let m = r?.message;
                metrics.on_gateway_status(&m);
                live.gateway_mode = msgs::GatewayMode::try_from(m.mode)
                    .map(|g| g.as_str_name().trim_start_matches("GATEWAY_MODE_").to_lowercase())
                    .unwrap_or_default();
            }
            r = mpc.recv() => {
                let m = r?.message;
                metrics.on_mpc_status(&m);
                live.mpc_ms = m.period_time_s * 1e3;
                live.mpc_outcome = m.outcome();
            }
            r = guide_status.recv() => {
                let m = r?.message;
                metrics.on_guide_status(&m);
                if m.state() == msgs::GuideState::Recovering && live.guide != m.detail {
                    progress.suspend(|| eprintln!("{tool}: stalled {:.1} m from the goal: {}", m.remaining_m, m.detail));
                }
                live.guide = m.detail;
            }
            r = sim.recv() => {
                let m = r?.message;
                metrics.on_sim_status(&m);
                live.comfortable_mps = m.comfortable_speed_mps;
            }
            _ = tick.tick() => {}
            _ = &mut shutdown => {
                eprintln!("{tool}: interrupted");
                interrupted = true;
                break;
            }
        }
        if metrics.reached() || metrics.guide_stopped() || Instant::now() > run_until {
            break;
        }
        if last_supervise.elapsed() >= SUPERVISE_EVERY {
            last_supervise = Instant::now();
            if let Some(s) = supervised.as_mut() {
                if s.no_restart {
                    if let Some((name, status)) = s.fleet.first_exited()? {
                        return Err(exited_error(s.fleet, &name, &status));
                    }
                } else {
                    for (name, status) in s.fleet.restart_exited()? {
                        progress.suspend(|| {
                            eprintln!("{tool}: {name} exited ({status}); restarted it")
                        });
                    }
                }
            }
            live.distance_to_goal_m = metrics.distance_to_goal_m();
            progress.set_message(live.line());
            progress.tick();
            if progress.is_hidden() && last_headless.elapsed() >= HEADLESS_PROGRESS_EVERY {
                last_headless = Instant::now();
                eprintln!(
                    "{tool}: t {:5.1} s {}",
                    started.elapsed().as_secs_f64(),
                    live.line()
                );
            }
        }
    }
    progress.finish_and_clear();
    if let Some(r) = recording {
        let stats = r.stop().await?;
        tracing::info!(
            messages = stats.recorded.messages,
            channels = stats.recorded.channels,
            served = stats.view_messages,
            undrawable = stats.undrawable,
            missed = stats.missed,
            "recording and live view closed"
        );
    }
    let restarts = supervised
        .as_ref()
        .map(|s| s.fleet.restarts().clone())
        .unwrap_or_default();
    Ok(Watched {
        summary: metrics.summary(&restarts),
        interrupted,
    })
}

/// Prints the summary, writes it as JSON to the run's summary file when it has one, and fails when the
/// run was interrupted ([`Exit::Interrupted`]) or the goal was not reached ([`Exit::CheckFailed`]).
pub fn report(watched: &Watched, run: &Run, where_to_look: &str) -> anyhow::Result<()> {
    let summary = &watched.summary;
    print_summary(summary);
    if let Some(path) = &run.summary {
        std::fs::write(path, serde_json::to_string_pretty(summary)? + "\n")
            .with_context(|| format!("cannot write the summary to {}", path.display()))?;
    }
    if watched.interrupted {
        return Err(Exit::Interrupted.error(format!(
            "interrupted after {:.1} s, before the person reached the goal (simulated run; {where_to_look})",
            summary.time_s
        )));
    }
    if let Some(why) = summary
        .guide_stopped
        .as_ref()
        .filter(|_| !summary.reached_goal)
    {
        return Err(Exit::CheckFailed.error(format!(
            "the guide stopped before the goal: {why} (simulated run; {where_to_look})"
        )));
    }
    if !summary.reached_goal {
        return Err(Exit::CheckFailed.error(format!(
            "the person did not reach the goal within {} s (simulated run; {where_to_look})",
            run.timeout_s
        )));
    }
    Ok(())
}

/// What the progress line shows.
#[derive(Debug, Default)]
struct Live {
    distance_to_goal_m: Option<f64>,
    /// The guide's last word on a stall (empty while guiding).
    guide: String,
    person_speed_mps: f64,
    comfortable_mps: f64,
    robot_speed_mps: f64,
    leash: (f64, f64),
    mpc_ms: f64,
    mpc_outcome: msgs::MpcOutcome,
    gateway_mode: String,
}

/// The outcome as the live line shows it: `solved`, `fallback`, ...
fn outcome_word(o: msgs::MpcOutcome) -> String {
    o.as_str_name()
        .trim_start_matches("MPC_OUTCOME_")
        .to_lowercase()
}

impl Live {
    fn line(&self) -> String {
        format!(
            "goal {} | person {:.2} m/s (comfortable {:.2}) | robot {:.2} m/s | leash {:.2} m {:4.1} N | mpc {:4.1} ms {} | gateway {} [simulated]",
            self.distance_to_goal_m
                .map_or("  ?  ".to_owned(), |d| format!("{d:5.1} m")),
            self.person_speed_mps,
            self.comfortable_mps,
            self.robot_speed_mps,
            self.leash.0,
            self.leash.1,
            self.mpc_ms,
            outcome_word(self.mpc_outcome),
            self.gateway_mode
        )
    }
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or("n/a".to_owned(), |v| format!("{v:.2} {unit}"))
}

fn p50_p99_ms(p50: Option<f64>, p99: Option<f64>) -> String {
    format!("p50 {}, p99 {}", opt(p50, "ms"), opt(p99, "ms"))
}

fn print_summary(s: &Summary) {
    let restarts: u64 = s.service_restarts.values().sum();
    println!("summary (simulated run, person {}):", s.person_id);
    println!(
        "  reached goal        {}  in {:.1} s, walked {:.1} m, {:.2} m from the goal at the end",
        s.reached_goal, s.time_s, s.person_path_m, s.final_distance_to_goal_m
    );
    println!(
        "  collisions          {} (robot {}, person {}); with pedestrians: robot {}, person {}",
        s.collisions,
        s.robot_collisions,
        s.person_collisions,
        s.robot_pedestrian_collisions,
        s.person_pedestrian_collisions
    );
    println!(
        "  robot's own guard   collision monitor {} stops, {} slowdowns (on its LiDAR); leash {} \
         protective stops; {} fault stops",
        s.monitor_stops, s.monitor_slowdowns, s.leash_stops, s.fault_stops
    );
    println!(
        "  person speed        mean {:.2} m/s, straight median {} = {} of comfortable {:.2} m/s",
        s.person_speed_mean_mps,
        opt(s.speed_straight_median_mps, "m/s"),
        s.speed_ratio_straight
            .map_or("n/a".to_owned(), |r| format!("{:.0}%", r * 100.0)),
        s.comfortable_speed_mps
    );
    println!(
        "  robot-person        distance {:.2} ± {:.2} m, speed difference {:.2} m/s",
        s.distance_mean_m, s.distance_std_m, s.speed_difference_mean_mps
    );
    println!(
        "  tension             mean {:.1} N, p99 {:.1} N, max {:.1} N, |dF/dt| mean {:.1} N/s, p99 {:.1} N/s",
        s.tension_mean_n,
        s.tension_p99_n,
        s.tension_max_n,
        s.tension_rate_mean_nps,
        s.tension_rate_p99_nps
    );
    println!(
        "  stalls              {} (no {:.1} m of progress in {:.0} s; longest still {:.1} s)",
        s.stalls,
        bvip_cli::run_metrics::STALL_PROGRESS_M,
        bvip_cli::run_metrics::STALL_S,
        s.longest_still_s
    );
    println!(
        "  guide               {} stalls seen, recoveries {:?}, longest still without one {:.1} s{}",
        s.guide_stalls,
        s.recoveries,
        s.longest_still_unanswered_s,
        s.guide_stopped
            .as_ref()
            .map_or(String::new(), |w| format!("; stopped: {w}"))
    );
    println!(
        "  control latency     {} ({} commands)",
        p50_p99_ms(s.control_latency_p50_ms, s.control_latency_p99_ms),
        s.control_latency_samples
    );
    println!(
        "  mpc period          {} ({} solved, {} fallbacks, {} stops, {} pulls released)",
        p50_p99_ms(s.mpc_solve_p50_ms, s.mpc_solve_p99_ms),
        s.mpc_solved,
        s.fallbacks,
        s.mpc_stops,
        s.pull_releases
    );
    println!(
        "  mpc preparation     {}; {} of {} solved periods took longer than T = {:.0} ms with it",
        p50_p99_ms(s.mpc_prepare_p50_ms, s.mpc_prepare_p99_ms),
        s.mpc_overruns,
        s.mpc_solved,
        PLANNING_STEP_S * 1e3
    );
    println!(
        "  RDM forecast        velocity error at its {:.2} s horizon {} ({} forecasts; the command held)",
        s.rdm_forecast_horizon_s,
        match (s.rdm_forecast_error_p50_mps, s.rdm_forecast_error_p99_mps) {
            (Some(a), Some(b)) => format!("p50 {a:.3} m/s, p99 {b:.3} m/s"),
            _ => "n/a".to_owned(),
        },
        s.rdm_forecast_samples
    );
    println!(
        "  safety              {} interventions, {} clamped ticks {:?}, {} restarts {:?}",
        s.interventions, s.clamped_ticks, s.interventions_by_reason, restarts, s.service_restarts
    );
    if s.mpc_degraded_periods > 0 {
        println!(
            "  mpc degraded        {} times; {} of {} solved periods planned over shorter horizons (down to {} steps of the human planner's)",
            s.mpc_degradations,
            s.mpc_degraded_periods,
            s.mpc_solved,
            s.mpc_shortest_horizon_steps.unwrap_or_default()
        );
    }
    if s.mpc_overruns as f64 > OVERRUN_WARN_SHARE * s.mpc_solved as f64 {
        println!(
            "  warning: the MPC's work outlasted the {:.0} ms sample interval in {:.0}% of its periods: \
             this machine is too busy for the 50 Hz loop, so commands lag their samples (the control \
             latency above)",
            PLANNING_STEP_S * 1e3,
            100.0 * s.mpc_overruns as f64 / s.mpc_solved.max(1) as f64
        );
    }
}
