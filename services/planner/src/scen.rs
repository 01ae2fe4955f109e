//! MovingAI scenario files (`.map.scen`): `version 1` (or `version 1.0`), then rows of bucket, map,
//! width, height, start x, start y, goal x, goal y, optimal length. Older files put a path before the map
//! name and print 2 or 5 decimals, or six significant digits truncated rather than rounded; lines that
//! are not scenario rows (citation blocks) are skipped.

use std::path::Path;

/// One benchmark problem, in MovingAI coordinates (x column, y row from the top).
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Difficulty bucket.
    pub bucket: u32,
    /// Map file name (any path prefix removed).
    pub map: String,
    /// Map width and height, cells.
    pub size: (usize, usize),
    /// Start (x, y).
    pub start: (i64, i64),
    /// Goal (x, y).
    pub goal: (i64, i64),
    /// Optimal octile length, cells.
    pub optimal: f64,
    /// Tolerance for matching `optimal`: one unit of its last printed decimal (a writer that truncates
    /// leaves up to one unit out, one that rounds half a unit), at least 1e-6 relative.
    pub tolerance: f64,
}

/// Errors reading a scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ScenError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The header is missing or unknown.
    #[error("{path}: line 1: expected `version 1` or `version 1.0`, found `{found}`")]
    Header {
        /// The file.
        path: String,
        /// The first line.
        found: String,
    },
}

/// Reads a scenario file.
pub fn load(path: &Path) -> Result<Vec<Scenario>, ScenError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse(&path.display().to_string(), &text)
}

/// Parses the text of a scenario file; `name` only names it in errors.
pub fn parse(name: &str, text: &str) -> Result<Vec<Scenario>, ScenError> {
    let mut lines = text.lines();
    let first = lines.next().unwrap_or("").trim();
    if !matches!(
        first.split_whitespace().collect::<Vec<_>>().as_slice(),
        ["version", "1" | "1.0"]
    ) {
        return Err(ScenError::Header {
            path: name.to_owned(),
            found: first.to_owned(),
        });
    }
    Ok(lines.filter_map(row).collect())
}

fn row(line: &str) -> Option<Scenario> {
    let f: Vec<&str> = line.split_whitespace().collect();
    if f.len() != 9 {
        return None;
    }
    let int = |s: &str| s.parse::<i64>().ok();
    let optimal_text = f[8];
    let optimal: f64 = optimal_text.parse().ok()?;
    let decimals = optimal_text.split_once('.').map_or(0, |(_, d)| d.len());
    let tolerance = 10f64.powi(-(decimals as i32)).max(1e-6 * optimal.abs());
    let map = f[1].rsplit(['/', '\\']).next().unwrap_or(f[1]).to_owned();
    Some(Scenario {
        bucket: f[0].parse().ok()?,
        map,
        size: (int(f[2])? as usize, int(f[3])? as usize),
        start: (int(f[4])?, int(f[5])?),
        goal: (int(f[6])?, int(f[7])?),
        optimal,
        tolerance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_versions_and_trailing_text() {
        let new = "version 1\n0\tarena.map\t49\t49\t19\t26\t19\t29\t3.00000000\n  url = {x},\n}\n";
        let s = parse("a.scen", new).unwrap();
        assert_eq!(s.len(), 1);
        assert_eq!(
            (s[0].start, s[0].goal, s[0].size),
            ((19, 26), (19, 29), (49, 49))
        );
        // 8 decimals: half a unit is 5e-9, below 1e-6 relative (3e-6), which wins.
        assert!((s[0].tolerance - 3e-6).abs() < 1e-12);
        let old = "version 1.0\n1 maps/dao/arena.map 49 49 1 11 1 13 2.00000\n2\tdir/x.map\t9\t9\t1\t1\t2\t2\t1.41\n";
        let s = parse("b.scen", old).unwrap();
        assert_eq!(s[0].map, "arena.map");
        assert!((s[0].tolerance - 1e-5).abs() < 1e-12);
        assert!((s[1].tolerance - 0.01).abs() < 1e-12);
        assert!(
            parse("c.scen", "version 3\n")
                .unwrap_err()
                .to_string()
                .contains("c.scen")
        );
    }

    #[test]
    fn six_significant_digits_truncated_match_and_a_wrong_length_does_not() {
        // An older DAO file prints 235.764502 as 235.764 (truncated): 0.000502 below the true length,
        // more than half a unit of the last digit but less than one.
        let truncated = "version 1\n58\tlak303d.map\t194\t194\t22\t43\t150\t176\t235.764\n";
        let s = &parse("t.scen", truncated).unwrap()[0];
        assert!((235.764502 - s.optimal).abs() <= s.tolerance);
        // A length wrong by two units of the last digit is a mismatch.
        assert!((235.766 - s.optimal).abs() > s.tolerance);
        assert!((235.762 - s.optimal).abs() > s.tolerance);
    }
}
