//! The analytical path on every shared map: 100 random start/goal pairs each, collision-free on the
//! inflated grid and at most 1 % longer than the raw Dijkstra path.

use bvip_planner::plan::{GlobalPlanner, PlanError, PlanParams, spline_is_clear};

/// Seeded xorshift, so the pairs are the same in every run.
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 % n as u64) as usize
    }
}

#[test]
fn spline_paths_are_clear_and_short_on_every_shared_map() {
    let Some(data) = bvip_bench::shared_data_or_skip("spline_paths_are_clear_and_short") else {
        return;
    };
    let maps = [
        ("maps/ros/willow_garage/willow-2010-02-18-0.10.yaml", 0.3),
        ("maps/ros/nav2_tb3_sandbox/tb3_sandbox.yaml", 0.2),
        ("maps/ros/nav2_depot/depot.yaml", 0.3),
        // MovingAI maps as the benchmark defines them: the raw grid (its doors are one or two cells wide).
        ("maps/movingai/arena.map", 0.0),
        ("maps/movingai/arena2.map", 0.0),
        ("maps/movingai/8room_000.map", 0.0),
        ("maps/movingai/maze512-1-0.map", 0.0),
    ];
    for (file, radius_m) in maps {
        let grid = bvip_grid::load(&data.join(file)).unwrap();
        let params = PlanParams {
            radius_m,
            clearance_weight: 0.0,
            clearance_cost_radius_m: 1.0,
            knot_spacing_m: 10.0 * grid.resolution_m(),
        };
        let mut planner = GlobalPlanner::new(&grid, &params);
        let free: Vec<(f64, f64)> = {
            let g = planner.inflated();
            (0..g.height() as i64)
                .flat_map(|r| (0..g.width() as i64).map(move |c| (c, r)))
                .filter(|&(c, r)| g.is_passable(c, r))
                .map(|(c, r)| g.cell_center(c, r))
                .collect()
        };
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let (mut planned, mut attempts, mut ratios) = (0, 0, Vec::new());
        let (mut reinserted, mut straightened, mut polylines) = (0, 0, 0);
        while planned < 100 {
            attempts += 1;
            assert!(attempts < 2000, "{file}: too few connected pairs");
            let (a, b) = (free[rng.below(free.len())], free[rng.below(free.len())]);
            let plan = match planner.plan(a, b) {
                Ok(p) => p,
                // Pairs in different components (or the same cell) are skipped.
                Err(PlanError::Unreachable(..) | PlanError::AtGoal(..)) => continue,
                Err(e) => panic!("{file}: {e}"),
            };
            planned += 1;
            assert!(
                spline_is_clear(planner.inflated(), &plan.spline),
                "{file}: the spline from {a:?} to {b:?} clips the inflated grid"
            );
            let ratio = plan.length_m() / plan.raw_length_m;
            assert!(
                ratio <= 1.01,
                "{file}: {a:?} -> {b:?}: spline {:.3} m vs raw {:.3} m",
                plan.length_m(),
                plan.raw_length_m
            );
            ratios.push(ratio);
            reinserted += plan.reinserted;
            straightened += plan.straightened;
            polylines += usize::from(plan.polyline);
        }
        ratios.sort_by(f64::total_cmp);
        eprintln!(
            "{file}: 100 plans, spline/raw length median {:.4}, max {:.4}; {reinserted} cells reinserted, \
             {straightened} pieces straightened, {polylines} polyline fallbacks",
            ratios[50], ratios[99]
        );
    }
}
