//! Pictures of one recorded run (`bvip plot FILE.mcap`), drawn with plotters: the paper's Fig. 5 panel
//! (robot speed, person speed and their comfortable speed, their distance, over time), the leash's
//! tension and length, the control latency and the MPC's period, and the walked paths on the map.
//! Time is when the recorder received each message (one clock, whichever host published it). Pure:
//! a file in, PNG files out.

use std::path::{Path, PathBuf};

use bvip_grid::Grid;
use bvip_msgs as msgs;
use plotters::prelude::*;
use prost::Message;

use crate::eval::plots::{
    PlotError, draw_walls, legend, map_chart, map_extent, map_size, register_font,
};

/// Sizes of the figures, pixels (width, height).
pub const FIG5_SIZE: (u32, u32) = (1000, 420);
/// The leash figure: tension above, length below.
pub const LEASH_SIZE: (u32, u32) = (1000, 560);
/// The timing figure: control latency above, the MPC's period below.
pub const TIMING_SIZE: (u32, u32) = (1000, 560);
/// The paths figure's width; its height follows the map's aspect.
pub const PATHS_WIDTH: u32 = 1000;

/// What a recording holds for the figures, times in s from the first message.
#[derive(Debug, Default)]
pub struct RunTrace {
    /// The simulator's robot: time, x, y (m), speed (m/s).
    pub robot: Vec<(f64, f64, f64, f64)>,
    /// The simulator's person: time, x, y (m), speed (m/s).
    pub person: Vec<(f64, f64, f64, f64)>,
    /// The simulated person's comfortable speed, m/s.
    pub comfortable_mps: Option<f64>,
    /// The leash: time, measured tension (N), length (m).
    pub leash: Vec<(f64, f64, f64)>,
    /// Control latency of each command the gateway accepted: time of its status, ms.
    pub latency_ms: Vec<(f64, f64)>,
    /// The MPC's periods: time, period (ms), its preparation (ms).
    pub mpc_ms: Vec<(f64, f64, f64)>,
    /// The map, when recorded.
    pub map: Option<Grid>,
    /// The goal, when recorded, m.
    pub goal_m: Option<(f64, f64)>,
}

fn speed(v: Option<msgs::Vec2>) -> f64 {
    v.map_or(0.0, |v| v.x.hypot(v.y))
}

impl RunTrace {
    /// Reads the MCAP recording at `path` (a file cut short is read up to its last whole chunk).
    pub fn read(path: &Path) -> Result<Self, PlotError> {
        let err = |detail: String| PlotError {
            file: path.display().to_string(),
            detail,
        };
        let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        let stream = mcap::MessageStream::new(&bytes).map_err(|e| err(e.to_string()))?;
        let mut trace = RunTrace::default();
        let mut t0: Option<u64> = None;
        for message in stream {
            let Ok(m) = message else {
                break;
            };
            let t_ns = *t0.get_or_insert(m.publish_time);
            let t = m.publish_time.saturating_sub(t_ns) as f64 * 1e-9;
            let topic = m.channel.topic.splitn(3, '/').nth(2).unwrap_or_default();
            let data: &[u8] = &m.data;
            let bad = |e: prost::DecodeError| err(format!("{}: {e}", m.channel.topic));
            match topic {
                "sim/truth/robot" => {
                    let s = msgs::RobotState::decode(data).map_err(bad)?;
                    let (p, v) = (s.pose.unwrap_or_default(), s.twist.unwrap_or_default());
                    trace.robot.push((t, p.x, p.y, v.vx.hypot(v.vy)));
                }
                "sim/truth/human" => {
                    let s = msgs::HumanState::decode(data).map_err(bad)?;
                    let p = s.position.unwrap_or_default();
                    trace.person.push((t, p.x, p.y, speed(s.velocity)));
                }
                "sim/status" => {
                    let s = msgs::SimStatus::decode(data).map_err(bad)?;
                    trace.comfortable_mps = Some(s.comfortable_speed_mps);
                }
                "state/leash" => {
                    let s = msgs::LeashState::decode(data).map_err(bad)?;
                    trace.leash.push((t, s.tension_n, s.length_m));
                }
                "status/gateway" => {
                    let s = msgs::GatewayStatus::decode(data).map_err(bad)?;
                    trace
                        .latency_ms
                        .extend(s.control_latency_ms.iter().map(|&ms| (t, ms)));
                }
                "status/mpc" => {
                    let s = msgs::MpcStatus::decode(data).map_err(bad)?;
                    if s.period_time_s > 0.0 {
                        trace
                            .mpc_ms
                            .push((t, s.period_time_s * 1e3, s.prepare_time_s * 1e3));
                    }
                }
                "map" => {
                    let s = msgs::OccupancyGrid::decode(data).map_err(bad)?;
                    trace.map =
                        Some(bvip_grid::message::from_message(&s).map_err(|e| err(e.to_string()))?);
                }
                "goal" => {
                    let s = msgs::Goal::decode(data).map_err(bad)?;
                    trace.goal_m = s.position.map(|p| (p.x, p.y));
                }
                _ => {}
            }
        }
        if trace.robot.is_empty() {
            return Err(err(
                "no sim/truth/robot in the recording: the figures are of simulated runs".into(),
            ));
        }
        Ok(trace)
    }

    /// Distance between robot and person over time, m: each person sample against the robot's
    /// latest at or before it.
    fn distance(&self) -> Vec<(f64, f64)> {
        let mut k = 0;
        self.person
            .iter()
            .filter_map(|&(t, x, y, _)| {
                while k + 1 < self.robot.len() && self.robot[k + 1].0 <= t {
                    k += 1;
                }
                let r = self.robot.get(k)?;
                Some((t, (x - r.1).hypot(y - r.2)))
            })
            .collect()
    }

    fn t_max(&self) -> f64 {
        self.robot.last().map_or(1.0, |r| r.0).max(1.0)
    }
}

fn err_at(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> PlotError + '_ {
    move |e| PlotError {
        file: path.display().to_string(),
        detail: e.to_string(),
    }
}

const ROBOT: RGBColor = RGBColor(0, 114, 178);
const PERSON: RGBColor = RGBColor(213, 94, 0);

/// A line series `label` in `colour` on `chart`.
macro_rules! line {
    ($chart:expr, $points:expr, $colour:expr, $label:expr, $err:expr) => {{
        let c = $colour;
        $chart
            .draw_series(LineSeries::new($points, c.stroke_width(2)))
            .map_err(|e| $err(&e))?
            .label($label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }};
}

/// The Fig. 5 panel of the run.
pub fn fig5(trace: &RunTrace, path: &Path, title: &str) -> Result<(), PlotError> {
    register_font();
    let err = err_at(path);
    let root = BitMapBackend::new(path, FIG5_SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let distance = trace.distance();
    let y_max = trace
        .robot
        .iter()
        .map(|r| r.3)
        .chain(trace.person.iter().map(|p| p.3))
        .chain(distance.iter().map(|d| d.1))
        .fold(1.0, f64::max)
        * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(34)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..trace.t_max(), 0.0..y_max)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("speed (m/s), distance (m)")
        .draw()
        .map_err(|e| err(&e))?;
    line!(
        chart,
        trace.robot.iter().map(|r| (r.0, r.3)),
        ROBOT,
        "robot speed",
        err
    );
    line!(
        chart,
        trace.person.iter().map(|p| (p.0, p.3)),
        PERSON,
        "person speed",
        err
    );
    if let Some(v) = trace.comfortable_mps {
        line!(
            chart,
            [(0.0, v), (trace.t_max(), v)],
            RGBColor(230, 159, 0),
            "person's comfortable speed",
            err
        );
    }
    line!(
        chart,
        distance.iter().copied(),
        BLACK,
        "robot-person distance",
        err
    );
    legend(&mut chart, SeriesLabelPosition::LowerRight).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}

/// Two panels one above the other, sharing the time axis: `(title, y label, series)` each.
type Stacked<'a> = [(&'a str, &'a str, Vec<(&'a str, RGBColor, Vec<(f64, f64)>)>); 2];

/// How a panel's series are drawn.
#[derive(Clone, Copy)]
enum Style {
    /// Lines: a signal sampled steadily.
    Lines,
    /// Dots: one value per event (a command's latency, a period's time).
    Dots,
}

fn stacked(
    path: &Path,
    size: (u32, u32),
    t_max: f64,
    style: Style,
    panels: Stacked,
) -> Result<(), PlotError> {
    register_font();
    let err = err_at(path);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let areas = root.split_evenly((2, 1));
    for (area, (title, y_desc, series)) in areas.iter().zip(panels) {
        let y_max = series
            .iter()
            .flat_map(|s| s.2.iter().map(|p| p.1))
            .filter(|v| v.is_finite())
            .fold(1e-3, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_max, 0.0..y_max)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(y_desc)
            .draw()
            .map_err(|e| err(&e))?;
        for (label, colour, points) in series {
            let points = points.into_iter().filter(|p| p.1.is_finite());
            match style {
                Style::Lines => line!(chart, points, colour, label, err),
                Style::Dots => {
                    chart
                        .draw_series(points.map(|p| Circle::new(p, 1, colour.filled())))
                        .map_err(|e| err(&e))?
                        .label(label)
                        .legend(move |(x, y)| Circle::new((x + 9, y), 3, colour.filled()));
                }
            }
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))
}

/// The leash's measured tension and its length over time.
pub fn leash(trace: &RunTrace, path: &Path) -> Result<(), PlotError> {
    stacked(
        path,
        LEASH_SIZE,
        trace.t_max(),
        Style::Lines,
        [
            (
                "leash tension (measured)",
                "tension (N)",
                vec![(
                    "tension",
                    ROBOT,
                    trace.leash.iter().map(|l| (l.0, l.1)).collect(),
                )],
            ),
            (
                "leash length",
                "length (m)",
                vec![(
                    "length",
                    PERSON,
                    trace.leash.iter().map(|l| (l.0, l.2)).collect(),
                )],
            ),
        ],
    )
}

/// The control latency of each accepted command and the MPC's period (and its preparation).
pub fn timing(trace: &RunTrace, path: &Path) -> Result<(), PlotError> {
    stacked(
        path,
        TIMING_SIZE,
        trace.t_max(),
        Style::Dots,
        [
            (
                "control latency (sensor sample to command at the gateway)",
                "latency (ms)",
                vec![("latency", ROBOT, trace.latency_ms.clone())],
            ),
            (
                "MPC period",
                "time (ms)",
                vec![
                    (
                        "period",
                        PERSON,
                        trace.mpc_ms.iter().map(|m| (m.0, m.1)).collect(),
                    ),
                    (
                        "its preparation, made a period ahead",
                        RGBColor(0, 158, 115),
                        trace
                            .mpc_ms
                            .iter()
                            .filter(|m| m.2 > 0.0)
                            .map(|m| (m.0, m.2))
                            .collect(),
                    ),
                ],
            ),
        ],
    )
}

/// The robot's and the person's paths over the map (or over the paths' own extent without one).
pub fn paths(trace: &RunTrace, path: &Path, title: &str) -> Result<(), PlotError> {
    register_font();
    let err = err_at(path);
    let points = trace
        .robot
        .iter()
        .map(|r| (r.1, r.2))
        .chain(trace.person.iter().map(|p| (p.1, p.2)));
    let (xs, ys) = match &trace.map {
        Some(grid) => map_extent(grid),
        None => {
            let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
            for (x, y) in points {
                lo = (lo.0.min(x), lo.1.min(y));
                hi = (hi.0.max(x), hi.1.max(y));
            }
            (lo.0 - 1.0..hi.0 + 1.0, lo.1 - 1.0..hi.1 + 1.0)
        }
    };
    let root = BitMapBackend::new(path, map_size(PATHS_WIDTH, &xs, &ys)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = map_chart(&root, title, xs, ys).map_err(|e| err(&e))?;
    if let Some(grid) = &trace.map {
        draw_walls(&mut chart, grid).map_err(|e| err(&e))?;
    }
    line!(
        chart,
        trace.robot.iter().map(|r| (r.1, r.2)),
        ROBOT,
        "robot",
        err
    );
    line!(
        chart,
        trace.person.iter().map(|p| (p.1, p.2)),
        PERSON,
        "person",
        err
    );
    if let Some(goal) = trace.goal_m {
        chart
            .draw_series(std::iter::once(Circle::new(goal, 6, RED.filled())))
            .map_err(|e| err(&e))?;
    }
    legend(&mut chart, SeriesLabelPosition::UpperLeft).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}

/// Draws every figure of the recording at `recording` into `out` (made if missing); the files written.
pub fn plot_run(recording: &Path, out: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let trace = RunTrace::read(recording)?;
    std::fs::create_dir_all(out).map_err(|e| PlotError {
        file: out.display().to_string(),
        detail: e.to_string(),
    })?;
    let name = recording
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let files = [
        out.join("fig5.png"),
        out.join("leash.png"),
        out.join("timing.png"),
        out.join("paths.png"),
    ];
    fig5(&trace, &files[0], &format!("{name} (simulated)"))?;
    leash(&trace, &files[1])?;
    timing(&trace, &files[2])?;
    paths(
        &trace,
        &files[3],
        &format!("{name}: the walked paths (simulated)"),
    )?;
    Ok(files.to_vec())
}
