//! Dijkstra against the MovingAI benchmark's optimal lengths on every shared map.

use bvip_planner::{run_scenarios, scen};

#[test]
fn dijkstra_matches_the_optimal_lengths() {
    let Some(data) = bvip_bench::shared_data_or_skip("dijkstra_matches_the_optimal_lengths") else {
        return;
    };
    let dir = data.join("maps/movingai");
    // Every scenario of the small maps; a deterministic sample of the 512 x 512 ones keeps the test short
    // (`bvip plan scen` runs them all).
    for (name, every) in [
        ("arena.map", 1),
        ("arena2.map", 1),
        ("8room_000.map", 10),
        ("maze512-1-0.map", 40),
    ] {
        let grid = bvip_grid::movingai::load(&dir.join(name)).unwrap();
        let scenarios = scen::load(&dir.join(format!("{name}.scen"))).unwrap();
        assert!(!scenarios.is_empty(), "{name}");
        let reports = run_scenarios(&grid, &scenarios, every);
        let solved: usize = reports.iter().map(|r| r.solved).sum();
        let mismatches: usize = reports.iter().map(|r| r.mismatches).sum();
        eprintln!("{name}: {solved} scenarios, {mismatches} mismatches");
        assert_eq!(mismatches, 0, "{name}: {reports:?}");
    }
}
