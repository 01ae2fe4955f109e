//! `cargo bench --bench map_load`: loading and inflating the largest shared map (target < 50 ms), with a
//! naive inflation (stamping a disc around every obstacle cell) as the peer in the same run.

use std::time::Instant;

use bvip_bench::{Report, summarize};
use bvip_grid::{Grid, OCCUPIED, inflate, movingai, ros};

const ROUNDS: usize = 20;
/// Robot inflation radius, m (the simulator's Go1-class robot radius).
const RADIUS_M: f64 = 0.30;

/// The peer: for every impassable cell, mark every cell whose centre is within the radius.
fn naive_inflate(grid: &Grid, radius_m: f64) -> Grid {
    let mut out = grid.clone();
    let r = (radius_m / grid.resolution_m() + 1e-9).floor() as i64;
    let r2 = (radius_m / grid.resolution_m()).powi(2);
    for row in 0..grid.height() as i64 {
        for col in 0..grid.width() as i64 {
            if grid.is_passable(col, row) {
                continue;
            }
            for dr in -r..=r {
                for dc in -r..=r {
                    if ((dr * dr + dc * dc) as f64) <= r2 + 1e-9
                        && out.is_passable(col + dc, row + dr)
                    {
                        out.set(col + dc, row + dr, OCCUPIED);
                    }
                }
            }
        }
    }
    out
}

fn main() {
    let Some(data) = bvip_bench::shared_data_dir() else {
        eprintln!("map_load: ../shared/data is missing; nothing to measure");
        std::process::exit(1);
    };
    let mut maps: Vec<(String, std::path::PathBuf)> = Vec::new();
    for entry in std::fs::read_dir(data.join("maps/ros"))
        .expect("maps/ros")
        .flatten()
    {
        for f in std::fs::read_dir(entry.path())
            .expect("a map folder")
            .flatten()
        {
            if f.path().extension().is_some_and(|e| e == "yaml") {
                maps.push((f.file_name().to_string_lossy().into_owned(), f.path()));
            }
        }
    }
    for f in std::fs::read_dir(data.join("maps/movingai"))
        .expect("maps/movingai")
        .flatten()
    {
        if f.path().extension().is_some_and(|e| e == "map") {
            maps.push((f.file_name().to_string_lossy().into_owned(), f.path()));
        }
    }
    let load = |p: &std::path::Path| -> Grid {
        if p.extension().is_some_and(|e| e == "yaml") {
            ros::load(p)
        } else {
            movingai::load(p)
        }
        .expect("a shared map loads")
    };
    let (name, path) = maps
        .iter()
        .max_by_key(|(_, p)| {
            let g = load(p);
            g.width() * g.height()
        })
        .expect("at least one map")
        .clone();
    let mut ours = Vec::new();
    let mut peer = Vec::new();
    let mut load_only = Vec::new();
    for _ in 0..ROUNDS {
        let t = Instant::now();
        let grid = load(&path);
        load_only.push(t.elapsed().as_secs_f64() * 1e3);
        let inflated = inflate::inflate(&grid, RADIUS_M);
        ours.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let naive = naive_inflate(&grid, RADIUS_M);
        peer.push(t.elapsed().as_secs_f64() * 1e3);
        let differing: Vec<usize> = (0..naive.cells().len())
            .filter(|&i| naive.cells()[i] != inflated.grid.cells()[i])
            .collect();
        assert!(
            differing.is_empty(),
            "the peer and ours differ in {} cells, first {:?}: naive {} ours {} clearance {}",
            differing.len(),
            differing.first(),
            naive.cells()[differing[0]],
            inflated.grid.cells()[differing[0]],
            inflated.clearance_m[differing[0]]
        );
    }
    let (o, p, l) = (
        summarize(&ours).unwrap(),
        summarize(&peer).unwrap(),
        summarize(&load_only).unwrap(),
    );
    let grid = load(&path);
    println!(
        "map_load: largest shared map {name} ({} x {} cells, {} m), inflation {RADIUS_M} m, {ROUNDS} rounds:",
        grid.width(),
        grid.height(),
        grid.resolution_m()
    );
    println!("  load:                      p50 {:.2} ms", l.p50);
    println!(
        "  load + distance transform + inflation: p50 {:.2} ms, max {:.2} ms (target < 50 ms)",
        o.p50, o.max
    );
    println!(
        "  peer, naive disc stamping (inflation only): p50 {:.2} ms -> ratio peer / ours {:.2}",
        p.p50,
        p.p50 / o.p50
    );
    let mut r = Report::new("map_load");
    r.set("map", name);
    r.set("cells", (grid.width() * grid.height()) as u64);
    r.set_summary("load_ms", &l);
    r.set_summary("load_inflate_ms", &o);
    r.set_summary("naive_inflate_ms", &p);
    r.set("ratio_naive_over_ours", p.p50 / o.p50);
    r.set("target_met", o.p50 < 50.0);
    println!("wrote {}", r.write().expect("report").display());
}
