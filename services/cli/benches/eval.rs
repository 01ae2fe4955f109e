//! `cargo bench --bench eval`: how fast `bvip eval` walks, in simulated seconds per wall second: one
//! walk alone, and a grid of walks on every core of this machine, for the MPC (`adaptive`) and, as the
//! peer in the same run, the model-free follower (`fixed-tension`), whose cost is the rest of the loop
//! (simulation, gateway, locator, planner). All numbers are of simulated walks.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use bvip_bench::Report;
use bvip_cli::eval::{self, Condition, Group, Planned, routes};

fn models() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../onnx/models"))
}

/// Simulated seconds per wall second of `plan` on `jobs` threads.
fn rate(plan: &[Planned], jobs: usize) -> (f64, f64, f64) {
    let started = Instant::now();
    let walks = eval::run_all(plan, &models(), jobs, &|_| {});
    let wall_s = started.elapsed().as_secs_f64();
    let simulated_s: f64 = walks
        .iter()
        .map(|w| match &w.result {
            Ok((row, _)) => row.simulated_s,
            Err(e) => panic!("a walk failed: {e}"),
        })
        .sum();
    (simulated_s / wall_s, simulated_s, wall_s)
}

fn main() {
    let route = Arc::new(routes::straight().expect("the straight hall"));
    let people = eval::slow_middle_fast(&Group::HeldOut.people());
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut report = Report::new("eval");
    report.set("cores", jobs as u64);
    let mut rates = Vec::new();
    for condition in [Condition::Adaptive, Condition::FixedTension] {
        let plan: Vec<Planned> = people
            .iter()
            .map(|p| Planned {
                condition,
                group: Group::HeldOut,
                person: p.clone(),
                route: route.clone(),
                seed: 1,
            })
            .collect();
        // One walk alone: the middle person.
        let (one, sim_one, wall_one) = rate(&plan[1..2], 1);
        // The three on every core (each thread walks on its own).
        let (grid, sim_grid, wall_grid) = rate(&plan, jobs);
        let name = condition.name().replace('-', "_");
        println!(
            "eval {}: one walk {one:.1} simulated s per wall s ({sim_one:.0} s in {wall_one:.1} s); \
             {} walks on {jobs} threads {grid:.1} ({sim_grid:.0} s in {wall_grid:.1} s)",
            condition.name(),
            plan.len()
        );
        report.set(&format!("{name}_one_walk_sim_s_per_wall_s"), one);
        report.set(&format!("{name}_grid_sim_s_per_wall_s"), grid);
        report.set(&format!("{name}_grid_walks"), plan.len() as u64);
        rates.push(one);
    }
    // The MPC's share of the loop's cost: how many times faster the follower walks.
    let ratio = rates[1] / rates[0];
    println!("eval: the follower walks {ratio:.1}x faster than the MPC (one walk each, same run)");
    report.set("follower_over_adaptive_one_walk", ratio);
    match report.write() {
        Ok(path) => println!("wrote {}", path.display()),
        Err(e) => eprintln!("eval bench: {e}"),
    }
}
