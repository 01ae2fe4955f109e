//! `bvip soak`: the whole loop for an hour (or as long as asked), in real time through the real
//! processes: the person guided round a loop of points (or back and forth between two), people taking
//! turns at the leash,
//! and every `--sample-every` seconds each process's memory and CPU, the bus's message rates and the
//! control latency. At the end, the verdict against the soak's targets ([`bvip_cli::soak`]). A leg
//! that misses its goal is reported with the guide's reason, and the next leg starts from wherever
//! the pair is: what a soak tests is that the loop lasts, which a missed leg does not end.
//!
//! Every number it reports comes from the simulation and is simulated.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use bvip_bus::{Bus, BusConfig, topics};
use bvip_cli::exit::Exit;
use bvip_cli::soak::{ProcessSample, Sample, Targets, Verdict, judge, read_process, ticks_per_s};

use crate::fleet::Fleet;
use crate::parse_xy;
use crate::up::{FleetArgs, Launch, Model, UpArgs, scenario};
use crate::watch::{RunArgs, Supervised, wait_for_services, watch};

/// The default loop on the default map: from the start (3.2, 3.0) east along the hall, north, back
/// west and south to the start, each turn a right angle. Back and forth between two points makes a
/// turn-around at every end, where the guide can end with the person between the robot and both
/// points and stop every later leg there; a loop keeps an hour of soak an hour of guiding.
const HALL_LOOP: [(f64, f64); 3] = [(17.5, 3.0), (17.5, 5.5), (3.2, 5.5)];

/// How long a restarted gateway has to come back.
const RESTART_TIMEOUT: Duration = Duration::from_secs(60);

/// Flags of `bvip soak`.
#[derive(Debug, clap::Args)]
pub struct SoakArgs {
    /// How long to guide, minutes. The targets (memory growth, latency drift) are judged on runs of
    /// 30 minutes or more; shorter runs print their figures only.
    #[arg(long, default_value_t = 60.0, value_name = "MINUTES")]
    pub minutes: f64,
    /// Seconds between samples.
    #[arg(long, default_value_t = 60.0, value_name = "SECONDS")]
    pub sample_every: f64,
    /// The simulated people who take turns at the leash, comma-separated [default: the configured
    /// `gateway.sim.person`, v05, the whole run]. A new person restarts the gateway's simulation with
    /// them and the robot back at the start; the laptop's services run on. The gateway's memory is
    /// then compared within one person's turn only, so an hour with one person judges every process.
    #[arg(long, value_delimiter = ',', value_name = "ID,ID,...")]
    pub people: Vec<String>,
    /// Loops each person walks before the next one takes over.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub loops_per_person: u32,
    /// Map (ROS .yaml or MovingAI .map) [default: the project's deploy/maps/hall.yaml]. With another
    /// map, give --start and --via too.
    #[arg(long, value_name = "FILE")]
    pub map: Option<PathBuf>,
    /// Where the robot starts and the loop begins and ends, m [default on the default map: 3.2,3.0].
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, allow_hyphen_values = true)]
    pub start: Option<(f64, f64)>,
    /// A point of the loop after the start, m; repeat for each, in order. One point: back and forth
    /// [default on the default map: 17.5,3.0, 17.5,5.5 and 3.2,5.5, a loop round the hall].
    #[arg(long = "via", value_name = "X,Y", value_parser = parse_xy, allow_hyphen_values = true)]
    pub via: Vec<(f64, f64)>,
    /// HMP of the forecasts and the MPC [default: the configured ones, the CNN].
    #[arg(long, value_enum)]
    pub model: Option<Model>,
    /// A leg counts as reached when the person is this close to its end, m.
    #[arg(long, default_value_t = 0.5, value_name = "M")]
    pub tolerance: f64,
    /// A leg's time limit, s: the next leg starts after it, wherever the person is.
    #[arg(long, default_value_t = 180.0, value_name = "SECONDS")]
    pub leg_timeout: f64,
    /// Write the samples, the legs and the verdict as JSON to this file (rewritten at every sample, so
    /// an interrupted soak keeps what it measured).
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    #[command(flatten)]
    pub fleet: FleetArgs,
}

/// One leg of the soak, as the report keeps it.
#[derive(Debug, Clone, serde::Serialize)]
struct Leg {
    index: u64,
    person: String,
    goal_m: (f64, f64),
    /// When the leg ended, s since the soak began.
    ended_s: f64,
    reached: bool,
    time_s: f64,
    collisions: u64,
    interventions: u64,
    guide_stopped: Option<String>,
    distance_std_m: f64,
    control_latency_p99_ms: Option<f64>,
}

/// What the report file holds.
#[derive(Debug, serde::Serialize)]
struct Report<'a> {
    simulated: bool,
    minutes: f64,
    sample_every_s: f64,
    people: &'a [String],
    samples: &'a [Sample],
    legs: &'a [Leg],
    service_crashes: &'a BTreeMap<String, u64>,
    verdict: Option<&'a Verdict>,
}

impl SoakArgs {
    fn check(&self) -> anyhow::Result<()> {
        for (name, value) in [
            ("--minutes", self.minutes),
            ("--sample-every", self.sample_every),
            ("--tolerance", self.tolerance),
            ("--leg-timeout", self.leg_timeout),
        ] {
            anyhow::ensure!(
                value.is_finite() && value > 0.0,
                "{name} must be a positive number, not {value}"
            );
        }
        anyhow::ensure!(
            self.sample_every <= self.minutes * 60.0,
            "--sample-every {} s is longer than the run ({} min): there would be no sample",
            self.sample_every,
            self.minutes
        );
        anyhow::ensure!(
            self.loops_per_person >= 1,
            "--loops-per-person must be at least 1"
        );
        anyhow::ensure!(
            self.map.is_none() || (self.start.is_some() && !self.via.is_empty()),
            "--start X,Y and at least one --via X,Y are needed with --map (the default loop is for \
             the default map)"
        );
        for id in &self.people {
            anyhow::ensure!(
                bvip_sim::population::find(id).is_some(),
                "--people: no simulated person {id:?} (`bvip sim people` lists them)"
            );
        }
        Ok(())
    }

    /// The loop's points after the start, in order: the `--via`s, or the hall's loop.
    fn vias(&self) -> Vec<(f64, f64)> {
        if self.via.is_empty() {
            HALL_LOOP.to_vec()
        } else {
            self.via.clone()
        }
    }

    /// The `bvip up` flags of the soak's first leg.
    fn up_args(&self) -> UpArgs {
        UpArgs {
            map: self.map.clone(),
            person: self.people.first().cloned(),
            start: self.start,
            start_yaw_deg: None,
            goal: self.via.first().copied(),
            model: self.model,
            run: RunArgs::plain(self.tolerance, self.leg_timeout),
            fleet: self.fleet.clone(),
            no_restart: false,
            crowd: None,
        }
    }
}

/// Runs the soak; `node` are the tool's own flags, passed on to every service.
pub async fn run(
    args: SoakArgs,
    node: &bvip_node::NodeArgs,
    bus_config: &BusConfig,
) -> anyhow::Result<()> {
    args.check().context(Exit::Config)?;
    let up = args.up_args();
    let scenario = scenario(&up)?;
    let mut points = args.vias();
    for (i, &(x, y)) in points.iter().enumerate().skip(1) {
        if !scenario
            .grid
            .disc_is_free(x, y, bvip_msgs::defaults::PERSON_RADIUS_M)
        {
            return Err(Exit::Config.error(format!(
                "--via {} ({x:.2}, {y:.2}) is not free on {}",
                i + 1,
                scenario.map.display()
            )));
        }
    }
    points.push((scenario.robot.0, scenario.robot.1));
    let mut launch = Launch::prepare(&up, &scenario, node, "bvip soak")?;
    let people = if args.people.is_empty() {
        vec![launch.person.clone()]
    } else {
        args.people.clone()
    };
    let mut fleet = Fleet::new(&launch.log_dir)?;
    let soak = Soak {
        args: &args,
        people: &people,
        points: &points,
        samples: RefCell::new(Vec::new()),
        legs: RefCell::new(Vec::new()),
        crashes: RefCell::new(BTreeMap::new()),
    };
    let result = async {
        let bus = launch.start(bus_config, &mut fleet).await?;
        let route: Vec<String> = std::iter::once(points[points.len() - 1])
            .chain(points.iter().copied())
            .map(|(x, y)| format!("({x:.1}, {y:.1})"))
            .collect();
        eprintln!(
            "bvip soak: all five services are up; guiding for {} min on {}, {}, a sample every {} s",
            args.minutes,
            route.join(" → "),
            match people.as_slice() {
                [one] => format!("person {one}"),
                many => format!("{} by turns", many.join(", ")),
            },
            args.sample_every
        );
        let outcome = soak.run(&bus, &mut launch, &mut fleet).await;
        bus.close().await?;
        outcome
    }
    .await;
    fleet.stop_saying("bvip soak").await;
    let interrupted = result?;
    let samples = soak.samples.borrow();
    let legs = soak.legs.borrow();
    let crashes = soak.crashes.borrow();
    // An interrupted soak is judged on the span it sampled.
    let judged_s = if interrupted {
        samples.last().map_or(0.0, |s| s.t_s)
    } else {
        args.minutes * 60.0
    };
    let verdict = judge(&samples, judged_s, &Targets::default());
    print_verdict(&verdict, &legs, &crashes);
    if let Some(path) = &args.report {
        write_report(
            path,
            &args,
            &people,
            &samples,
            &legs,
            &crashes,
            Some(&verdict),
        )?;
    }
    let where_to_look = format!("simulated run; logs in {}", launch.log_dir.display());
    if interrupted {
        return Err(Exit::Interrupted.error(format!(
            "interrupted after {} samples ({where_to_look})",
            samples.len()
        )));
    }
    if !crashes.is_empty() {
        return Err(Exit::CheckFailed.error(format!(
            "services exited during the soak and were restarted: {crashes:?} ({where_to_look})"
        )));
    }
    if !legs.iter().any(|l| l.reached) {
        return Err(Exit::CheckFailed.error(format!(
            "no leg of {} reached its goal ({where_to_look})",
            legs.len()
        )));
    }
    if verdict.judged && !verdict.pass {
        return Err(Exit::CheckFailed.error(format!(
            "the soak missed its targets: {} ({where_to_look})",
            verdict.findings.join("; ")
        )));
    }
    Ok(())
}

/// A soak under way: what it measured so far (shared by the legs and the sampler, which run in one
/// task).
struct Soak<'a> {
    args: &'a SoakArgs,
    people: &'a [String],
    /// Where the legs go, in turn: the loop's points, the start last.
    points: &'a [(f64, f64)],
    samples: RefCell<Vec<Sample>>,
    legs: RefCell<Vec<Leg>>,
    crashes: RefCell<BTreeMap<String, u64>>,
}

impl Soak<'_> {
    /// The legs and the sampler until the sampler's last sample (the leg under way then is not
    /// counted); true when interrupted.
    async fn run(&self, bus: &Bus, launch: &mut Launch, fleet: &mut Fleet) -> anyhow::Result<bool> {
        let started = Instant::now();
        let log_dir = launch.log_dir.clone();
        tokio::select! {
            interrupted = self.legs(bus, launch, fleet, started) => interrupted,
            sampled = self.sample(bus, &log_dir, started) => sampled.map(|()| false),
        }
    }

    /// Legs in turn until interrupted (true) or an error; the sampler ends the soak.
    async fn legs(
        &self,
        bus: &Bus,
        launch: &mut Launch,
        fleet: &mut Fleet,
        started: Instant,
    ) -> anyhow::Result<bool> {
        let run_args = self.args.up_args().run;
        let mut person = 0;
        let mut index: u64 = 0;
        loop {
            if index > 0
                && self.people.len() > 1
                && index.is_multiple_of(
                    u64::from(self.args.loops_per_person) * self.points.len() as u64,
                )
            {
                person = (person + 1) % self.people.len();
                self.change_person(bus, launch, fleet, &self.people[person])
                    .await?;
            }
            let goal = self.points[(index % self.points.len() as u64) as usize];
            let mut run = run_args.run_to(goal, "bvip soak")?;
            run.goal_id = format!("bvip-soak-{index}");
            let watched = watch(
                bus,
                &run,
                Some(Supervised {
                    fleet: &mut *fleet,
                    no_restart: false,
                }),
            )
            .await?;
            if watched.interrupted {
                return Ok(true);
            }
            let s = &watched.summary;
            for (name, n) in &s.service_restarts {
                *self.crashes.borrow_mut().entry(name.clone()).or_default() = *n;
            }
            let leg = Leg {
                index,
                person: self.people[person].clone(),
                goal_m: goal,
                ended_s: started.elapsed().as_secs_f64(),
                reached: s.reached_goal,
                time_s: s.time_s,
                collisions: s.collisions,
                interventions: s.interventions,
                guide_stopped: s.guide_stopped.clone(),
                distance_std_m: s.distance_std_m,
                control_latency_p99_ms: s.control_latency_p99_ms,
            };
            eprintln!(
                "bvip soak: leg {} ({}, to ({:.1}, {:.1})): {} in {:.1} s, {} contacts, {} \
                 interventions{}",
                leg.index,
                leg.person,
                goal.0,
                goal.1,
                if leg.reached {
                    "reached"
                } else {
                    "NOT reached"
                },
                leg.time_s,
                leg.collisions,
                leg.interventions,
                leg.guide_stopped
                    .as_ref()
                    .map(|w| format!("; the guide stopped: {w}"))
                    .unwrap_or_default()
            );
            self.legs.borrow_mut().push(leg);
            index += 1;
        }
    }

    /// Puts `id` at the leash: the gateway's simulation restarted with them, the robot at the start.
    async fn change_person(
        &self,
        bus: &Bus,
        launch: &mut Launch,
        fleet: &mut Fleet,
        id: &str,
    ) -> anyhow::Result<()> {
        let sim = launch
            .config
            .get_mut(bvip_gateway::SERVICE)
            .and_then(|g| g.get_mut("sim"))
            .and_then(|s| s.as_table_mut())
            .context("the run's configuration has no [gateway.sim] table")?;
        sim.insert("person".into(), id.into());
        launch.write_config()?;
        let killed = fleet.restart(bvip_gateway::SERVICE).await?;
        wait_for_services(bus, RESTART_TIMEOUT, Some(fleet)).await?;
        eprintln!(
            "bvip soak: {id} takes the leash (the gateway's simulation restarted{})",
            if killed {
                ", killed after its grace"
            } else {
                ""
            }
        );
        Ok(())
    }

    /// Samples every `--sample-every` seconds, as many samples as fit in `--minutes`.
    async fn sample(&self, bus: &Bus, log_dir: &Path, started: Instant) -> anyhow::Result<()> {
        let count = (self.args.minutes * 60.0 / self.args.sample_every + 1e-9).floor() as usize;
        let every_topic = bus.every_topic().await?;
        let gateway = bus.subscriber(topics::GATEWAY_STATUS).await?;
        let every = Duration::from_secs_f64(self.args.sample_every);
        let mut tick = tokio::time::interval_at((started + every).into(), every);
        let mut counts: BTreeMap<String, u64> = BTreeMap::new();
        let mut latencies_ms: Vec<f64> = Vec::new();
        // CPU ticks of each pid at the last sample (at the start, for the first).
        let mut cpu_before: BTreeMap<u32, u64> = read_pids(log_dir)?
            .into_values()
            .filter_map(|pid| Some((pid, read_process(pid)?.1)))
            .collect();
        let mut window_start = Instant::now();
        let ticks_per_s = ticks_per_s();
        loop {
            tokio::select! {
                s = every_topic.recv_async() => {
                    if let Ok(s) = s
                        && let Some(rel) = bus.keys().relative(s.key_expr().as_str())
                    {
                        *counts.entry(rel.to_owned()).or_default() += 1;
                    }
                }
                r = gateway.recv() => {
                    if let Ok(r) = r {
                        latencies_ms.extend(r.message.control_latency_ms.iter().filter(|x| x.is_finite()));
                    }
                }
                _ = tick.tick() => {
                    let window_s = window_start.elapsed().as_secs_f64();
                    window_start = Instant::now();
                    let pids = read_pids(log_dir)?;
                    let mut processes = Vec::new();
                    for (name, pid) in pids {
                        let Some((rss_kib, ticks)) = read_process(pid) else { continue };
                        let cpu_share = cpu_before
                            .insert(pid, ticks)
                            .map(|before| ticks.saturating_sub(before) as f64 / ticks_per_s / window_s);
                        processes.push(ProcessSample { name, pid, rss_kib, cpu_share });
                    }
                    let latency = bvip_bench::summarize(&latencies_ms);
                    let legs = self.legs.borrow();
                    let sample = Sample {
                        t_s: started.elapsed().as_secs_f64(),
                        processes,
                        rates_hz: std::mem::take(&mut counts)
                            .into_iter()
                            .map(|(k, n)| (k, n as f64 / window_s))
                            .collect(),
                        control_latency_p50_ms: latency.map(|l| l.p50),
                        control_latency_p99_ms: latency.map(|l| l.p99),
                        control_latency_samples: latencies_ms.len(),
                        legs: legs.len() as u64,
                        reached: legs.iter().filter(|l| l.reached).count() as u64,
                        control_latencies_ms: std::mem::take(&mut latencies_ms),
                    };
                    drop(legs);
                    eprintln!("bvip soak: {}", sample_line(&sample));
                    self.samples.borrow_mut().push(sample);
                    let done = self.samples.borrow().len() >= count;
                    if let Some(path) = &self.args.report {
                        write_report(
                            path,
                            self.args,
                            self.people,
                            &self.samples.borrow(),
                            &self.legs.borrow(),
                            &self.crashes.borrow(),
                            None,
                        )?;
                    }
                    if done {
                        return Ok(());
                    }
                }
            }
        }
    }
}

/// `pids.json` of the fleet: name → pid.
fn read_pids(log_dir: &Path) -> anyhow::Result<BTreeMap<String, u32>> {
    let path = log_dir.join("pids.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not a pid table", path.display()))
}

/// A sample as one line: the time, each process's memory and CPU, the commands' rate and the latency.
fn sample_line(s: &Sample) -> String {
    let processes: Vec<String> = s
        .processes
        .iter()
        .map(|p| {
            format!(
                "{} {:.1} MiB {}",
                p.name,
                p.rss_kib as f64 / 1024.0,
                p.cpu_share
                    .map_or("-".into(), |c| format!("{:.0} %", c * 100.0))
            )
        })
        .collect();
    format!(
        "{:6.1} min | {} | cmd/velocity {:.1} Hz | control latency p99 {} ms | legs {} ({} reached)",
        s.t_s / 60.0,
        processes.join(", "),
        s.rates_hz.get("cmd/velocity").copied().unwrap_or(0.0),
        s.control_latency_p99_ms
            .map_or("-".into(), |l| format!("{l:.1}")),
        s.legs,
        s.reached
    )
}

fn print_verdict(v: &Verdict, legs: &[Leg], crashes: &BTreeMap<String, u64>) {
    let reached = legs.iter().filter(|l| l.reached).count();
    let contacts: u64 = legs.iter().map(|l| l.collisions).sum();
    let interventions: u64 = legs.iter().map(|l| l.interventions).sum();
    println!(
        "legs: {} ({reached} reached), {contacts} contacts, {interventions} interventions (simulated)",
        legs.len()
    );
    for l in legs.iter().filter(|l| !l.reached) {
        println!(
            "  leg {} ({}, to ({:.1}, {:.1})) missed its goal: {}",
            l.index,
            l.person,
            l.goal_m.0,
            l.goal_m.1,
            l.guide_stopped
                .as_deref()
                .unwrap_or("the leg's time ran out")
        );
    }
    println!("memory from the end of the warm-up to the end:");
    for r in &v.rss {
        println!(
            "  {:<10} {:>8.1} → {:>8.1} MiB  {:+.1} %{}",
            r.name,
            r.from_kib as f64 / 1024.0,
            r.to_kib as f64 / 1024.0,
            r.growth * 100.0,
            if r.same_process { "" } else { "  (restarted)" }
        );
    }
    let ms = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.1} ms"));
    println!(
        "control latency p99: first span {}, last span {}, ratio {}",
        ms(v.latency_first_p99_ms),
        ms(v.latency_last_p99_ms),
        v.latency_p99_ratio
            .map_or("-".into(), |r| format!("{r:.2}"))
    );
    if !crashes.is_empty() {
        println!("services that exited and were restarted: {crashes:?}");
    }
    for f in &v.findings {
        println!("  {f}");
    }
    println!(
        "verdict: {}",
        match (v.judged, v.pass) {
            (false, _) => "not judged (too short)",
            (true, true) => "pass",
            (true, false) => "FAIL",
        }
    );
}

#[allow(clippy::too_many_arguments)]
fn write_report(
    path: &Path,
    args: &SoakArgs,
    people: &[String],
    samples: &[Sample],
    legs: &[Leg],
    crashes: &BTreeMap<String, u64>,
    verdict: Option<&Verdict>,
) -> anyhow::Result<()> {
    let report = Report {
        simulated: true,
        minutes: args.minutes,
        sample_every_s: args.sample_every,
        people,
        samples,
        legs,
        service_crashes: crashes,
        verdict,
    };
    std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("cannot write the soak report to {}", path.display()))
}
