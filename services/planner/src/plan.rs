//! The global path planning pipeline: Dijkstra on the inflated grid → LOPS → WRPS → IPS spline, with
//! every spline piece checked against the inflated grid and dropped grid cells reinserted where a piece
//! clips an obstacle. The analytical path never enters an occupied or inflated cell.

use std::time::Instant;

use bvip_grid::inflate::{Inflated, inflate};
use bvip_grid::{Grid, line};

use crate::dijkstra::{Dijkstra, SearchError};
use crate::smooth::{KeepClearance, lops, wrps};
use crate::spline::{PathPoint, Spline};

/// Arc-length step of the clearance check, in cells: consecutive check points are joined by a supercover
/// line, and at a quarter cell the curve cannot leave that line's cells by more than a hair.
const CHECK_STEP_CELLS: f64 = 0.25;

/// Longest the spline may be against the grid path before the planner falls back to the polyline.
pub const MAX_STRETCH: f64 = 1.01;

/// Distance of the guard knots before and after each turn, in cells.
const CORNER_GUARD_CELLS: f64 = 2.0;

/// Why no path was planned. Positions are map-frame metres.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A coordinate is not finite.
    #[error("{what} ({x}, {y}) is not a finite position")]
    NotFinite {
        /// "start" or "goal".
        what: &'static str,
        /// x, m.
        x: f64,
        /// y, m.
        y: f64,
    },
    /// The start is off the map, or inside an obstacle with no free cell near it.
    #[error(
        "start ({0:.2}, {1:.2}) m is off the map or inside an obstacle (no free cell within {2:.2} m)"
    )]
    StartBlocked(f64, f64, f64),
    /// The goal is off the map, occupied or within the inflation radius of an obstacle.
    #[error(
        "goal ({0:.2}, {1:.2}) m is off the map, occupied or closer than {2:.2} m to an obstacle"
    )]
    GoalBlocked(f64, f64, f64),
    /// No path joins start and goal.
    #[error("goal ({2:.2}, {3:.2}) m is unreachable from ({0:.2}, {1:.2}) m")]
    Unreachable(f64, f64, f64, f64),
    /// Start and goal lie in the same cell: there is nothing to plan.
    #[error("start and goal are in the same cell ({0:.2}, {1:.2}) m")]
    AtGoal(f64, f64),
}

/// Time spent per stage, ms.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    /// Dijkstra.
    pub dijkstra_ms: f64,
    /// LOPS and WRPS.
    pub smooth_ms: f64,
    /// Spline, clearance checks and reinsertion.
    pub spline_ms: f64,
}

/// A planned path.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The Dijkstra cells (column, row).
    pub cells: Vec<(i64, i64)>,
    /// Length of the raw grid path, m (centre to centre).
    pub raw_length_m: f64,
    /// The analytical path, map frame, metres.
    pub spline: Spline,
    /// Cells expanded by Dijkstra.
    pub expanded: u64,
    /// Points left after LOPS and after WRPS.
    pub kept_after_lops: usize,
    /// Points left after WRPS (before reinsertion).
    pub kept_after_wrps: usize,
    /// Grid cells reinserted to keep the spline clear.
    pub reinserted: usize,
    /// Pieces made straight as a last resort.
    pub straightened: usize,
    /// True when no spline stayed clear within [`MAX_STRETCH`] of the grid path's length, and the path
    /// is the WRPS polyline (heading changes at its corners, curvature zero elsewhere).
    pub polyline: bool,
    /// Where the path starts: the start, or the nearest free cell's centre when the start lay within the
    /// inflation radius of an obstacle.
    pub start_m: (f64, f64),
    /// Per-stage times.
    pub times: StageTimes,
}

impl Plan {
    /// Length of the analytical path, m.
    pub fn length_m(&self) -> f64 {
        self.spline.length()
    }

    /// The path sampled every `step_m` (both ends included).
    pub fn samples(&self, step_m: f64) -> Vec<PathPoint> {
        self.spline.sample_range(0.0, self.spline.length(), step_m)
    }
}

/// The global planner over one map: the grid inflated by the robot radius and a reusable search.
pub struct GlobalPlanner {
    inflated: Inflated,
    search: Dijkstra,
    knot_spacing_m: f64,
    /// The most clearance a WRPS shortcut keeps, m: the clearance cost radius, 0 without that cost.
    shortcut_clearance_m: f64,
}

/// How the planner treats a map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanParams {
    /// Obstacles are inflated by this, m (the robot's radius).
    pub radius_m: f64,
    /// Weight of the clearance cost per cell entered (0: shortest paths).
    pub clearance_weight: f64,
    /// Clearance beyond which a cell costs nothing extra, m.
    pub clearance_cost_radius_m: f64,
    /// Most distance between spline knots along a straight shortcut, m.
    pub knot_spacing_m: f64,
}

impl GlobalPlanner {
    /// A planner on `grid` inflated by `params.radius_m`. With a clearance weight, entering a cell also
    /// costs that weight times its clearance cost (1 at the inflated edge, 0 beyond the cost radius), so
    /// paths keep a wider berth where they can.
    pub fn new(grid: &Grid, params: &PlanParams) -> Self {
        let inflated = inflate(grid, params.radius_m);
        let mut search = Dijkstra::new(&inflated.grid);
        if params.clearance_weight > 0.0 {
            let costs = (0..inflated.clearance_m.len())
                .map(|i| params.clearance_weight * inflated.cost(i, params.clearance_cost_radius_m))
                .collect();
            search = search.with_cell_costs(costs);
        }
        Self {
            inflated,
            search,
            knot_spacing_m: params.knot_spacing_m.max(grid.resolution_m()),
            shortcut_clearance_m: if params.clearance_weight > 0.0 {
                params.clearance_cost_radius_m
            } else {
                0.0
            },
        }
    }

    /// The inflated grid the planner works on.
    pub fn inflated(&self) -> &Grid {
        &self.inflated.grid
    }

    /// The inflation radius, m.
    pub fn radius_m(&self) -> f64 {
        self.inflated.radius_m
    }

    /// Clearance of the cell holding `(x_m, y_m)`: the distance from its centre to the nearest
    /// obstacle cell's centre, m; `None` off the map.
    pub fn clearance_at(&self, x_m: f64, y_m: f64) -> Option<f64> {
        let (c, r) = self.inflated.grid.cell_of(x_m, y_m);
        self.inflated.clearance_at(c, r)
    }

    /// Spline knots for the kept cell indices, and the kept segment each spline piece belongs to.
    fn knots(&self, cells: &[(i64, i64)], kept: &[usize]) -> (Vec<(f64, f64)>, Vec<usize>) {
        let grid = &self.inflated.grid;
        let centre = |c: (i64, i64)| grid.cell_center(c.0, c.1);
        // Knots: the kept cells' centres, plus points every `knot_spacing_m` along the straight
        // (line-of-sight) segments between them, so that the spline hugs the shortcut polyline
        // instead of swinging wide between far-apart turns, and a guard point `CORNER_GUARD_CELLS`
        // before and after every turn, so that it turns close to the corner and overshoots little.
        let mut knots = Vec::new();
        let mut segment_of_piece = Vec::new();
        let guard_m = CORNER_GUARD_CELLS * grid.resolution_m();
        let last = kept.len() - 1;
        for (j, w) in kept.windows(2).enumerate() {
            let (a, b) = (centre(cells[w[0]]), centre(cells[w[1]]));
            let length = (a.0 - b.0).hypot(a.1 - b.1);
            let n = (length / self.knot_spacing_m).ceil().max(1.0) as usize;
            let mut fractions: Vec<f64> = (0..n).map(|k| k as f64 / n as f64).collect();
            let g = guard_m / length;
            if g < 0.3 {
                if j > 0 {
                    fractions.push(g);
                }
                if j + 1 < last {
                    fractions.push(1.0 - g);
                }
            }
            fractions.sort_by(f64::total_cmp);
            fractions.dedup_by(|x, y| *x - *y < 0.5 * g.min(1.0 / n as f64));
            for f in fractions {
                knots.push((a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)));
                segment_of_piece.push(j);
            }
        }
        knots.push(centre(cells[*kept.last().expect("a path has cells")]));
        (knots, segment_of_piece)
    }

    /// Plans from `start_m` to `goal_m` (map frame, m).
    pub fn plan(&mut self, start_m: (f64, f64), goal_m: (f64, f64)) -> Result<Plan, PlanError> {
        for (what, p) in [("start", start_m), ("goal", goal_m)] {
            if !(p.0.is_finite() && p.1.is_finite()) {
                return Err(PlanError::NotFinite {
                    what,
                    x: p.0,
                    y: p.1,
                });
            }
        }
        let grid = &self.inflated.grid;
        let radius = self.inflated.radius_m;
        let goal = grid.cell_of(goal_m.0, goal_m.1);
        if !grid.is_passable(goal.0, goal.1) {
            return Err(PlanError::GoalBlocked(goal_m.0, goal_m.1, radius));
        }
        // A person or robot standing near a wall is inside the inflated band: start from the nearest free
        // cell within one radius and a cell.
        let snap_cells = (radius / grid.resolution_m()).ceil() as i64 + 1;
        let start = nearest_free(grid, grid.cell_of(start_m.0, start_m.1), snap_cells).ok_or(
            PlanError::StartBlocked(start_m.0, start_m.1, radius + grid.resolution_m()),
        )?;
        if start == goal {
            return Err(PlanError::AtGoal(goal_m.0, goal_m.1));
        }
        let t0 = Instant::now();
        let found = self.search.search(start, goal).map_err(|e| match e {
            SearchError::Unreachable(..) => {
                PlanError::Unreachable(start_m.0, start_m.1, goal_m.0, goal_m.1)
            }
            SearchError::StartBlocked(..) => PlanError::StartBlocked(start_m.0, start_m.1, radius),
            SearchError::GoalBlocked(..) => PlanError::GoalBlocked(goal_m.0, goal_m.1, radius),
        })?;
        let t1 = Instant::now();
        let grid = &self.inflated.grid;
        let cells = found.cells;
        let after_lops = lops(&cells);
        let kept_after_lops = after_lops.len();
        // Shortcuts keep the clearance the clearance cost bought the path (none without that cost).
        let keep = KeepClearance {
            inflated: &self.inflated,
            cap_m: self.shortcut_clearance_m,
        };
        let mut kept = wrps(grid, &cells, after_lops, Some(keep));
        let kept_after_wrps = kept.len();
        let t2 = Instant::now();
        let centre = |c: (i64, i64)| grid.cell_center(c.0, c.1);
        let (mut reinserted, mut straightened) = (0, 0);
        let wrps_kept = kept.clone();
        let mut spline = loop {
            let (knots, segment_of_piece) = self.knots(&cells, &kept);
            let mut spline = Spline::through(&knots).expect("distinct cell centres");
            let clipped: Vec<usize> = (0..spline.piece_count())
                .filter(|&i| !piece_is_clear(grid, &spline, i))
                .collect();
            if clipped.is_empty() {
                break spline;
            }
            let mut segments: Vec<usize> = clipped
                .iter()
                .map(|&i| segment_of_piece[i])
                .filter(|&j| kept[j + 1] - kept[j] > 1)
                .collect();
            segments.dedup();
            if segments.is_empty() {
                // Every clipping piece joins neighbouring cells: a straight step between two free,
                // 8-connected cells without a corner cut is clear.
                for &i in &clipped {
                    spline.straighten(i);
                    straightened += 1;
                }
                break spline;
            }
            for &j in segments.iter().rev() {
                kept.insert(j + 1, (kept[j] + kept[j + 1]) / 2);
                reinserted += 1;
            }
        };
        // In corridors too narrow for a curve (a one-cell maze), reinsertion can make the spline wind
        // longer than the grid path; then the path is the WRPS polyline itself, clear by line of sight
        // and never longer than the grid path.
        let polyline = spline.length() > MAX_STRETCH * found.length_cells * grid.resolution_m();
        if polyline {
            let (knots, _) = self.knots(&cells, &wrps_kept);
            spline = Spline::through(&knots).expect("distinct cell centres");
            for i in 0..spline.piece_count() {
                spline.straighten(i);
            }
        }
        let t3 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        Ok(Plan {
            raw_length_m: found.length_cells * grid.resolution_m(),
            start_m: centre(start),
            cells,
            spline,
            expanded: found.expanded,
            kept_after_lops,
            kept_after_wrps,
            reinserted,
            straightened,
            polyline,
            times: StageTimes {
                dijkstra_ms: ms(t0, t1),
                smooth_ms: ms(t1, t2),
                spline_ms: ms(t2, t3),
            },
        })
    }
}

/// The passable cell nearest to `cell` (by centre distance) within `max_cells`, `cell` itself first.
fn nearest_free(grid: &Grid, cell: (i64, i64), max_cells: i64) -> Option<(i64, i64)> {
    if grid.is_passable(cell.0, cell.1) {
        return Some(cell);
    }
    let mut best: Option<((i64, i64), i64)> = None;
    for dr in -max_cells..=max_cells {
        for dc in -max_cells..=max_cells {
            let d2 = dc * dc + dr * dr;
            let c = (cell.0 + dc, cell.1 + dr);
            if d2 <= max_cells * max_cells
                && grid.is_passable(c.0, c.1)
                && best.is_none_or(|(_, b)| d2 < b)
            {
                best = Some((c, d2));
            }
        }
    }
    best.map(|(c, _)| c)
}

/// True when spline piece `i` touches only passable cells of `grid`.
pub fn piece_is_clear(grid: &Grid, spline: &Spline, i: usize) -> bool {
    let (s0, s1) = spline.piece_range(i);
    let res = grid.resolution_m();
    let to_cells = |p: &PathPoint| {
        let (gx, gy) = grid.to_grid_frame(p.x, p.y);
        (gx / res, gy / res)
    };
    let points = spline.sample_range(s0, s1, CHECK_STEP_CELLS * res);
    points.windows(2).all(|w| {
        line::supercover(to_cells(&w[0]), to_cells(&w[1]), |c, r| {
            grid.is_passable(c, r)
        })
    })
}

/// True when the whole spline touches only passable cells of `grid`.
pub fn spline_is_clear(grid: &Grid, spline: &Spline) -> bool {
    (0..spline.piece_count()).all(|i| piece_is_clear(grid, spline, i))
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvip_grid::{FREE, OCCUPIED, Origin};

    fn room() -> Grid {
        // 10 m x 6 m at 0.1 m, a wall across the middle with a 1 m door near the top.
        let mut g = Grid::filled(100, 60, 0.1, Origin::default(), FREE).unwrap();
        for r in 0..45 {
            g.set(50, r, OCCUPIED);
            g.set(51, r, OCCUPIED);
        }
        g
    }

    fn params() -> PlanParams {
        PlanParams {
            radius_m: 0.3,
            clearance_weight: 0.0,
            clearance_cost_radius_m: 1.0,
            knot_spacing_m: 0.5,
        }
    }

    #[test]
    fn plans_through_the_door_clear_and_short() {
        let mut p = GlobalPlanner::new(&room(), &params());
        let plan = p.plan((1.0, 1.0), (9.0, 1.0)).unwrap();
        assert!(spline_is_clear(p.inflated(), &plan.spline));
        assert!(
            plan.length_m() <= plan.raw_length_m * 1.01,
            "{} vs {}",
            plan.length_m(),
            plan.raw_length_m
        );
        assert!(plan.kept_after_wrps < plan.kept_after_lops || plan.kept_after_lops <= 3);
        let end = plan.spline.sample(plan.length_m());
        assert!(
            (end.x - 9.05).abs() < 0.06 && (end.y - 1.05).abs() < 0.06,
            "{end:?}"
        );
        // The path goes through the door (above row 45 → y > 4.5 m at the wall).
        let at_wall = plan
            .samples(0.05)
            .into_iter()
            .find(|q| (q.x - 5.1).abs() < 0.05)
            .unwrap();
        assert!(at_wall.y > 4.5, "{at_wall:?}");
    }

    #[test]
    fn clear_errors_for_bad_requests() {
        let mut p = GlobalPlanner::new(&room(), &params());
        assert!(matches!(
            p.plan((1.0, 1.0), (5.05, 1.0)),
            Err(PlanError::GoalBlocked(..))
        ));
        assert!(matches!(
            p.plan((1.0, 1.0), (50.0, 1.0)),
            Err(PlanError::GoalBlocked(..))
        ));
        assert!(matches!(
            p.plan((f64::NAN, 1.0), (2.0, 1.0)),
            Err(PlanError::NotFinite { .. })
        ));
        assert!(matches!(
            p.plan((1.0, 1.0), (1.02, 1.03)),
            Err(PlanError::AtGoal(..))
        ));
        // Near a wall (inside the inflation band) the start snaps to the nearest free cell.
        let plan = p.plan((4.85, 1.0), (1.0, 1.0)).unwrap();
        assert!(plan.start_m.0 < 4.75, "{:?}", plan.start_m);
        // A closed room: unreachable, with both positions in the message.
        let mut g = room();
        for r in 45..60 {
            g.set(50, r, OCCUPIED);
        }
        let mut p = GlobalPlanner::new(&g, &params());
        let e = p.plan((1.0, 1.0), (9.0, 1.0)).unwrap_err();
        assert!(matches!(e, PlanError::Unreachable(..)));
        assert!(e.to_string().contains("(9.00, 1.00)"), "{e}");
    }
}
