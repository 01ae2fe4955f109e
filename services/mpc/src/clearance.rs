//! The map as the planners' obstacles: each cell's distance to the nearest impassable cell (the grid
//! crate's exact distance transform) and, from its gradient, the direction away from that obstacle.

use bvip_grid::Grid;
use bvip_grid::distance::clearance_m;

use bvip_types::{Point2, Vector2};

use crate::human::Clearance;

/// Clearance of every cell of a map.
pub struct ClearanceField {
    grid: Grid,
    clearance_m: Vec<f32>,
}

impl ClearanceField {
    /// The field of `grid` (a linear-time transform: milliseconds on building-sized maps).
    pub fn new(grid: Grid) -> Self {
        let clearance_m = clearance_m(&grid);
        Self { grid, clearance_m }
    }

    fn at(&self, col: i64, row: i64) -> Option<f64> {
        self.grid
            .index(col, row)
            .map(|i| f64::from(self.clearance_m[i]))
    }
}

impl Clearance for ClearanceField {
    fn nearest(&self, p: Point2) -> Option<(f64, Vector2)> {
        let (col, row) = self.grid.cell_of(p.x, p.y);
        // Off the map counts as touching an obstacle: the planners must not lead anyone there.
        let here = self.at(col, row).unwrap_or(0.0);
        if !here.is_finite() {
            return None;
        }
        let side = |dc: i64, dr: i64| self.at(col + dc, row + dr).unwrap_or(0.0);
        let res = self.grid.resolution_m();
        let (gx, gy) = (
            (side(1, 0) - side(-1, 0)) / (2.0 * res),
            (side(0, 1) - side(0, -1)) / (2.0 * res),
        );
        let norm = gx.hypot(gy);
        if norm < 1e-9 {
            return None;
        }
        // The gradient is in the grid's axes; rotate it into the map frame.
        let yaw = self.grid.origin().yaw_rad;
        let (s, c) = yaw.sin_cos();
        let (ux, uy) = (gx / norm, gy / norm);
        Some((here, Vector2::new(c * ux - s * uy, s * ux + c * uy)))
    }

    fn blocked(&self, p: Point2) -> bool {
        let (col, row) = self.grid.cell_of(p.x, p.y);
        !self.grid.is_passable(col, row)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_away_from_the_nearest_wall() {
        // 40 x 20 free cells of 0.1 m with a wall in column 0.
        let mut grid = Grid::filled(40, 20, 0.1, Default::default(), 0).unwrap();
        for row in 0..20 {
            grid.set(0, row, 100);
        }
        let field = ClearanceField::new(grid);
        let (d, n) = field.nearest(Point2::new(1.05, 1.05)).unwrap();
        assert!((d - 1.0).abs() < 1e-6, "{d}");
        assert!((n.x - 1.0).abs() < 1e-6 && n.y.abs() < 1e-6, "{n:?}");
    }
}
