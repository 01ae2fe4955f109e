//! `cargo bench --bench planner`: our Dijkstra against the `pathfinding` crate's on the same grids and
//! queries in the same run — the 512 x 512 MovingAI maps (their longest scenarios) and the Willow Garage
//! map inflated by the robot radius — with the ratio printed.

use std::time::Instant;

use bvip_bench::{Report, summarize};
use bvip_grid::Grid;
use bvip_planner::dijkstra::Dijkstra;
use bvip_planner::plan::GlobalPlanner;
use bvip_planner::scen;

/// Fixed-point octile costs for `pathfinding`, whose costs must be integers.
const STRAIGHT: u64 = 1_000_000;
const DIAGONAL: u64 = 1_414_214;

fn pathfinding_length(
    passable: &[bool],
    w: usize,
    h: usize,
    start: (i64, i64),
    goal: (i64, i64),
) -> Option<f64> {
    let free = |c: i64, r: i64| {
        c >= 0
            && r >= 0
            && (c as usize) < w
            && (r as usize) < h
            && passable[r as usize * w + c as usize]
    };
    let successors = |&(c, r): &(i64, i64)| {
        let mut out = Vec::with_capacity(8);
        for (dc, dr) in [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ] {
            let (nc, nr) = (c + dc, r + dr);
            if !free(nc, nr) || (dc != 0 && dr != 0 && !(free(c + dc, r) && free(c, r + dr))) {
                continue;
            }
            out.push((
                (nc, nr),
                if dc != 0 && dr != 0 {
                    DIAGONAL
                } else {
                    STRAIGHT
                },
            ));
        }
        out
    };
    pathfinding::prelude::dijkstra(&start, successors, |&p| p == goal)
        .map(|(_, cost)| cost as f64 / STRAIGHT as f64)
}

struct Case {
    name: String,
    grid: Grid,
    queries: Vec<((i64, i64), (i64, i64))>,
}

fn movingai_case(data: &std::path::Path, name: &str, count: usize) -> Case {
    let dir = data.join("maps/movingai");
    let grid = bvip_grid::movingai::load(&dir.join(name)).expect("map");
    let mut scenarios = scen::load(&dir.join(format!("{name}.scen"))).expect("scen");
    // The longest problems, where search cost matters.
    scenarios.sort_by(|a, b| b.optimal.total_cmp(&a.optimal));
    let h = grid.height();
    let queries = scenarios
        .iter()
        .take(count)
        .map(|s| {
            (
                bvip_grid::movingai::to_grid_cell(h, s.start.0, s.start.1),
                bvip_grid::movingai::to_grid_cell(h, s.goal.0, s.goal.1),
            )
        })
        .collect();
    Case {
        name: name.to_owned(),
        grid,
        queries,
    }
}

fn willow_case(data: &std::path::Path, count: usize) -> Case {
    let raw =
        bvip_grid::ros::load(&data.join("maps/ros/willow_garage/willow-2010-02-18-0.10.yaml"))
            .expect("willow");
    let grid = bvip_grid::inflate::inflate(&raw, 0.30).grid;
    let free: Vec<(i64, i64)> = (0..grid.cells().len())
        .filter(|&i| Grid::is_passable_value(grid.cells()[i]))
        .map(|i| ((i % grid.width()) as i64, (i / grid.width()) as i64))
        .collect();
    // Seeded pairs of free cells; pairs in different components are skipped by both searches alike.
    let mut seed = 7u64;
    let mut pick = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        free[(seed >> 33) as usize % free.len()]
    };
    let mut search = Dijkstra::new(&grid);
    let mut queries = Vec::new();
    while queries.len() < count {
        let (a, b) = (pick(), pick());
        if search.search(a, b).is_ok() {
            queries.push((a, b));
        }
    }
    Case {
        name: "willow_garage (inflated 0.3 m)".into(),
        grid,
        queries,
    }
}

fn main() {
    let Some(data) = bvip_bench::shared_data_dir() else {
        eprintln!("planner: ../shared/data is missing; nothing to measure");
        std::process::exit(1);
    };
    let cases = [
        movingai_case(&data, "maze512-1-0.map", 40),
        movingai_case(&data, "8room_000.map", 40),
        willow_case(&data, 40),
    ];
    let mut report = Report::new("planner");
    println!("planner: Dijkstra, ours vs the pathfinding crate, same queries, same run:");
    for case in &cases {
        let (w, h) = (case.grid.width(), case.grid.height());
        let passable: Vec<bool> = case
            .grid
            .cells()
            .iter()
            .map(|&v| Grid::is_passable_value(v))
            .collect();
        let mut ours = Dijkstra::new(&case.grid);
        let (mut t_ours, mut t_peer) = (Vec::new(), Vec::new());
        for &(a, b) in &case.queries {
            let t = Instant::now();
            let mine = ours.search(a, b).ok().map(|p| p.length_cells);
            t_ours.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let theirs = pathfinding_length(&passable, w, h, a, b);
            t_peer.push(t.elapsed().as_secs_f64() * 1e3);
            match (mine, theirs) {
                (Some(x), Some(y)) => assert!(
                    (x - y).abs() <= 1e-5 * x.max(1.0),
                    "{}: {x} vs {y}",
                    case.name
                ),
                (None, None) => {}
                other => panic!("{}: {other:?}", case.name),
            }
        }
        let (o, p) = (summarize(&t_ours).unwrap(), summarize(&t_peer).unwrap());
        let ratio = t_peer.iter().sum::<f64>() / t_ours.iter().sum::<f64>();
        println!(
            "  {:<32} {} queries: ours p50 {:.2} ms p99 {:.2} ms | pathfinding p50 {:.2} ms p99 {:.2} ms | pathfinding / ours {:.2}x",
            case.name,
            case.queries.len(),
            o.p50,
            o.p99,
            p.p50,
            p.p99,
            ratio
        );
        let key = case
            .name
            .split([' ', '.'])
            .next()
            .unwrap_or("case")
            .replace('-', "_");
        report.set_summary(&format!("{key}_ours_ms"), &o);
        report.set_summary(&format!("{key}_pathfinding_ms"), &p);
        report.set(&format!("{key}_ratio"), ratio);
    }
    full_plan_on_willow(&data, &cases[2], &mut report);
    println!("wrote {}", report.write().expect("report").display());
}

/// Plan + smooth + spline (the whole analytical path) on Willow Garage, the same queries as above.
fn full_plan_on_willow(data: &std::path::Path, case: &Case, report: &mut Report) {
    let raw = bvip_grid::load(&data.join("maps/ros/willow_garage/willow-2010-02-18-0.10.yaml"))
        .expect("willow garage");
    let params = bvip_planner::Config::default().plan_params();
    let mut planner = GlobalPlanner::new(&raw, &params);
    let (mut total, mut dijkstra, mut rest, mut ratio) = (vec![], vec![], vec![], vec![]);
    // The least clearance along each path, against the least along its grid path (what the
    // clearance-weighted Dijkstra kept, up to the cost radius): how much the smoothing gave away.
    let mut least_clearance = vec![];
    let least_along = |planner: &GlobalPlanner, points: &mut dyn Iterator<Item = (f64, f64)>| {
        points
            .filter_map(|(x, y)| planner.clearance_at(x, y))
            .fold(f64::INFINITY, f64::min)
    };
    for &(a, b) in &case.queries {
        let (pa, pb) = (raw.cell_center(a.0, a.1), raw.cell_center(b.0, b.1));
        let t = Instant::now();
        let plan = planner
            .plan(pa, pb)
            .expect("the Dijkstra queries are connected");
        total.push(t.elapsed().as_secs_f64() * 1e3);
        dijkstra.push(plan.times.dijkstra_ms);
        rest.push(plan.times.smooth_ms + plan.times.spline_ms);
        ratio.push(plan.length_m() / plan.raw_length_m);
        let path = least_along(&planner, &mut plan.samples(0.05).iter().map(|p| (p.x, p.y)));
        let cells = least_along(
            &planner,
            &mut plan.cells.iter().map(|&(c, r)| raw.cell_center(c, r)),
        );
        least_clearance.push(path / cells.min(params.clearance_cost_radius_m));
    }
    let (t, d, r, q, c) = (
        summarize(&total).unwrap(),
        summarize(&dijkstra).unwrap(),
        summarize(&rest).unwrap(),
        summarize(&ratio).unwrap(),
        summarize(&least_clearance).unwrap(),
    );
    let lowest = least_clearance
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    println!(
        "  willow_garage plan + smooth + spline ({} queries, robot radius {} m): p50 {:.2} ms p99 {:.2} ms \
         (Dijkstra p50 {:.2} ms, smoothing + spline p50 {:.2} ms); spline / raw length p50 {:.3}, max {:.3}; \
         least clearance along the spline / along the grid path (capped at the cost radius) p50 {:.3}, min {:.3}",
        case.queries.len(),
        params.radius_m,
        t.p50,
        t.p99,
        d.p50,
        r.p50,
        q.p50,
        q.max,
        c.p50,
        lowest
    );
    report.set_summary("willow_plan_ms", &t);
    report.set_summary("willow_plan_dijkstra_ms", &d);
    report.set_summary("willow_plan_smooth_spline_ms", &r);
    report.set_summary("willow_spline_over_raw", &q);
    report.set_summary("willow_least_clearance_over_grid_path", &c);
    report.set("willow_least_clearance_over_grid_path_min", lowest);
}
