//! Obstacle inflation and the clearance cost layer, both read off the distance transform.
//!
//! A disc of radius r centred in a cell touches an obstacle cell exactly when the obstacle's square comes
//! within r of the centre; inflating by r marks those cells occupied, so a planner can treat the robot (or
//! the person) as a point. The cost layer falls from 1 at the inflated edge to 0 at `cost_radius_m`.

use crate::{Grid, OCCUPIED, distance};

/// Distances within this of the radius count as on it, m.
const TIE_M: f64 = 1e-6;

/// An obstacle map grown by a radius, with every cell's clearance kept for cost queries.
#[derive(Debug, Clone)]
pub struct Inflated {
    /// The grid with every cell whose centre lies within the radius of an obstacle marked occupied.
    pub grid: Grid,
    /// Clearance of every cell (distance from its centre to the nearest obstacle cell's centre), m.
    pub clearance_m: Vec<f32>,
    /// The inflation radius, m.
    pub radius_m: f64,
}

/// Inflates `grid` by `radius_m` (≥ 0): a cell becomes occupied when an impassable cell's centre is
/// within `radius_m` of its centre. Unknown cells stay unknown unless inflated over.
pub fn inflate(grid: &Grid, radius_m: f64) -> Inflated {
    let clearance_m = distance::clearance_m(grid);
    let radius_m = if radius_m.is_finite() {
        radius_m.max(0.0)
    } else {
        0.0
    };
    let mut cells = grid.cells().to_vec();
    for (cell, &d) in cells.iter_mut().zip(&clearance_m) {
        // Clearances are f32: a tolerance far below any cell size keeps exact ties inflated.
        if f64::from(d) <= radius_m + TIE_M && Grid::is_passable_value(*cell) {
            *cell = OCCUPIED;
        }
    }
    let inflated = Grid::new(
        grid.width(),
        grid.height(),
        grid.resolution_m(),
        grid.origin(),
        cells,
    )
    .expect("same shape and valid values as the input grid");
    Inflated {
        grid: inflated,
        clearance_m,
        radius_m,
    }
}

impl Inflated {
    /// Clearance of cell (`col`, `row`), m; `None` off the grid.
    pub fn clearance_at(&self, col: i64, row: i64) -> Option<f64> {
        self.grid
            .index(col, row)
            .and_then(|i| self.clearance_m.get(i))
            .map(|&d| f64::from(d))
    }

    /// Clearance cost of a cell in [0, 1]: 1 within the inflation radius, falling linearly to 0 at
    /// `cost_radius_m` of clearance (a planner adds `weight * cost` per metre to prefer wide berths).
    pub fn cost(&self, index: usize, cost_radius_m: f64) -> f64 {
        let d = f64::from(self.clearance_m[index]);
        if d <= self.radius_m {
            1.0
        } else if d >= cost_radius_m {
            0.0
        } else {
            (cost_radius_m - d) / (cost_radius_m - self.radius_m)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FREE, Origin, UNKNOWN};

    #[test]
    fn inflation_matches_brute_force() {
        let mut seed = 5u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        for _ in 0..30 {
            let (w, h) = (5 + rnd() as usize % 40, 5 + rnd() as usize % 40);
            let cells: Vec<i8> = (0..w * h)
                .map(|_| match rnd() % 100 {
                    0..=4 => OCCUPIED,
                    5 => UNKNOWN,
                    _ => FREE,
                })
                .collect();
            let g = Grid::new(w, h, 0.1, Origin::default(), cells).unwrap();
            let radius = f64::from(rnd() % 40) / 100.0;
            let inflated = inflate(&g, radius);
            for row in 0..h as i64 {
                for col in 0..w as i64 {
                    let near = (0..h as i64).any(|r| {
                        (0..w as i64).any(|c| {
                            !g.is_passable(c, r)
                                && ((((c - col).pow(2) + (r - row).pow(2)) as f64).sqrt() * 0.1)
                                    <= radius + 1e-6
                        })
                    });
                    let expected = match g.value(col, row).unwrap() {
                        v if !Grid::is_passable_value(v) => v,
                        _ if near => OCCUPIED,
                        v => v,
                    };
                    assert_eq!(
                        inflated.grid.value(col, row),
                        Some(expected),
                        "({col}, {row}) r = {radius}"
                    );
                }
            }
        }
    }

    #[test]
    fn cost_falls_from_the_inflated_edge() {
        let mut g = Grid::filled(20, 1, 0.1, Origin::default(), FREE).unwrap();
        g.set(0, 0, OCCUPIED);
        let inf = inflate(&g, 0.25);
        assert_eq!(inf.cost(2, 1.0), 1.0);
        assert!((inf.cost(5, 1.0) - (1.0 - 0.5) / 0.75).abs() < 1e-6);
        assert_eq!(inf.cost(15, 1.0), 0.0);
    }
}
