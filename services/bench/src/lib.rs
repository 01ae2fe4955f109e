//! Shared helpers of the benchmarks (`cargo bench --bench NAME`): latency statistics and the flat JSON
//! report each benchmark prints and writes to `target/bench/NAME.json`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Errors writing a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The report file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// Order statistics of a set of samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Number of samples.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest sample.
    pub max: f64,
    /// Arithmetic mean.
    pub mean: f64,
}

/// The `q`-quantile (0..=1) of sorted samples, nearest-rank; `None` when empty.
pub fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = (q.clamp(0.0, 1.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// p50, p99, max and mean of `samples` (NaNs ignored); `None` when there is no finite sample.
pub fn summarize(samples: &[f64]) -> Option<Summary> {
    let mut sorted: Vec<f64> = samples.iter().copied().filter(|x| x.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    Some(Summary {
        count: sorted.len(),
        p50: quantile(&sorted, 0.50)?,
        p99: quantile(&sorted, 0.99)?,
        max: *sorted.last()?,
        mean: sorted.iter().sum::<f64>() / sorted.len() as f64,
    })
}

/// Mean and population standard deviation of `x`; (0, 0) when empty.
pub fn mean_std(x: &[f64]) -> (f64, f64) {
    if x.is_empty() {
        return (0.0, 0.0);
    }
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// The time of each of `n` calls of `f`, µs (no warm-up: see [`time_us`]).
pub fn samples_us(n: usize, mut f: impl FnMut()) -> Vec<f64> {
    (0..n)
        .map(|_| {
            let t = std::time::Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect()
}

/// [`summarize`] of `n` timed calls of `f` after up to 10 warm-up calls, µs. `n` must be at least 1.
pub fn time_us(n: usize, mut f: impl FnMut()) -> Summary {
    for _ in 0..n.min(10) {
        f();
    }
    summarize(&samples_us(n, f)).expect("at least one timed call")
}

/// A benchmark's figures: flat `name -> number`, printed and written as JSON.
#[derive(Debug, Default)]
pub struct Report {
    name: String,
    figures: BTreeMap<String, serde_json::Value>,
}

impl Report {
    /// An empty report for the benchmark `name`.
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            figures: BTreeMap::new(),
        }
    }

    /// Records one figure.
    pub fn set(&mut self, key: &str, value: impl Into<serde_json::Value>) {
        self.figures.insert(key.to_owned(), value.into());
    }

    /// Records `<prefix>_p50`, `_p99`, `_max`, `_mean` and `_count` of a summary.
    pub fn set_summary(&mut self, prefix: &str, s: &Summary) {
        self.set(&format!("{prefix}_p50"), s.p50);
        self.set(&format!("{prefix}_p99"), s.p99);
        self.set(&format!("{prefix}_max"), s.max);
        self.set(&format!("{prefix}_mean"), s.mean);
        self.set(&format!("{prefix}_count"), s.count as u64);
    }

    /// The figures recorded so far.
    pub fn figures(&self) -> &BTreeMap<String, serde_json::Value> {
        &self.figures
    }

    /// Writes `<target>/bench/<name>.json` and returns its path.
    pub fn write(&self) -> Result<PathBuf, ReportError> {
        let dir = target_dir().join("bench");
        let path = dir.join(format!("{}.json", self.name));
        let io = |source| ReportError::Io {
            path: path.clone(),
            source,
        };
        std::fs::create_dir_all(&dir).map_err(io)?;
        let text = serde_json::to_string_pretty(&self.figures).expect("numbers always serialize");
        std::fs::write(&path, text + "\n").map_err(io)?;
        Ok(path)
    }
}

/// Cargo's target directory: `CARGO_TARGET_DIR`, else the `target` folder the running binary lives in.
pub fn target_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("CARGO_TARGET_DIR") {
        return PathBuf::from(dir);
    }
    std::env::current_exe()
        .ok()
        .and_then(|exe| {
            exe.ancestors()
                .find(|p| p.file_name().is_some_and(|n| n == "target"))
                .map(Path::to_path_buf)
        })
        .unwrap_or_else(|| PathBuf::from("target"))
}

/// The shared real data (`../shared/data` beside the project's root), if present.
///
/// Tests and benchmarks that need it call [`shared_data_or_skip`]; this returns `None` when it is absent.
pub fn shared_data_dir() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = root.join("../shared/data");
    dir.is_dir().then(|| dir.canonicalize().unwrap_or(dir))
}

/// The shared data folder, or `None` after saying loudly on stderr that `test` is skipped. CI says so
/// too, once per run, before the tests start (`.ci/run`).
pub fn shared_data_or_skip(test: &str) -> Option<PathBuf> {
    let dir = shared_data_dir();
    if dir.is_none() {
        eprintln!("SKIPPED {test}: ../shared/data is missing (expected beside the project's root)");
    }
    dir
}

/// The Python of the model pipeline's virtual environment (`onnx/venv.sh`: `$ONNX_VENV`, else
/// `onnx/.venv`), or `python3` when none was made.
pub fn model_python() -> PathBuf {
    let venv = std::env::var_os("ONNX_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../onnx/.venv"));
    let python = venv.join("bin/python");
    if python.is_file() {
        python
    } else {
        PathBuf::from("python3")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_nearest_rank() {
        let xs: Vec<f64> = (1..=100).map(f64::from).collect();
        let s = summarize(&xs).unwrap();
        assert_eq!((s.p50, s.p99, s.max, s.count), (50.0, 99.0, 100.0, 100));
        assert_eq!(s.mean, 50.5);
        assert_eq!(quantile(&[7.0], 0.99), Some(7.0));
        assert!(summarize(&[]).is_none());
        assert!(summarize(&[f64::NAN]).is_none());
    }

    #[test]
    fn report_is_flat() {
        let mut r = Report::new("unit");
        r.set("a_us", 1.5);
        r.set_summary("lat_us", &summarize(&[1.0, 2.0, 3.0]).unwrap());
        let text = serde_json::to_string(r.figures()).unwrap();
        assert!(text.contains("\"lat_us_p99\":3.0"), "{text}");
        assert!(text.contains("\"a_us\":1.5"), "{text}");
        assert!(target_dir().ends_with("target"));
    }
}
