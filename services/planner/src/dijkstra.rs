//! Dijkstra on the occupancy grid: 8-connected, octile costs (1 and √2 cells), corner cutting forbidden
//! (a diagonal step needs both side cells free), an optional clearance cost per cell entered. Flat arrays,
//! a binary heap, no allocation per node, early exit at the goal; buffers are reused between queries
//! (a generation counter marks what belongs to the current query, so nothing is cleared).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use bvip_grid::Grid;

/// √2, the cost of a diagonal step in cells.
pub const DIAGONAL: f64 = std::f64::consts::SQRT_2;

/// The result of a search.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPath {
    /// Cells (column, row) from start to goal.
    pub cells: Vec<(i64, i64)>,
    /// Path length in cells (octile), not counting clearance costs.
    pub length_cells: f64,
    /// Total cost including clearance costs.
    pub cost: f64,
    /// Nodes expanded.
    pub expanded: u64,
}

/// Why no path was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SearchError {
    /// The start is off the grid or on an impassable cell.
    #[error("start cell ({0}, {1}) is blocked or off the map")]
    StartBlocked(i64, i64),
    /// The goal is off the grid or on an impassable cell.
    #[error("goal cell ({0}, {1}) is blocked or off the map")]
    GoalBlocked(i64, i64),
    /// Start and goal are not connected.
    #[error("no path from ({0}, {1}) to ({2}, {3})")]
    Unreachable(i64, i64, i64, i64),
}

#[derive(Clone, Copy, PartialEq)]
struct Entry {
    cost: f64,
    index: u32,
}

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on cost; ties broken by index for determinism.
        other
            .cost
            .total_cmp(&self.cost)
            .then_with(|| other.index.cmp(&self.index))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// A reusable Dijkstra search over one grid's passability.
pub struct Dijkstra {
    width: usize,
    height: usize,
    passable: Vec<bool>,
    /// Extra cost per cell entered (clearance cost), or empty.
    cell_cost: Vec<f64>,
    dist: Vec<f64>,
    parent: Vec<u32>,
    seen: Vec<u32>,
    closed: Vec<u32>,
    generation: u32,
    heap: BinaryHeap<Entry>,
}

impl Dijkstra {
    /// A search over `grid`'s passable cells.
    pub fn new(grid: &Grid) -> Self {
        let passable = grid
            .cells()
            .iter()
            .map(|&v| Grid::is_passable_value(v))
            .collect();
        Self::from_passable(grid.width(), grid.height(), passable)
    }

    /// A search over a passability mask (row-major from the lower-left).
    pub fn from_passable(width: usize, height: usize, passable: Vec<bool>) -> Self {
        let n = width * height;
        assert_eq!(passable.len(), n, "one passability flag per cell");
        Self {
            width,
            height,
            passable,
            cell_cost: Vec::new(),
            dist: vec![0.0; n],
            parent: vec![0; n],
            seen: vec![0; n],
            closed: vec![0; n],
            generation: 0,
            heap: BinaryHeap::new(),
        }
    }

    /// Adds `weight * cost(cell)` for every cell entered (e.g. the clearance cost layer); `costs` has
    /// one finite, non-negative value per cell.
    pub fn with_cell_costs(mut self, costs: Vec<f64>) -> Self {
        assert_eq!(costs.len(), self.passable.len(), "one cost per cell");
        self.cell_cost = costs;
        self
    }

    fn index(&self, c: i64, r: i64) -> Option<usize> {
        (c >= 0 && r >= 0 && (c as usize) < self.width && (r as usize) < self.height)
            .then(|| r as usize * self.width + c as usize)
    }

    fn free(&self, c: i64, r: i64) -> bool {
        self.index(c, r).is_some_and(|i| self.passable[i])
    }

    /// The shortest path from `start` to `goal` (cells).
    pub fn search(&mut self, start: (i64, i64), goal: (i64, i64)) -> Result<GridPath, SearchError> {
        let s = self
            .index(start.0, start.1)
            .filter(|&i| self.passable[i])
            .ok_or(SearchError::StartBlocked(start.0, start.1))?;
        let g = self
            .index(goal.0, goal.1)
            .filter(|&i| self.passable[i])
            .ok_or(SearchError::GoalBlocked(goal.0, goal.1))?;
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            // Wrapped after 4 billion queries: start the marks afresh.
            self.seen.fill(0);
            self.closed.fill(0);
            self.generation = 1;
        }
        let gen_ = self.generation;
        self.heap.clear();
        self.dist[s] = 0.0;
        self.seen[s] = gen_;
        self.parent[s] = s as u32;
        self.heap.push(Entry {
            cost: 0.0,
            index: s as u32,
        });
        let mut expanded = 0u64;
        const STEPS: [(i64, i64, f64); 8] = [
            (1, 0, 1.0),
            (-1, 0, 1.0),
            (0, 1, 1.0),
            (0, -1, 1.0),
            (1, 1, DIAGONAL),
            (1, -1, DIAGONAL),
            (-1, 1, DIAGONAL),
            (-1, -1, DIAGONAL),
        ];
        while let Some(Entry { cost, index }) = self.heap.pop() {
            let i = index as usize;
            if self.closed[i] == gen_ {
                continue;
            }
            self.closed[i] = gen_;
            expanded += 1;
            if i == g {
                return Ok(self.trace(s, g, expanded));
            }
            let (c, r) = ((i % self.width) as i64, (i / self.width) as i64);
            for &(dc, dr, step) in &STEPS {
                let (nc, nr) = (c + dc, r + dr);
                let Some(j) = self.index(nc, nr) else {
                    continue;
                };
                if !self.passable[j] || self.closed[j] == gen_ {
                    continue;
                }
                if dc != 0 && dr != 0 && !(self.free(c + dc, r) && self.free(c, r + dr)) {
                    continue; // no corner cutting
                }
                let extra = self.cell_cost.get(j).copied().unwrap_or(0.0) * step;
                let next = cost + step + extra;
                if self.seen[j] != gen_ || next < self.dist[j] {
                    self.seen[j] = gen_;
                    self.dist[j] = next;
                    self.parent[j] = i as u32;
                    self.heap.push(Entry {
                        cost: next,
                        index: j as u32,
                    });
                }
            }
        }
        Err(SearchError::Unreachable(start.0, start.1, goal.0, goal.1))
    }

    fn trace(&self, s: usize, g: usize, expanded: u64) -> GridPath {
        let mut cells = Vec::new();
        let mut length = 0.0;
        let mut i = g;
        loop {
            cells.push(((i % self.width) as i64, (i / self.width) as i64));
            if i == s {
                break;
            }
            let p = self.parent[i] as usize;
            let diagonal = (p % self.width != i % self.width) && (p / self.width != i / self.width);
            length += if diagonal { DIAGONAL } else { 1.0 };
            i = p;
        }
        cells.reverse();
        GridPath {
            cells,
            length_cells: length,
            cost: self.dist[g],
            expanded,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(rows: &[&str]) -> Dijkstra {
        // Rows given top first, as drawn.
        let h = rows.len();
        let w = rows[0].len();
        let mut passable = vec![false; w * h];
        for (top, row) in rows.iter().enumerate() {
            for (c, ch) in row.chars().enumerate() {
                passable[(h - 1 - top) * w + c] = ch == '.';
            }
        }
        Dijkstra::from_passable(w, h, passable)
    }

    #[test]
    fn octile_lengths_and_no_corner_cutting() {
        let mut d = mask(&["....", "....", "...."]);
        let p = d.search((0, 0), (3, 2)).unwrap();
        assert!((p.length_cells - (1.0 + 2.0 * DIAGONAL)).abs() < 1e-12);
        assert_eq!(p.cells.first(), Some(&(0, 0)));
        assert_eq!(p.cells.last(), Some(&(3, 2)));
        // A diagonal between two blocked side cells is not allowed: around it is 4 straight steps.
        let mut d = mask(&["#.", ".#"]);
        assert!(matches!(
            d.search((0, 0), (1, 1)),
            Err(SearchError::Unreachable(..))
        ));
        let mut d = mask(&["..", ".#"]);
        let p = d.search((0, 0), (1, 1)).unwrap();
        assert_eq!(p.length_cells, 2.0);
        assert!(matches!(
            d.search((1, 0), (0, 0)),
            Err(SearchError::StartBlocked(1, 0))
        ));
        assert!(matches!(
            d.search((0, 0), (5, 5)),
            Err(SearchError::GoalBlocked(5, 5))
        ));
        // Buffers are reused: a second query gives the same answer.
        let again = d.search((0, 0), (1, 1)).unwrap();
        assert_eq!(again, p);
    }

    #[test]
    fn clearance_costs_bend_the_path() {
        let mut d = mask(&[".....", ".....", "....."]).with_cell_costs({
            // Expensive middle row.
            let mut c = vec![0.0; 15];
            for col in 1..4 {
                c[5 + col] = 10.0;
            }
            c
        });
        let p = d.search((0, 1), (4, 1)).unwrap();
        assert!(
            p.cells.iter().all(|&(c, r)| r != 1 || c == 0 || c == 4),
            "{:?}",
            p.cells
        );
        assert!(p.cost >= p.length_cells);
    }
}
