//! The processes `bvip up` runs: each service started from its binary as its own OS process, its output
//! in a log file, restarted when it exits on its own, and stopped cleanly (SIGTERM, then SIGKILL after a
//! grace period) at the end.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use tokio::process::{Child, Command};

/// How long a process has after SIGTERM before it is killed.
pub const STOP_GRACE: Duration = Duration::from_secs(5);

/// What to start: a binary with its arguments. It inherits this process's environment but for the
/// `BVIP_*` variables: `bvip up` has merged those into the configuration file it passes, and a
/// variable left in place would override that file, this run's own settings included.
#[derive(Debug, Clone)]
pub struct Spec {
    /// The service's name (the log file's and the restart count's).
    pub name: String,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
}

struct Running {
    spec: Spec,
    child: Child,
}

/// The running processes, in start order.
pub struct Fleet {
    log_dir: PathBuf,
    running: Vec<Running>,
    restarts: BTreeMap<String, u64>,
}

impl Fleet {
    /// An empty fleet writing its logs (`<name>.log`) and `pids.json` under `log_dir`.
    pub fn new(log_dir: &Path) -> anyhow::Result<Self> {
        std::fs::create_dir_all(log_dir)
            .with_context(|| format!("cannot create the log folder {}", log_dir.display()))?;
        Ok(Self {
            log_dir: log_dir.to_owned(),
            running: Vec::new(),
            restarts: BTreeMap::new(),
        })
    }

    /// The executable `name` next to `bin_dir`, or an error saying how to build it.
    pub fn binary(bin_dir: &Path, name: &str) -> anyhow::Result<PathBuf> {
        let path = bin_dir.join(name);
        anyhow::ensure!(
            path.is_file(),
            "{} not found: build every binary first (`cargo build --release --locked --workspace --bins`, or \
             without --release for a debug build) or point --bin-dir at them",
            path.display()
        );
        Ok(path)
    }

    fn spawn(&self, spec: &Spec) -> anyhow::Result<Child> {
        let log_path = self.log_dir.join(format!("{}.log", spec.name));
        let log = File::options()
            .create(true)
            .append(true)
            .open(&log_path)
            .with_context(|| format!("cannot open {}", log_path.display()))?;
        let err = log.try_clone().context("cannot share the log file")?;
        let mut command = Command::new(&spec.program);
        for (key, _) in std::env::vars_os() {
            if key.to_string_lossy().starts_with(bvip_node::ENV_PREFIX) {
                command.env_remove(key);
            }
        }
        command
            .args(&spec.args)
            .stdin(std::process::Stdio::null())
            .stdout(log)
            .stderr(err)
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("cannot start {}", spec.program.display()))
    }

    /// Starts `spec`.
    pub fn start(&mut self, spec: Spec) -> anyhow::Result<()> {
        let child = self.spawn(&spec)?;
        tracing::info!(service = %spec.name, pid = child.id(), "started");
        self.running.push(Running { spec, child });
        self.write_pids()
    }

    /// `pids.json` in the log folder: service name → pid, for tools and tests that need to reach one.
    fn write_pids(&self) -> anyhow::Result<()> {
        let pids: BTreeMap<&str, u32> = self
            .running
            .iter()
            .filter_map(|r| Some((r.spec.name.as_str(), r.child.id()?)))
            .collect();
        let path = self.log_dir.join("pids.json");
        std::fs::write(&path, serde_json::to_string_pretty(&pids)?)
            .with_context(|| format!("cannot write {}", path.display()))
    }

    /// Restarts every process that exited since the last call; returns their names and exit statuses.
    pub fn restart_exited(&mut self) -> anyhow::Result<Vec<(String, String)>> {
        let mut exited = Vec::new();
        for i in 0..self.running.len() {
            let status = self.running[i]
                .child
                .try_wait()
                .context("cannot poll a child")?;
            if let Some(status) = status {
                let spec = self.running[i].spec.clone();
                tracing::warn!(service = %spec.name, %status, "exited; restarting it");
                self.running[i].child = self.spawn(&spec)?;
                *self.restarts.entry(spec.name.clone()).or_default() += 1;
                exited.push((spec.name, status.to_string()));
            }
        }
        if !exited.is_empty() {
            self.write_pids()?;
        }
        Ok(exited)
    }

    /// Stops `name` (SIGTERM, then SIGKILL after [`STOP_GRACE`]) and starts it again from its spec:
    /// a restart asked for, not one after a failure, so [`Fleet::restarts`] does not count it. Returns
    /// whether the process had to be killed.
    pub async fn restart(&mut self, name: &str) -> anyhow::Result<bool> {
        let i = self
            .running
            .iter()
            .position(|r| r.spec.name == name)
            .with_context(|| format!("no process named {name} to restart"))?;
        let child = &mut self.running[i].child;
        if let Some(pid) = child
            .id()
            .and_then(|id| rustix::process::Pid::from_raw(id as i32))
        {
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
        let killed = tokio::time::timeout(STOP_GRACE, child.wait())
            .await
            .is_err();
        if killed {
            let _ = child.kill().await;
        }
        let spec = self.running[i].spec.clone();
        self.running[i].child = self.spawn(&spec)?;
        tracing::info!(service = %spec.name, pid = self.running[i].child.id(), "restarted as asked");
        self.write_pids()?;
        Ok(killed)
    }

    /// The first process that has exited, with its status, without restarting it.
    pub fn first_exited(&mut self) -> anyhow::Result<Option<(String, String)>> {
        for r in &mut self.running {
            if let Some(status) = r.child.try_wait().context("cannot poll a child")? {
                return Ok(Some((r.spec.name.clone(), status.to_string())));
            }
        }
        Ok(None)
    }

    /// How often each service was restarted.
    pub fn restarts(&self) -> &BTreeMap<String, u64> {
        &self.restarts
    }

    /// The log file of `name`.
    pub fn log_path(&self, name: &str) -> PathBuf {
        self.log_dir.join(format!("{name}.log"))
    }

    /// [`Fleet::stop`], saying as `tool` which processes had to be killed.
    pub async fn stop_saying(&mut self, tool: &str) {
        let killed = self.stop().await;
        if !killed.is_empty() {
            eprintln!("{tool}: killed after {STOP_GRACE:?} without stopping: {killed:?}");
        }
    }

    /// Stops every process, the last started first: SIGTERM, then SIGKILL after [`STOP_GRACE`].
    /// Returns the names of those that had to be killed.
    pub async fn stop(&mut self) -> Vec<String> {
        let mut killed = Vec::new();
        for r in self.running.iter_mut().rev() {
            if let Some(pid) = r
                .child
                .id()
                .and_then(|id| rustix::process::Pid::from_raw(id as i32))
            {
                let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
            }
        }
        for r in self.running.iter_mut().rev() {
            if tokio::time::timeout(STOP_GRACE, r.child.wait())
                .await
                .is_err()
            {
                let _ = r.child.kill().await;
                killed.push(r.spec.name.clone());
            }
        }
        self.running.clear();
        killed
    }
}
