//! One guided walk with the whole loop in one thread on simulated time: the gateway's control loop
//! (safety layer, tension loop) over its simulation backend, the mapping service's locator, the
//! predictor's models, the planner's core and the guide (the MPC core, or a baseline), each fed exactly
//! what its service's `main.rs` hands it, in the order the bus delivers it. No Zenoh and no wall clock:
//! every stamp is simulated time, so a walk is deterministic for its seed and runs as fast as the
//! machine computes it. Every number from it is simulated.
//!
//! Timing: the gateway ticks every 2 ms and publishes its sensors every 20 ms; the mapping service
//! answers each message at once, the predictor and the planner run every 20 ms, and the MPC runs a period
//! on each fresh sample. What the services compute arrives at once, but the guide's commands arrive
//! [`WalkSpec::command_delay_s`] after the sample they answer: the time a period takes on a laptop.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::Arc;

use bvip_gateway::control::{ControlLoop, Incoming, Outgoing, Rates};
use bvip_grid::Grid;
use bvip_mapping::MapLayers;
use bvip_mapping::locator::Locator;
use bvip_models::{Architecture, ModelsConfig, Predictors};
use bvip_mpc::service::MpcCore;
use bvip_msgs::{self as msgs, HeaderStamper};
use bvip_planner::service::PlannerCore;
use bvip_sim::{PersonParams, Pose};

use super::follower::{Follower, FollowerConfig};
use crate::run_metrics::{RunMetrics, Summary};

/// The first tick's stamp: stamps of 0 mean "none" in the contract.
const EPOCH_NS: u64 = 1_000_000_000;
/// The robot's id in the stamps.
const ROBOT_ID: &str = "eval";
/// A walk is abandoned when the person has not moved [`crate::run_metrics::STALL_PROGRESS_M`] in this
/// long, s: three stalls' worth. A pair that still is stuck, as an operator beside a real pair would
/// judge; walking on to the time limit would only spend compute on the same outcome.
pub const ABANDON_STILL_S: f64 = 30.0;

/// Who guides: the MPC (with a given HMP and RDM) or the model-free follower.
#[derive(Debug, Clone, PartialEq)]
pub enum Guide {
    /// The system as designed: the planner's waypoint selector and the MPC on these models.
    Mpc {
        /// The HMP of the MPC and of the forecasts the waypoints are spaced by.
        hmp: Architecture,
        /// The RDM of the MPC.
        rdm: Architecture,
        /// Space the waypoints at this speed for everyone instead of by the person's forecast, m/s.
        fixed_pace_mps: Option<f64>,
    },
    /// A constant pull and the robot held at a set leash length ahead on the planner's path.
    Follower(FollowerConfig),
}

/// One walk: where, who, how guided.
#[derive(Debug, Clone)]
pub struct WalkSpec {
    /// The map the person walks on (the simulated world and every service's map).
    pub map: Arc<Grid>,
    /// Its name, for the messages.
    pub map_name: String,
    /// The robot's start; the person starts behind it (`bvip_sim::person_start`).
    pub robot: Pose,
    /// The goal for the person, m.
    pub goal_m: (f64, f64),
    /// The goal counts as reached this close, m.
    pub tolerance_m: f64,
    /// The simulated person.
    pub person: PersonParams,
    /// Seed of the simulation's noise.
    pub seed: u64,
    /// Who guides.
    pub guide: Guide,
    /// The walk ends unreached after this long, simulated s.
    pub max_time_s: f64,
    /// The ONNX models and sidecars.
    pub models_dir: PathBuf,
    /// From a sensor sample to the guide's commands at the gateway, s: 4 ms, about one MPC period with
    /// its messages on this kind of laptop.
    pub command_delay_s: f64,
    /// Keep a trace sample this often, s (0: none).
    pub trace_every_s: f64,
}

/// One moment of a walk, from the simulator's truth.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TraceSample {
    /// Time since the start, s.
    pub t_s: f64,
    /// Robot position, m.
    pub robot_m: (f64, f64),
    /// Robot speed, m/s.
    pub robot_speed_mps: f64,
    /// Person position, m.
    pub person_m: (f64, f64),
    /// Person speed, m/s.
    pub person_speed_mps: f64,
    /// Robot–person distance (centres), m.
    pub distance_m: f64,
    /// Measured leash tension, N.
    pub tension_n: f64,
    /// Robot heading, rad.
    pub robot_yaw_rad: f64,
    /// The person's next waypoint, m (none before the planner's first).
    pub waypoint_m: Option<(f64, f64)>,
    /// Their last waypoint, at the end of the horizon: where the person's way leads, m.
    pub horizon_end_m: Option<(f64, f64)>,
    /// What the MPC's latest period did (none for the follower, or before its first period).
    pub mpc: Option<MpcPeriod>,
    /// What the guide was doing (`status/guide`; none before the planner's first status).
    pub guide: Option<GuidePhase>,
    /// Contacts with obstacles since the start, of the robot and of the person.
    pub contacts: (u64, u64),
    /// What the gateway's collision monitor did to the last command (`clear`, `approach`,
    /// `slowdown`, `stop`, `scan-stale`, `awaiting-scan`) and the factor it scaled the translation by
    /// (none before the gateway's first status).
    pub monitor: Option<(Monitor, f64)>,
}

/// What the gateway's collision monitor did to a command, as `status/gateway` says.
pub use bvip_gateway::collision::Action as Monitor;

/// What an MPC period did, as `status/mpc` says (`bvip.v1.MpcOutcome`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MpcPeriod {
    /// Both subproblems solved.
    Solved,
    /// The previous plan, shifted.
    Fallback,
    /// A controlled stop.
    Stop,
    /// Nothing to do yet.
    Idle,
    /// A strong pull that moved nobody, held off.
    Released,
}

impl MpcPeriod {
    fn of(outcome: msgs::MpcOutcome) -> Option<Self> {
        match outcome {
            msgs::MpcOutcome::Solved => Some(Self::Solved),
            msgs::MpcOutcome::Fallback => Some(Self::Fallback),
            msgs::MpcOutcome::Stop => Some(Self::Stop),
            msgs::MpcOutcome::Idle => Some(Self::Idle),
            msgs::MpcOutcome::Released => Some(Self::Released),
            msgs::MpcOutcome::Unspecified => None,
        }
    }
}

/// What the guide was doing, as `status/guide` says (its state, and the recovery while recovering).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GuidePhase {
    /// No goal or no path yet.
    NoGoal,
    /// Leading along the path.
    Guiding,
    /// Recovering by waiting.
    Wait,
    /// Recovering by a new path.
    Replan,
    /// Recovering by re-leading.
    Relead,
    /// At the goal.
    Arrived,
    /// Given up.
    Stopped,
}

impl GuidePhase {
    fn of(status: &msgs::GuideStatus) -> Option<Self> {
        use msgs::GuideState as S;
        Some(match status.state() {
            S::Unspecified => return None,
            S::NoGoal => Self::NoGoal,
            S::Guiding => Self::Guiding,
            S::Arrived => Self::Arrived,
            S::Stopped => Self::Stopped,
            S::Recovering => match status.recovery() {
                msgs::GuideRecovery::Wait => Self::Wait,
                msgs::GuideRecovery::Replan => Self::Replan,
                msgs::GuideRecovery::Relead => Self::Relead,
                msgs::GuideRecovery::None | msgs::GuideRecovery::Stop => return None,
            },
        })
    }
}

/// Why a walk ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Ended {
    /// The person reached the goal.
    Goal,
    /// The time limit passed.
    TimeLimit,
    /// The person stood still for [`ABANDON_STILL_S`].
    Stalled,
    /// The guide gave up after its recoveries (`status/guide`: stopped).
    GuideStopped,
}

/// What a walk gave.
#[derive(Debug, Clone)]
pub struct WalkResult {
    /// Why it ended.
    pub ended: Ended,
    /// The same summary as `bvip up`'s.
    pub summary: Summary,
    /// Simulated seconds walked.
    pub simulated_s: f64,
    /// The trace, at [`WalkSpec::trace_every_s`].
    pub trace: Vec<TraceSample>,
    /// Messages a core refused, by what refused them (none is expected).
    pub refused: BTreeMap<String, u64>,
}

/// Why a walk cannot start.
#[derive(Debug, thiserror::Error)]
pub enum WalkError {
    /// The simulation refused its start.
    #[error("the simulation: {0}")]
    Sim(#[from] bvip_gateway::sim::SimStartError),
    /// A model could not be loaded.
    #[error("the models in {dir}: {source}")]
    Models {
        /// The folder.
        dir: PathBuf,
        /// Why.
        source: bvip_models::sidecar::ModelError,
    },
    /// A service's configuration was refused.
    #[error("a setting: {0}")]
    Setting(#[from] bvip_models::InvalidSetting),
    /// The map was refused by a core.
    #[error("the map was refused by the {service}: {detail}")]
    Map {
        /// Which core.
        service: &'static str,
        /// Why.
        detail: String,
    },
}

enum Guiding {
    Mpc(Box<MpcCore>),
    Follower(Box<Follower>),
}

/// A message of a walk as a service receives it, for [`run_tapped`].
#[derive(Debug, Clone, Copy)]
pub enum Tapped<'a> {
    /// `state/robot/odom`, to the mapping service.
    Odometry(&'a msgs::RobotState),
    /// `state/leash`, to the mapping service, the predictor, the planner and the MPC.
    Leash(&'a msgs::LeashState),
    /// `sensor/torso`, to the mapping service.
    Torso(&'a msgs::TorsoDetection),
    /// `state/robot`, to the predictor, the planner and the MPC.
    Robot(&'a msgs::RobotState),
    /// `state/human`, to the predictor, the planner and the MPC.
    Human(&'a msgs::HumanState),
    /// `forecast/human`, to the planner.
    Forecast(&'a msgs::HumanForecast),
    /// `plan/waypoints`, to the MPC.
    Waypoints(&'a msgs::Waypoints),
    /// `cmd/velocity`, `cmd/leash`, to the gateway (and the velocity to the predictor).
    Command(&'a Incoming),
}

/// Runs one walk to the goal or to its time limit.
pub fn run(spec: &WalkSpec) -> Result<WalkResult, WalkError> {
    run_tapped(spec, &mut |_, _| {})
}

/// [`run`], showing `tap` every message a service receives, as it receives it, with the simulated
/// time then, ns (the fuzzer's seeds and the stream it injects into are real messages this way).
pub fn run_tapped(
    spec: &WalkSpec,
    tap: &mut dyn FnMut(u64, Tapped<'_>),
) -> Result<WalkResult, WalkError> {
    let rates = Rates::default();
    let tick_ns = (rates.tick_s * 1e9).round() as u64;
    let sim = bvip_gateway::SimSettings {
        person: spec.person.id.clone(),
        robot_x_m: spec.robot.x,
        robot_y_m: spec.robot.y,
        robot_yaw_rad: spec.robot.yaw,
        seed: spec.seed,
        map: None,
        crowd: Vec::new(),
    };
    let backend = sim.backend_with(spec.person.clone(), spec.map.clone())?;
    let gateway_config = bvip_gateway::Config::default();
    let mut gateway = ControlLoop::new(backend, &gateway_config, rates, ROBOT_ID);

    let mapping_config = bvip_mapping::Config::default();
    let layers = Arc::new(MapLayers::new(
        (*spec.map).clone(),
        spec.map_name.clone(),
        mapping_config.robot_radius_m,
        mapping_config.person_radius_m,
    ));
    let map = bvip_mapping::to_message(&layers.occupancy, &layers.source, msgs::Header::default());
    let mut locator = Locator::new(mapping_config, Some(layers), ROBOT_ID);

    let (hmp, rdm, fixed_pace_mps) = match &spec.guide {
        Guide::Mpc {
            hmp,
            rdm,
            fixed_pace_mps,
        } => (*hmp, *rdm, *fixed_pace_mps),
        // The follower needs no forecast; the planner's waypoints are not used.
        Guide::Follower(_) => (Architecture::Cnn, Architecture::Cnn, None),
    };
    let models = |hmp: Architecture, rdm: Architecture| ModelsConfig {
        dir: spec.models_dir.clone(),
        hmp,
        rdm,
        ..ModelsConfig::default()
    };
    let models_error = |source| WalkError::Models {
        dir: spec.models_dir.clone(),
        source,
    };
    let predictor_config = bvip_predictor::Config {
        // As `bvip up --model` does: the forecasts come from the model the MPC controls with, the
        // TCN streamed when it is asked for.
        models: models(hmp, rdm),
        ..Default::default()
    };
    predictor_config.validate()?;
    let mut predictor = Predictors::new(predictor_config.models.clone()).map_err(models_error)?;

    let mut planner_config = bvip_planner::Config::default();
    if let Some(v) = fixed_pace_mps {
        planner_config.fixed_pace_mps = v;
    }
    planner_config.validate()?;
    let waypoint_every = ((1.0 / planner_config.waypoint_rate_hz) / rates.tick_s)
        .round()
        .max(1.0) as u64;
    let mut planner = PlannerCore::new(planner_config);
    planner.on_map(&map).map_err(|e| WalkError::Map {
        service: "planner",
        detail: e.to_string(),
    })?;
    planner
        .on_goal(&msgs::Goal {
            position: Some(msgs::Vec2 {
                x: spec.goal_m.0,
                y: spec.goal_m.1,
            }),
            tolerance_m: spec.tolerance_m,
            goal_id: "eval".into(),
            ..Default::default()
        })
        .map_err(|e| WalkError::Map {
            service: "planner",
            detail: e.to_string(),
        })?;

    let mut guide = match &spec.guide {
        Guide::Mpc { .. } => {
            let mut config = bvip_mpc::Config {
                models: models(mpc_architecture(hmp), mpc_architecture(rdm)),
                ..Default::default()
            };
            // Determinism: Clarabel stops on its iteration limit only, never on the wall clock (a
            // loaded machine would otherwise change the walk). The real-time cost is the mpc bench's.
            config.solve_time_limit_s = 1e3;
            // For the same reason, the configured horizons always (no degradation on overruns).
            config.degrade.enabled = false;
            config.validate()?;
            let mut core = MpcCore::new(config).map_err(models_error)?;
            core.on_map(&map).map_err(|e| WalkError::Map {
                service: "mpc",
                detail: e.to_string(),
            })?;
            Guiding::Mpc(Box::new(core))
        }
        Guide::Follower(config) => {
            Guiding::Follower(Box::new(Follower::new(config.clone(), spec.map.clone())))
        }
    };

    let mut metrics = RunMetrics::new(spec.goal_m, spec.tolerance_m);
    let mut stampers = (
        HeaderStamper::new(ROBOT_ID, "base_link"),
        HeaderStamper::new(ROBOT_ID, "leash"),
        HeaderStamper::new(ROBOT_ID, "map"),
    );
    let mut refused: BTreeMap<String, u64> = BTreeMap::new();
    let mut refuse = |what: &str| *refused.entry(what.to_owned()).or_default() += 1;
    let mut commands: VecDeque<(u64, Incoming)> = VecDeque::new();
    let delay_ns = (spec.command_delay_s.max(0.0) * 1e9).round() as u64;
    let mut out = Vec::new();
    let mut have_path = false;
    let mut trace = Vec::new();
    let trace_every_ticks = if spec.trace_every_s > 0.0 {
        ((spec.trace_every_s / rates.tick_s).round() as u64).max(1)
    } else {
        0
    };
    let mut truth_robot: Option<msgs::RobotState> = None;
    let mut truth_human: Option<msgs::HumanState> = None;
    let mut measured_tension_n = 0.0;
    let mut waypoint_m: Option<(f64, f64)> = None;
    let mut horizon_end_m: Option<(f64, f64)> = None;
    let mut mpc_period: Option<MpcPeriod> = None;
    let mut guide_phase: Option<GuidePhase> = None;
    let mut monitor: Option<(Monitor, f64)> = None;
    let mut contacts = (0, 0);
    let steps = (spec.max_time_s / rates.tick_s).ceil() as u64;
    let mut k = 0;
    let mut ended = Ended::TimeLimit;
    while k < steps {
        if metrics.reached() {
            ended = Ended::Goal;
            break;
        }
        if metrics.still_for_s() >= ABANDON_STILL_S {
            ended = Ended::Stalled;
            break;
        }
        if metrics.guide_stopped() {
            ended = Ended::GuideStopped;
            break;
        }
        let now_ns = EPOCH_NS + k * tick_ns;
        let now_s = now_ns as f64 * 1e-9;
        while commands.front().is_some_and(|(due, _)| *due <= now_ns) {
            let Some((_, c)) = commands.pop_front() else {
                break;
            };
            tap(now_ns, Tapped::Command(&c));
            if let Incoming::Velocity(v) = &c
                && predictor.on_command(v, now_s).is_err()
            {
                refuse("predictor: cmd/velocity");
            }
            gateway.command(&c, now_ns);
        }
        gateway.tick(now_ns, &mut out);
        for m in out.drain(..) {
            match m {
                Outgoing::Odometry(odom) => match locator.on_odometry(&odom) {
                    Ok(state) => {
                        tap(now_ns, Tapped::Odometry(&odom));
                        tap(now_ns, Tapped::Robot(&state));
                        if predictor.on_robot(&state, now_s).is_err() {
                            refuse("predictor: state/robot");
                        }
                        if planner.on_robot(&state).is_err() {
                            refuse("planner: state/robot");
                        }
                        match &mut guide {
                            Guiding::Mpc(core) => {
                                if core.on_robot(&state, now_s).is_err() {
                                    refuse("mpc: state/robot");
                                }
                            }
                            Guiding::Follower(f) => f.on_robot(&state),
                        }
                    }
                    Err(_) => refuse("mapping: state/robot/odom"),
                },
                Outgoing::Leash(leash) => {
                    tap(now_ns, Tapped::Leash(&leash));
                    measured_tension_n = leash.tension_n;
                    metrics.on_leash(&leash);
                    if predictor.on_leash(&leash, now_s).is_err() {
                        refuse("predictor: state/leash");
                    }
                    if planner.on_leash(&leash, now_s).is_err() {
                        refuse("planner: state/leash");
                    }
                    match &mut guide {
                        Guiding::Mpc(core) => {
                            if core.on_leash(&leash, now_s).is_err() {
                                refuse("mpc: state/leash");
                            }
                        }
                        Guiding::Follower(f) => f.on_leash(&leash, now_s),
                    }
                    // The mapping service locates the person from the leash.
                    // Before the first fix there is no person to publish: not a refusal.
                    let located = locator.on_leash(&leash);
                    if let Err(e) = &located
                        && !matches!(e, bvip_mapping::locator::Rejected::NotLocated { .. })
                    {
                        refuse(&format!("mapping: state/leash ({e})"));
                    }
                    if let Ok(human) = located {
                        tap(now_ns, Tapped::Human(&human));
                        if predictor.on_human(&human, now_s).is_err() {
                            refuse("predictor: state/human");
                        }
                        if let Err(e) = planner.on_person(&human) {
                            refuse(&format!("planner: state/human ({e})"));
                        }
                        if let Guiding::Mpc(core) = &mut guide
                            && core.on_human(&human, now_s).is_err()
                        {
                            refuse("mpc: state/human");
                        }
                    }
                }
                Outgoing::Torso(torso) => {
                    tap(now_ns, Tapped::Torso(&torso));
                    // As the mapping service: a detection it cannot use is skipped.
                    let _ = locator.on_torso(&torso);
                }
                Outgoing::Status(status) => {
                    if let Some(c) = &status.collision {
                        monitor = Monitor::from_message(c.action()).map(|m| (m, c.speed_scale));
                    }
                    metrics.on_gateway_status(&status);
                }
                Outgoing::TruthRobot(state) => {
                    metrics.on_robot(&state);
                    truth_robot = Some(state);
                }
                Outgoing::TruthHuman(state) => {
                    if have_path {
                        metrics.on_person(&state);
                    }
                    truth_human = Some(state);
                }
                Outgoing::SimStatus(status) => {
                    contacts = (status.robot_collisions, status.person_collisions);
                    metrics.on_sim_status(&status);
                }
                // The gateway's collision monitor reads it in its control loop; no laptop service does.
                Outgoing::Scan(_) => {}
            }
        }
        // The predictor and the planner every 20 ms, out of phase with the sensors as on the bus.
        if k % waypoint_every == waypoint_every / 2 {
            if matches!(guide, Guiding::Mpc(_)) {
                match predictor.tick(
                    now_s,
                    predictor_config.horizon_steps,
                    predictor_config.guide_tension_n,
                ) {
                    Ok(forecasts) => {
                        if let Some(f) = forecasts.robot {
                            let mut f = f;
                            let mut header = stampers.2.stamp_at(now_ns);
                            header.source_stamp_ns = forecasts.source_stamp_ns;
                            f.header = Some(header);
                            metrics.on_robot_forecast(&f);
                        }
                        if let Some(f) = forecasts.human {
                            tap(now_ns, Tapped::Forecast(&f));
                            if planner.on_forecast(&f, now_s).is_err() {
                                refuse("planner: forecast/human");
                            }
                        }
                    }
                    Err(_) => refuse("predictor: tick"),
                }
            }
            let waypoints = planner.waypoints(now_s);
            // The guide's watch acts through the waypoints, which only the MPC follows.
            if matches!(guide, Guiding::Mpc(_)) {
                let mut status = planner.guide_status();
                status.header = Some(stampers.2.stamp_at(now_ns));
                metrics.on_guide_status(&status);
                guide_phase = GuidePhase::of(&status);
            }
            match waypoints {
                Some(Ok(mut w)) => {
                    w.header = Some(stampers.2.stamp_at(now_ns));
                    let at =
                        |p: Option<&msgs::Waypoint>| p.and_then(|p| p.position).map(|p| (p.x, p.y));
                    if let Some(p) = at(w.waypoints.first()) {
                        waypoint_m = Some(p);
                    }
                    if let Some(p) = at(w.waypoints.last()) {
                        horizon_end_m = Some(p);
                    }
                    tap(now_ns, Tapped::Waypoints(&w));
                    if let Guiding::Mpc(core) = &mut guide
                        && core.on_waypoints(&w, now_s).is_err()
                    {
                        refuse("mpc: plan/waypoints");
                    }
                }
                Some(Err(_)) => refuse("planner: waypoints"),
                None => {}
            }
            if planner.take_replan_error().is_some() {
                refuse("planner: no path from the person (the old one kept)");
            }
        }
        if let Some(mut path) = planner.take_path() {
            path.header = Some(stampers.2.stamp_at(now_ns));
            metrics.on_path(&path);
            if let Guiding::Follower(f) = &mut guide {
                f.on_path(&path);
            }
            have_path = true;
        }
        match &mut guide {
            Guiding::Mpc(core) => {
                if core.period_due(now_s) {
                    let mut period = core.step(now_s);
                    let mut header = stampers.0.stamp_at(now_ns);
                    header.source_stamp_ns = period.source_stamp_ns;
                    period.velocity.header = Some(header);
                    let mut header = stampers.1.stamp_at(now_ns);
                    header.source_stamp_ns = period.source_stamp_ns;
                    period.leash.header = Some(header);
                    period.status.header = Some(stampers.2.stamp_at(now_ns));
                    metrics.on_mpc_status(&period.status);
                    mpc_period = MpcPeriod::of(period.status.outcome());
                    commands.push_back((now_ns + delay_ns, Incoming::Velocity(period.velocity)));
                    commands.push_back((now_ns + delay_ns, Incoming::Leash(period.leash)));
                    core.prepare(now_s);
                }
            }
            Guiding::Follower(f) => {
                if let Some((mut velocity, mut leash)) = f.step(now_s) {
                    let source = f.source_stamp_ns();
                    let mut header = stampers.0.stamp_at(now_ns);
                    header.source_stamp_ns = source;
                    velocity.header = Some(header);
                    let mut header = stampers.1.stamp_at(now_ns);
                    header.source_stamp_ns = source;
                    leash.header = Some(header);
                    commands.push_back((now_ns + delay_ns, Incoming::Velocity(velocity)));
                    commands.push_back((now_ns + delay_ns, Incoming::Leash(leash)));
                }
            }
        }
        if trace_every_ticks > 0
            && k % trace_every_ticks == 0
            && have_path
            && let (Some(r), Some(h)) = (&truth_robot, &truth_human)
            && let Some(mut sample) =
                trace_sample(k as f64 * rates.tick_s, r, h, measured_tension_n)
        {
            sample.waypoint_m = waypoint_m;
            sample.horizon_end_m = horizon_end_m;
            sample.mpc = mpc_period;
            sample.guide = guide_phase;
            sample.contacts = contacts;
            sample.monitor = monitor;
            trace.push(sample);
        }
        k += 1;
    }
    if ended == Ended::TimeLimit && metrics.reached() {
        ended = Ended::Goal;
    }
    Ok(WalkResult {
        ended,
        summary: metrics.summary(&BTreeMap::new()),
        simulated_s: k as f64 * rates.tick_s,
        trace,
        refused,
    })
}

/// The MPC runs window models only: the streamed TCN is linearised as the CNN, as in `bvip up`.
fn mpc_architecture(a: Architecture) -> Architecture {
    if a == Architecture::Tcn {
        Architecture::Cnn
    } else {
        a
    }
}

fn trace_sample(
    t_s: f64,
    robot: &msgs::RobotState,
    human: &msgs::HumanState,
    tension_n: f64,
) -> Option<TraceSample> {
    let p = robot.pose?;
    let v = robot.twist?;
    let h = human.position?;
    let hv = human.velocity?;
    Some(TraceSample {
        t_s,
        robot_m: (p.x, p.y),
        robot_speed_mps: v.vx.hypot(v.vy),
        person_m: (h.x, h.y),
        person_speed_mps: hv.x.hypot(hv.y),
        distance_m: (p.x - h.x).hypot(p.y - h.y),
        tension_n,
        robot_yaw_rad: p.yaw,
        waypoint_m: None,
        horizon_end_m: None,
        mpc: None,
        guide: None,
        contacts: (0, 0),
        monitor: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::routes;

    fn spec(guide: Guide, person: &str) -> WalkSpec {
        let route = routes::straight().unwrap();
        WalkSpec {
            map: route.map,
            map_name: route.map_name,
            robot: route.robot,
            goal_m: route.goal_m,
            tolerance_m: 0.5,
            person: bvip_sim::population::held_out()
                .into_iter()
                .find(|p| p.id == person)
                .unwrap(),
            seed: 3,
            guide,
            max_time_s: 60.0,
            models_dir: PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../onnx/models")),
            command_delay_s: 0.004,
            trace_every_s: 0.1,
        }
    }

    /// Everything but the wall-clock figures (the MPC's compute times).
    fn simulated(r: &WalkResult) -> String {
        let mut s = r.summary.clone();
        s.mpc_solve_p50_ms = None;
        s.mpc_solve_p99_ms = None;
        s.mpc_prepare_p50_ms = None;
        s.mpc_prepare_p99_ms = None;
        s.mpc_overruns = 0;
        format!("{s:?} {:?} {}", r.trace, r.simulated_s)
    }

    #[test]
    fn a_walk_is_the_same_for_the_same_seed_and_reaches_the_goal() {
        let mpc = Guide::Mpc {
            hmp: Architecture::Cnn,
            rdm: Architecture::Cnn,
            fixed_pace_mps: None,
        };
        for guide in [mpc, Guide::Follower(FollowerConfig::default())] {
            let a = run(&spec(guide.clone(), "h10")).unwrap();
            assert!(a.summary.reached_goal, "{guide:?}: {:?}", a.summary);
            assert!(a.refused.is_empty(), "{:?}", a.refused);
            assert!(!a.trace.is_empty());
            let b = run(&spec(guide.clone(), "h10")).unwrap();
            assert_eq!(simulated(&a), simulated(&b), "{guide:?}");
            let mut other = spec(guide.clone(), "h10");
            other.seed = 4;
            assert_ne!(simulated(&a), simulated(&run(&other).unwrap()), "{guide:?}");
        }
    }

    #[test]
    fn a_person_left_standing_ends_the_walk_as_stalled() {
        // Without a pull the person never sets off (their threshold is above 0 N).
        let still = FollowerConfig {
            tension_n: 0.0,
            max_speed_mps: 0.0,
            ..FollowerConfig::default()
        };
        let r = run(&spec(Guide::Follower(still), "h10")).unwrap();
        assert_eq!(r.ended, Ended::Stalled, "{:?}", r.summary);
        assert!(!r.summary.reached_goal);
        assert!(
            (ABANDON_STILL_S..ABANDON_STILL_S + 2.0).contains(&r.simulated_s),
            "ended after {} s",
            r.simulated_s
        );
        let moving = run(&spec(Guide::Follower(FollowerConfig::default()), "h10")).unwrap();
        assert_eq!(moving.ended, Ended::Goal);
    }

    #[test]
    fn a_missing_models_folder_is_named() {
        let mut s = spec(
            Guide::Mpc {
                hmp: Architecture::Cnn,
                rdm: Architecture::Cnn,
                fixed_pace_mps: None,
            },
            "h01",
        );
        s.models_dir = PathBuf::from("/nonexistent/models");
        let e = run(&s).expect_err("no models");
        assert!(e.to_string().contains("/nonexistent/models"), "{e}");
    }
}
