//! The gateway's control loop, one tick at the tension loop's rate: commands through the safety layer to
//! the drivers, the tension loop closed on the force sensor, and what the gateway publishes. Pure: the
//! service feeds it commands and forwards its messages to the bus.

use bvip_msgs::{self as msgs, GatewayMode, HeaderStamper};

use crate::collision::{Action, CollisionMonitor};
use crate::driver::{DriverError, LeashDriver, LidarDriver, QuadrupedDriver};
use crate::leash_guard::{LeashAlarm, LeashGuard};
use crate::odometry_watch::{OdometryAlarm, OdometryWatch};
use crate::safety::SafetyLayer;
use crate::tension::TensionLoop;

/// A backend: the drivers, advanced once per tick, optionally with extra sensors and ground truth.
pub trait Backend: QuadrupedDriver + LeashDriver + LidarDriver {
    /// Its name in the status ("sim", a hardware driver's name).
    fn name(&self) -> &'static str;
    /// Lets the hardware (or the simulation) advance one tick.
    fn advance(&mut self) -> Result<(), DriverError>;
    /// Extra messages this tick (torso detections, simulator truth), stamped with `stamp_ns`.
    fn extras(&mut self, _stamp_ns: u64, _out: &mut Vec<Outgoing>) {}
}

/// A command for the gateway, as received.
#[derive(Debug, Clone)]
pub enum Incoming {
    /// A velocity command.
    Velocity(msgs::VelocityCommand),
    /// A leash command.
    Leash(msgs::LeashCommand),
    /// An e-stop or its reset.
    EStop(msgs::EStop),
}

/// A message for the bus.
#[derive(Debug, Clone, PartialEq)]
pub enum Outgoing {
    /// Raw odometry (`state/robot/odom`).
    Odometry(msgs::RobotState),
    /// The leash (`state/leash`).
    Leash(msgs::LeashState),
    /// A LiDAR scan (`sensor/scan`).
    Scan(msgs::LaserScan),
    /// The torso tag (`sensor/torso`).
    Torso(msgs::TorsoDetection),
    /// The gateway's status (`status/gateway`).
    Status(msgs::GatewayStatus),
    /// Simulator truth of the robot (`sim/truth/robot`).
    TruthRobot(msgs::RobotState),
    /// Simulator truth of the person (`sim/truth/human`).
    TruthHuman(msgs::HumanState),
    /// The simulation backend's account (`sim/status`).
    SimStatus(msgs::SimStatus),
}

/// A deadman stop as it happens, for the log: how long after the newest command each stage came, which is
/// what an operator (and the partition test) checks against the safety bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SafetyEvent {
    /// Commands stopped coming: braking began `command_age_s` after the newest, from `speed_mps` (the
    /// speed of the tick before).
    DeadmanBraking {
        /// Age of the newest velocity command when braking began, s.
        command_age_s: f64,
        /// Body speed when braking began, m/s.
        speed_mps: f64,
        /// Yaw rate when braking began, rad/s.
        yaw_rate_radps: f64,
    },
    /// The robot came to rest `command_age_s` after the newest command.
    AtRest {
        /// Age of the newest velocity command at rest, s.
        command_age_s: f64,
    },
    /// A driver or sensor failed on every tick for `failing_for_s`: a fault stop, latched until an
    /// e-stop reset (the failures are in `status/gateway`'s `faults`).
    FaultStop {
        /// How long it had been failing, s.
        failing_for_s: f64,
    },
    /// Fresh commands again, after `stopped_s` under the deadman stop.
    Resumed {
        /// Time from the start of braking to the first fresh command, s.
        stopped_s: f64,
    },
    /// The odometry watch latched a fault stop: a jump, or a stop that did not brake.
    OdometryFault {
        /// What the watch found.
        alarm: OdometryAlarm,
    },
    /// The leash guard latched a protective stop: `alarm` says why.
    ProtectiveStop {
        /// What the leash measured.
        alarm: LeashAlarm,
    },
    /// The collision monitor began to hold the robot back (or changed how): `action`, with the
    /// nearest point of the scan `nearest_m` from the footprint.
    Collision {
        /// What the monitor does now.
        action: Action,
        /// Distance from the footprint's edge to the nearest point, m.
        nearest_m: f64,
        /// Time to collision along the command, s (infinite when not within the approach).
        time_to_collision_s: f64,
    },
}

/// Rates of the loop's outputs, as tick divisors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rates {
    /// Tick period, s (0.002: 500 Hz).
    pub tick_s: f64,
    /// Sensor messages every this many ticks (10: 50 Hz).
    pub sensor_every: u64,
    /// Status every this many ticks (50: 10 Hz), and at once on a mode change.
    pub status_every: u64,
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            tick_s: 0.002,
            sensor_every: 10,
            status_every: 50,
        }
    }
}

/// The control loop over a backend.
pub struct ControlLoop<B: Backend> {
    backend: B,
    safety: SafetyLayer,
    monitor: CollisionMonitor,
    /// The monitor's current episode: the worst action in it (0 none, 1 slowing, 2 stopping) and when
    /// it last held the robot back.
    monitor_episode: Option<(u8, u64)>,
    leash_guard: LeashGuard,
    odometry_watch: OdometryWatch,
    /// What latched the current fault stop, reported in the status's faults until a reset clears it.
    fault_cause: Option<String>,
    tension: TensionLoop,
    /// The motor current of the hold tension by feed-forward alone, A: what the drop guard leaves.
    hold_current_a: f64,
    rates: Rates,
    ticks: u64,
    last_mode: GatewayMode,
    measured_tension_n: f64,
    faults: Vec<String>,
    odom_stamper: HeaderStamper,
    leash_stamper: HeaderStamper,
    status_stamper: HeaderStamper,
    scan_stamper: HeaderStamper,
    rejected: u64,
    /// Control-loop latencies of the velocity commands accepted since the last status, ms.
    control_latency_ms: Vec<f64>,
    /// When the current deadman stop began, and whether the robot has come to rest in it.
    deadman: Option<(u64, bool)>,
    /// Safety events since the caller last took them (not bus messages: lines for the log).
    events: Vec<SafetyEvent>,
    /// The twist passed to the drivers in the previous tick.
    last_twist: crate::driver::Twist,
    /// When the previous tick ran.
    last_tick_ns: Option<u64>,
    /// The motor current of the previous tick, A.
    last_current_a: f64,
    /// Since when some driver or sensor has failed on every tick.
    failing_since_ns: Option<u64>,
}

/// The collision monitor holding the robot back again within this long continues its episode, s (as a
/// contact in the simulator: a robot creeping past a wall is one slowdown, not one per tick).
const MONITOR_EPISODE_GAP_S: f64 = 0.5;

/// The longest time one tick's rate limits and tension loop integrate over, s: a control thread that
/// stalled longer than this does not earn a bigger step than that.
const MAX_TICK_DT_S: f64 = 0.05;

impl<B: Backend> ControlLoop<B> {
    /// A loop over `backend` for `robot_id`, with the gateway's `config` (its limits, tension gains,
    /// collision monitor and leash guard).
    pub fn new(backend: B, config: &crate::Config, rates: Rates, robot_id: &str) -> Self {
        Self {
            backend,
            safety: SafetyLayer::new(config.limits.clone()),
            monitor: CollisionMonitor::new(
                config.collision.clone(),
                config.limits.max_vx_mps.hypot(config.limits.max_vy_mps),
            ),
            monitor_episode: None,
            leash_guard: LeashGuard::new(config.leash_guard.clone()),
            odometry_watch: OdometryWatch::new(
                config.odometry_watch.clone(),
                config.limits.reject_factor
                    * config.limits.max_vx_mps.hypot(config.limits.max_vy_mps),
                config.limits.reject_factor * config.limits.max_wz_radps,
            ),
            fault_cause: None,
            tension: TensionLoop::new(config.tension),
            hold_current_a: config.tension.feedforward_a_per_n * config.limits.hold_tension_n,
            rates,
            ticks: 0,
            last_mode: GatewayMode::Unspecified,
            measured_tension_n: 0.0,
            faults: Vec::new(),
            odom_stamper: HeaderStamper::new(robot_id, "odom"),
            leash_stamper: HeaderStamper::new(robot_id, "base_link"),
            status_stamper: HeaderStamper::new(robot_id, ""),
            scan_stamper: HeaderStamper::new(robot_id, "base_link"),
            rejected: 0,
            control_latency_ms: Vec::new(),
            deadman: None,
            events: Vec::new(),
            last_twist: Default::default(),
            last_tick_ns: None,
            last_current_a: 0.0,
            failing_since_ns: None,
        }
    }

    /// Takes a command received at `now_ns`; a rejected one is counted by the safety layer.
    pub fn command(&mut self, incoming: &Incoming, now_ns: u64) {
        let result = match incoming {
            Incoming::Velocity(c) => {
                let accepted = self.safety.on_velocity(c, now_ns);
                // The sensor sample the command was planned on carries the gateway's own stamp, so
                // the difference is on one clock even when the planning runs on another host.
                let source_ns = c.header.as_ref().map_or(0, |h| h.source_stamp_ns);
                if accepted.is_ok() && source_ns != 0 && source_ns <= now_ns {
                    self.control_latency_ms
                        .push((now_ns - source_ns) as f64 / 1e6);
                }
                accepted
            }
            Incoming::Leash(c) => self.safety.on_leash(c, now_ns),
            Incoming::EStop(e) => self.safety.on_estop(e, now_ns),
        };
        if result.is_err() {
            self.rejected += 1;
        }
    }

    /// Commands rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// One tick at `now_ns`: safety, drivers, tension loop; appends what to publish to `out`.
    pub fn tick(&mut self, now_ns: u64, out: &mut Vec<Outgoing>) {
        // Rate limits and the tension loop act over the time that really passed: a late tick is a
        // longer step (up to MAX_TICK_DT_S), a repeated stamp none.
        let dt_s = self.last_tick_ns.map_or(self.rates.tick_s, |last| {
            (now_ns.saturating_sub(last) as f64 * 1e-9).min(MAX_TICK_DT_S)
        });
        self.last_tick_ns = Some(now_ns);
        let monitor = &mut self.monitor;
        let output = self
            .safety
            .tick_guarded(now_ns, dt_s, |t| monitor.limit(t, now_ns).twist);
        self.follow_monitor(output.mode, now_ns);
        self.faults.clear();
        if let Err(e) = self.backend.send_velocity(output.twist) {
            self.faults.push(e.to_string());
        }
        let leash = self.backend.read();
        match &leash {
            Ok(l) => {
                self.measured_tension_n = l.tension_n;
                self.monitor.on_leash(l, now_ns);
                let guiding = output.mode == GatewayMode::Active;
                if let Some(alarm) = self.leash_guard.check(l, output.tension_n, guiding, now_ns)
                    && !self.safety.protective_latched()
                {
                    self.safety.on_protective_stop(match alarm {
                        LeashAlarm::OverForce { .. } => msgs::InterventionReason::OverForce,
                        LeashAlarm::LetGo { .. } => msgs::InterventionReason::LeashLetGo,
                    });
                    self.events.push(SafetyEvent::ProtectiveStop { alarm });
                }
            }
            Err(e) => self.faults.push(e.to_string()),
        }
        let current = if dt_s > 0.0 {
            self.tension
                .step(output.tension_n, self.measured_tension_n, dt_s)
        } else {
            self.last_current_a
        };
        self.last_current_a = current;
        if let Err(e) = self.backend.set_current(current, output.length_m) {
            self.faults.push(e.to_string());
        }
        if let Err(e) = self.backend.advance() {
            self.faults.push(e.to_string());
        }
        // The scan's points move with the robot until the next scan replaces them.
        self.monitor.on_motion(output.twist, dt_s);
        match self.backend.read_scan() {
            Ok(Some(scan)) => {
                self.monitor.on_scan(&scan, now_ns);
                out.push(Outgoing::Scan(
                    scan.to_message(self.scan_stamper.stamp_at(now_ns)),
                ));
            }
            Ok(None) => {}
            Err(e) => self.faults.push(e.to_string()),
        }
        self.ticks += 1;

        let sensing = self.ticks.is_multiple_of(self.rates.sensor_every);
        let odometry = if sensing {
            let o = self.backend.read_odometry();
            if let Err(e) = &o {
                self.faults.push(e.to_string());
            }
            o.ok()
        } else {
            None
        };
        // A fault that lasts (every tick failing for the fault timeout) latches a fault stop; one missed
        // read does not.
        if self.faults.is_empty() {
            self.failing_since_ns = None;
        } else {
            let since = *self.failing_since_ns.get_or_insert(now_ns);
            let failing_for_s = now_ns.saturating_sub(since) as f64 * 1e-9;
            if failing_for_s >= self.safety.limits().fault_timeout_s && !self.safety.fault_latched()
            {
                self.safety.on_fault(msgs::InterventionReason::Fault);
                self.fault_cause = Some(format!(
                    "fault stop: failing for {:.0} ms: {}",
                    failing_for_s * 1e3,
                    self.faults.join("; ")
                ));
                self.events.push(SafetyEvent::FaultStop { failing_for_s });
            }
        }
        if let Some(o) = &odometry
            && let Some(alarm) =
                self.odometry_watch
                    .check(o, output.stopping(), output.twist, now_ns)
        {
            let reason = match alarm {
                OdometryAlarm::NonFinite | OdometryAlarm::Jump { .. } => {
                    msgs::InterventionReason::OdometryJump
                }
                OdometryAlarm::BrakingTooSlow { .. } | OdometryAlarm::Creep { .. } => {
                    msgs::InterventionReason::BrakingFailed
                }
            };
            if !self.safety.fault_latched() {
                self.fault_cause = Some(alarm.describe());
            }
            self.safety.on_fault(reason);
            self.events.push(SafetyEvent::OdometryFault { alarm });
        }
        if !self.safety.fault_latched() {
            self.fault_cause = None;
        }

        if sensing {
            if let Some(o) = odometry {
                out.push(Outgoing::Odometry(msgs::RobotState {
                    header: Some(self.odom_stamper.stamp_at(now_ns)),
                    pose: Some(o.pose.into()),
                    twist: Some(o.twist.into()),
                    pose_covariance: None,
                    on_free_cell: true,
                }));
            }
            if let Ok(l) = self.backend.read() {
                out.push(Outgoing::Leash(
                    l.to_message(self.leash_stamper.stamp_at(now_ns)),
                ));
            }
            self.backend.extras(now_ns, out);
        }
        self.follow_deadman(output.mode, output.twist, now_ns);
        if output.mode != self.last_mode || self.ticks.is_multiple_of(self.rates.status_every) {
            self.last_mode = output.mode;
            let (vel_age, leash_age) = self.safety.command_ages_s(now_ns);
            out.push(Outgoing::Status(msgs::GatewayStatus {
                header: Some(self.status_stamper.stamp_at(now_ns)),
                mode: output.mode as i32,
                last_velocity_command_age_s: vel_age,
                last_leash_command_age_s: leash_age,
                interventions: self.safety.interventions(),
                limits_hit: self.safety.take_limits_hit(),
                faults: self
                    .fault_cause
                    .iter()
                    .chain(&self.faults)
                    .cloned()
                    .collect(),
                backend: self.backend.name().to_owned(),
                applied_twist: Some(output.twist.into()),
                applied_tension_n: output.tension_n,
                measured_tension_n: self.measured_tension_n,
                control_latency_ms: std::mem::take(&mut self.control_latency_ms),
                collision: Some(self.monitor.status()),
                commander_id: self.safety.commander(now_ns).unwrap_or_default().to_owned(),
            }));
        }
    }
}

impl<B: Backend> ControlLoop<B> {
    /// Begins the stop of a gateway that exits: from the next tick the robot brakes to rest at the
    /// e-stop's deceleration and the leash holds, whatever commands come. Tick on until
    /// [`ControlLoop::at_rest`].
    pub fn begin_shutdown(&mut self) {
        self.safety.on_shutdown();
    }

    /// True while an e-stop is latched.
    pub fn estop_latched(&self) -> bool {
        self.safety.estop_latched()
    }

    /// True when the drivers were last given no motion.
    pub fn at_rest(&self) -> bool {
        self.last_twist.is_zero()
    }

    /// The safety events of the ticks since the last call, oldest first.
    pub fn take_events(&mut self) -> std::vec::Drain<'_, SafetyEvent> {
        self.events.drain(..)
    }

    /// Counts and logs the collision monitor's episodes: one begins when it holds the robot back after
    /// [`MONITOR_EPISODE_GAP_S`] without doing so, counted by its action; an episode that turns into a
    /// stop (or a stale scan) is counted again as that. Only while commands are applied.
    fn follow_monitor(&mut self, mode: GatewayMode, now_ns: u64) {
        let verdict = *self.monitor.last();
        let action = if mode == GatewayMode::Active {
            verdict.action
        } else {
            Action::Clear
        };
        let severity = |a: Action| -> u8 {
            match a {
                Action::Clear | Action::AwaitingScan => 0,
                Action::Approach | Action::Slowdown => 1,
                Action::Stop | Action::ScanStale => 2,
            }
        };
        if severity(action) == 0 {
            return;
        }
        let gap_ns = (MONITOR_EPISODE_GAP_S * 1e9) as u64;
        let counted = match self.monitor_episode {
            Some((worst, last_ns)) if now_ns.saturating_sub(last_ns) <= gap_ns => {
                (severity(action) > worst).then_some(action)
            }
            _ => Some(action),
        };
        let worst = self.monitor_episode.map_or(0, |(w, last_ns)| {
            if now_ns.saturating_sub(last_ns) <= gap_ns {
                w
            } else {
                0
            }
        });
        self.monitor_episode = Some((worst.max(severity(action)), now_ns));
        if let Some(action) = counted {
            self.safety.record(match action {
                Action::Stop => msgs::InterventionReason::CollisionStop,
                Action::ScanStale => msgs::InterventionReason::ScanStale,
                _ => msgs::InterventionReason::CollisionSlowdown,
            });
            self.events.push(SafetyEvent::Collision {
                action,
                nearest_m: verdict.nearest_m,
                time_to_collision_s: verdict.time_to_collision_s,
            });
        }
    }

    /// Follows a deadman stop through braking, rest and resumption (`self.last_mode` is the previous
    /// tick's mode here).
    fn follow_deadman(&mut self, mode: GatewayMode, twist: crate::driver::Twist, now_ns: u64) {
        let command_age_s = self.safety.command_ages_s(now_ns).0;
        let before = std::mem::replace(&mut self.last_twist, twist);
        match (self.last_mode, mode, self.deadman) {
            (GatewayMode::Active, GatewayMode::DeadmanStop, _) => {
                self.deadman = Some((now_ns, false));
                self.events.push(SafetyEvent::DeadmanBraking {
                    command_age_s,
                    speed_mps: before.vx.hypot(before.vy),
                    yaw_rate_radps: before.wz,
                });
            }
            (_, GatewayMode::DeadmanStop, Some((since, false))) if twist.is_zero() => {
                self.deadman = Some((since, true));
                self.events.push(SafetyEvent::AtRest { command_age_s });
            }
            (GatewayMode::DeadmanStop, GatewayMode::Active, Some((since, _))) => {
                self.deadman = None;
                self.events.push(SafetyEvent::Resumed {
                    stopped_s: now_ns.saturating_sub(since) as f64 / 1e9,
                });
            }
            (_, GatewayMode::DeadmanStop, _) => {}
            _ => self.deadman = None,
        }
    }
}

/// The drop guard of the drivers: however the loop ends — an exit that skipped the braking, or a panic
/// unwinding through the control thread — the last commands the hardware gets are no motion and the
/// leash's hold tension.
impl<B: Backend> Drop for ControlLoop<B> {
    fn drop(&mut self) {
        let _ = self.backend.send_velocity(crate::driver::Twist::default());
        let hold_a = self.hold_current_a;
        let _ = self
            .backend
            .set_current(hold_a, self.safety.limits().max_length_m);
    }
}

#[cfg(all(test, feature = "sim"))]
mod tests {
    use super::*;
    use crate::collision::CollisionSettings;
    use crate::safety::Limits;
    use crate::sim::SimBackend;

    const MS: u64 = 1_000_000;

    /// The simulated robot alone at (3, 3) on the built-in hall, heading +x.
    fn sim_backend() -> SimBackend {
        let params = bvip_sim::SimParams {
            step_s: Rates::default().tick_s,
            ..Default::default()
        };
        let robot = bvip_sim::Pose {
            x: 3.0,
            y: 3.0,
            yaw: 0.0,
        };
        SimBackend::new(params, bvip_sim::protocol::hmp_hall(), robot, None).unwrap()
    }

    fn sim_loop() -> ControlLoop<SimBackend> {
        ControlLoop::new(
            sim_backend(),
            &crate::Config::default(),
            Rates::default(),
            "t",
        )
    }

    /// An e-stop reset at `now_ns` that saw a status of 50 ms before.
    fn reset(now_ns: u64) -> Incoming {
        Incoming::EStop(msgs::EStop {
            header: Some(HeaderStamper::new("t", "").stamp_at(now_ns)),
            reset: true,
            seen_status_stamp_ns: now_ns - 50 * MS,
            ..Default::default()
        })
    }

    /// A velocity command of 0.5 m/s straight ahead, stamped at `now_ns`.
    fn forward(stamper: &mut HeaderStamper, now_ns: u64) -> Incoming {
        Incoming::Velocity(msgs::VelocityCommand {
            header: Some(stamper.stamp_at(now_ns)),
            twist: Some(msgs::Twist2D {
                vx: 0.5,
                vy: 0.0,
                wz: 0.0,
            }),
            ..Default::default()
        })
    }

    /// The simulation behind drivers a test rigs: a leash sensor that fails on the ticks `failing`
    /// says, a LiDAR silent from tick `silent_from`, odometry shifted `odometry_shift_m` ahead from
    /// tick `shift_from`, a locomotion controller that ignores stops from tick `deaf_from` (it keeps
    /// the last motion it was given), and the last velocity (vx) and motor current the drivers were
    /// given, in `last`.
    struct Rigged {
        sim: SimBackend,
        tick: u64,
        failing: fn(u64) -> bool,
        silent_from: u64,
        shift_from: u64,
        odometry_shift_m: f64,
        deaf_from: u64,
        last: std::rc::Rc<std::cell::Cell<(f64, f64)>>,
    }

    impl Rigged {
        /// The simulation, nothing rigged.
        fn new() -> Self {
            Self {
                sim: sim_backend(),
                tick: 0,
                failing: |_| false,
                silent_from: u64::MAX,
                shift_from: u64::MAX,
                odometry_shift_m: 0.0,
                deaf_from: u64::MAX,
                last: Default::default(),
            }
        }
    }

    impl crate::driver::QuadrupedDriver for Rigged {
        fn send_velocity(&mut self, twist: crate::driver::Twist) -> Result<(), DriverError> {
            let ignored = self.tick >= self.deaf_from && twist.vx.abs() < self.last.get().0.abs();
            if ignored {
                return Ok(());
            }
            self.last.set((twist.vx, self.last.get().1));
            self.sim.send_velocity(twist)
        }
        fn read_odometry(&mut self) -> Result<crate::driver::Odometry, DriverError> {
            let mut o = self.sim.read_odometry()?;
            if self.tick >= self.shift_from {
                o.pose.x += self.odometry_shift_m;
            }
            Ok(o)
        }
    }

    impl crate::driver::LidarDriver for Rigged {
        fn read_scan(&mut self) -> Result<Option<crate::driver::Scan>, DriverError> {
            let scan = self.sim.read_scan()?;
            Ok(scan.filter(|_| self.tick < self.silent_from))
        }
    }

    impl crate::driver::LeashDriver for Rigged {
        fn set_current(&mut self, current_a: f64, max_length_m: f64) -> Result<(), DriverError> {
            self.last.set((self.last.get().0, current_a));
            self.sim.set_current(current_a, max_length_m)
        }
        fn read(&mut self) -> Result<crate::driver::LeashReading, DriverError> {
            if (self.failing)(self.tick) {
                return Err(DriverError::Timeout {
                    device: "leash",
                    timeout_ms: 2,
                });
            }
            self.sim.read()
        }
    }

    impl Backend for Rigged {
        fn name(&self) -> &'static str {
            "rigged"
        }
        fn advance(&mut self) -> Result<(), DriverError> {
            self.tick += 1;
            self.sim.advance()
        }
    }

    #[test]
    fn a_lasting_sensor_fault_latches_a_braking_stop_until_reset() {
        // The leash sensor misses 10 ticks at 1 s (20 ms: not a fault), then fails for good at 2 s.
        let backend = Rigged {
            failing: |t| (500..510).contains(&t) || t >= 1000,
            ..Rigged::new()
        };
        let limits = Limits::default();
        let mut control =
            ControlLoop::new(backend, &crate::Config::default(), Rates::default(), "t");
        let mut stamper = HeaderStamper::new("t", "");
        let mut out = Vec::new();
        let mut modes = Vec::new();
        type Seen = Vec<(u64, i32, f64, f64)>;
        let mut run =
            |control: &mut ControlLoop<Rigged>, ticks: std::ops::Range<u64>, modes: &mut Seen| {
                for tick in ticks {
                    let now = 1_000 * MS + tick * 2 * MS;
                    if tick % 10 == 0 {
                        control.command(&forward(&mut stamper, now), now);
                    }
                    control.tick(now, &mut out);
                    let tension = out.drain(..).fold(None, |t, o| match o {
                        Outgoing::Status(s) => Some(s.applied_tension_n),
                        _ => t,
                    });
                    // Every tick: its mode, the twist passed to the drivers, the status's tension if any.
                    modes.push((
                        tick,
                        control.last_mode as i32,
                        control.last_twist.vx,
                        tension.unwrap_or(f64::NAN),
                    ));
                }
            };
        run(&mut control, 0..1500, &mut modes);
        assert!(
            modes[10..1000]
                .iter()
                .all(|m| m.1 == GatewayMode::Active as i32),
            "a 20 ms glitch is not a fault"
        );
        let fault = modes
            .iter()
            .find(|m| m.1 == GatewayMode::Fault as i32)
            .copied()
            .expect("a fault stop");
        // Failing from tick 1000 (its read comes after the tick's advance): latched 25 ticks later.
        assert!(
            (1024..=1027).contains(&fault.0),
            "fault stop at tick {}",
            fault.0
        );
        // Braked at the e-stop's 2 m/s² from 0.5 m/s: at rest within 0.25 s, leash at its hold.
        let rest = modes
            .iter()
            .find(|m| m.0 > fault.0 && m.2 == 0.0)
            .copied()
            .expect("at rest");
        assert!(
            rest.0 - fault.0 <= 130,
            "at rest {} ticks later",
            rest.0 - fault.0
        );
        let last = *modes.last().unwrap();
        assert_eq!(
            last.1,
            GatewayMode::Fault as i32,
            "commands do not release it"
        );
        let held = modes.iter().rev().find(|m| !m.3.is_nan()).unwrap();
        assert!((held.3 - limits.hold_tension_n).abs() < 1e-9, "{held:?}");
        assert_eq!(control.safety.count(msgs::InterventionReason::Fault), 1);
        // The sensor comes back: still latched. A reset releases it to the fresh commands.
        control.backend.failing = |_| false;
        modes.clear();
        run(&mut control, 1500..1600, &mut modes);
        assert!(
            modes.iter().all(|m| m.1 == GatewayMode::Fault as i32),
            "{modes:?}"
        );
        control.command(
            &reset(1_000 * MS + 1600 * 2 * MS),
            1_000 * MS + 1600 * 2 * MS,
        );
        run(&mut control, 1600..1700, &mut modes);
        assert_eq!(
            modes.last().unwrap().1,
            GatewayMode::Active as i32,
            "{modes:?}"
        );
    }

    /// Drives `backend` at 0.5 m/s for ticks `0..command_until`, then runs it to tick `until`: each
    /// tick's mode and the faults of the last status.
    fn drive_rigged(
        backend: Rigged,
        command_until: u64,
        until: u64,
    ) -> (ControlLoop<Rigged>, Vec<GatewayMode>, Vec<String>) {
        let mut control =
            ControlLoop::new(backend, &crate::Config::default(), Rates::default(), "t");
        let mut stamper = HeaderStamper::new("t", "");
        let mut out = Vec::new();
        let mut modes = Vec::new();
        let mut faults = Vec::new();
        for tick in 0..until {
            let now = 1_000 * MS + tick * 2 * MS;
            if tick < command_until && tick % 10 == 0 {
                control.command(&forward(&mut stamper, now), now);
            }
            control.tick(now, &mut out);
            for o in out.drain(..) {
                if let Outgoing::Status(s) = o {
                    faults = s.faults;
                }
            }
            modes.push(control.last_mode);
        }
        (control, modes, faults)
    }

    #[test]
    fn an_odometry_jump_latches_a_fault_stop() {
        // Cruising at 0.5 m/s, the odometry jumps 0.4 m ahead at 2 s.
        let backend = Rigged {
            shift_from: 1000,
            odometry_shift_m: 0.4,
            ..Rigged::new()
        };
        let (control, modes, faults) = drive_rigged(backend, 2000, 2000);
        let fault = modes.iter().position(|m| *m == GatewayMode::Fault);
        // Sampled every 10 ticks: caught at the first sample after the jump.
        assert!(
            fault.is_some_and(|t| (1000..=1011).contains(&t)),
            "fault at tick {fault:?}"
        );
        assert!(
            modes[fault.unwrap()..]
                .iter()
                .all(|m| *m == GatewayMode::Fault)
        );
        assert_eq!(
            control.safety.count(msgs::InterventionReason::OdometryJump),
            1
        );
        assert!(
            faults.iter().any(|f| f.contains("odometry: jumped 0.4")),
            "{faults:?}"
        );
        // The same run with an honest odometry: no fault.
        let (control, modes, _) = drive_rigged(Rigged::new(), 2000, 2000);
        assert!(!modes.contains(&GatewayMode::Fault));
        assert_eq!(
            control.safety.count(msgs::InterventionReason::OdometryJump),
            0
        );
    }

    #[test]
    fn a_stop_the_robot_does_not_make_latches_a_fault_stop() {
        // Commands stop at 2 s; a locomotion controller that ignores the stop walks on at 0.5 m/s.
        let deaf = Rigged {
            deaf_from: 1000,
            ..Rigged::new()
        };
        let (control, modes, faults) = drive_rigged(deaf, 1000, 2500);
        let deadman = modes.iter().position(|m| *m == GatewayMode::DeadmanStop);
        let fault = modes.iter().position(|m| *m == GatewayMode::Fault);
        let (Some(deadman), Some(fault)) = (deadman, fault) else {
            panic!("deadman at {deadman:?}, fault at {fault:?}")
        };
        // The ramp starts from the 0.5 m/s commanded; the robot walks on at 0.4-0.5 m/s (the person's
        // pull on the leash slows it a little), above ramp + 0.1 m/s from 0.6-0.8 s into the stop;
        // then 0.1 s of violation, sampled every 20 ms.
        let after_s = (fault - deadman) as f64 * 0.002;
        assert!(
            (0.6..=1.0).contains(&after_s),
            "fault {after_s} s into the stop"
        );
        assert_eq!(
            control
                .safety
                .count(msgs::InterventionReason::BrakingFailed),
            1
        );
        assert!(
            faults.iter().any(|f| f.starts_with("braking:")),
            "{faults:?}"
        );
        // A robot that brakes passes the same stop: at rest, no fault.
        let (control, modes, _) = drive_rigged(Rigged::new(), 1000, 2500);
        assert!(modes.contains(&GatewayMode::DeadmanStop));
        assert!(!modes.contains(&GatewayMode::Fault));
        assert_eq!(
            control
                .safety
                .count(msgs::InterventionReason::BrakingFailed),
            0
        );
        assert!(control.at_rest());
    }

    /// The robot, commanded straight ahead at 0.8 m/s from (3, 3) for 16 s, on the built-in hall with
    /// `pedestrian` in it: its contacts with them, how far it got, and the monitor's actions seen.
    fn drive_among(
        pedestrian: bvip_sim::Pedestrian,
        monitor: CollisionSettings,
    ) -> (u64, f64, Vec<Action>) {
        let params = bvip_sim::SimParams {
            step_s: Rates::default().tick_s,
            crowd: vec![pedestrian],
            ..Default::default()
        };
        let robot = bvip_sim::Pose {
            x: 3.0,
            y: 3.0,
            yaw: 0.0,
        };
        let backend = SimBackend::new(params, bvip_sim::protocol::hmp_hall(), robot, None).unwrap();
        let config = crate::Config {
            collision: monitor,
            ..Default::default()
        };
        let mut control = ControlLoop::new(backend, &config, Rates::default(), "t");
        let mut stamper = HeaderStamper::new("t", "");
        let mut out = Vec::new();
        let mut actions = Vec::new();
        for tick in 0..8000u64 {
            let now = 1_000 * MS + tick * 2 * MS;
            if tick % 10 == 0 {
                let mut c = forward(&mut stamper, now);
                if let Incoming::Velocity(v) = &mut c {
                    v.twist.as_mut().unwrap().vx = 0.8;
                }
                control.command(&c, now);
            }
            control.tick(now, &mut out);
            out.clear();
            for e in control.take_events() {
                if let SafetyEvent::Collision { action, .. } = e {
                    actions.push(action);
                }
            }
        }
        let truth = *control.backend().world().truth().unwrap();
        (
            truth.collisions.robot_pedestrian,
            truth.robot_pose.x,
            actions,
        )
    }

    /// A slow walker 2 m ahead on the robot's line, who turns aside after 4 m (in 10 s).
    fn slow_walker_ahead() -> bvip_sim::Pedestrian {
        bvip_sim::Pedestrian {
            path_m: vec![[5.0, 3.0], [9.0, 3.0], [9.0, 6.0]],
            speed_mps: 0.4,
            radius_m: 0.25,
            start_s: 0.0,
            back_and_forth: false,
            yields: false,
        }
    }

    #[test]
    fn the_robot_follows_a_slower_pedestrian_ahead_without_touching_then_goes_on() {
        // Without the monitor the robot runs into their back: the scenario is a real conflict.
        let off = CollisionSettings {
            enabled: false,
            ..Default::default()
        };
        let (contacts, _, actions) = drive_among(slow_walker_ahead(), off);
        assert!(contacts >= 1, "no conflict to resolve");
        assert!(actions.is_empty());
        let (contacts, x_m, actions) =
            drive_among(slow_walker_ahead(), CollisionSettings::default());
        assert_eq!(contacts, 0, "touched the pedestrian: {actions:?}");
        assert!(actions.contains(&Action::Approach), "{actions:?}");
        // Once they turned aside it went on: they reach the turn after 10 s and leave the robot's way
        // 1.4 s later; 4.6 s more at up to 0.8 m/s.
        assert!(x_m > 10.5, "stopped at x = {x_m:.2} m");
    }

    #[test]
    fn a_person_who_lets_go_is_not_walked_away_from() {
        // The guide leads the middle volunteer straight down the hall at 0.8 m/s with a 6 N pull; at
        // 6 s the person lets go.
        let params = bvip_sim::SimParams {
            step_s: Rates::default().tick_s,
            person: bvip_sim::population::volunteers()
                .into_iter()
                .find(|p| p.id == "v05")
                .unwrap(),
            ..Default::default()
        };
        let robot = bvip_sim::Pose {
            x: 3.0,
            y: 8.0,
            yaw: 0.0,
        };
        let person = bvip_sim::person_start(robot, &params.leash);
        let backend =
            SimBackend::new(params, bvip_sim::protocol::hmp_hall(), robot, Some(person)).unwrap();
        let mut control =
            ControlLoop::new(backend, &crate::Config::default(), Rates::default(), "t");
        let mut stamper = HeaderStamper::new("t", "");
        let mut leash_stamper = HeaderStamper::new("t", "");
        let mut out = Vec::new();
        let (mut stopped_at, mut rest_at, mut alarm) = (None, None, None);
        let (mut rest_pose, mut stop_pose) = (None, None);
        for tick in 0..6000u64 {
            let now = 1_000 * MS + tick * 2 * MS;
            if tick == 3000 {
                control.backend.world_mut().let_go();
            }
            if tick % 10 == 0 {
                let mut c = forward(&mut stamper, now);
                if let Incoming::Velocity(v) = &mut c {
                    v.twist.as_mut().unwrap().vx = 0.8;
                }
                control.command(&c, now);
                let leash = msgs::LeashCommand {
                    header: Some(leash_stamper.stamp_at(now)),
                    target_tension_n: 6.0,
                    ..Default::default()
                };
                control.command(&Incoming::Leash(leash), now);
            }
            control.tick(now, &mut out);
            out.clear();
            for e in control.take_events() {
                if let SafetyEvent::ProtectiveStop { alarm: a } = e {
                    alarm = Some(a);
                    stopped_at.get_or_insert(tick);
                }
            }
            let truth = *control.backend().world().truth().unwrap();
            if stopped_at.is_some()
                && rest_at.is_none()
                && truth.robot_twist.vx.hypot(truth.robot_twist.vy) < 0.02
            {
                rest_at = Some(tick);
                rest_pose = Some(truth.robot_pose);
            }
            if stopped_at == Some(tick) {
                stop_pose = Some(truth.robot_pose);
            }
            if tick == 2999 {
                assert!(alarm.is_none(), "a false alarm while guiding: {alarm:?}");
                assert_eq!(control.last_mode, GatewayMode::Active);
            }
        }
        // The 1.5 s of slack line under the pull, counted from the let-go; the simulated robot at rest
        // within 1.5 s more and 0.5 m on (its own 1 m/s², its 0.15 s lag and its gait's sway, slower
        // than the e-stop's 2 m/s² asked: 0.44 m from 0.8 m/s); latched, the leash at its hold.
        let stopped = stopped_at.expect("a protective stop");
        assert!(matches!(alarm, Some(LeashAlarm::LetGo { .. })), "{alarm:?}");
        assert!(
            (3000..=3000 + 750 + 100).contains(&stopped),
            "stopped {} ms after the let-go",
            (stopped - 3000) * 2
        );
        let rest = rest_at.expect("at rest");
        let (p0, p1) = (stop_pose.unwrap(), rest_pose.unwrap());
        eprintln!(
            "let go: protective stop {} ms after, at rest {} ms later, {:.2} m on",
            (stopped - 3000) * 2,
            (rest - stopped) * 2,
            (p1.x - p0.x).hypot(p1.y - p0.y)
        );
        assert!(
            rest - stopped <= 750,
            "at rest {} ms later",
            (rest - stopped) * 2
        );
        assert!((p1.x - p0.x).hypot(p1.y - p0.y) < 0.5, "{p0:?} -> {p1:?}");
        assert_eq!(control.last_mode, GatewayMode::ProtectiveStop, "latched");
        let end = control.backend().world().truth().unwrap().robot_pose;
        assert!(
            (end.x - p1.x).hypot(end.y - p1.y) < 0.05,
            "it walked on after the stop"
        );
        assert_eq!(
            control.safety.count(msgs::InterventionReason::LeashLetGo),
            1
        );
        let hold = control
            .safety
            .tick(1_000 * MS + 6000 * 2 * MS, 0.002)
            .tension_n;
        assert!(
            (hold - Limits::default().hold_tension_n).abs() < 1e-9,
            "{hold}"
        );
    }

    #[test]
    fn an_exiting_gateway_brakes_to_rest_and_its_drop_guard_leaves_no_motion() {
        let mut control = sim_loop();
        let mut stamper = HeaderStamper::new("t", "");
        let mut out = Vec::new();
        for tick in 0..1000u64 {
            let now = 1_000 * MS + tick * 2 * MS;
            if tick % 10 == 0 {
                control.command(&forward(&mut stamper, now), now);
            }
            control.tick(now, &mut out);
        }
        assert_eq!(control.last_twist.vx, 0.5, "cruising");
        control.begin_shutdown();
        let mut ticks = 0u64;
        while !control.at_rest() {
            let now = 1_000 * MS + (1000 + ticks) * 2 * MS;
            // Commands keep coming: they move nothing any more.
            if ticks.is_multiple_of(10) {
                control.command(&forward(&mut stamper, now), now);
            }
            control.tick(now, &mut out);
            ticks += 1;
            assert!(ticks < 1000, "never at rest");
        }
        // 0.5 m/s at the e-stop's 2 m/s²: 0.25 s.
        assert!(ticks <= 126, "at rest after {ticks} ticks");
        assert_eq!(control.last_mode, GatewayMode::Shutdown);

        // However the loop ends, the drivers are left with no motion and the hold current.
        let backend = Rigged::new();
        let last = backend.last.clone();
        let config = crate::Config::default();
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let mut control = ControlLoop::new(backend, &config, Rates::default(), "t");
            let mut stamper = HeaderStamper::new("t", "");
            let mut out = Vec::new();
            for tick in 0..500u64 {
                let now = 1_000 * MS + tick * 2 * MS;
                if tick % 10 == 0 {
                    control.command(&forward(&mut stamper, now), now);
                }
                control.tick(now, &mut out);
            }
            assert!(last.get().0 > 0.3, "moving before the panic");
            panic!("a bug in the control thread");
        }));
        assert!(result.is_err());
        let (vx, current_a) = last.get();
        assert_eq!(vx, 0.0, "the drop guard's last command");
        let hold_a = config.tension.feedforward_a_per_n * config.limits.hold_tension_n;
        assert!((current_a - hold_a).abs() < 1e-12, "{current_a} A");
    }

    #[test]
    fn a_silent_lidar_stops_the_robot() {
        let backend = Rigged {
            silent_from: 1000,
            ..Rigged::new()
        };
        let mut control =
            ControlLoop::new(backend, &crate::Config::default(), Rates::default(), "t");
        let mut stamper = HeaderStamper::new("t", "");
        let mut out = Vec::new();
        let mut stale_at = None;
        let mut rest_at = None;
        for tick in 0..2000u64 {
            let now = 1_000 * MS + tick * 2 * MS;
            if tick % 10 == 0 {
                control.command(&forward(&mut stamper, now), now);
            }
            control.tick(now, &mut out);
            for o in out.drain(..) {
                if let Outgoing::Status(s) = o {
                    let c = s.collision.unwrap();
                    if c.action == msgs::CollisionAction::ScanStale as i32 {
                        stale_at.get_or_insert(tick);
                        if s.applied_twist.unwrap().vx == 0.0 {
                            rest_at.get_or_insert(tick);
                        }
                    }
                }
            }
            if tick == 999 {
                assert_eq!(control.last_twist.vx, 0.5, "cruising while it sees");
            }
        }
        // The last scan came at tick 950 or so (10 Hz); 0.3 s later the monitor stops the robot,
        // braking at 2 m/s² from 0.5 m/s: at rest 0.25 s on (statuses every 50 ticks).
        let stale = stale_at.expect("the stale scan reported");
        assert!((1050..=1200).contains(&stale), "stale at tick {stale}");
        let rest = rest_at.expect("at rest");
        assert!(rest - stale <= 175, "at rest {} ticks after", rest - stale);
        assert_eq!(control.safety.count(msgs::InterventionReason::ScanStale), 1);
    }

    #[test]
    fn rate_limits_follow_the_time_that_passed() {
        // Ticks every 4 ms instead of 2: the 1 m/s² acceleration limit acts over real time.
        let mut control = sim_loop();
        let mut stamper = HeaderStamper::new("t", "");
        let mut out = Vec::new();
        let mut applied = Vec::new();
        for tick in 0..50u64 {
            let now = 1_000 * MS + tick * 4 * MS;
            if tick % 5 == 0 {
                control.command(&forward(&mut stamper, now), now);
            }
            control.tick(now, &mut out);
            for o in out.drain(..) {
                if let Outgoing::Status(s) = o {
                    applied.push(s.applied_twist.unwrap().vx);
                }
            }
        }
        // The first tick holds still (the collision monitor has no scan yet), the 49 after it step 4 ms
        // each: 0.196 m/s, not 0.098.
        let vx = *applied.last().unwrap();
        assert!((vx - 0.196).abs() < 1e-9, "{vx} m/s after {applied:?}");
    }

    #[test]
    fn a_deadman_stop_is_reported_braking_at_rest_and_resumed() {
        let mut control = sim_loop();
        let mut stamper = HeaderStamper::new("t", "");
        let mut command = |now_ns: u64| forward(&mut stamper, now_ns);
        let mut out = Vec::new();
        let mut seen = Vec::new();
        // Commands at 50 Hz for 2 s, then none for 2 s, then again.
        for tick in 0..3000u64 {
            let now = 1_000 * MS + tick * 2 * MS;
            let commanding = !(1000..2000).contains(&tick);
            if commanding && tick % 10 == 0 {
                control.command(&command(now), now);
            }
            control.tick(now, &mut out);
            out.clear();
            seen.extend(control.take_events().map(|e| (tick, e)));
        }
        let limits = Limits::default();
        assert_eq!(seen.len(), 3, "{seen:?}");
        let SafetyEvent::DeadmanBraking {
            command_age_s,
            speed_mps,
            ..
        } = seen[0].1
        else {
            panic!("{seen:?}")
        };
        // The last command came at tick 990: braking within the timeout plus a tick.
        assert!(
            (limits.command_timeout_s..limits.command_timeout_s + 0.003).contains(&command_age_s),
            "{command_age_s}"
        );
        assert!((speed_mps - 0.5).abs() < 1e-9, "{speed_mps}");
        let SafetyEvent::AtRest {
            command_age_s: rest,
        } = seen[1].1
        else {
            panic!("{seen:?}")
        };
        let bound = limits.command_timeout_s + 0.5 / limits.brake_decel_mps2 + 0.01;
        assert!(rest > command_age_s && rest <= bound, "{rest} > {bound}");
        let SafetyEvent::Resumed { stopped_s } = seen[2].1 else {
            panic!("{seen:?}")
        };
        assert_eq!(seen[2].0, 2000);
        assert!(
            (stopped_s - (2000 - 1065) as f64 * 0.002).abs() < 0.01,
            "{stopped_s}"
        );
    }
}
