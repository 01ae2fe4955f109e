//! The fuzz targets: each file reader as the services call it, and each service's core behind the
//! decoders of the messages it subscribes to, fed as its `main.rs` feeds it.
//!
//! A bus input is one byte choosing the message (its low bits) and whether its header is left as
//! fuzzed (bit 7) or stamped with the target's clock (so that mutants of real messages are fresh
//! and get past the staleness checks), then the protobuf payload.

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use bvip_gateway::control::{Backend, ControlLoop, Incoming, Outgoing, Rates};
use bvip_gateway::driver::{
    DriverError, LeashDriver, LeashReading, LidarDriver, Odometry, QuadrupedDriver, Scan, Twist,
};
use bvip_gateway::sim::SimBackend;
use bvip_grid::Grid;
use bvip_mapping::MapLayers;
use bvip_mapping::locator::Locator;
use bvip_models::contract::Task;
use bvip_models::sidecar::Sidecar;
use bvip_models::{Architecture, ModelsConfig, Predictors};
use bvip_mpc::service::MpcCore;
use bvip_msgs as msgs;
use bvip_planner::service::PlannerCore;
use prost::Message;
use prost_reflect::{DescriptorPool, DynamicMessage, Value};

use super::{Target, Verdict};
use crate::eval::routes;
use crate::eval::walk::{self, Guide, Tapped, WalkSpec};

/// Every target's name, in the order [`make`] knows them.
pub const NAMES: [&str; 12] = [
    "map.ros_yaml",
    "map.pgm",
    "map.png",
    "map.movingai",
    "model.sidecar",
    "config.toml",
    "bus.messages",
    "bus.gateway",
    "bus.mapping",
    "bus.planner",
    "bus.predictor",
    "bus.mpc",
];

/// Why a target cannot start.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// No such target.
    #[error("no fuzz target `{0}` (one of {names})", names = NAMES.join(", "))]
    Unknown(String),
    /// A seed file or the seed walk failed.
    #[error("{0}")]
    Seeds(String),
}

/// The target named `name`, its seeds from the project at `project` (its `deploy/` and `onnx/`).
pub fn make(name: &str, project: &Path) -> Result<Box<dyn Target>, SetupError> {
    let models = project.join("onnx/models");
    Ok(match name {
        "map.ros_yaml" => Box::new(RosYaml),
        "map.pgm" => Box::new(RosImage { png: false }),
        "map.png" => Box::new(RosImage { png: true }),
        "map.movingai" => Box::new(MovingAi),
        "model.sidecar" => Box::new(SidecarTarget::new(&models)?),
        "config.toml" => Box::new(ConfigToml::new(project)?),
        "bus.messages" => Box::new(AllMessages::new()?),
        "bus.gateway" => Box::new(GatewayTarget::new(&models)?),
        "bus.mapping" => Box::new(MappingTarget::new(&models)?),
        "bus.planner" => Box::new(PlannerTarget::new(&models)?),
        "bus.predictor" => Box::new(PredictorTarget::new(&models)?),
        "bus.mpc" => Box::new(MpcTarget::new(&models)?),
        other => return Err(SetupError::Unknown(other.to_owned())),
    })
}

fn verdict<T, E>(r: &Result<T, E>) -> Verdict {
    if r.is_ok() {
        Verdict::Accepted
    } else {
        Verdict::Refused
    }
}

// ---------------------------------------------------------------------------------------------
// Files.

const MAP_YAML: &str = "image: m.pgm\nresolution: 0.05\norigin: [-1.5, 2.0, 0.0]\nnegate: 0\n\
                        occupied_thresh: 0.65\nfree_thresh: 0.196\n";

/// A small image of a room: walls, free floor, unknown corners; `(width, height, shades)`.
fn room(width: usize, height: usize) -> Vec<u8> {
    let mut shades = vec![254u8; width * height];
    for r in 0..height {
        for c in 0..width {
            if r == 0 || c == 0 || r == height - 1 || c == width - 1 {
                shades[r * width + c] = 0;
            } else if r < 2 && c < 3 {
                shades[r * width + c] = 205;
            } else if (r + c) % 7 == 0 {
                shades[r * width + c] = 128;
            }
        }
    }
    shades
}

fn pgm_image(width: usize, height: usize, ascii: bool, wide: bool) -> Vec<u8> {
    let shades = room(width, height);
    let max = if wide { 65535 } else { 255 };
    let magic = if ascii { "P2" } else { "P5" };
    let mut out = format!("{magic}\n# a room\n{width} {height}\n{max}\n").into_bytes();
    for s in shades {
        let v = if wide {
            u32::from(s) * 257
        } else {
            u32::from(s)
        };
        if ascii {
            out.extend_from_slice(format!("{v} ").as_bytes());
        } else if wide {
            out.extend_from_slice(&(v as u16).to_be_bytes());
        } else {
            out.push(v as u8);
        }
    }
    out
}

fn png_image(width: u32, height: u32, color: png::ColorType, depth: png::BitDepth) -> Vec<u8> {
    let shades = room(width as usize, height as usize);
    let samples = match color {
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        _ => 1,
    };
    // 16-bit samples are big-endian pairs; shade s is s * 257, both bytes s.
    let bytes_per_sample = if depth == png::BitDepth::Sixteen {
        2
    } else {
        1
    };
    let data: Vec<u8> = shades
        .iter()
        .flat_map(|&s| {
            let mut px = vec![s; samples];
            if samples == 2 || samples == 4 {
                px[samples - 1] = if s == 205 { 0 } else { 255 };
            }
            px.into_iter()
                .flat_map(move |b| std::iter::repeat_n(b, bytes_per_sample))
        })
        .collect();
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, width, height);
        enc.set_color(color);
        enc.set_depth(depth);
        let mut writer = enc.write_header().expect("a png header in memory");
        writer.write_image_data(&data).expect("png data in memory");
    }
    bytes
}

/// The YAML of a ROS map, with a fixed image.
struct RosYaml;

impl Target for RosYaml {
    fn name(&self) -> &'static str {
        "map.ros_yaml"
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        vec![
            MAP_YAML.as_bytes().to_vec(),
            format!("{MAP_YAML}mode: scale\n").into_bytes(),
            format!("{MAP_YAML}mode: raw\n").into_bytes(),
            MAP_YAML.replace("negate: 0", "negate: 1").into_bytes(),
            MAP_YAML
                .replace("origin: [-1.5, 2.0, 0.0]", "origin: [0, 0, 0.7853]")
                .into_bytes(),
        ]
    }
    fn is_text(&self) -> bool {
        true
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        static IMAGE: OnceLock<Vec<u8>> = OnceLock::new();
        let image = IMAGE.get_or_init(|| pgm_image(12, 9, false, false));
        let Ok(text) = std::str::from_utf8(input) else {
            return Ok(Verdict::Refused);
        };
        let r = bvip_grid::ros::from_bytes(Path::new("fuzz.yaml"), text, image);
        if let Ok(g) = &r {
            check_grid(g)?;
        }
        Ok(verdict(&r))
    }
}

/// The image of a ROS map (PGM binary, 16-bit and ASCII, or PNG of every colour type), with a fixed
/// YAML.
struct RosImage {
    png: bool,
}

impl Target for RosImage {
    fn name(&self) -> &'static str {
        if self.png { "map.png" } else { "map.pgm" }
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        use png::{BitDepth, ColorType};
        if self.png {
            vec![
                png_image(12, 9, ColorType::Grayscale, BitDepth::Eight),
                png_image(12, 9, ColorType::Grayscale, BitDepth::Sixteen),
                png_image(7, 5, ColorType::GrayscaleAlpha, BitDepth::Eight),
                png_image(7, 5, ColorType::Rgb, BitDepth::Eight),
                png_image(7, 5, ColorType::Rgba, BitDepth::Eight),
            ]
        } else {
            vec![
                pgm_image(12, 9, false, false),
                pgm_image(12, 9, false, true),
                pgm_image(7, 5, true, false),
                pgm_image(7, 5, true, true),
            ]
        }
    }
    fn fixup(&self, input: &mut Vec<u8>) {
        if self.png {
            fix_png_crcs(input);
        }
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        let yaml = if self.png {
            MAP_YAML.replace("m.pgm", "m.png")
        } else {
            MAP_YAML.to_owned()
        };
        let r = bvip_grid::ros::from_bytes(Path::new("fuzz.yaml"), &yaml, input);
        if let Ok(g) = &r {
            check_grid(g)?;
        }
        Ok(verdict(&r))
    }
}

/// Rewrites the CRC of every whole chunk after the signature, so that mutants reach the decoder
/// instead of stopping at the first checksum.
fn fix_png_crcs(bytes: &mut [u8]) {
    let mut at = 8;
    while at + 12 <= bytes.len() {
        let len = u32::from_be_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
        let end = at + 8 + len as usize;
        if end + 4 > bytes.len() {
            break;
        }
        let crc = crc32fast::hash(&bytes[at + 4..end]);
        bytes[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
}

/// What a grid from any file must be: as many cells as its size, a finite positive resolution.
fn check_grid(g: &Grid) -> Result<(), String> {
    if g.cells().len() != g.width() * g.height() || g.cells().is_empty() {
        return Err(format!(
            "{} cells for {}x{}",
            g.cells().len(),
            g.width(),
            g.height()
        ));
    }
    if !(g.resolution_m().is_finite() && g.resolution_m() > 0.0) {
        return Err(format!("resolution {}", g.resolution_m()));
    }
    let o = g.origin();
    if !(o.x_m.is_finite() && o.y_m.is_finite() && o.yaw_rad.is_finite()) {
        return Err(format!("origin {o:?}"));
    }
    Ok(())
}

/// MovingAI `.map` files.
struct MovingAi;

impl Target for MovingAi {
    fn name(&self) -> &'static str {
        "map.movingai"
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        let rows = ["@@@@@@@@", "@..T...@", "@.@@..G@", "@S...W.@", "@@@@@@@@"];
        let mut a = format!("type octile\nheight {}\nwidth 8\nmap\n", rows.len());
        for r in rows {
            a.push_str(r);
            a.push('\n');
        }
        let b = a.replace('\n', "\r\n");
        let c = format!("{a}citation: a block after the rows\n");
        vec![a.into_bytes(), b.into_bytes(), c.into_bytes()]
    }
    fn is_text(&self) -> bool {
        true
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        let Ok(text) = std::str::from_utf8(input) else {
            return Ok(Verdict::Refused);
        };
        let r = bvip_grid::movingai::parse(Path::new("fuzz.map"), text);
        if let Ok(g) = &r {
            check_grid(g)?;
        }
        Ok(verdict(&r))
    }
}

/// The models' sidecar JSON, for the task its seed names (the first byte: even HMP, odd RDM).
struct SidecarTarget {
    seeds: Vec<Vec<u8>>,
}

impl SidecarTarget {
    fn new(models: &Path) -> Result<Self, SetupError> {
        let mut seeds = Vec::new();
        let entries = std::fs::read_dir(models)
            .map_err(|e| SetupError::Seeds(format!("{}: {e}", models.display())))?;
        let mut paths: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        paths.sort();
        for p in paths {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            let task = if name.starts_with("hmp") {
                0
            } else if name.starts_with("rdm") {
                1
            } else {
                continue;
            };
            let text = std::fs::read(&p)
                .map_err(|e| SetupError::Seeds(format!("{}: {e}", p.display())))?;
            let mut seed = vec![task];
            seed.extend_from_slice(&text);
            seeds.push(seed);
        }
        if seeds.is_empty() {
            return Err(SetupError::Seeds(format!(
                "no hmp_*.json or rdm_*.json in {}",
                models.display()
            )));
        }
        Ok(Self { seeds })
    }
}

impl Target for SidecarTarget {
    fn name(&self) -> &'static str {
        "model.sidecar"
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        self.seeds.clone()
    }
    fn is_text(&self) -> bool {
        true
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        let Some((&task, text)) = input.split_first() else {
            return Ok(Verdict::Refused);
        };
        let Ok(text) = std::str::from_utf8(text) else {
            return Ok(Verdict::Refused);
        };
        let task = if task % 2 == 0 { Task::Hmp } else { Task::Rdm };
        Ok(verdict(&Sidecar::parse(Path::new("fuzz.json"), text, task)))
    }
}

/// The TOML configuration file, loaded and checked as each of the five services loads it.
struct ConfigToml {
    seeds: Vec<Vec<u8>>,
    dir: tempfile::TempDir,
}

impl ConfigToml {
    fn new(project: &Path) -> Result<Self, SetupError> {
        let path = project.join("deploy/bvip.toml");
        let full = std::fs::read(&path)
            .map_err(|e| SetupError::Seeds(format!("{}: {e}", path.display())))?;
        let dir = tempfile::tempdir().map_err(|e| SetupError::Seeds(e.to_string()))?;
        let small = b"[bus]\nrobot_id = \"guide1\"\n[mpc]\nhorizon_steps = 10\n\
                      [gateway.limits]\nmax_vx_mps = 1.2\n[planner]\nrobot_radius_m = 0.3\n"
            .to_vec();
        Ok(Self {
            seeds: vec![full, small],
            dir,
        })
    }
}

impl Target for ConfigToml {
    fn name(&self) -> &'static str {
        "config.toml"
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        self.seeds.clone()
    }
    fn is_text(&self) -> bool {
        true
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        let path = self.dir.path().join("bvip.toml");
        std::fs::write(&path, input).map_err(|e| format!("cannot write the input: {e}"))?;
        let args = bvip_node::NodeArgs {
            config: Some(path),
            ..Default::default()
        };
        fn load<S: serde::Serialize + serde::de::DeserializeOwned + Default>(
            service: &str,
            args: &bvip_node::NodeArgs,
            validate: impl FnOnce(&S) -> Result<(), bvip_types::InvalidSetting>,
        ) -> bool {
            bvip_node::load_config::<S>(service, args)
                .ok()
                .is_some_and(|c| validate(&c.service).is_ok())
        }
        let accepted = [
            load::<bvip_gateway::Config>("gateway", &args, |c| c.validate()),
            load::<bvip_mapping::Config>("mapping", &args, |_| Ok(())),
            load::<bvip_planner::Config>("planner", &args, |c| c.validate()),
            load::<bvip_predictor::Config>("predictor", &args, |c| c.validate()),
            load::<bvip_mpc::Config>("mpc", &args, |c| c.validate()),
        ];
        Ok(if accepted.iter().any(|&a| a) {
            Verdict::Accepted
        } else {
            Verdict::Refused
        })
    }
}

// ---------------------------------------------------------------------------------------------
// The bus.

/// The messages a service receives, as the seed walk tapped them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Odometry,
    Leash,
    Torso,
    Robot,
    Human,
    Forecast,
    Waypoints,
    Velocity,
    LeashCommand,
}

/// Real messages, as the services received them on a simulated walk (in order, with the time each
/// arrived), and the walk's map and goal.
struct Captured {
    stream: Vec<(u64, Kind, Vec<u8>)>,
    map: Vec<u8>,
    goal: Vec<u8>,
    /// The walk's map, for the cores.
    grid: Arc<Grid>,
    /// Where the walk started the robot.
    start: bvip_sim::Pose,
}

/// Every this many of a kind is a seed.
const KEEP_EVERY: usize = 25;
/// Simulated seconds of the seed walk: the pair sets off, the MPC commands, the person follows. A
/// bus target replays it while it fuzzes, and starts afresh before its end
/// ([`REPLAY_INPUTS`]).
const SEED_WALK_S: f64 = 10.0;
/// Inputs a bus target takes within one replay of the seed walk (one tick each): reset the target at
/// least this often (`Options::reset_every`) to keep it fed.
pub const REPLAY_INPUTS: u64 = 4096;

impl Captured {
    /// Every [`KEEP_EVERY`]-th message of `kind`, as inputs choosing `index`.
    fn seeds(&self, kind: Kind, index: usize) -> Vec<Vec<u8>> {
        self.stream
            .iter()
            .filter(|(_, k, _)| *k == kind)
            .step_by(KEEP_EVERY)
            .map(|(_, _, p)| seed(index, p))
            .collect()
    }

    /// The time of the walk's first message, ns: where a replay starts its clock.
    fn start_ns(&self) -> u64 {
        self.stream.first().map_or(1_000_000_000, |(t, _, _)| *t)
    }
}

fn captured(models: &Path) -> Result<&'static Captured, SetupError> {
    static CAPTURED: OnceLock<Result<Captured, String>> = OnceLock::new();
    CAPTURED
        .get_or_init(|| capture(models))
        .as_ref()
        .map_err(|e| SetupError::Seeds(e.clone()))
}

fn capture(models: &Path) -> Result<Captured, String> {
    let route = routes::straight().map_err(|e| e.to_string())?;
    let person = bvip_sim::population::volunteers()
        .into_iter()
        .next()
        .ok_or("no volunteers")?;
    let spec = WalkSpec {
        map: route.map.clone(),
        map_name: route.map_name.clone(),
        robot: route.robot,
        goal_m: route.goal_m,
        tolerance_m: 0.5,
        person,
        seed: 1,
        guide: Guide::Mpc {
            hmp: Architecture::Cnn,
            rdm: Architecture::Cnn,
            fixed_pace_mps: None,
        },
        max_time_s: SEED_WALK_S,
        models_dir: models.to_path_buf(),
        command_delay_s: 0.004,
        trace_every_s: 0.0,
    };
    let mut stream = Vec::new();
    walk::run_tapped(&spec, &mut |t, m| {
        let (kind, bytes) = match m {
            Tapped::Odometry(x) => (Kind::Odometry, x.encode_to_vec()),
            Tapped::Leash(x) => (Kind::Leash, x.encode_to_vec()),
            Tapped::Torso(x) => (Kind::Torso, x.encode_to_vec()),
            Tapped::Robot(x) => (Kind::Robot, x.encode_to_vec()),
            Tapped::Human(x) => (Kind::Human, x.encode_to_vec()),
            Tapped::Forecast(x) => (Kind::Forecast, x.encode_to_vec()),
            Tapped::Waypoints(x) => (Kind::Waypoints, x.encode_to_vec()),
            Tapped::Command(Incoming::Velocity(x)) => (Kind::Velocity, x.encode_to_vec()),
            Tapped::Command(Incoming::Leash(x)) => (Kind::LeashCommand, x.encode_to_vec()),
            Tapped::Command(Incoming::EStop(_)) => return,
        };
        stream.push((t, kind, bytes));
    })
    .map_err(|e| format!("the seed walk: {e}"))?;
    for kind in [
        Kind::Odometry,
        Kind::Leash,
        Kind::Robot,
        Kind::Human,
        Kind::Forecast,
        Kind::Waypoints,
        Kind::Velocity,
        Kind::LeashCommand,
    ] {
        if !stream.iter().any(|(_, k, _)| *k == kind) {
            return Err(format!("the seed walk gave no {kind:?} message"));
        }
    }
    let map =
        bvip_mapping::to_message(&route.map, &route.map_name, stamped_header(1)).encode_to_vec();
    let goal = msgs::Goal {
        header: Some(stamped_header(1)),
        position: Some(msgs::Vec2 {
            x: route.goal_m.0,
            y: route.goal_m.1,
        }),
        tolerance_m: 0.5,
        goal_id: "fuzz".into(),
    }
    .encode_to_vec();
    Ok(Captured {
        stream,
        map,
        goal,
        grid: route.map.clone(),
        start: route.robot,
    })
}

/// The seed walk replayed to one core: what it subscribes to, at the time it arrived, so that the
/// core is guiding (histories full, the MPC solving) when a fuzzed message comes in between.
struct Replay {
    captured: &'static Captured,
    /// The target's kinds, by the index a bus input's first byte chooses.
    kinds: &'static [Kind],
    next: usize,
    now_ns: u64,
}

impl Replay {
    fn new(captured: &'static Captured, kinds: &'static [Kind]) -> Self {
        Self {
            captured,
            kinds,
            next: 0,
            now_ns: captured.start_ns(),
        }
    }

    /// Back to the walk's start.
    fn restart(&mut self) {
        self.next = 0;
        self.now_ns = self.captured.start_ns();
    }

    /// The seeds: every kind's.
    fn seeds(&self) -> Vec<Vec<u8>> {
        (0..self.kinds.len())
            .flat_map(|i| self.captured.seeds(self.kinds[i], i))
            .collect()
    }

    /// Advances the clock one input; the walk's messages due by then, as `(index, payload)`.
    fn tick(&mut self) -> Vec<(usize, &'static [u8])> {
        self.now_ns += INPUT_NS;
        let mut due = Vec::new();
        let stream = &self.captured.stream;
        while let Some((t, kind, payload)) = stream.get(self.next) {
            if *t > self.now_ns {
                break;
            }
            if let Some(i) = self.kinds.iter().position(|k| k == kind) {
                due.push((i, payload.as_slice()));
            }
            self.next += 1;
        }
        due
    }
}

fn stamped_header(stamp_ns: u64) -> msgs::Header {
    msgs::Header {
        stamp_ns,
        robot_id: "eval".into(),
        ..Default::default()
    }
}

/// Messages with a header the target may stamp.
trait Stamped: Message + Default {
    fn header_mut(&mut self) -> &mut Option<msgs::Header>;
}

macro_rules! stamped {
    ($($t:ty),*) => {$(
        impl Stamped for $t {
            fn header_mut(&mut self) -> &mut Option<msgs::Header> {
                &mut self.header
            }
        }
    )*};
}

stamped!(
    msgs::RobotState,
    msgs::LeashState,
    msgs::TorsoDetection,
    msgs::HumanState,
    msgs::HumanForecast,
    msgs::Waypoints,
    msgs::VelocityCommand,
    msgs::LeashCommand,
    msgs::EStop,
    msgs::OccupancyGrid,
    msgs::Goal,
    msgs::PlanRequest
);

/// Decodes `payload` as the services do; unless `raw`, stamps it `now_ns` (its source stamp too,
/// when it has one).
fn decode<M: Stamped>(payload: &[u8], raw: bool, now_ns: u64) -> Option<M> {
    let mut m = M::decode(payload).ok()?;
    if !raw && let Some(h) = m.header_mut().as_mut() {
        h.stamp_ns = now_ns;
        if h.source_stamp_ns != 0 {
            h.source_stamp_ns = now_ns;
        }
    }
    Some(m)
}

/// `(kind, raw, payload)` of a bus input.
fn split(input: &[u8], kinds: usize) -> Option<(usize, bool, &[u8])> {
    let (&first, payload) = input.split_first()?;
    Some((
        usize::from(first & 0x7f) % kinds,
        first & 0x80 != 0,
        payload,
    ))
}

fn seed(kind: usize, payload: &[u8]) -> Vec<u8> {
    let mut v = vec![kind as u8];
    v.extend_from_slice(payload);
    v
}

/// The contract's descriptors, once.
fn pool() -> &'static DescriptorPool {
    static POOL: OnceLock<DescriptorPool> = OnceLock::new();
    POOL.get_or_init(|| bvip_msgs::descriptor_pool().expect("the contract's own descriptors"))
}

/// The first non-finite number in `m` (by its field path), for the property that no service
/// publishes NaN or infinity.
fn non_finite<M: Message + prost::Name>(m: &M) -> Option<String> {
    fn walk(m: &DynamicMessage, path: &str) -> Option<String> {
        for (field, value) in m.fields() {
            let here = format!("{path}.{}", field.name());
            if let Some(bad) = walk_value(value, &here) {
                return Some(bad);
            }
        }
        None
    }
    fn walk_value(v: &Value, path: &str) -> Option<String> {
        match v {
            Value::F64(x) if !x.is_finite() => Some(format!("{path} = {x}")),
            Value::F32(x) if !x.is_finite() => Some(format!("{path} = {x}")),
            Value::Message(m) => walk(m, path),
            Value::List(items) => items
                .iter()
                .enumerate()
                .find_map(|(i, x)| walk_value(x, &format!("{path}[{i}]"))),
            _ => None,
        }
    }
    let name = M::full_name();
    let Some(desc) = pool().get_message_by_name(&name) else {
        return Some(format!("{name}: not in the contract"));
    };
    match DynamicMessage::decode(desc, m.encode_to_vec().as_slice()) {
        Ok(d) => walk(&d, M::NAME),
        Err(e) => Some(format!("{name}: does not decode as its own type: {e}")),
    }
}

/// Simulated time a bus input takes, ns: one gateway tick.
const INPUT_NS: u64 = 2_000_000;

/// Every message type of the contract, decoded as the services decode it (prost) and as the tools
/// do (`bvip echo`'s reflection).
struct AllMessages {
    codec: crate::JsonCodec,
    names: Vec<String>,
    seeds: Vec<Vec<u8>>,
}

impl AllMessages {
    fn new() -> Result<Self, SetupError> {
        let codec = crate::JsonCodec::new().map_err(|e| SetupError::Seeds(e.to_string()))?;
        let mut names: Vec<String> = Vec::new();
        for e in bvip_bus::catalog() {
            names.push(e.message.clone());
            if let Some(r) = &e.reply {
                names.push(r.clone());
            }
        }
        names.sort();
        names.dedup();
        let pool = pool();
        // Seeds: each message with every field set to a small value of its type.
        let seeds = names
            .iter()
            .enumerate()
            .filter_map(|(i, n)| {
                let d = pool.get_message_by_name(n)?;
                Some(seed(i, &filled(&d, 2).encode_to_vec()))
            })
            .collect();
        Ok(Self {
            codec,
            names,
            seeds,
        })
    }
}

/// A message of `d` with every field set (messages `depth` deep).
fn filled(d: &prost_reflect::MessageDescriptor, depth: usize) -> DynamicMessage {
    use prost_reflect::Kind;
    let mut m = DynamicMessage::new(d.clone());
    for f in d.fields() {
        let one = match f.kind() {
            Kind::Double => Value::F64(1.5),
            Kind::Float => Value::F32(1.5),
            Kind::Int32 | Kind::Sint32 | Kind::Sfixed32 => Value::I32(-3),
            Kind::Int64 | Kind::Sint64 | Kind::Sfixed64 => Value::I64(-3),
            Kind::Uint32 | Kind::Fixed32 => Value::U32(3),
            Kind::Uint64 | Kind::Fixed64 => Value::U64(3),
            Kind::Bool => Value::Bool(true),
            Kind::String => Value::String("a".into()),
            Kind::Bytes => Value::Bytes(vec![1, 2, 3].into()),
            Kind::Enum(e) => Value::EnumNumber(e.values().last().map_or(0, |v| v.number())),
            Kind::Message(inner) if depth > 0 => Value::Message(filled(&inner, depth - 1)),
            Kind::Message(_) => continue,
        };
        let v = if f.is_list() {
            Value::List(vec![one.clone(), one])
        } else if f.is_map() {
            continue;
        } else {
            one
        };
        m.set_field(&f, v);
    }
    m
}

/// Decodes `payload` as the generated type of `name` (what a service does); None for a name this
/// list lacks.
fn decode_generated(name: &str, payload: &[u8]) -> Option<bool> {
    macro_rules! try_types {
        ($($t:ty),*) => {
            $( if name == <$t as prost::Name>::full_name() {
                return Some(<$t>::decode(payload).is_ok());
            } )*
        };
    }
    try_types!(
        msgs::RobotState,
        msgs::HumanState,
        msgs::LeashState,
        msgs::LaserScan,
        msgs::TorsoDetection,
        msgs::OccupancyGrid,
        msgs::Goal,
        msgs::Path,
        msgs::Waypoints,
        msgs::HumanForecast,
        msgs::RobotForecast,
        msgs::VelocityCommand,
        msgs::LeashCommand,
        msgs::MpcPlan,
        msgs::EStop,
        msgs::GatewayStatus,
        msgs::MpcStatus,
        msgs::GuideStatus,
        msgs::Heartbeat,
        msgs::SimStatus,
        msgs::MapRequest,
        msgs::PlanRequest,
        msgs::PlanResponse,
        msgs::ReloadModelsRequest,
        msgs::ReloadModelsResponse
    );
    None
}

impl Target for AllMessages {
    fn name(&self) -> &'static str {
        "bus.messages"
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        self.seeds.clone()
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        let Some((i, _, payload)) = split(input, self.names.len()) else {
            return Ok(Verdict::Refused);
        };
        let name = &self.names[i];
        let generated = decode_generated(name, payload)
            .ok_or_else(|| format!("{name}: in the catalog but not in the fuzzer's list"))?;
        let reflected = self.codec.to_json(name, payload).is_ok();
        if generated != reflected {
            return Err(format!(
                "{name}: prost {} it, reflection {} it",
                if generated { "decodes" } else { "refuses" },
                if reflected { "decodes" } else { "refuses" }
            ));
        }
        Ok(if generated {
            Verdict::Accepted
        } else {
            Verdict::Refused
        })
    }
}

/// The gateway's drivers, watched: what the safety layer lets through to the hardware.
struct Probe {
    sim: SimBackend,
    limits: bvip_gateway::safety::Limits,
    tension: bvip_gateway::tension::TensionGains,
    tick_s: f64,
    last: Option<Twist>,
    violations: Vec<String>,
}

impl Probe {
    fn check_twist(&mut self, t: Twist) {
        let l = &self.limits;
        let fine = |x: f64, max: f64| x.is_finite() && x.abs() <= max + 1e-9;
        if !(fine(t.vx, l.max_vx_mps) && fine(t.vy, l.max_vy_mps) && fine(t.wz, l.max_wz_radps)) {
            self.violations
                .push(format!("a twist past the limits reached the driver: {t:?}"));
        }
        if let Some(p) = self.last {
            let dt = self.tick_s;
            let decel = l.estop_decel_mps2.max(l.brake_decel_mps2);
            let step = |from: f64, to: f64, accel: f64, decel: f64| {
                let d = (to - from).abs();
                // Speeding up at most at the acceleration limit; any change at most at the
                // quickest braking the layer allows.
                (to.abs() <= from.abs() || d <= accel * dt + 1e-9)
                    && d <= accel.max(decel) * dt + 1e-9
            };
            if !(step(p.vx, t.vx, l.max_accel_x_mps2, decel)
                && step(p.vy, t.vy, l.max_accel_y_mps2, decel)
                && step(p.wz, t.wz, l.max_accel_wz_radps2, l.brake_decel_wz_radps2))
            {
                self.violations.push(format!(
                    "a twist changed faster than the limits allow in one tick: {p:?} -> {t:?}"
                ));
            }
        }
        self.last = Some(t);
    }
}

impl QuadrupedDriver for Probe {
    fn send_velocity(&mut self, twist: Twist) -> Result<(), DriverError> {
        self.check_twist(twist);
        self.sim.send_velocity(twist)
    }
    fn read_odometry(&mut self) -> Result<Odometry, DriverError> {
        self.sim.read_odometry()
    }
}

impl LeashDriver for Probe {
    fn set_current(&mut self, current_a: f64, max_length_m: f64) -> Result<(), DriverError> {
        let g = &self.tension;
        if !(current_a.is_finite()
            && current_a >= g.min_current_a.min(0.0) - 1e-9
            && current_a <= g.max_current_a + 1e-9)
        {
            self.violations.push(format!(
                "a motor current of {current_a} A reached the driver"
            ));
        }
        let l = &self.limits;
        if !(max_length_m.is_finite()
            && max_length_m >= l.min_length_m - 1e-9
            && max_length_m <= l.max_length_m + 1e-9)
        {
            self.violations.push(format!(
                "a leash length of {max_length_m} m reached the driver"
            ));
        }
        self.sim.set_current(current_a, max_length_m)
    }
    fn read(&mut self) -> Result<LeashReading, DriverError> {
        self.sim.read()
    }
}

impl LidarDriver for Probe {
    fn read_scan(&mut self) -> Result<Option<Scan>, DriverError> {
        self.sim.read_scan()
    }
}

impl Backend for Probe {
    fn name(&self) -> &'static str {
        "fuzz"
    }
    fn advance(&mut self) -> Result<(), DriverError> {
        self.sim.advance()
    }
    fn extras(&mut self, stamp_ns: u64, out: &mut Vec<Outgoing>) {
        self.sim.extras(stamp_ns, out);
    }
}

/// Which way a message went: taken by the core (`Some(true)`), refused (`Some(false)`) or not a
/// message of its type (`None`); `Err` is a broken property.
type Delivered = Result<Option<bool>, String>;

/// The verdict on the fuzzed input, from its delivery.
fn judged(delivered: Option<Delivered>) -> Result<Verdict, String> {
    match delivered {
        Some(Ok(Some(true))) => Ok(Verdict::Accepted),
        Some(Err(e)) => Err(e),
        _ => Ok(Verdict::Refused),
    }
}

/// Feeds the replay's due messages (their own stamps) and then the fuzzed input (stamped now unless
/// raw) through `deliver`: the verdict on the fuzzed one. The fuzzed input may also choose `extra`
/// kinds past the replayed ones (the map, an e-stop: what the walk does not stream).
fn replay_and_inject<T>(
    target: &mut T,
    input: &[u8],
    extra: usize,
    replay: impl Fn(&mut T) -> &mut Replay,
    deliver: impl Fn(&mut T, usize, bool, &[u8], u64) -> Delivered,
) -> Result<Verdict, String> {
    let due = replay(target).tick();
    let now = replay(target).now_ns;
    for (i, payload) in due {
        // A replayed message is real: one the core refuses is a broken property only if it
        // panics or publishes a non-finite number, which `deliver` reports.
        deliver(target, i, true, payload, now)?;
    }
    let fuzzed = split(input, replay(target).kinds.len() + extra);
    judged(fuzzed.map(|(i, raw, payload)| deliver(target, i, raw, payload, now)))
}

const GATEWAY_KINDS: &[Kind] = &[Kind::Velocity, Kind::LeashCommand];

/// The gateway: `cmd/velocity`, `cmd/leash` (the seed walk's, replayed) and `cmd/estop` into its
/// control loop, one tick per input. Properties: what reaches the drivers is finite and within every
/// limit, changes no faster than the limits allow, and never speeds up under a latched e-stop,
/// whatever the commands.
struct GatewayTarget {
    seeds: Vec<Vec<u8>>,
    replay: Replay,
    control: Option<ControlLoop<Probe>>,
    last_status_ns: u64,
    out: Vec<Outgoing>,
}

impl GatewayTarget {
    fn new(models: &Path) -> Result<Self, SetupError> {
        let c = captured(models)?;
        // Index 2 (past the replayed kinds) is the e-stop, which the walk never sends.
        let replay = Replay::new(c, GATEWAY_KINDS);
        let mut seeds = replay.seeds();
        let engage = msgs::EStop {
            header: Some(stamped_header(1)),
            engage: true,
            reason: "fuzz".into(),
            ..Default::default()
        };
        let reset = msgs::EStop {
            header: Some(stamped_header(1)),
            engage: false,
            reset: true,
            reason: "fuzz".into(),
            seen_status_stamp_ns: 1,
        };
        seeds.push(seed(2, &engage.encode_to_vec()));
        seeds.push(seed(2, &reset.encode_to_vec()));
        let mut t = Self {
            seeds,
            replay,
            control: None,
            last_status_ns: 0,
            out: Vec::new(),
        };
        t.reset();
        Ok(t)
    }

    fn deliver(&mut self, kind: usize, raw: bool, payload: &[u8], now: u64) -> Delivered {
        let Some(control) = self.control.as_mut() else {
            return Err("no control loop".into());
        };
        let incoming = match kind {
            0 => decode::<msgs::VelocityCommand>(payload, raw, now).map(Incoming::Velocity),
            1 => decode::<msgs::LeashCommand>(payload, raw, now).map(Incoming::Leash),
            _ => decode::<msgs::EStop>(payload, raw, now).map(|mut e| {
                // A fresh reset quotes the newest status, as `bvip estop reset` does.
                if !raw && e.reset {
                    e.seen_status_stamp_ns = self.last_status_ns;
                }
                Incoming::EStop(e)
            }),
        };
        let Some(incoming) = incoming else {
            return Ok(None);
        };
        let before = control.rejected();
        control.command(&incoming, now);
        Ok(Some(control.rejected() == before))
    }
}

impl Target for GatewayTarget {
    fn name(&self) -> &'static str {
        "bus.gateway"
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        self.seeds.clone()
    }
    fn reset(&mut self) {
        let config = bvip_gateway::Config::default();
        let rates = Rates::default();
        let c = self.replay.captured;
        let sim = bvip_gateway::SimSettings {
            robot_x_m: c.start.x,
            robot_y_m: c.start.y,
            robot_yaw_rad: c.start.yaw,
            seed: 1,
            ..Default::default()
        };
        let person = bvip_sim::population::volunteers()
            .into_iter()
            .next()
            .expect("the volunteers");
        let backend = sim
            .backend_with(person, c.grid.clone())
            .expect("the simulation starts on the seed walk's map");
        let probe = Probe {
            sim: backend,
            limits: config.limits.clone(),
            tension: config.tension,
            tick_s: rates.tick_s,
            last: None,
            violations: Vec::new(),
        };
        // Dropping the old loop brakes its drivers at once; that probe goes with it.
        self.control = Some(ControlLoop::new(probe, &config, rates, "eval"));
        self.replay.restart();
        self.last_status_ns = 0;
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        // The e-stop is past the replayed kinds: a third index.
        let verdict = replay_and_inject(self, input, 1, |t| &mut t.replay, Self::deliver)?;
        let now = self.replay.now_ns;
        let control = self.control.as_mut().ok_or("no control loop")?;
        let latched = control.estop_latched();
        let speed_before = control.backend().last.map_or(0.0, |t| t.vx.hypot(t.vy));
        self.out.clear();
        control.tick(now, &mut self.out);
        for m in &self.out {
            if let Outgoing::Status(s) = m {
                self.last_status_ns = s.header.as_ref().map_or(0, |h| h.stamp_ns);
            }
        }
        let probe = control.backend();
        let speed_after = probe.last.map_or(0.0, |t| t.vx.hypot(t.vy));
        if latched && control.estop_latched() && speed_after > speed_before + 1e-12 {
            return Err(format!(
                "the robot sped up under a latched e-stop: {speed_before} -> {speed_after} m/s"
            ));
        }
        if let Some(v) = probe.violations.first() {
            return Err(v.clone());
        }
        Ok(verdict)
    }
}

const MAPPING_KINDS: &[Kind] = &[Kind::Odometry, Kind::Leash, Kind::Torso];

/// The mapping service's locator: `state/robot/odom`, `state/leash`, `sensor/torso`. Property: the
/// states it publishes are finite.
struct MappingTarget {
    seeds: Vec<Vec<u8>>,
    replay: Replay,
    locator: Locator,
}

impl MappingTarget {
    fn new(models: &Path) -> Result<Self, SetupError> {
        let c = captured(models)?;
        let replay = Replay::new(c, MAPPING_KINDS);
        Ok(Self {
            seeds: replay.seeds(),
            replay,
            locator: locator(&c.grid),
        })
    }

    fn deliver(&mut self, kind: usize, raw: bool, payload: &[u8], now: u64) -> Delivered {
        let published = match kind {
            0 => match decode::<msgs::RobotState>(payload, raw, now) {
                Some(m) => self.locator.on_odometry(&m).map(|s| non_finite(&s)),
                None => return Ok(None),
            },
            1 => match decode::<msgs::LeashState>(payload, raw, now) {
                Some(m) => self.locator.on_leash(&m).map(|s| non_finite(&s)),
                None => return Ok(None),
            },
            _ => match decode::<msgs::TorsoDetection>(payload, raw, now) {
                Some(m) => self.locator.on_torso(&m).map(|()| None),
                None => return Ok(None),
            },
        };
        match published {
            Ok(Some(bad)) => Err(format!("the mapping service would publish {bad}")),
            Ok(None) => Ok(Some(true)),
            Err(_) => Ok(Some(false)),
        }
    }
}

fn locator(grid: &Grid) -> Locator {
    let config = bvip_mapping::Config::default();
    let layers = Arc::new(MapLayers::new(
        grid.clone(),
        "fuzz".into(),
        config.robot_radius_m,
        config.person_radius_m,
    ));
    Locator::new(config, Some(layers), "eval")
}

impl Target for MappingTarget {
    fn name(&self) -> &'static str {
        "bus.mapping"
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        self.seeds.clone()
    }
    fn reset(&mut self) {
        self.locator = locator(&self.replay.captured.grid);
        self.replay.restart();
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        replay_and_inject(self, input, 0, |t| &mut t.replay, Self::deliver)
    }
}

const PLANNER_KINDS: &[Kind] = &[Kind::Robot, Kind::Leash, Kind::Human, Kind::Forecast];

/// The planner's core: `state/robot`, `state/leash`, `state/human`, `forecast/human` (replayed), and
/// `map`, `goal` and `srv/plan` (indices 4-6); its waypoints every 10 inputs (20 ms). Property: what
/// it publishes and answers is finite.
struct PlannerTarget {
    seeds: Vec<Vec<u8>>,
    replay: Replay,
    core: PlannerCore,
    fed: u64,
}

impl PlannerTarget {
    fn new(models: &Path) -> Result<Self, SetupError> {
        let c = captured(models)?;
        let replay = Replay::new(c, PLANNER_KINDS);
        let mut seeds = replay.seeds();
        seeds.push(seed(4, &c.map));
        seeds.push(seed(5, &c.goal));
        let request = msgs::PlanRequest {
            header: Some(stamped_header(1)),
            start: Some(msgs::Vec2 {
                x: c.start.x,
                y: c.start.y,
            }),
            goal: msgs::Goal::decode(c.goal.as_slice())
                .ok()
                .and_then(|g| g.position),
            inflation_radius_m: 0.0,
        };
        seeds.push(seed(6, &request.encode_to_vec()));
        let mut t = Self {
            seeds,
            replay,
            core: PlannerCore::new(bvip_planner::Config::default()),
            fed: 0,
        };
        t.reset();
        Ok(t)
    }

    fn deliver(&mut self, kind: usize, raw: bool, payload: &[u8], now: u64) -> Delivered {
        let now_s = now as f64 * 1e-9;
        let c = &mut self.core;
        Ok(match kind {
            0 => decode::<msgs::RobotState>(payload, raw, now).map(|m| c.on_robot(&m).is_ok()),
            1 => {
                decode::<msgs::LeashState>(payload, raw, now).map(|m| c.on_leash(&m, now_s).is_ok())
            }
            2 => decode::<msgs::HumanState>(payload, raw, now).map(|m| c.on_person(&m).is_ok()),
            3 => decode::<msgs::HumanForecast>(payload, raw, now)
                .map(|m| c.on_forecast(&m, now_s).is_ok()),
            4 => decode::<msgs::OccupancyGrid>(payload, raw, now).map(|m| c.on_map(&m).is_ok()),
            5 => decode::<msgs::Goal>(payload, raw, now).map(|m| c.on_goal(&m).is_ok()),
            _ => match decode::<msgs::PlanRequest>(payload, raw, now) {
                Some(m) => {
                    let answer = c.answer(&m);
                    if let Some(bad) = non_finite(&answer) {
                        return Err(format!("srv/plan would answer {bad}"));
                    }
                    Some(answer.error.is_empty())
                }
                None => None,
            },
        })
    }
}

impl Target for PlannerTarget {
    fn name(&self) -> &'static str {
        "bus.planner"
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        self.seeds.clone()
    }
    fn reset(&mut self) {
        let c = self.replay.captured;
        self.core = PlannerCore::new(bvip_planner::Config::default());
        let map = msgs::OccupancyGrid::decode(c.map.as_slice()).expect("the seed map");
        let goal = msgs::Goal::decode(c.goal.as_slice()).expect("the seed goal");
        self.core.on_map(&map).expect("the seed map is taken");
        self.core.on_goal(&goal).expect("the seed goal is taken");
        self.replay.restart();
        self.fed = 0;
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        let verdict = replay_and_inject(self, input, 3, |t| &mut t.replay, Self::deliver)?;
        let now = self.replay.now_ns;
        self.fed += 1;
        if self.fed.is_multiple_of(10) {
            let now_s = now as f64 * 1e-9;
            if let Some(Ok(w)) = self.core.waypoints(now_s)
                && let Some(bad) = non_finite(&w)
            {
                return Err(format!("the planner would publish {bad}"));
            }
            if let Some(p) = self.core.take_path()
                && let Some(bad) = non_finite(&p)
            {
                return Err(format!("the planner would publish {bad}"));
            }
            let _ = self.core.take_replan_error();
        }
        Ok(verdict)
    }
}

fn models_config(models: &Path) -> ModelsConfig {
    ModelsConfig {
        dir: models.to_path_buf(),
        hmp: Architecture::Cnn,
        rdm: Architecture::Cnn,
        ..ModelsConfig::default()
    }
}

const PREDICTOR_KINDS: &[Kind] = &[Kind::Robot, Kind::Human, Kind::Leash, Kind::Velocity];

/// The predictor: `state/robot`, `state/human`, `state/leash`, `cmd/velocity`; a model step every 10
/// inputs (20 ms). Property: the forecasts are finite.
struct PredictorTarget {
    seeds: Vec<Vec<u8>>,
    replay: Replay,
    models: PathBuf,
    config: bvip_predictor::Config,
    core: Predictors,
    fed: u64,
}

impl PredictorTarget {
    fn new(models: &Path) -> Result<Self, SetupError> {
        let c = captured(models)?;
        let replay = Replay::new(c, PREDICTOR_KINDS);
        let config = bvip_predictor::Config {
            models: models_config(models),
            ..Default::default()
        };
        let core = Predictors::new(config.models.clone())
            .map_err(|e| SetupError::Seeds(format!("the models: {e}")))?;
        Ok(Self {
            seeds: replay.seeds(),
            replay,
            models: models.to_path_buf(),
            config,
            core,
            fed: 0,
        })
    }

    fn deliver(&mut self, kind: usize, raw: bool, payload: &[u8], now: u64) -> Delivered {
        let now_s = now as f64 * 1e-9;
        let p = &mut self.core;
        Ok(match kind {
            0 => {
                decode::<msgs::RobotState>(payload, raw, now).map(|m| p.on_robot(&m, now_s).is_ok())
            }
            1 => {
                decode::<msgs::HumanState>(payload, raw, now).map(|m| p.on_human(&m, now_s).is_ok())
            }
            2 => {
                decode::<msgs::LeashState>(payload, raw, now).map(|m| p.on_leash(&m, now_s).is_ok())
            }
            _ => decode::<msgs::VelocityCommand>(payload, raw, now)
                .map(|m| p.on_command(&m, now_s).is_ok()),
        })
    }
}

impl Target for PredictorTarget {
    fn name(&self) -> &'static str {
        "bus.predictor"
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        self.seeds.clone()
    }
    fn reset(&mut self) {
        self.core = Predictors::new(models_config(&self.models)).expect("the models loaded before");
        self.replay.restart();
        self.fed = 0;
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        let verdict = replay_and_inject(self, input, 0, |t| &mut t.replay, Self::deliver)?;
        self.fed += 1;
        if self.fed.is_multiple_of(10) {
            let now_s = self.replay.now_ns as f64 * 1e-9;
            if let Ok(f) = self.core.tick(
                now_s,
                self.config.horizon_steps,
                self.config.guide_tension_n,
            ) {
                if let Some(bad) = f.human.as_ref().and_then(non_finite) {
                    return Err(format!("the predictor would publish {bad}"));
                }
                if let Some(bad) = f.robot.as_ref().and_then(non_finite) {
                    return Err(format!("the predictor would publish {bad}"));
                }
            }
        }
        Ok(verdict)
    }
}

const MPC_KINDS: &[Kind] = &[Kind::Robot, Kind::Leash, Kind::Human, Kind::Waypoints];

/// The MPC: `state/robot`, `state/leash`, `state/human`, `plan/waypoints` (replayed) and `map` (index
/// 4); a period and its preparation every 10 inputs (20 ms). Property: its commands, plan and status
/// are finite.
struct MpcTarget {
    seeds: Vec<Vec<u8>>,
    replay: Replay,
    models: PathBuf,
    core: MpcCore,
    fed: u64,
    /// Periods that solved since the start, to show the replay keeps the MPC guiding.
    solved: u64,
}

fn mpc_core(models: &Path, map: &[u8]) -> Result<MpcCore, String> {
    let mut config = bvip_mpc::Config {
        models: models_config(models),
        ..Default::default()
    };
    // As `bvip eval`: the iteration limit only, so a run repeats on a loaded machine.
    config.solve_time_limit_s = 1e3;
    config.degrade.enabled = false;
    let mut core = MpcCore::new(config).map_err(|e| format!("the models: {e}"))?;
    let map = msgs::OccupancyGrid::decode(map).map_err(|e| e.to_string())?;
    core.on_map(&map).map_err(|e| e.to_string())?;
    Ok(core)
}

impl MpcTarget {
    fn new(models: &Path) -> Result<Self, SetupError> {
        let c = captured(models)?;
        let replay = Replay::new(c, MPC_KINDS);
        let mut seeds = replay.seeds();
        seeds.push(seed(4, &c.map));
        Ok(Self {
            seeds,
            replay,
            models: models.to_path_buf(),
            core: mpc_core(models, &c.map).map_err(SetupError::Seeds)?,
            fed: 0,
            solved: 0,
        })
    }

    fn deliver(&mut self, kind: usize, raw: bool, payload: &[u8], now: u64) -> Delivered {
        let now_s = now as f64 * 1e-9;
        let c = &mut self.core;
        Ok(match kind {
            0 => {
                decode::<msgs::RobotState>(payload, raw, now).map(|m| c.on_robot(&m, now_s).is_ok())
            }
            1 => {
                decode::<msgs::LeashState>(payload, raw, now).map(|m| c.on_leash(&m, now_s).is_ok())
            }
            2 => {
                decode::<msgs::HumanState>(payload, raw, now).map(|m| c.on_human(&m, now_s).is_ok())
            }
            3 => decode::<msgs::Waypoints>(payload, raw, now)
                .map(|m| c.on_waypoints(&m, now_s).is_ok()),
            _ => decode::<msgs::OccupancyGrid>(payload, raw, now).map(|m| c.on_map(&m).is_ok()),
        })
    }
}

impl Target for MpcTarget {
    fn name(&self) -> &'static str {
        "bus.mpc"
    }
    fn seeds(&self) -> Vec<Vec<u8>> {
        self.seeds.clone()
    }
    fn reset(&mut self) {
        self.core =
            mpc_core(&self.models, &self.replay.captured.map).expect("the MPC started before");
        self.replay.restart();
        self.fed = 0;
    }
    fn run(&mut self, input: &[u8]) -> Result<Verdict, String> {
        let verdict = replay_and_inject(self, input, 1, |t| &mut t.replay, Self::deliver)?;
        let now = self.replay.now_ns;
        self.fed += 1;
        if self.fed.is_multiple_of(10) {
            let now_s = now as f64 * 1e-9;
            let period = self.core.step(now_s);
            if period.status.outcome() == msgs::MpcOutcome::Solved {
                self.solved += 1;
            }
            for (what, bad) in [
                ("cmd/velocity", non_finite(&period.velocity)),
                ("cmd/leash", non_finite(&period.leash)),
                ("status/mpc", non_finite(&period.status)),
                ("plan/mpc", period.plan.as_ref().and_then(non_finite)),
            ] {
                if let Some(bad) = bad {
                    return Err(format!("the MPC would publish {bad} on {what}"));
                }
            }
            self.core.prepare(now_s);
        }
        Ok(verdict)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_crcs_are_rewritten_so_a_flipped_byte_reaches_the_decoder() {
        let good = png_image(4, 3, png::ColorType::Grayscale, png::BitDepth::Eight);
        let mut bad = good.clone();
        // A byte of IHDR's width: a CRC error as it stands.
        bad[19] ^= 0x01;
        let mut fixed = bad.clone();
        fix_png_crcs(&mut fixed);
        assert_ne!(bad, fixed);
        let mut again = good.clone();
        fix_png_crcs(&mut again);
        assert_eq!(again, good, "a valid file is left as it is");
    }

    /// The short seeded run of every target the test suite keeps (the 10^6-input runs are the
    /// fuzz bench's): no panic, no property broken, no hang, and inputs on both sides of every
    /// reader's checks.
    #[test]
    fn every_target_survives_a_short_seeded_run() {
        let project = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let options = super::super::Options {
            inputs: 3000,
            seed: 1,
            reset_every: REPLAY_INPUTS,
        };
        let mut failures = Vec::new();
        for name in NAMES {
            let mut target = make(name, &project).unwrap_or_else(|e| panic!("{name}: {e}"));
            let r = super::super::run(target.as_mut(), &options, &mut |_| {});
            eprintln!(
                "{name}: {} inputs, {} accepted, {} refused, {} findings, slowest {:.1} ms",
                r.inputs,
                r.accepted,
                r.refused,
                r.finding_count,
                r.slowest_s * 1e3
            );
            if r.accepted == 0 || r.refused == 0 {
                failures.push(format!(
                    "{name}: {} accepted, {} refused: the mutants do not reach both sides",
                    r.accepted, r.refused
                ));
            }
            for f in &r.findings {
                failures.push(format!(
                    "{name}: {:?}: {} on {:?} ({} inputs after a reset, seed 1)",
                    f.kind, f.message, f.input, f.since_reset
                ));
            }
        }
        assert!(failures.is_empty(), "{}", failures.join("\n"));
    }

    /// The replay keeps the MPC guiding while fuzzed messages come in: its periods solve, so the
    /// fuzzed messages reach the solver, not an idle core.
    #[test]
    fn the_mpc_target_keeps_the_mpc_solving() {
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../onnx/models");
        let mut t = MpcTarget::new(&models).unwrap();
        let options = super::super::Options {
            inputs: 2000,
            seed: 3,
            reset_every: REPLAY_INPUTS,
        };
        let r = super::super::run(&mut t, &options, &mut |_| {});
        assert_eq!(r.finding_count, 0, "{:?}", r.findings);
        assert!(t.solved >= 50, "{} of 200 periods solved", t.solved);
    }

    #[test]
    fn non_finite_names_the_field() {
        let m = msgs::LeashState {
            tension_n: f64::NAN,
            ..Default::default()
        };
        let bad = non_finite(&m).unwrap();
        assert!(bad.contains("tension_n"), "{bad}");
        assert_eq!(non_finite(&msgs::LeashState::default()), None);
    }
}
