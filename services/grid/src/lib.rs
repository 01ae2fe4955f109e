//! Occupancy grids, as the mapping service serves them and the simulator and planner use them.
//!
//! Cells hold ROS `nav_msgs/OccupancyGrid` values: `-1` unknown, `0` free .. `100` occupied, row-major from
//! the lower-left corner (row 0 is the bottom row; image files are flipped on load and save). The grid's
//! origin is the pose of the lower-left corner of cell (0, 0) in the map frame.
//!
//! - [`ros`]: map_server YAML + PGM/PNG, read exactly as Nav2's map_server reads them, and saved back.
//! - [`movingai`]: MovingAI benchmark `.map` files.
//! - [`line`]: supercover traversal of the cells a segment touches (line of sight, ray casting).
//! - [`distance`]: exact Euclidean distance transform (clearance of every cell), linear time.
//! - [`inflate`]: obstacles grown by a radius (robot, person) and the clearance cost layer.

pub mod distance;
pub mod inflate;
pub mod line;
pub mod message;
pub mod movingai;
pub mod ros;

use std::path::PathBuf;

/// Loads a map by its extension: `.yaml`/`.yml` (ROS map_server) or `.map` (MovingAI).
pub fn load(path: &std::path::Path) -> Result<Grid, GridError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("yaml") | Some("yml") => ros::load(path),
        Some("map") => movingai::load(path),
        _ => Err(GridError::format(
            path,
            "file name",
            "expected a ROS map .yaml or a MovingAI .map",
        )),
    }
}

/// Value of an unknown cell.
pub const UNKNOWN: i8 = -1;
/// Value of a free cell.
pub const FREE: i8 = 0;
/// Value of an occupied cell.
pub const OCCUPIED: i8 = 100;
/// Cells at or above this value are obstacles (65 %: map_server's customary `occupied_thresh`, so a
/// scale-mode map blocks where a trinary reading of the same image would).
pub const OBSTACLE_MIN: i8 = 65;

/// The most cells a grid may hold (a 1 km x 1 km floor at 0.1 m, 100 MB of cells before the
/// planners' layers): a map file or message claiming more is refused before anything is allocated.
pub const MAX_CELLS: usize = 100_000_000;

/// A planar pose: the grid origin, m and rad.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Origin {
    /// x of the lower-left corner of cell (0, 0), m.
    pub x_m: f64,
    /// y of the lower-left corner of cell (0, 0), m.
    pub y_m: f64,
    /// Rotation of the grid about that corner, rad (counter-clockwise).
    pub yaw_rad: f64,
}

/// Errors of grids and map files; each names the file and the field or line at fault.
#[derive(Debug, thiserror::Error)]
pub enum GridError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A map file's content is invalid.
    #[error("{path}: {location}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// The field or line at fault (e.g. `field occupied_thresh`, `line 3`, `header`).
        location: String,
        /// What is wrong.
        message: String,
    },
    /// Grid dimensions or values are inconsistent.
    #[error("invalid grid: {0}")]
    Invalid(String),
}

impl GridError {
    pub(crate) fn format(
        path: &std::path::Path,
        location: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        GridError::Format {
            path: path.to_path_buf(),
            location: location.into(),
            message: message.into(),
        }
    }

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        GridError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// An occupancy grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    width: usize,
    height: usize,
    resolution_m: f64,
    origin: Origin,
    cells: Vec<i8>,
}

impl Grid {
    /// A grid of `width` x `height` cells of edge `resolution_m`, with `cells` row-major from the
    /// lower-left; every value must be -1 or 0..=100.
    pub fn new(
        width: usize,
        height: usize,
        resolution_m: f64,
        origin: Origin,
        cells: Vec<i8>,
    ) -> Result<Self, GridError> {
        if width == 0 || height == 0 {
            return Err(GridError::Invalid(format!(
                "size {width}x{height} has no cells"
            )));
        }
        if width.checked_mul(height).is_none_or(|n| n > MAX_CELLS) {
            return Err(GridError::Invalid(format!(
                "size {width}x{height} is more than the {MAX_CELLS} cells a grid may hold"
            )));
        }
        if cells.len() != width * height {
            return Err(GridError::Invalid(format!(
                "{} cells given for a {width}x{height} grid",
                cells.len()
            )));
        }
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(GridError::Invalid(format!(
                "resolution must be a positive number of metres, got {resolution_m}"
            )));
        }
        if ![origin.x_m, origin.y_m, origin.yaw_rad]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(GridError::Invalid(format!(
                "origin {origin:?} is not finite"
            )));
        }
        if let Some((i, v)) = cells
            .iter()
            .enumerate()
            .find(|&(_, &v)| !(v == UNKNOWN || (FREE..=OCCUPIED).contains(&v)))
        {
            return Err(GridError::Invalid(format!(
                "cell {i} has value {v}; values are -1 (unknown) or 0..=100"
            )));
        }
        Ok(Self {
            width,
            height,
            resolution_m,
            origin,
            cells,
        })
    }

    /// A grid whose every cell has value `value`.
    pub fn filled(
        width: usize,
        height: usize,
        resolution_m: f64,
        origin: Origin,
        value: i8,
    ) -> Result<Self, GridError> {
        let cells = match width.checked_mul(height).filter(|&n| n <= MAX_CELLS) {
            Some(n) => vec![value; n],
            // Too many: `new` refuses the size by name, and nothing is allocated for it.
            None => Vec::new(),
        };
        Self::new(width, height, resolution_m, origin, cells)
    }

    /// Number of columns.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Number of rows.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Cell edge, m.
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }
    /// Pose of the lower-left corner of cell (0, 0).
    pub fn origin(&self) -> Origin {
        self.origin
    }
    /// All cells, row-major from the lower-left.
    pub fn cells(&self) -> &[i8] {
        &self.cells
    }

    /// Index of cell (column, row) in [`cells`](Self::cells), if inside the grid.
    pub fn index(&self, col: i64, row: i64) -> Option<usize> {
        (col >= 0 && row >= 0 && (col as usize) < self.width && (row as usize) < self.height)
            .then(|| row as usize * self.width + col as usize)
    }

    /// Value of cell (column, row); `None` outside the grid.
    pub fn value(&self, col: i64, row: i64) -> Option<i8> {
        self.index(col, row).map(|i| self.cells[i])
    }

    /// Sets cell (column, row); false (and nothing changed) outside the grid or for an invalid value.
    pub fn set(&mut self, col: i64, row: i64, value: i8) -> bool {
        let valid = value == UNKNOWN || (FREE..=OCCUPIED).contains(&value);
        match self.index(col, row) {
            Some(i) if valid => {
                self.cells[i] = value;
                true
            }
            _ => false,
        }
    }

    /// True when a cell value can be walked on: known and below [`OBSTACLE_MIN`]. Unknown space is not
    /// walkable: the planner must not route through it and a person led there counts as colliding.
    pub fn is_passable_value(value: i8) -> bool {
        (FREE..OBSTACLE_MIN).contains(&value)
    }

    /// True when cell (column, row) is inside the grid and passable.
    pub fn is_passable(&self, col: i64, row: i64) -> bool {
        self.value(col, row).is_some_and(Self::is_passable_value)
    }

    /// The point (x, y) in grid coordinates: metres from the origin corner along the grid's axes.
    pub fn to_grid_frame(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        let (s, c) = self.origin.yaw_rad.sin_cos();
        let (dx, dy) = (x_m - self.origin.x_m, y_m - self.origin.y_m);
        (c * dx + s * dy, -s * dx + c * dy)
    }

    /// The map-frame point of grid-frame coordinates (metres along the grid's axes from the origin).
    pub fn from_grid_frame(&self, gx_m: f64, gy_m: f64) -> (f64, f64) {
        let (s, c) = self.origin.yaw_rad.sin_cos();
        (
            self.origin.x_m + c * gx_m - s * gy_m,
            self.origin.y_m + s * gx_m + c * gy_m,
        )
    }

    /// The cell (column, row) containing map point (x, y); may lie outside the grid.
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> (i64, i64) {
        let (gx, gy) = self.to_grid_frame(x_m, y_m);
        (
            (gx / self.resolution_m).floor() as i64,
            (gy / self.resolution_m).floor() as i64,
        )
    }

    /// Map-frame centre of cell (column, row).
    pub fn cell_center(&self, col: i64, row: i64) -> (f64, f64) {
        self.from_grid_frame(
            (col as f64 + 0.5) * self.resolution_m,
            (row as f64 + 0.5) * self.resolution_m,
        )
    }

    /// True when the map point lies on a passable cell.
    pub fn is_passable_at(&self, x_m: f64, y_m: f64) -> bool {
        let (c, r) = self.cell_of(x_m, y_m);
        self.is_passable(c, r)
    }

    /// True when a disc of `radius_m` centred at (x, y) touches no impassable cell (cells outside the
    /// grid count as impassable).
    pub fn disc_is_free(&self, x_m: f64, y_m: f64, radius_m: f64) -> bool {
        let (gx, gy) = self.to_grid_frame(x_m, y_m);
        let res = self.resolution_m;
        let c0 = ((gx - radius_m) / res).floor() as i64;
        let c1 = ((gx + radius_m) / res).floor() as i64;
        let r0 = ((gy - radius_m) / res).floor() as i64;
        let r1 = ((gy + radius_m) / res).floor() as i64;
        let r2 = radius_m * radius_m;
        for row in r0..=r1 {
            for col in c0..=c1 {
                if self.is_passable(col, row) {
                    continue;
                }
                // Nearest point of the cell square to the centre.
                let nx = gx.clamp(col as f64 * res, (col + 1) as f64 * res);
                let ny = gy.clamp(row as f64 * res, (row + 1) as f64 * res);
                let (dx, dy) = (gx - nx, gy - ny);
                if dx * dx + dy * dy < r2 {
                    return false;
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Grid {
        let mut g = Grid::filled(
            10,
            5,
            0.1,
            Origin {
                x_m: -1.0,
                y_m: 2.0,
                yaw_rad: 0.0,
            },
            FREE,
        )
        .unwrap();
        g.set(3, 2, OCCUPIED);
        g
    }

    #[test]
    fn sizes_past_max_cells_are_refused_by_name_without_allocating() {
        for (w, h) in [(usize::MAX, 2), (200_000, 200_000), (MAX_CELLS + 1, 1)] {
            let err = Grid::filled(w, h, 0.1, Origin::default(), FREE)
                .unwrap_err()
                .to_string();
            assert!(
                err.contains(&format!("{w}x{h}")) && err.contains("cells"),
                "{err}"
            );
            let err = Grid::new(w, h, 0.1, Origin::default(), vec![FREE; 4])
                .unwrap_err()
                .to_string();
            assert!(err.contains("may hold"), "{err}");
        }
    }

    #[test]
    fn cells_and_points_convert_both_ways() {
        let g = grid();
        assert_eq!(g.cell_of(-1.0 + 0.35, 2.0 + 0.25), (3, 2));
        let (x, y) = g.cell_center(3, 2);
        assert!((x - (-0.65)).abs() < 1e-12 && (y - 2.25).abs() < 1e-12);
        assert!(!g.is_passable_at(x, y));
        assert!(g.is_passable_at(-0.95, 2.05));
        assert!(
            !g.is_passable_at(-1.05, 2.05),
            "outside the grid is not passable"
        );
        let rotated = Grid::filled(
            4,
            4,
            1.0,
            Origin {
                x_m: 0.0,
                y_m: 0.0,
                yaw_rad: std::f64::consts::FRAC_PI_2,
            },
            FREE,
        )
        .unwrap();
        assert_eq!(rotated.cell_of(-0.5, 2.5), (2, 0));
    }

    #[test]
    fn disc_touches_obstacles_by_distance() {
        let g = grid();
        // Obstacle cell spans x in [-0.7, -0.6], y in [2.2, 2.3].
        assert!(g.disc_is_free(-0.45, 2.25, 0.1));
        assert!(!g.disc_is_free(-0.45, 2.25, 0.2));
        assert!(!g.disc_is_free(-0.95, 2.05, 0.1), "the grid edge blocks");
    }

    #[test]
    fn invalid_grids_are_refused() {
        let o = Origin::default();
        assert!(Grid::new(0, 3, 0.1, o, vec![]).is_err());
        assert!(Grid::new(2, 2, 0.1, o, vec![0; 3]).is_err());
        assert!(Grid::new(1, 1, f64::NAN, o, vec![0]).is_err());
        assert!(Grid::new(1, 1, 0.1, o, vec![101]).is_err());
        assert!(Grid::new(1, 1, 0.1, o, vec![-2]).is_err());
    }
}
