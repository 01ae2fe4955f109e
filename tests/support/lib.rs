//! Helpers of the workspace-level tests in `tests/`: they start the real binaries as OS processes.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The project's ONNX models folder, as a flag's value.
pub fn models() -> String {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("onnx/models")
        .display()
        .to_string()
}

/// A new empty folder under the system temp dir, named after the test process and `name`.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bvip-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A new TOML file under the system temp dir holding `config` as the table `service`.
pub fn config_file<S: serde::Serialize>(service: &str, config: &S) -> PathBuf {
    let mut file = toml::Table::new();
    let table = toml::Table::try_from(config).expect("a configuration serialises to TOML");
    file.insert(service.to_owned(), toml::Value::Table(table));
    static FILES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = FILES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let path = std::env::temp_dir().join(format!(
        "bvip-test-{service}-{}-{n}.toml",
        std::process::id()
    ));
    std::fs::write(&path, toml::to_string(&file).expect("TOML text")).expect("write the config");
    path
}

/// The directory holding the workspace's binaries (the profile directory these tests were built in).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    // target/<profile>/deps/<test> -> target/<profile>
    exe.parent()
        .and_then(|deps| deps.parent())
        .expect("test binary lives in target/<profile>/deps")
        .to_path_buf()
}

/// Path of the workspace binary `name`; panics with the command to build it when it is missing.
pub fn bin(name: &str) -> PathBuf {
    let path = bin_dir().join(name);
    assert!(
        path.is_file(),
        "{} is missing: build the binaries of this profile first (`cargo build [--release] --locked --workspace --bins`)",
        path.display()
    );
    path
}

/// Path of the release build of the workspace binary `name` (`target/release/`), for the tests that run
/// the whole loop in real time: an unoptimised MPC misses its 20 ms period. Panics with the command to
/// build it when it is missing.
pub fn release_bin(name: &str) -> PathBuf {
    let path = bin_dir()
        .parent()
        .expect("target/<profile> has a parent")
        .join("release")
        .join(name);
    assert!(
        path.is_file(),
        "{} is missing: build the release binaries first (`cargo build --release --locked --workspace --bins`)",
        path.display()
    );
    path
}

/// A free TCP port on loopback (bound, read, released).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// A child process whose stdout lines are collected; stopped with SIGTERM (then SIGKILL) when dropped.
pub struct Proc {
    name: String,
    child: Child,
    lines: mpsc::Receiver<String>,
}

impl Proc {
    /// Starts binary `name` with `args`; stderr goes to the test's stderr.
    pub fn start(name: &str, args: &[&str]) -> Self {
        Self::start_with_env(name, args, &[])
    }

    /// [`Proc::start`] with a configuration file holding the service's own `config` as its table
    /// `service` (`--config`): the typed way to set a service up.
    pub fn start_configured<S: serde::Serialize>(
        name: &str,
        args: &[&str],
        service: &str,
        config: &S,
    ) -> Self {
        let path = config_file(service, config);
        let mut all = args.to_vec();
        let path = path.to_str().expect("a UTF-8 temp path").to_owned();
        all.extend(["--config", &path]);
        Self::start_with_env(name, &all, &[])
    }

    /// [`Proc::start`] with extra environment variables.
    pub fn start_with_env(name: &str, args: &[&str], env: &[(&str, &str)]) -> Self {
        Self::start_program(name, &bin(name), args, env)
    }

    /// Starts the executable at `program` (named `name` in messages) with `args` and extra `env`.
    pub fn start_program(
        name: &str,
        program: &std::path::Path,
        args: &[&str],
        env: &[(&str, &str)],
    ) -> Self {
        let mut child = Command::new(program)
            .args(args)
            .env("RUST_LOG", "warn")
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            name: name.to_owned(),
            child,
            lines,
        }
    }

    /// The next stdout line, waiting at most `timeout`.
    pub fn line(&self, timeout: Duration) -> Option<String> {
        self.lines.recv_timeout(timeout).ok()
    }

    /// Waits for the process to exit by itself, at most `timeout`; its exit success.
    pub fn wait(&mut self, timeout: Duration) -> Option<bool> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status.success());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// Kills the process at once (SIGKILL), as a crash or a pulled cable would end it.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Sends SIGTERM and waits up to `timeout` for a clean exit; true if it exited successfully.
    pub fn terminate(&mut self, timeout: Duration) -> bool {
        if let Ok(Some(status)) = self.child.try_wait() {
            return status.success();
        }
        if let Some(pid) = rustix::process::Pid::from_raw(self.child.id() as i32) {
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
        match self.wait(timeout) {
            Some(ok) => ok,
            None => {
                let _ = self.child.kill();
                let _ = self.child.wait();
                eprintln!("{} ignored SIGTERM and was killed", self.name);
                false
            }
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.terminate(Duration::from_secs(3));
        }
    }
}

/// A `bvip router` on a fresh loopback port, listening, and the endpoint to connect to it.
pub fn router() -> (Proc, String) {
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let proc = Proc::start("bvip", &["router", "--listen", &endpoint]);
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            Instant::now() < deadline,
            "bvip router did not listen on {endpoint} within 20 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    (proc, endpoint)
}

/// Runs `command` to completion, asserts that it succeeded (showing its stderr if not) and parses its
/// stdout as JSON.
pub fn json_output(command: &mut Command) -> serde_json::Value {
    let out = command.output().expect("the command starts");
    assert!(
        out.status.success(),
        "{:?} failed: {}",
        command,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the command prints JSON")
}

/// `bvip echo TOPIC --count 1`: prints the first message on `topic` as one JSON line (read it with
/// [`Proc::line`]); gives up after `duration_s`.
pub fn echo_once(endpoint: &str, topic: &str, duration_s: u32) -> Proc {
    echo(endpoint, topic, 1, duration_s)
}

/// `bvip echo TOPIC --count N`: prints the first `count` messages on `topic`, one JSON line each;
/// gives up after `duration_s`.
pub fn echo(endpoint: &str, topic: &str, count: u32, duration_s: u32) -> Proc {
    let (count, duration) = (count.to_string(), duration_s.to_string());
    Proc::start(
        "bvip",
        &[
            "echo",
            topic,
            "--count",
            &count,
            "--duration",
            &duration,
            "--connect",
            endpoint,
        ],
    )
}

/// `bvip pub TOPIC JSON`: publishes `json` `count` times at `rate_hz`.
pub fn publish(endpoint: &str, topic: &str, json: &str, count: u32, rate_hz: u32) -> Proc {
    let (count, rate) = (count.to_string(), rate_hz.to_string());
    Proc::start(
        "bvip",
        &[
            "pub",
            topic,
            json,
            "--count",
            &count,
            "--rate",
            &rate,
            "--connect",
            endpoint,
        ],
    )
}

/// True when openssl runs; otherwise says the test skips (`deploy/tls/make-certs.sh` needs it).
pub fn have_openssl() -> bool {
    let found = Command::new("openssl").arg("version").output().is_ok();
    if !found {
        eprintln!("SKIPPED: no openssl; deploy/tls/make-certs.sh needs it");
    }
    found
}

/// Runs `deploy/tls/make-certs.sh --out OUT EXTRA...`, failing the test with its stderr if it fails.
pub fn make_certs(out: &std::path::Path, extra: &[&str]) {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/tls/make-certs.sh");
    let made = Command::new(script)
        .arg("--out")
        .arg(out)
        .arg("--ca-dir")
        .arg(ca_dir(out))
        .args(extra)
        .output()
        .expect("run deploy/tls/make-certs.sh");
    assert!(
        made.status.success(),
        "make-certs.sh {extra:?}: {}",
        String::from_utf8_lossy(&made.stderr)
    );
}

/// Where [`make_certs`] keeps the CA of the bundles in `out`: under the system temp dir, out of the
/// project (as the script keeps a user's out of the tree the containers mount); the caller removes it.
pub fn ca_dir(out: &std::path::Path) -> PathBuf {
    let name: String = out
        .display()
        .to_string()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    std::env::temp_dir().join(format!("bvip-ca{name}"))
}

/// A number field of a `walks.json` row (or of a trace sample); panics naming it when absent.
pub fn num(row: &serde_json::Value, key: &str) -> f64 {
    row[key].as_f64().unwrap_or_else(|| panic!("{key}: {row}"))
}

/// The most a stalled person may stand with no recovery begun, s: the guide's promise on any route.
pub const UNANSWERED_MAX_S: f64 = 10.0;

/// The shared ROS maps' folder (`../shared/data/maps/ros`), or `None` after saying loudly that the test
/// that needs it skips.
pub fn shared_ros_maps() -> Option<PathBuf> {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/maps/ros");
    if data.is_dir() {
        Some(data)
    } else {
        eprintln!(
            "!! SKIPPED: {} is missing: the random routes need the shared ROS maps",
            data.display()
        );
        None
    }
}

/// Runs `bvip eval` with `args`, on two threads, the project's models and `--out out`; panics unless it
/// succeeds, and returns its `walks.json`.
pub fn eval_walks(out: &std::path::Path, args: &[&str]) -> serde_json::Value {
    let status = Command::new(release_bin("bvip"))
        .arg("eval")
        .args(args)
        .args(["--jobs", "2", "--models", &models(), "--out"])
        .arg(out)
        .status()
        .expect("bvip eval runs");
    assert!(status.success(), "bvip eval: {status}");
    serde_json::from_slice(&std::fs::read(out.join("walks.json")).expect("walks.json"))
        .expect("walks.json is JSON")
}

/// One message of an MCAP recording.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// The topic relative to the robot (`status/gateway`).
    pub topic: String,
    /// The schema's name: the message's full protobuf name.
    pub schema: String,
    /// The schema's encoded `FileDescriptorSet`, as the recording carries it.
    pub schema_data: std::sync::Arc<[u8]>,
    /// Log time (the header's stamp), ns.
    pub log_ns: u64,
    /// Publish time (when the recorder received it), ns.
    pub publish_ns: u64,
    /// The protobuf payload.
    pub data: Vec<u8>,
}

impl Recorded {
    /// The payload decoded as `M`; panics naming the topic when it does not decode.
    pub fn decode<M: prost::Message + Default>(&self) -> M {
        M::decode(self.data.as_slice())
            .unwrap_or_else(|e| panic!("{} does not decode: {e}", self.topic))
    }
}

/// The messages of the MCAP recording at `path`, in file order. A recording still being written (or
/// cut short by a crash) gives the messages of its closed chunks: reading stops at the first record
/// that is not whole.
pub fn read_recording(path: &Path) -> Vec<Recorded> {
    let bytes = std::fs::read(path).unwrap_or_default();
    let Ok(stream) = mcap::MessageStream::new(&bytes) else {
        return Vec::new();
    };
    // One copy of each schema's descriptors, shared by its messages.
    let mut schema_data: std::collections::HashMap<u16, std::sync::Arc<[u8]>> = Default::default();
    stream
        .map_while(Result::ok)
        .map(|m| {
            let data = m.channel.schema.as_ref().map(|s| {
                schema_data
                    .entry(s.id)
                    .or_insert_with(|| std::sync::Arc::from(&*s.data))
                    .clone()
            });
            let topic = m.channel.topic.clone();
            let relative = topic.splitn(3, '/').nth(2).unwrap_or(&topic).to_owned();
            Recorded {
                topic: relative,
                schema: m
                    .channel
                    .schema
                    .as_ref()
                    .map_or(String::new(), |s| s.name.clone()),
                schema_data: data.unwrap_or_else(|| std::sync::Arc::from(&[][..])),
                log_ns: m.log_time,
                publish_ns: m.publish_time,
                data: m.data.into_owned(),
            }
        })
        .collect()
}

/// The safety properties of a test that nextest retries for timing noise (`.config/nextest.toml`):
/// a safety property that fails once is a failure, so [`SafetyLedger::check`] writes the failure
/// where every later try of the same test in the same `cargo nextest run` finds it
/// ([`SafetyLedger::open`] fails that try at once). What is retried is only what the tests assert
/// of a real-time run's progress (the goal reached, the pace), never what they assert of its safety.
pub struct SafetyLedger {
    path: Option<PathBuf>,
}

impl SafetyLedger {
    /// The ledger of the test `name` (unique among the tests); panics when an earlier try of it in
    /// this run failed a safety property. Outside nextest (no `NEXTEST_RUN_ID`) nothing retries, and
    /// nothing is kept.
    pub fn open(name: &str) -> Self {
        Self::at(std::env::var("NEXTEST_RUN_ID").ok().map(|run| {
            std::env::temp_dir()
                .join(format!("bvip-safety-{run}"))
                .join(name)
        }))
    }

    /// The ledger kept in the file `path` (none: nothing kept).
    fn at(path: Option<PathBuf>) -> Self {
        if let Some(p) = &path
            && let Ok(earlier) = std::fs::read_to_string(p)
        {
            panic!(
                "an earlier try of this test in this run failed a safety property, which no \
                 retry may hide: {earlier} ({})",
                p.display()
            );
        }
        Self { path }
    }

    /// Fails the test, and every later try of it in this run, unless `ok`.
    #[track_caller]
    pub fn check(&self, ok: bool, what: impl FnOnce() -> String) {
        if ok {
            return;
        }
        let message = what();
        if let Some(p) = &self.path {
            if let Some(dir) = p.parent() {
                let _ = std::fs::create_dir_all(dir);
            }
            if let Err(e) = std::fs::write(p, &message) {
                eprintln!("safety ledger: cannot write {}: {e}", p.display());
            }
        }
        panic!("safety property failed: {message}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_safety_failure_fails_every_later_try() {
        let dir = scratch("ledger");
        let path = dir.join("run").join("a-test");
        let ledger = SafetyLedger::at(Some(path.clone()));
        ledger.check(true, || {
            unreachable!("a property that holds writes nothing")
        });
        assert!(!path.exists());
        let failed = std::panic::catch_unwind(|| ledger.check(false, || "2 collisions".into()));
        assert!(failed.is_err());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "2 collisions");
        let retried = std::panic::catch_unwind(|| SafetyLedger::at(Some(path.clone())));
        assert!(retried.is_err(), "the next try fails at once");
        // Another test's ledger is its own.
        SafetyLedger::at(Some(dir.join("run").join("another-test")));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
