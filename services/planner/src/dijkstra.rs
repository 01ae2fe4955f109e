//! Dijkstra on the occupancy grid: 8-connected, octile costs (1 and √2 cells), corner cutting forbidden
//! (a diagonal step needs both side cells free), an optional clearance cost per cell entered.
//!
//! Why it is fast: the grid is padded with a blocked border so a step is one index addition with no
//! bounds check; the moves allowed out of each cell (passable target, no corner cut) are precomputed
//! as an 8-bit mask; the node state is one flat array; and the priority queue is a **bucket queue**
//! of width one cell. Every step costs at least 1, so when the search reaches bucket k (distances in
//! [k, k + 1)) no node in it can still improve another one in it: they are all final, in any order.
//! That is exact Dijkstra with O(1) queue operations. Buffers are reused between queries (a
//! generation counter marks what belongs to the current query, so nothing is cleared).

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

/// The eight moves: (column step, row step, cost in cells). Straight moves first.
const MOVES: [(i64, i64, f64); 8] = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, DIAGONAL),
    (1, -1, DIAGONAL),
    (-1, 1, DIAGONAL),
    (-1, -1, DIAGONAL),
];

/// Bit of a cell's move mask that marks the cell itself passable (an isolated free cell has no move).
const FREE_BIT: u16 = 1 << 8;

/// Per-cell search state of the current query.
#[derive(Debug, Clone, Copy, Default)]
struct Node {
    /// Best cost found, cells.
    dist: f64,
    /// Padded index of the predecessor.
    parent: u32,
    /// 2 * generation when reached in this query, 2 * generation + 1 once final.
    mark: u32,
}

/// The bucket queue's ring for steps costing at most √2 (1 + `max_cell_cost`): entries in flight span
/// at most one step's cost beyond the current bucket. A power of two, so a bucket's slot is a mask
/// rather than a division.
fn bucket_ring(max_cell_cost: f64) -> Vec<Vec<u32>> {
    let n = ((DIAGONAL * (1.0 + max_cell_cost)).floor() as usize + 2).next_power_of_two();
    vec![Vec::new(); n]
}

/// A reusable Dijkstra search over one grid's passability.
pub struct Dijkstra {
    width: usize,
    height: usize,
    /// Padded width (width + 2).
    stride: usize,
    /// Allowed moves out of each padded cell, bit m for `MOVES[m]`, and [`FREE_BIT`] on passable
    /// cells; 0 on blocked and border cells.
    moves: Vec<u16>,
    /// Extra cost per padded cell entered (clearance cost), or empty.
    cell_cost: Vec<f64>,
    nodes: Vec<Node>,
    generation: u32,
    buckets: Vec<Vec<u32>>,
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
        assert_eq!(
            passable.len(),
            width * height,
            "one passability flag per cell"
        );
        let stride = width + 2;
        let free = |c: i64, r: i64| {
            c >= 0
                && r >= 0
                && (c as usize) < width
                && (r as usize) < height
                && passable[r as usize * width + c as usize]
        };
        let mut moves = vec![0u16; stride * (height + 2)];
        for r in 0..height as i64 {
            for c in 0..width as i64 {
                if !free(c, r) {
                    continue;
                }
                let mut mask = FREE_BIT;
                for (m, &(dc, dr, _)) in MOVES.iter().enumerate() {
                    let diagonal_ok = dc == 0 || dr == 0 || (free(c + dc, r) && free(c, r + dr));
                    if free(c + dc, r + dr) && diagonal_ok {
                        mask |= 1 << m;
                    }
                }
                moves[(r as usize + 1) * stride + c as usize + 1] = mask;
            }
        }
        Self {
            width,
            height,
            stride,
            nodes: vec![Node::default(); moves.len()],
            moves,
            cell_cost: Vec::new(),
            generation: 0,
            buckets: bucket_ring(0.0),
        }
    }

    /// Adds `cost(cell) * step` for every cell entered (e.g. the clearance cost layer); `costs` has one
    /// finite, non-negative value per cell (row-major from the lower-left).
    pub fn with_cell_costs(mut self, costs: Vec<f64>) -> Self {
        assert_eq!(costs.len(), self.width * self.height, "one cost per cell");
        assert!(
            costs.iter().all(|c| c.is_finite() && *c >= 0.0),
            "cell costs must be finite and non-negative"
        );
        let mut padded = vec![0.0; self.moves.len()];
        for r in 0..self.height {
            let row = &costs[r * self.width..(r + 1) * self.width];
            padded[(r + 1) * self.stride + 1..(r + 1) * self.stride + 1 + self.width]
                .copy_from_slice(row);
        }
        self.buckets = bucket_ring(costs.iter().copied().fold(0.0, f64::max));
        self.cell_cost = padded;
        self
    }

    /// Padded index of a passable cell.
    fn passable_index(&self, c: i64, r: i64) -> Option<usize> {
        let inside = c >= 0 && r >= 0 && (c as usize) < self.width && (r as usize) < self.height;
        let i = inside.then(|| (r as usize + 1) * self.stride + c as usize + 1)?;
        (self.moves[i] & FREE_BIT != 0).then_some(i)
    }

    /// The shortest path from `start` to `goal` (cells).
    pub fn search(&mut self, start: (i64, i64), goal: (i64, i64)) -> Result<GridPath, SearchError> {
        let s = self
            .passable_index(start.0, start.1)
            .ok_or(SearchError::StartBlocked(start.0, start.1))?;
        let g = self
            .passable_index(goal.0, goal.1)
            .ok_or(SearchError::GoalBlocked(goal.0, goal.1))?;
        self.generation = self.generation.wrapping_add(1);
        if self.generation >= u32::MAX / 2 {
            // Wrapped after two billion queries: start the marks afresh.
            self.nodes.iter_mut().for_each(|n| n.mark = 0);
            self.generation = 1;
        }
        self.buckets.iter_mut().for_each(Vec::clear);
        if self.cell_cost.is_empty() {
            self.run::<false>(s, g, start, goal)
        } else {
            self.run::<true>(s, g, start, goal)
        }
    }

    /// The search loop, specialised on whether cells carry extra costs.
    fn run<const COSTS: bool>(
        &mut self,
        s: usize,
        g: usize,
        start: (i64, i64),
        goal: (i64, i64),
    ) -> Result<GridPath, SearchError> {
        let reached = 2 * self.generation;
        let done = reached + 1;
        let slot_mask = self.buckets.len() - 1;
        let stride = self.stride as isize;
        let offsets: [isize; 8] = MOVES.map(|(dc, dr, _)| dr as isize * stride + dc as isize);
        self.nodes[s] = Node {
            dist: 0.0,
            parent: s as u32,
            mark: reached,
        };
        self.buckets[0].push(s as u32);
        let (mut pending, mut bucket, mut expanded) = (1usize, 0usize, 0u64);
        while pending > 0 {
            let slot = bucket & slot_mask;
            while let Some(i) = self.buckets[slot].pop() {
                pending -= 1;
                let i = i as usize;
                let node = self.nodes[i];
                if node.mark == done {
                    continue;
                }
                self.nodes[i].mark = done;
                expanded += 1;
                if i == g {
                    return Ok(self.trace(s, g, expanded));
                }
                let mut mask = self.moves[i] & !FREE_BIT;
                while mask != 0 {
                    let m = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    let j = (i as isize + offsets[m]) as usize;
                    let target = self.nodes[j];
                    if target.mark == done {
                        continue;
                    }
                    let step = MOVES[m].2;
                    let next = if COSTS {
                        node.dist + step * (1.0 + self.cell_cost[j])
                    } else {
                        node.dist + step
                    };
                    if target.mark != reached || next < target.dist {
                        self.nodes[j] = Node {
                            dist: next,
                            parent: i as u32,
                            mark: reached,
                        };
                        self.buckets[next as usize & slot_mask].push(j as u32);
                        pending += 1;
                    }
                }
            }
            bucket += 1;
        }
        Err(SearchError::Unreachable(start.0, start.1, goal.0, goal.1))
    }

    fn trace(&self, s: usize, g: usize, expanded: u64) -> GridPath {
        let cell = |i: usize| ((i % self.stride) as i64 - 1, (i / self.stride) as i64 - 1);
        let mut cells = Vec::new();
        let mut length = 0.0;
        let mut i = g;
        loop {
            cells.push(cell(i));
            if i == s {
                break;
            }
            let p = self.nodes[i].parent as usize;
            let (a, b) = (cell(p), cell(i));
            length += if a.0 != b.0 && a.1 != b.1 {
                DIAGONAL
            } else {
                1.0
            };
            i = p;
        }
        cells.reverse();
        GridPath {
            cells,
            length_cells: length,
            cost: self.nodes[g].dist,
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
        // An isolated free cell is passable: a start equal to the goal there is a one-cell path.
        let mut lone = mask(&["#.#", "#.#", "###"]);
        let mut island = mask(&["###", "#.#", "###"]);
        assert_eq!(island.search((1, 1), (1, 1)).unwrap().cells, vec![(1, 1)]);
        assert_eq!(lone.search((1, 1), (1, 2)).unwrap().length_cells, 1.0);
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
