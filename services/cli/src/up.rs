//! `bvip up`: the whole guiding loop in one command. Starts a Zenoh router and the five services as their
//! own OS processes (the gateway on its simulation backend), sends the goal, shows the run live, stops
//! everything at the goal, at the time limit or on Ctrl-C, and prints the run's summary.
//!
//! Every number it reports comes from the simulation and is simulated.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use bvip_bus::{Bus, BusConfig, Mode};
use bvip_cli::exit::Exit;
use bvip_cli::{DEFAULT_GOAL, DEFAULT_MAP, DEFAULT_MODELS, DEFAULT_START, project_path};
use bvip_models::Architecture;
use bvip_msgs as msgs;
use bvip_node::NodeConfig;

use crate::fleet::{Fleet, Spec};
use crate::parse_xy;
use crate::watch::{
    RunArgs, SERVICES, Supervised, open_bus_retrying, report, wait_for_services, watch,
};

/// How long the services have to come up and report their liveliness.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(60);
/// How long the router may take to listen and accept the tool's session.
const ROUTER_TIMEOUT: Duration = Duration::from_secs(15);

/// The HMP the forecasts (and the MPC) use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Model {
    /// Temporal convolutional network (the paper's best; the predictor streams it, the MPC then
    /// linearises the CNN, since the streamed TCN does not fit its period).
    Tcn,
    /// Long short-term memory network.
    Lstm,
    /// Convolutional network.
    Cnn,
    /// Affine baseline.
    Linear,
    /// Linear baseline over the whole window (ARX).
    Arx,
    /// The person goes on as they are (v_{k+1} = v_k): a guide whose forecast ignores the pull.
    Persistence,
}

impl Model {
    /// The HMP the predictor runs.
    fn architecture(self) -> Architecture {
        match self {
            Model::Tcn => Architecture::Tcn,
            Model::Lstm => Architecture::Lstm,
            Model::Cnn => Architecture::Cnn,
            Model::Linear => Architecture::Linear,
            Model::Arx => Architecture::Arx,
            Model::Persistence => Architecture::Persistence,
        }
    }

    /// The HMP the MPC linearises: window models only.
    fn mpc_architecture(self) -> Architecture {
        match self {
            Model::Tcn => Architecture::Cnn,
            other => other.architecture(),
        }
    }
}

/// Flags of `bvip up`.
#[derive(Debug, clap::Args)]
pub struct UpArgs {
    /// Map (ROS .yaml or MovingAI .map) [default: the project's deploy/maps/hall.yaml]. With another
    /// map, give --start and --goal too.
    #[arg(long, value_name = "FILE")]
    pub map: Option<PathBuf>,
    /// The simulated person (`bvip sim people` lists them): v01..v10, h01..h10, o01..o05 [default: the
    /// configured `gateway.sim.person`, v05].
    #[arg(long)]
    pub person: Option<String>,
    /// Where the robot starts, m; the person starts behind its leash attachment, on its heading
    /// [default on the default map: 3.2,3.0].
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, allow_hyphen_values = true)]
    pub start: Option<(f64, f64)>,
    /// The robot's heading at the start, degrees [default: along its planned path to the goal].
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub start_yaw_deg: Option<f64>,
    /// Where to guide the person, m [default on the default map: 17.5,5.0].
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, allow_hyphen_values = true)]
    pub goal: Option<(f64, f64)>,
    /// HMP of the forecasts and the MPC [default: the configured `predictor.models.hmp` and
    /// `mpc.models.hmp`, the CNN].
    #[arg(long, value_enum)]
    pub model: Option<Model>,
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub fleet: FleetArgs,
    /// Stop the run when a service exits instead of restarting it.
    #[arg(long)]
    pub no_restart: bool,
    /// Pedestrians walking through the simulated world: a TOML file of `[[pedestrian]]` tables
    /// (`path_m` corners, m; optionally `speed_mps`, `radius_m`, `start_s`, `back_and_forth`,
    /// `yields`: see `[gateway.sim]` in deploy/bvip.toml), or a number N of random walkers that go back
    /// and forth on straight free routes and yield to the robot and the person (seeded by --seed).
    #[arg(long, value_name = "FILE|N")]
    pub crowd: Option<String>,
}

/// Where a launched loop's processes come from, what they load and where they log: the flags `bvip up`
/// and `bvip soak` share.
#[derive(Debug, Clone, clap::Args)]
pub struct FleetArgs {
    /// Folder for the services' logs and `pids.json` [default: a new folder under the system temp dir].
    #[arg(long, value_name = "DIR")]
    pub log_dir: Option<PathBuf>,
    /// Folder of the service binaries [default: the folder of this `bvip`].
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
    /// Folder of the ONNX models and their sidecars [default: the project's onnx/models].
    #[arg(long, value_name = "DIR")]
    pub models: Option<PathBuf>,
    /// TCP port of the router on 127.0.0.1 [default: a free one].
    #[arg(long)]
    pub port: Option<u16>,
    /// Seed of the simulation [default: the configured `gateway.sim.seed`, 1].
    #[arg(long)]
    pub seed: Option<u64>,
}

/// A crowd file: the pedestrians of `bvip up --crowd FILE`.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CrowdFile {
    pedestrian: Vec<bvip_sim::Pedestrian>,
}

/// The pedestrians `--crowd` asks for: a file's, or `N` random ones on `grid`; a configuration error
/// ([`Exit::Config`]) naming the file and the pedestrian otherwise.
fn crowd(
    spec: &str,
    grid: &bvip_grid::Grid,
    seed: u64,
) -> anyhow::Result<Vec<bvip_sim::Pedestrian>> {
    let crowd = match spec.parse::<usize>() {
        Ok(n) => bvip_sim::crowd::random_crowd(grid, n, seed)
            .with_context(|| format!("--crowd {n}: cannot place {n} pedestrians on the map"))?,
        Err(_) => {
            let text = std::fs::read_to_string(spec)
                .with_context(|| format!("--crowd {spec}: cannot read the crowd file"))?;
            let file: CrowdFile = toml::from_str(&text)
                .with_context(|| format!("--crowd {spec}: not a crowd file"))?;
            for (i, p) in file.pedestrian.iter().enumerate() {
                p.validate(i)
                    .with_context(|| format!("--crowd {spec}: pedestrian {}", i + 1))?;
            }
            file.pedestrian
        }
    };
    Ok(crowd)
}

fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    std::fs::canonicalize(p).with_context(|| format!("{} not found", p.display()))
}

/// The run's geometry, checked against the map.
#[derive(Debug)]
pub struct Scenario {
    /// The map file.
    pub map: PathBuf,
    /// Its grid.
    pub grid: bvip_grid::Grid,
    /// The robot's start: x, y (m) and heading (rad).
    pub robot: (f64, f64, f64),
    /// The person's start, m.
    pub person: (f64, f64),
    /// The goal, m.
    pub goal: (f64, f64),
}

/// The run's geometry from the flags, or a configuration error ([`Exit::Config`]) naming what is wrong.
pub fn scenario(args: &UpArgs) -> anyhow::Result<Scenario> {
    scenario_checked(args).context(Exit::Config)
}

fn scenario_checked(args: &UpArgs) -> anyhow::Result<Scenario> {
    let (map, start, goal) = match &args.map {
        None => (
            project_path(DEFAULT_MAP),
            args.start.unwrap_or(DEFAULT_START),
            args.goal.unwrap_or(DEFAULT_GOAL),
        ),
        Some(m) => (
            m.clone(),
            args.start.context(
                "--start X,Y is needed with --map (the default start is for the default map)",
            )?,
            args.goal.context(
                "--goal X,Y is needed with --map (the default goal is for the default map)",
            )?,
        ),
    };
    let map = absolute(&map).context("the map")?;
    let grid = bvip_grid::load(&map).with_context(|| format!("cannot load {}", map.display()))?;
    let yaw = match args.start_yaw_deg {
        Some(d) => d.to_radians(),
        None => bvip_cli::eval::routes::start_yaw(&grid, start, goal),
    };
    // Where the gateway's simulation puts the person.
    let robot = bvip_sim::Pose {
        x: start.0,
        y: start.1,
        yaw,
    };
    let person = bvip_sim::person_start(robot, &bvip_sim::SimParams::default().leash);
    for (what, (x, y), r) in [
        (
            "the robot's start (--start)".to_owned(),
            start,
            msgs::defaults::ROBOT_RADIUS_M,
        ),
        (
            format!(
                "the person's start ({} m behind the leash attachment; turn it with --start-yaw-deg)",
                bvip_sim::PERSON_START_BEHIND_ATTACHMENT_M
            ),
            person,
            msgs::defaults::PERSON_RADIUS_M,
        ),
        (
            "the goal (--goal)".to_owned(),
            goal,
            msgs::defaults::PERSON_RADIUS_M,
        ),
    ] {
        anyhow::ensure!(
            grid.disc_is_free(x, y, r),
            "{what} ({x:.2}, {y:.2}) is not free on {} (within {r} m of an obstacle, unknown or \
             outside the map)",
            map.display()
        );
    }
    Ok(Scenario {
        map,
        grid,
        robot: (start.0, start.1, yaw),
        person,
        goal,
    })
}

fn free_port() -> anyhow::Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").context("cannot find a free port")?;
    Ok(listener.local_addr()?.port())
}

/// Runs the whole loop; `node` are the tool's own flags, passed on to every service.
pub async fn run(
    args: UpArgs,
    node: &bvip_node::NodeArgs,
    bus_config: &BusConfig,
) -> anyhow::Result<()> {
    let scenario = scenario(&args)?;
    let run = args.run.run_to(scenario.goal, "bvip up")?;
    let launch = Launch::prepare(&args, &scenario, node, "bvip up")?;
    let mut fleet = Fleet::new(&launch.log_dir)?;
    let result = async {
        let bus = launch.start(bus_config, &mut fleet).await?;
        eprintln!("bvip up: all five services are up; sending the goal");
        let watched = watch(
            &bus,
            &run,
            Some(Supervised {
                fleet: &mut fleet,
                no_restart: args.no_restart,
            }),
        )
        .await;
        bus.close().await?;
        watched
    }
    .await;
    fleet.stop_saying("bvip up").await;
    let watched = result?;
    report(
        &watched,
        &run,
        &format!("logs in {}", launch.log_dir.display()),
    )
}

/// A loop ready to start: the router's endpoint, the service binaries and the children's
/// configuration file, written.
pub struct Launch {
    /// The services' logs and `pids.json`.
    pub log_dir: PathBuf,
    /// The children's configuration file (one for all).
    pub config_path: PathBuf,
    /// Its contents.
    pub config: toml::Table,
    /// The simulated person.
    pub person: String,
    port: u16,
    endpoint: String,
    programs: Vec<(String, PathBuf)>,
}

impl Launch {
    /// Finds the binaries and the models, picks the port and writes the configuration of `scenario`
    /// under the log folder; `tool` names the run in the line it prints.
    pub fn prepare(
        args: &UpArgs,
        scenario: &Scenario,
        node: &bvip_node::NodeArgs,
        tool: &str,
    ) -> anyhow::Result<Self> {
        let bin_dir = match &args.fleet.bin_dir {
            Some(d) => d.clone(),
            None => std::env::current_exe()
                .context("cannot find this executable")?
                .parent()
                .context("this executable has no folder")?
                .to_owned(),
        };
        let models = absolute(
            &args
                .fleet
                .models
                .clone()
                .unwrap_or_else(|| project_path(DEFAULT_MODELS)),
        )
        .context(Exit::Config)
        .context("the models folder (--models)")?;
        let log_dir = args.fleet.log_dir.clone().unwrap_or_else(|| {
            std::env::temp_dir().join(format!("{}-{}", tool.replace(' ', "-"), std::process::id()))
        });
        let port = match args.fleet.port {
            Some(p) => p,
            None => free_port()?,
        };
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let programs: Vec<(String, PathBuf)> = SERVICES
            .iter()
            .map(|s| {
                Ok((
                    s.to_string(),
                    Fleet::binary(&bin_dir, &format!("bvip-{s}"))?,
                ))
            })
            .collect::<anyhow::Result<_>>()?;
        std::fs::create_dir_all(&log_dir)
            .with_context(|| format!("cannot create the log folder {}", log_dir.display()))?;
        let config = run_config(args, scenario, &models, node)?;
        eprintln!(
            "{tool}: {} on {}: robot at ({:.2}, {:.2}), person {} at ({:.2}, {:.2}), goal ({:.2}, {:.2}), HMP {}; logs in {}",
            endpoint,
            scenario.map.display(),
            scenario.robot.0,
            scenario.robot.1,
            config.person,
            scenario.person.0,
            scenario.person.1,
            scenario.goal.0,
            scenario.goal.1,
            config.hmp,
            log_dir.display()
        );
        let launch = Self {
            config_path: log_dir.join("services.toml"),
            log_dir,
            config: config.file,
            person: config.person,
            port,
            endpoint,
            programs,
        };
        launch.write_config()?;
        Ok(launch)
    }

    /// Writes [`Launch::config`] to [`Launch::config_path`]: the children read it when they start.
    pub fn write_config(&self) -> anyhow::Result<()> {
        std::fs::write(&self.config_path, toml::to_string(&self.config)?)
            .with_context(|| format!("cannot write {}", self.config_path.display()))
    }

    /// The flags every child gets: the router and the configuration file.
    fn common(&self) -> Vec<String> {
        vec![
            "--connect".to_owned(),
            self.endpoint.clone(),
            "--config".to_owned(),
            self.config_path.display().to_string(),
        ]
    }

    /// The service `name`'s process as the fleet starts it.
    pub fn spec(&self, name: &str) -> Option<Spec> {
        let (_, program) = self.programs.iter().find(|(n, _)| n == name)?;
        Some(Spec {
            name: name.to_owned(),
            program: program.clone(),
            args: self.common(),
        })
    }

    /// Starts the router and the five services in `fleet`, opens the tool's session and waits until
    /// every service is up. Ctrl-C while they start ends the run as interrupted.
    pub async fn start(&self, bus_config: &BusConfig, fleet: &mut Fleet) -> anyhow::Result<Bus> {
        let this = std::env::current_exe().context("cannot find this executable")?;
        let mut router_args = vec![
            "router".to_owned(),
            "--listen".to_owned(),
            self.endpoint.clone(),
        ];
        router_args.extend(self.common()[2..].iter().cloned());
        fleet.start(Spec {
            name: "router".into(),
            program: this,
            args: router_args,
        })?;
        let starting = async {
            let bus = open_bus(bus_config, self.port).await?;
            for (name, _) in &self.programs {
                fleet.start(self.spec(name).expect("a service of the launch"))?;
            }
            wait_for_services(&bus, STARTUP_TIMEOUT, Some(&mut *fleet)).await?;
            anyhow::Ok(bus)
        };
        tokio::select! {
            bus = starting => bus,
            _ = bvip_node::shutdown_signal() => {
                Err(Exit::Interrupted.error("interrupted while the services were starting"))
            }
        }
    }
}

/// The children's configuration file, and the person and HMP it names.
struct RunConfig {
    file: toml::Table,
    person: String,
    hmp: Architecture,
}

/// The configuration of this run's router and services, as one file: each service's own `Config`,
/// loaded as the service itself would load it (defaults < the `--config` file < `BVIP_*` environment <
/// the common flags), with this run's flags on top: the map, the start and the models folder always
/// (they make the run), the person, the seed and the HMP when given. The children read this file
/// alone: [`crate::fleet`] starts them without the `BVIP_*` variables already merged into it.
fn run_config(
    args: &UpArgs,
    s: &Scenario,
    models: &Path,
    node: &bvip_node::NodeArgs,
) -> anyhow::Result<RunConfig> {
    fn load<S>(service: &str, node: &bvip_node::NodeArgs) -> anyhow::Result<NodeConfig<S>>
    where
        S: serde::Serialize + serde::de::DeserializeOwned + Default,
    {
        bvip_node::load_config::<S>(service, node)
            .context(Exit::Config)
            .with_context(|| format!("the {service} configuration"))
    }
    let mut gateway = load::<bvip_gateway::Config>(bvip_gateway::SERVICE, node)?;
    let sim = &mut gateway.service.sim;
    sim.map = Some(s.map.clone());
    if let Some(person) = &args.person {
        sim.person = person.clone();
    }
    (sim.robot_x_m, sim.robot_y_m, sim.robot_yaw_rad) = s.robot;
    if let Some(seed) = args.fleet.seed {
        sim.seed = seed;
    }
    if let Some(spec) = &args.crowd {
        sim.crowd = crowd(spec, &s.grid, sim.seed).context(Exit::Config)?;
    }
    let person = sim.person.clone();
    let mut mapping = load::<bvip_mapping::Config>(bvip_mapping::SERVICE, node)?.service;
    mapping.map = Some(s.map.clone());
    let mut predictor = load::<bvip_predictor::Config>(bvip_predictor::SERVICE, node)?.service;
    predictor.models.dir = models.to_owned();
    let mut mpc = load::<bvip_mpc::Config>(bvip_mpc::SERVICE, node)?.service;
    mpc.models.dir = models.to_owned();
    if let Some(model) = args.model {
        predictor.models.hmp = model.architecture();
        mpc.models.hmp = model.mpc_architecture();
    }
    for (service, checked) in [
        (bvip_predictor::SERVICE, predictor.validate()),
        (bvip_mpc::SERVICE, mpc.validate()),
    ] {
        checked
            .context(Exit::Config)
            .with_context(|| format!("the {service} configuration"))?;
    }
    let hmp = predictor.models.hmp;
    let planner = load::<bvip_planner::Config>(bvip_planner::SERVICE, node)?.service;
    let mut node_table = toml::Table::new();
    node_table.insert(
        "heartbeat_period_s".into(),
        gateway.heartbeat_period_s.into(),
    );
    let mut file = toml::Table::new();
    let mut put = |name: &str, value: toml::Table| {
        file.insert(name.to_owned(), toml::Value::Table(value));
    };
    put("bus", toml::Table::try_from(&gateway.bus)?);
    put("node", node_table);
    put(
        bvip_gateway::SERVICE,
        toml::Table::try_from(&gateway.service)?,
    );
    put(bvip_mapping::SERVICE, toml::Table::try_from(&mapping)?);
    put(bvip_planner::SERVICE, toml::Table::try_from(&planner)?);
    put(bvip_predictor::SERVICE, toml::Table::try_from(&predictor)?);
    put(bvip_mpc::SERVICE, toml::Table::try_from(&mpc)?);
    Ok(RunConfig { file, person, hmp })
}

/// Waits until the router accepts TCP connections on `port` of the loopback, at most `timeout`: a
/// session opened before that fails and zenoh logs each failed attempt as a warning.
async fn wait_for_router(port: u16, timeout: Duration) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    // A refused connection on the loopback returns at once, so the blocking call is brief.
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if started.elapsed() > timeout {
            return Err(Exit::ServiceFailed.error(format!(
                "the router did not listen on 127.0.0.1:{port} within {timeout:?}"
            )));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Ok(())
}

/// Opens the tool's own session on the router at `port`, once it listens.
async fn open_bus(config: &BusConfig, port: u16) -> anyhow::Result<Bus> {
    wait_for_router(port, ROUTER_TIMEOUT).await?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut config = config.clone();
    config.mode = Some(Mode::Client);
    config.connect = Some(vec![endpoint]);
    open_bus_retrying(&config, ROUTER_TIMEOUT).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xy_parses_and_names_what_is_wrong() {
        assert_eq!(parse_xy("3.2, -1").unwrap(), (3.2, -1.0));
        assert!(parse_xy("3.2").unwrap_err().contains("expected X,Y"));
        assert!(parse_xy("3.2,nan").unwrap_err().contains("not a finite"));
    }

    #[test]
    fn the_default_scenario_is_free_and_a_start_in_the_cabinet_is_refused() {
        let args = |start: Option<(f64, f64)>| UpArgs {
            map: None,
            person: None,
            start,
            start_yaw_deg: None,
            goal: None,
            model: None,
            run: RunArgs::plain(0.5, 1.0),
            fleet: FleetArgs {
                log_dir: None,
                bin_dir: None,
                models: None,
                port: None,
                seed: None,
            },
            crowd: None,
            no_restart: false,
        };
        let s = scenario(&args(None)).unwrap();
        assert_eq!(s.goal, DEFAULT_GOAL);
        assert!(s.person.0 < s.robot.0, "the person starts behind the robot");
        let err = format!("{:#}", scenario(&args(Some((6.7, 0.7)))).unwrap_err());
        assert!(
            err.contains("robot's start") && err.contains("not free"),
            "{err}"
        );
        // The children's configuration: the user's file, with this run's settings on top.
        let dir = tempfile::tempdir().unwrap();
        let user = dir.path().join("user.toml");
        std::fs::write(
            &user,
            "[mpc]\nmax_iter = 40\n[mapping]\nmap = \"elsewhere.yaml\"\n[gateway.sim]\nperson = \"v09\"\n",
        )
        .unwrap();
        let node = bvip_node::NodeArgs {
            config: Some(user),
            robot_id: Some("guide7".into()),
            ..Default::default()
        };
        let mut a = args(None);
        a.model = Some(Model::Tcn);
        let s = scenario(&a).unwrap();
        let config = run_config(&a, &s, Path::new("/models"), &node).unwrap();
        // The file's person stands, since --person was not given; the flag's model is on top.
        assert_eq!(
            (config.person.as_str(), config.hmp),
            ("v09", Architecture::Tcn)
        );
        let text = toml::to_string(&config.file).unwrap();
        let back: toml::Table = toml::from_str(&text).unwrap();
        let get = |table: &str, key: &str| back[table][key].clone();
        assert_eq!(get("mpc", "max_iter").as_integer(), Some(40));
        assert_eq!(get("bus", "robot_id").as_str(), Some("guide7"));
        let map = s.map.display().to_string();
        assert_eq!(get("mapping", "map").as_str(), Some(map.as_str()));
        assert_eq!(back["gateway"]["sim"]["person"].as_str(), Some("v09"));
        assert_eq!(back["predictor"]["models"]["hmp"].as_str(), Some("tcn"));
        assert_eq!(back["mpc"]["models"]["hmp"].as_str(), Some("cnn"));
        assert_eq!(back["mpc"]["models"]["dir"].as_str(), Some("/models"));
        // Each service reads its table back as its own Config.
        let mpc: bvip_mpc::Config = back["mpc"].clone().try_into().unwrap();
        mpc.validate().unwrap();
        let gateway: bvip_gateway::Config = back["gateway"].clone().try_into().unwrap();
        assert_eq!(gateway.sim.seed, 1);
        // A flag beats the file.
        a.person = Some("v02".into());
        let config = run_config(&a, &s, Path::new("/models"), &node).unwrap();
        assert_eq!(config.person, "v02");
        // A start inside the cabinet is a configuration error (exit 3).
        let err = scenario(&args(Some((6.7, 0.7)))).unwrap_err();
        assert_eq!(Exit::of(&err), Exit::Config);
    }
}
