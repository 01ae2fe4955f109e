//! The two smoothers the paper applies after Dijkstra (after Song et al. 2019, smoothed A*). Their exact
//! definitions were not available; this is our reading, on grid cells:
//!
//! - **LOPS** (line-of-points smoother): drops every point that lies on the straight run between its
//!   neighbours (same step direction in and out), so only the turning points of the grid path remain.
//! - **WRPS** (waypoint removal by path shortcutting): drops every point whose two neighbours see each
//!   other along a collision-free straight segment on the inflated grid, checked with a supercover line
//!   so that no touched cell is skipped; passes repeat until nothing changes. Beyond the paper, a
//!   shortcut may also be asked to keep the clearance of the grid path it replaces (up to a cap): the
//!   clearance-weighted Dijkstra path keeps off the walls, and a shortcut that only avoids them would
//!   cut every inner corner at the inflation radius, where the person, walking the path beside the
//!   robot, has no room and the robot none to come round them.
//!
//! Both return indices into the grid path, so that the spline can later reinsert dropped cells.

use bvip_grid::inflate::Inflated;
use bvip_grid::{Grid, line};

/// LOPS: indices of the grid path's start, end and turning points.
pub fn lops(cells: &[(i64, i64)]) -> Vec<usize> {
    if cells.len() <= 2 {
        return (0..cells.len()).collect();
    }
    let mut kept = vec![0];
    for i in 1..cells.len() - 1 {
        let (a, b, c) = (cells[i - 1], cells[i], cells[i + 1]);
        let into = (b.0 - a.0, b.1 - a.1);
        let out = (c.0 - b.0, c.1 - b.1);
        if into != out {
            kept.push(i);
        }
    }
    kept.push(cells.len() - 1);
    kept
}

/// True when the straight segment between the centres of cells `a` and `b` touches only cells that
/// pass `ok` (a supercover line: no touched cell is skipped).
fn touches_only(a: (i64, i64), b: (i64, i64), ok: impl FnMut(i64, i64) -> bool) -> bool {
    let centre = |c: (i64, i64)| (c.0 as f64 + 0.5, c.1 as f64 + 0.5);
    line::supercover(centre(a), centre(b), ok)
}

/// True when the straight segment between the centres of cells `a` and `b` touches only passable cells.
pub fn line_of_sight(grid: &Grid, a: (i64, i64), b: (i64, i64)) -> bool {
    touches_only(a, b, |c, r| grid.is_passable(c, r))
}

/// The clearance a WRPS shortcut must keep.
#[derive(Debug, Clone, Copy)]
pub struct KeepClearance<'a> {
    /// The inflated grid WRPS runs on, with every cell's clearance.
    pub inflated: &'a Inflated,
    /// A shortcut keeps the least clearance of the grid path it replaces, but never more than this, m.
    pub cap_m: f64,
}

impl KeepClearance<'_> {
    /// True when the segment from cell `a` to cell `b` touches only passable cells whose clearance is
    /// at least `required_m` less one cell (a supercover line touches cells up to a cell off it).
    fn sees(&self, a: (i64, i64), b: (i64, i64), required_m: f64) -> bool {
        let grid = &self.inflated.grid;
        let floor_m = required_m - grid.resolution_m();
        touches_only(a, b, |c, r| {
            grid.is_passable(c, r)
                && self
                    .inflated
                    .clearance_at(c, r)
                    .is_some_and(|d| d >= floor_m)
        })
    }

    /// The clearance a shortcut over `path` must keep, m.
    fn required_m(&self, path: &[(i64, i64)]) -> f64 {
        path.iter()
            .filter_map(|&(c, r)| self.inflated.clearance_at(c, r))
            .fold(self.cap_m, f64::min)
    }
}

/// WRPS: from the kept indices `kept` into `cells`, drops every point whose neighbours see each other
/// on `grid` (with `keep`, on its inflated grid, keeping the clearance of the cells between them),
/// until a pass changes nothing. The first and last points always stay.
pub fn wrps(
    grid: &Grid,
    cells: &[(i64, i64)],
    mut kept: Vec<usize>,
    keep: Option<KeepClearance<'_>>,
) -> Vec<usize> {
    let sees = |from: usize, to: usize| match keep {
        None => line_of_sight(grid, cells[from], cells[to]),
        Some(k) => k.sees(cells[from], cells[to], k.required_m(&cells[from..=to])),
    };
    loop {
        let before = kept.len();
        let mut i = 1;
        while i + 1 < kept.len() {
            if sees(kept[i - 1], kept[i + 1]) {
                kept.remove(i);
            } else {
                i += 1;
            }
        }
        if kept.len() == before {
            return kept;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvip_grid::{FREE, OCCUPIED, Origin};

    #[test]
    fn lops_keeps_only_turns() {
        let cells = [(0, 0), (1, 0), (2, 0), (3, 1), (4, 2), (4, 3), (4, 4)];
        assert_eq!(lops(&cells), vec![0, 2, 4, 6]);
        assert_eq!(lops(&cells[..2]), vec![0, 1]);
    }

    #[test]
    fn wrps_shortcuts_free_space_but_not_through_walls() {
        // 10 x 10 free with a wall at column 5, rows 0..=6.
        let mut g = Grid::filled(10, 10, 1.0, Origin::default(), FREE).unwrap();
        for r in 0..=6 {
            g.set(5, r, OCCUPIED);
        }
        // An L path in free space: the corner goes.
        let l_path: Vec<_> = (0..4)
            .map(|c| (c, 0))
            .chain((1..4).map(|r| (3, r)))
            .collect();
        let kept = wrps(&g, &l_path, lops(&l_path), None);
        assert_eq!(kept, vec![0, l_path.len() - 1]);
        // Around the wall's end: the segment from (0, 0) to (9, 0) crosses the wall, so a point stays.
        let around = [(0, 0), (4, 7), (6, 7), (9, 0)];
        let kept = wrps(&g, &around, vec![0, 1, 2, 3], None);
        assert!(kept.len() >= 3, "{kept:?}");
        for w in kept.windows(2) {
            assert!(line_of_sight(&g, around[w[0]], around[w[1]]));
        }
        // A segment grazing the wall's corner exactly is refused by the supercover.
        assert!(!line_of_sight(&g, (4, 6), (6, 8)));
    }

    #[test]
    fn wrps_keeps_the_clearance_of_the_path_it_shortcuts() {
        // An L corridor round an inner corner at (10, 5) m, 4 m wide, at 0.25 m cells: free where
        // x < 14 and 1 <= y < 5, or 10 <= x < 14 and y >= 1.
        let res = 0.25;
        let mut g = Grid::filled(64, 64, res, Origin::default(), FREE).unwrap();
        let at = |m: f64| (m / res) as i64;
        for c in 0..64 {
            for r in 0..64 {
                let (x, y) = ((c as f64 + 0.5) * res, (r as f64 + 0.5) * res);
                let in_first = (1.0..5.0).contains(&y) && x < 14.0;
                let in_second = (10.0..14.0).contains(&x) && y >= 1.0;
                if !(in_first || in_second) {
                    g.set(c, r, OCCUPIED);
                }
            }
        }
        let inflated = bvip_grid::inflate::inflate(&g, 0.0);
        let clearance = |c: (i64, i64)| inflated.clearance_at(c.0, c.1).unwrap();
        // Along the first corridor's middle line to (10, 3) m, diagonally round the inner corner to
        // (12, 5) m and up the second one's: as a clearance-weighted Dijkstra path rounds it.
        let diagonal = at(2.0);
        let path: Vec<_> = (at(1.0)..at(10.0))
            .map(|c| (c, at(3.0)))
            .chain((0..diagonal).map(|k| (at(10.0) + k, at(3.0) + k)))
            .chain((at(5.0)..=at(15.0)).map(|r| (at(12.0), r)))
            .collect();
        let path_least_m = path
            .iter()
            .map(|&c| clearance(c))
            .fold(f64::INFINITY, f64::min);
        let least_m = |kept: &[usize]| {
            let mut least = f64::INFINITY;
            for w in kept.windows(2) {
                let centre = |c: (i64, i64)| (c.0 as f64 + 0.5, c.1 as f64 + 0.5);
                line::supercover(centre(path[w[0]]), centre(path[w[1]]), |c, r| {
                    least = least.min(clearance((c, r)));
                    true
                });
            }
            least
        };
        // Plain WRPS cuts the inner corner: a shortcut only has to miss the wall.
        let plain = wrps(&g, &path, lops(&path), None);
        assert!(least_m(&plain) < 1.0, "{plain:?}: {}", least_m(&plain));
        // Keeping the path's clearance, the shortcuts stay as far from the walls, less a cell.
        let keep = KeepClearance {
            inflated: &inflated,
            cap_m: 5.0,
        };
        let kept = wrps(&g, &path, lops(&path), Some(keep));
        assert!(
            path_least_m > 1.2 && least_m(&kept) >= path_least_m - res,
            "{kept:?}: {} of the path's {path_least_m}",
            least_m(&kept)
        );
        // Up to the cap: with a cap of 0 it is plain WRPS again.
        let none = KeepClearance { cap_m: 0.0, ..keep };
        assert_eq!(wrps(&g, &path, lops(&path), Some(none)), plain);
    }
}
