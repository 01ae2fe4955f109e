//! The two smoothers the paper applies after Dijkstra (after Song et al. 2019, smoothed A*). Their exact
//! definitions were not available; this is our reading, on grid cells:
//!
//! - **LOPS** (line-of-points smoother): drops every point that lies on the straight run between its
//!   neighbours (same step direction in and out), so only the turning points of the grid path remain.
//! - **WRPS** (waypoint removal by path shortcutting): drops every point whose two neighbours see each
//!   other along a collision-free straight segment on the inflated grid, checked with a supercover line
//!   so that no touched cell is skipped; passes repeat until nothing changes.
//!
//! Both return indices into the grid path, so that the spline can later reinsert dropped cells.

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

/// True when the straight segment between the centres of cells `a` and `b` touches only passable cells.
pub fn line_of_sight(grid: &Grid, a: (i64, i64), b: (i64, i64)) -> bool {
    let centre = |c: (i64, i64)| (c.0 as f64 + 0.5, c.1 as f64 + 0.5);
    line::supercover(centre(a), centre(b), |c, r| grid.is_passable(c, r))
}

/// WRPS: from the kept indices `kept` into `cells`, drops every point whose neighbours see each other
/// on `grid`, until a pass changes nothing. The first and last points always stay.
pub fn wrps(grid: &Grid, cells: &[(i64, i64)], mut kept: Vec<usize>) -> Vec<usize> {
    loop {
        let before = kept.len();
        let mut i = 1;
        while i + 1 < kept.len() {
            if line_of_sight(grid, cells[kept[i - 1]], cells[kept[i + 1]]) {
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
        let kept = wrps(&g, &l_path, lops(&l_path));
        assert_eq!(kept, vec![0, l_path.len() - 1]);
        // Around the wall's end: the segment from (0, 0) to (9, 0) crosses the wall, so a point stays.
        let around = [(0, 0), (4, 7), (6, 7), (9, 0)];
        let kept = wrps(&g, &around, vec![0, 1, 2, 3]);
        assert!(kept.len() >= 3, "{kept:?}");
        for w in kept.windows(2) {
            assert!(line_of_sight(&g, around[w[0]], around[w[1]]));
        }
        // A segment grazing the wall's corner exactly is refused by the supercover.
        assert!(!line_of_sight(&g, (4, 6), (6, 8)));
    }
}
