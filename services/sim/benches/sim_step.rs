//! `cargo bench --bench sim_step`: cost of one simulated step (robot + leash + person, 50 Hz) with the
//! default sensors, LiDAR included (10 Hz, 360 beams), on the Willow Garage map (or, when the shared data
//! is missing, a generated 20 m x 10 m room); printed as a real-time factor. In the same run, the step
//! without sensors is measured as the peer, and the ratio printed. All numbers are of the simulation.

use std::sync::Arc;
use std::time::Instant;

use bvip_bench::{Report, summarize};
use bvip_grid::{FREE, Grid, OCCUPIED, Origin};
use bvip_sim::{LeashTarget, Pose, SimParams, Twist, World};

const STEPS: usize = 50_000;
const ROUNDS: usize = 5;

fn map() -> (Arc<Grid>, Pose, (f64, f64), &'static str) {
    if let Some(data) = bvip_bench::shared_data_dir() {
        let path = data.join("maps/ros/willow_garage/willow-2010-02-18-0.10.yaml");
        match bvip_grid::ros::load(&path) {
            Ok(grid) => {
                // The first spot (on a 0.5 m lattice) with 1.6 m free all round: the robot circles
                // there (radius 1.25 m) with the person behind it.
                let (w, h) = (grid.width() as f64 * 0.1, grid.height() as f64 * 0.1);
                let spot = (0..(w * 2.0) as usize)
                    .flat_map(|i| {
                        (0..(h * 2.0) as usize).map(move |j| (i as f64 * 0.5, j as f64 * 0.5))
                    })
                    .find(|&(x, y)| grid.disc_is_free(x, y, 1.6));
                if let Some((x, y)) = spot {
                    return (
                        Arc::new(grid),
                        Pose { x, y, yaw: 0.0 },
                        (x - 1.4, y),
                        "willow_garage",
                    );
                }
            }
            Err(e) => eprintln!("sim_step: {e}"),
        }
    }
    eprintln!("sim_step: ../shared/data missing or no free start found; using a generated room");
    let mut g = Grid::filled(400, 200, 0.05, Origin::default(), FREE).unwrap();
    for c in 0..400 {
        g.set(c, 0, OCCUPIED);
        g.set(c, 199, OCCUPIED);
    }
    (
        Arc::new(g),
        Pose {
            x: 3.0,
            y: 5.0,
            yaw: 0.0,
        },
        (1.6, 5.0),
        "generated_room",
    )
}

/// Nanoseconds per step over `STEPS` steps, circling so the robot stays on free space.
fn measure(grid: &Arc<Grid>, start: Pose, person: (f64, f64), with_sensors: bool) -> f64 {
    let mut w = World::new(SimParams::default(), grid.clone(), start, Some(person)).unwrap();
    let cmd = Twist {
        vx: 0.5,
        vy: 0.0,
        wz: 0.4,
    };
    let leash = LeashTarget {
        tension_n: 6.0,
        length_m: 0.0,
    };
    let t0 = Instant::now();
    let mut sink = 0.0;
    for _ in 0..STEPS {
        let t = w.step(cmd, leash);
        sink += t.tension_n;
        if with_sensors && let Some(f) = w.sense() {
            sink += f.leash.tension_n + f.scan.map_or(0.0, |s| s.ranges_m[0] as f64);
        }
    }
    std::hint::black_box(sink);
    t0.elapsed().as_nanos() as f64 / STEPS as f64
}

fn main() {
    let (grid, start, person, which) = map();
    let step_s = SimParams::default().step_s;
    let (mut full, mut bare) = (Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        full.push(measure(&grid, start, person, true));
        bare.push(measure(&grid, start, person, false));
    }
    let f = summarize(&full).unwrap();
    let b = summarize(&bare).unwrap();
    let realtime = step_s * 1e9 / f.p50;
    println!(
        "sim_step on {which} ({} x {} cells), {STEPS} steps x {ROUNDS} rounds, simulated:",
        grid.width(),
        grid.height()
    );
    println!(
        "  step + sensors (LiDAR 10 Hz, 360 beams): p50 {:.2} µs/step  -> {realtime:.0}x faster than real time (target ≥ 500x)",
        f.p50 / 1e3
    );
    println!(
        "  step alone (peer):                       p50 {:.2} µs/step  -> ratio with sensors / without {:.2}",
        b.p50 / 1e3,
        f.p50 / b.p50
    );
    let mut report = Report::new("sim_step");
    report.set("map", which);
    report.set("step_with_sensors_us_p50", f.p50 / 1e3);
    report.set("step_with_sensors_us_max", f.max / 1e3);
    report.set("step_alone_us_p50", b.p50 / 1e3);
    report.set("ratio_sensors_over_alone", f.p50 / b.p50);
    report.set("realtime_factor", realtime);
    report.set("target_met", realtime >= 500.0);
    println!("wrote {}", report.write().expect("report").display());
}
