//! Supercover traversal: every cell a segment passes through, including both cells where it crosses
//! exactly through a corner, so a line-of-sight or ray test never skips a cell.

/// One axis of a grid traversal starting at coordinate `start` in cell `cell`, moving `d` per unit of the
/// parameter t: the cell step (±1), the t per cell, and the t of the first boundary crossed.
fn axis(start: f64, cell: i64, d: f64) -> (i64, f64, f64) {
    if d > 0.0 {
        (1, 1.0 / d, ((cell + 1) as f64 - start) / d)
    } else if d < 0.0 {
        (-1, -1.0 / d, (cell as f64 - start) / d)
    } else {
        (-1, f64::INFINITY, f64::INFINITY)
    }
}

/// Calls `visit(col, row)` for each cell the segment from grid-frame point `a` to `b` (in cell units)
/// touches, in order from `a`; stops early (returning false) when `visit` returns false.
pub fn supercover(a: (f64, f64), b: (f64, f64), mut visit: impl FnMut(i64, i64) -> bool) -> bool {
    let (mut col, mut row) = (a.0.floor() as i64, a.1.floor() as i64);
    let (end_col, end_row) = (b.0.floor() as i64, b.1.floor() as i64);
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (step_c, t_delta_c, mut t_max_c) = axis(a.0, col, dx);
    let (step_r, t_delta_r, mut t_max_r) = axis(a.1, row, dy);
    if !visit(col, row) {
        return false;
    }
    let max_steps = (end_col - col).abs() + (end_row - row).abs();
    for _ in 0..max_steps + 2 {
        if col == end_col && row == end_row {
            break;
        }
        if (t_max_c - t_max_r).abs() < 1e-12 {
            // Through a corner: both side cells are touched.
            if !visit(col + step_c, row) || !visit(col, row + step_r) {
                return false;
            }
            col += step_c;
            row += step_r;
            t_max_c += t_delta_c;
            t_max_r += t_delta_r;
        } else if t_max_c < t_max_r {
            col += step_c;
            t_max_c += t_delta_c;
        } else {
            row += step_r;
            t_max_r += t_delta_r;
        }
        if t_max_c.min(t_max_r) > 1.0 + 1e-12 && (col != end_col || row != end_row) {
            // Numerical guard: never run past the end cell.
            col = end_col;
            row = end_row;
        }
        if !visit(col, row) {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(a: (f64, f64), b: (f64, f64)) -> Vec<(i64, i64)> {
        let mut v = Vec::new();
        supercover(a, b, |c, r| {
            v.push((c, r));
            true
        });
        v
    }

    #[test]
    fn straight_and_diagonal_segments() {
        assert_eq!(
            cells((0.5, 0.5), (3.5, 0.5)),
            [(0, 0), (1, 0), (2, 0), (3, 0)]
        );
        assert_eq!(cells((0.5, 0.5), (0.5, -1.5)), [(0, 0), (0, -1), (0, -2)]);
        // Exactly through corners: the side cells are included.
        assert_eq!(
            cells((0.5, 0.5), (2.5, 2.5)),
            [(0, 0), (1, 0), (0, 1), (1, 1), (2, 1), (1, 2), (2, 2)]
        );
        assert_eq!(cells((0.2, 0.2), (0.7, 0.9)), [(0, 0)]);
    }

    #[test]
    fn every_cell_the_segment_crosses_is_visited() {
        // Dense sampling along random segments must find no cell the traversal missed.
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 20.0 - 10.0
        };
        for _ in 0..500 {
            let (a, b) = ((rnd(), rnd()), (rnd(), rnd()));
            let visited = cells(a, b);
            for k in 0..=4000 {
                let t = k as f64 / 4000.0;
                let p = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                let c = (p.0.floor() as i64, p.1.floor() as i64);
                assert!(visited.contains(&c), "{a:?}->{b:?} misses {c:?}");
            }
            assert_eq!(
                visited.last(),
                Some(&(b.0.floor() as i64, b.1.floor() as i64))
            );
        }
    }
}

/// Distance along the ray from grid-frame point `origin` (cell units) in unit direction `dir` to the first
/// cell for which `blocked(col, row)` holds, up to `max` (cell units); `None` when nothing is hit.
/// Amanatides-Woo traversal: each crossed boundary is visited once, so no cell is skipped.
pub fn raycast(
    origin: (f64, f64),
    dir: (f64, f64),
    max: f64,
    mut blocked: impl FnMut(i64, i64) -> bool,
) -> Option<f64> {
    let (mut col, mut row) = (origin.0.floor() as i64, origin.1.floor() as i64);
    if blocked(col, row) {
        return Some(0.0);
    }
    let (step_c, t_delta_c, mut t_max_c) = axis(origin.0, col, dir.0);
    let (step_r, t_delta_r, mut t_max_r) = axis(origin.1, row, dir.1);
    loop {
        let t = if t_max_c < t_max_r {
            col += step_c;
            let t = t_max_c;
            t_max_c += t_delta_c;
            t
        } else {
            row += step_r;
            let t = t_max_r;
            t_max_r += t_delta_r;
            t
        };
        if t > max {
            return None;
        }
        if blocked(col, row) {
            return Some(t);
        }
    }
}

#[cfg(test)]
mod raycast_tests {
    use super::*;

    #[test]
    fn hits_the_first_blocked_cell_at_its_boundary() {
        let wall = |c: i64, _r: i64| c >= 5;
        let d = raycast((0.5, 0.5), (1.0, 0.0), 100.0, wall).unwrap();
        assert!((d - 4.5).abs() < 1e-12);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let d = raycast((0.5, 0.5), (s, s), 100.0, wall).unwrap();
        assert!((d - 4.5 / s).abs() < 1e-9);
        assert!(raycast((0.5, 0.5), (-1.0, 0.0), 100.0, wall).is_none());
        assert!(raycast((0.5, 0.5), (1.0, 0.0), 3.0, wall).is_none());
        assert_eq!(raycast((6.5, 0.5), (1.0, 0.0), 3.0, wall), Some(0.0));
    }
}
