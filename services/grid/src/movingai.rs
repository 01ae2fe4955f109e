//! MovingAI benchmark maps (`type octile`, `height H`, `width W`, `map`, then H rows of W cells).
//!
//! `.` `G` `S` are passable, `@` `O` `T` `W` blocked; text after the H rows (citation blocks) is ignored.
//! MovingAI's y counts rows from the top; grids count rows from the bottom, so MovingAI (x, y) is grid
//! cell (x, H - 1 - y): use [`to_grid_cell`] and [`from_grid_cell`]. Resolution is 1 m per cell, origin 0.

use std::path::Path;

use crate::{FREE, Grid, GridError, OCCUPIED, Origin};

/// Loads a `.map` file.
pub fn load(path: &Path) -> Result<Grid, GridError> {
    let text = std::fs::read_to_string(path).map_err(|e| GridError::io(path, e))?;
    parse(path, &text)
}

/// Parses the text of a `.map` file; `path` only names it in errors.
pub fn parse(path: &Path, text: &str) -> Result<Grid, GridError> {
    let mut lines = text.lines().enumerate();
    let mut header = |key: &str| -> Result<(usize, String), GridError> {
        let (n, line) = lines
            .next()
            .ok_or_else(|| GridError::format(path, "header", format!("ends before `{key}`")))?;
        let mut parts = line.split_whitespace();
        if parts.next() != Some(key) {
            return Err(GridError::format(
                path,
                format!("line {}", n + 1),
                format!("expected `{key} ...`, found `{}`", line.trim()),
            ));
        }
        Ok((n + 1, parts.collect::<Vec<_>>().join(" ")))
    };
    let (_, kind) = header("type")?;
    if kind != "octile" {
        return Err(GridError::format(
            path,
            "line 1",
            format!("type `{kind}` is not `octile`"),
        ));
    }
    let number = |(n, v): (usize, String), what: &str| {
        v.parse::<usize>().ok().filter(|&x| x > 0).ok_or_else(|| {
            GridError::format(
                path,
                format!("line {n}"),
                format!("{what} `{v}` is not a positive integer"),
            )
        })
    };
    let height = number(header("height")?, "height")?;
    let width = number(header("width")?, "width")?;
    header("map")?;
    // Untrusted sizes: check them against the file before allocating, so that a short file with a
    // huge header is an error rather than gigabytes of cells (or a product that wraps).
    if width.checked_mul(height).is_none_or(|n| n > text.len()) {
        return Err(GridError::format(
            path,
            "map",
            format!(
                "{width}x{height} cells where the file has {} bytes",
                text.len()
            ),
        ));
    }
    let mut cells = vec![FREE; width * height];
    for y in 0..height {
        let (n, line) = lines.next().ok_or_else(|| {
            GridError::format(
                path,
                "map",
                format!("{y} rows where the header says {height}"),
            )
        })?;
        let row = line.trim_end_matches('\r');
        if row.chars().count() != width {
            return Err(GridError::format(
                path,
                format!("line {}", n + 1),
                format!(
                    "{} cells where the header says width {width}",
                    row.chars().count()
                ),
            ));
        }
        let grid_row = height - 1 - y;
        for (x, c) in row.chars().enumerate() {
            cells[grid_row * width + x] = match c {
                '.' | 'G' | 'S' => FREE,
                '@' | 'O' | 'T' | 'W' => OCCUPIED,
                other => {
                    return Err(GridError::format(
                        path,
                        format!("line {}, column {}", n + 1, x + 1),
                        format!("unknown terrain `{other}`"),
                    ));
                }
            };
        }
    }
    Grid::new(width, height, 1.0, Origin::default(), cells)
}

/// Grid cell (column, row) of MovingAI cell (x, y) on a map of `height` rows.
pub fn to_grid_cell(height: usize, x: i64, y: i64) -> (i64, i64) {
    (x, height as i64 - 1 - y)
}

/// MovingAI cell (x, y) of grid cell (column, row) on a map of `height` rows.
pub fn from_grid_cell(height: usize, col: i64, row: i64) -> (i64, i64) {
    (col, height as i64 - 1 - row)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_flips_rows() {
        let g = parse(
            Path::new("t.map"),
            "type octile\nheight 2\nwidth 3\nmap\n.@.\nGTS\ntrailing citation\n",
        )
        .unwrap();
        assert_eq!((g.width(), g.height()), (3, 2));
        let (c, r) = to_grid_cell(2, 1, 0);
        assert_eq!(g.value(c, r), Some(OCCUPIED));
        let (c, r) = to_grid_cell(2, 1, 1);
        assert_eq!(g.value(c, r), Some(OCCUPIED));
        assert_eq!(g.value(0, 0), Some(FREE));
        assert_eq!(from_grid_cell(2, c, r), (1, 1));
    }

    #[test]
    fn errors_name_the_line() {
        for (text, needle) in [
            ("type grid\nheight 1\nwidth 1\nmap\n.\n", "line 1"),
            ("type octile\nheight x\nwidth 1\nmap\n.\n", "line 2"),
            ("type octile\nheight 2\nwidth 2\nmap\n..\n", "1 rows"),
            ("type octile\nheight 1\nwidth 2\nmap\n...\n", "line 5"),
            ("type octile\nheight 1\nwidth 2\nmap\n.?\n", "column 2"),
            (
                "type octile\nheight 100000\nwidth 100000\nmap\n..\n",
                "100000x100000 cells",
            ),
            (
                "type octile\nheight 4294967296\nwidth 4294967296\nmap\n.\n",
                "4294967296x4294967296 cells",
            ),
        ] {
            let err = parse(Path::new("bad.map"), text).unwrap_err().to_string();
            assert!(
                err.contains("bad.map") && err.contains(needle),
                "{text:?}: {err}"
            );
        }
    }
}
