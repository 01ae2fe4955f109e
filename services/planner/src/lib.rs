//! The planner service's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the bus.
//!
//! The paper's global path planning system, in the order data flows: [`dijkstra`] (8-connected octile
//! search without corner cutting, exact on the MovingAI benchmark) → [`smooth`] (LOPS and WRPS) →
//! [`spline`] (IPS, the analytical path) — chained with clearance checks by [`plan`] — and
//! [`waypoints`] (the speed-adaptive waypoint selector). [`scen`] reads MovingAI scenario files.

pub mod dijkstra;
pub mod plan;
pub mod scen;
pub mod smooth;
pub mod spline;

use serde::{Deserialize, Serialize};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "planner";

/// The `[planner]` table of the service's configuration file (`BVIP_PLANNER__*` in the environment).
/// Unknown keys are refused, so a misspelt setting is an error rather than silently ignored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {}

/// Result of running a scenario file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BucketReport {
    /// Bucket number.
    pub bucket: u32,
    /// Scenarios run.
    pub solved: usize,
    /// Lengths that differ from the optimum by more than the tolerance.
    pub mismatches: usize,
    /// Total search time, ms.
    pub time_ms: f64,
}

/// Runs `scenarios` on `grid` (a MovingAI map, raw: no inflation) and reports per bucket; `every` runs one
/// scenario in that many (1: all).
pub fn run_scenarios(
    grid: &bvip_grid::Grid,
    scenarios: &[scen::Scenario],
    every: usize,
) -> Vec<BucketReport> {
    let mut search = dijkstra::Dijkstra::new(grid);
    let mut reports: std::collections::BTreeMap<u32, BucketReport> = Default::default();
    for s in scenarios.iter().step_by(every.max(1)) {
        let to_cell = |(x, y): (i64, i64)| bvip_grid::movingai::to_grid_cell(grid.height(), x, y);
        let t = std::time::Instant::now();
        let found = search.search(to_cell(s.start), to_cell(s.goal));
        let elapsed = t.elapsed().as_secs_f64() * 1e3;
        let r = reports.entry(s.bucket).or_insert_with(|| BucketReport {
            bucket: s.bucket,
            ..Default::default()
        });
        r.solved += 1;
        r.time_ms += elapsed;
        let ok = found.is_ok_and(|p| (p.length_cells - s.optimal).abs() <= s.tolerance);
        if !ok {
            r.mismatches += 1;
        }
    }
    reports.into_values().collect()
}
