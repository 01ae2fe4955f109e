//! `docker-compose up` on this machine, as a user runs it: the image built with no registry
//! (`deploy/docker/rootfs.sh` from the release binaries, then compose's own `build:` FROM scratch), a router, the five services and
//! `bvip guide` each in their own container; the simulated person reaches the goal, also when the
//! predictor is replaced mid-run, and through faults on the secured link (mutual TLS over QUIC + access
//! control, `deploy/*/tls.yml`): the robot cut off past Zenoh's lease, a flapping link, packet loss
//! with latency, the router restarted, the gateway killed and restarted; containers with another role's
//! certificate cannot command the gateway. Every figure here is simulated. Runs alone (see `.config/nextest.toml`):
//! the loop needs the machine's cores in real time. Without a Docker engine the tests say so and skip.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use bvip_system_tests::{SafetyLedger, ca_dir, have_openssl, make_certs, release_bin};

fn project_root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn docker_engine_answers() -> bool {
    Command::new("docker")
        .args(["info", "--format", "{{.ServerVersion}}"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// A compose project of its own (name, image tag, and for the secured link its certificates), taken down
/// with its image and certificates when dropped.
struct Project {
    name: String,
    image: String,
    /// The bundles' folder (`BVIP_CERTS`: each container is given its own bundle from it), when secured.
    certs: Option<PathBuf>,
    /// The test's safety properties, which no retry may hide.
    safety: SafetyLedger,
}

/// The compose files of the secured link on one machine.
const SECURED: [&str; 6] = [
    "-f",
    "docker-compose.yml",
    "-f",
    "deploy/laptop/tls.yml",
    "-f",
    "deploy/robot/tls.yml",
];

impl Project {
    fn new(label: &str) -> Self {
        let id = format!("{}{label}", std::process::id());
        Self {
            name: format!("bvipci{id}"),
            image: format!("bvip:ci{id}"),
            certs: None,
            safety: SafetyLedger::open(&format!("compose-{label}")),
        }
    }

    fn compose(&self, args: &[&str]) -> Command {
        let mut c = Command::new("docker-compose");
        c.current_dir(project_root());
        if let Some(certs) = &self.certs {
            c.args(SECURED).env("BVIP_CERTS", certs);
            if !running_as_root() {
                // The keys are the test user's, mode 0600: the containers run as that user.
                c.env("BVIP_USER", format!("{}:{}", id("-u"), id("-g")));
            }
        }
        c.args(["--project-name", &self.name, "--ansi", "never"])
            .args(args)
            .env("BVIP_IMAGE", &self.image)
            // The router on a free loopback port of the host, not 7447 (which a user's router may hold).
            .env("BVIP_ROUTER_PUBLISH", "127.0.0.1:")
            .env("BVIP_GUIDE_TIMEOUT", "150");
        c
    }

    /// Runs `docker-compose` with `args` to its end and returns what it printed, failing the test with
    /// the end of it if it fails.
    fn run(&self, args: &[&str]) -> String {
        let out = self.compose(args).output().expect("run docker-compose");
        let text = printed(&out);
        assert!(
            out.status.success(),
            "docker-compose {args:?} failed ({}):\n{}",
            out.status,
            last_lines(&text)
        );
        text
    }

    /// A project labelled `label` with its image built; `None` (the test skips, saying so) without a
    /// Docker engine.
    fn with_image(label: &str) -> Option<Self> {
        if !docker_engine_answers() {
            eprintln!(
                "SKIPPED: no Docker engine answers `docker info`; the compose tests need one"
            );
            return None;
        }
        let project = Self::new(label);
        project.build_image();
        Some(project)
    }

    /// [`Self::with_image`] on the secured link: the project's own bundles made by
    /// `deploy/tls/make-certs.sh` (the router's and one per role), a stranger signed by the same CA
    /// (`intruder`) and another CA's bundles named like ours (`foreign/`).
    fn secured(label: &str) -> Option<Self> {
        if !have_openssl() {
            return None;
        }
        let mut project = Self::with_image(label)?;
        // One level under the temp dir: make-certs.sh opens the folder it makes to the containers' user,
        // not the parents it would make on the way.
        let out = std::env::temp_dir().join(format!("bvip-certs-{}", project.name));
        project.certs = Some(out.clone());
        let owner: &[&str] = if running_as_root() {
            &["--owner", "10001:10001"]
        } else {
            &[]
        };
        make_certs(&out, owner);
        make_certs(
            &out,
            &[owner, &["--identity", "intruder:bvip-intruder"]].concat(),
        );
        make_certs(&out.join("foreign"), owner);
        Some(project)
    }

    /// The host's address of the router's published QUIC (UDP) port, e.g. `127.0.0.1:49153`.
    fn router_address(&self) -> String {
        self.run(&["port", "--protocol", "udp", "router", "7447"])
            .trim()
            .to_owned()
    }

    /// `bvip` on the host as the operator's client of the project's secured router.
    fn operator_tool(&self) -> Command {
        let certs = self.certs.as_ref().expect("a secured project");
        let mut c = Command::new(release_bin("bvip"));
        c.arg("--tls")
            .arg(certs.join("operator"))
            .args(["--mode", "client", "--connect"])
            .arg(format!("quic/{}", self.router_address()));
        for (k, _) in std::env::vars().filter(|(k, _)| k.starts_with("BVIP_")) {
            c.env_remove(k);
        }
        c
    }

    /// The gateway's status, read on the host through the secured router with the operator's bundle.
    fn gateway_status(&self) -> serde_json::Value {
        let out = self
            .operator_tool()
            .args(["echo", "status/gateway", "-n", "1", "--duration", "10"])
            .output()
            .expect("run bvip echo");
        let text = String::from_utf8_lossy(&out.stdout);
        serde_json::from_str(text.lines().next().unwrap_or_default())
            .unwrap_or_else(|e| panic!("no gateway status ({e}):\n{}", tail(&out)))
    }

    /// `bvip pub` of 50 `command`s from a container of the laptop's image with the bundle `bundle` (a
    /// folder under the project's certificates) in place of the operator's.
    fn publish_as(&self, bundle: &str, command: Publication) -> Output {
        let certs = self.certs.as_ref().expect("a secured project");
        let mount = format!("{}:/opt/bvip/as:ro", certs.join(bundle).display());
        self.compose(&["run", "--rm", "--no-deps", "-v", &mount])
            .args(["-e", "BVIP_BUS__TLS=/opt/bvip/as", "guide"])
            .args(["bvip", "pub", command.topic, command.json])
            .args(["-n", "50", "--rate", "50", "--wait", "1"])
            .output()
            .expect("docker-compose run")
    }

    /// Builds the project's image as a user does, with no registry: `deploy/docker/rootfs.sh` stages
    /// the root filesystem from the release binaries the README's test command built, and compose's
    /// own `build:` (deploy/docker/Dockerfile.rootfs, FROM scratch) makes the image. Every service
    /// names that one image, so building the router's builds them all.
    fn build_image(&self) {
        release_bin("bvip");
        let started = Instant::now();
        let stage = Command::new(project_root().join("deploy/docker/rootfs.sh"))
            .env("BVIP_SKIP_CARGO", "1")
            .output()
            .expect("run deploy/docker/rootfs.sh");
        assert!(
            stage.status.success(),
            "rootfs.sh failed:\n{}",
            tail(&stage)
        );
        let compose_build = self.run(&["build", "router"]);
        eprintln!(
            "image {} built in {:.1} s: {} {}",
            self.image,
            started.elapsed().as_secs_f64(),
            String::from_utf8_lossy(&stage.stdout).trim(),
            last_lines(&compose_build).lines().last().unwrap_or("")
        );
    }

    /// Returns once `bvip guide` has reported `seconds` of guiding (mid-run).
    fn wait_until_guided_for(&self, seconds: f64) {
        let deadline = Instant::now() + Duration::from_secs(120);
        let under_way = |log: &str| {
            log.lines()
                .filter_map(|l| l.split("bvip guide: t").nth(1))
                .filter_map(|t| t.split_whitespace().next()?.parse::<f64>().ok())
                .any(|t| t >= seconds)
        };
        while !under_way(&self.run(&["logs", "--no-color", "guide"])) {
            assert!(Instant::now() < deadline, "the run never got under way");
            std::thread::sleep(Duration::from_millis(500));
        }
    }

    /// Waits for `bvip guide` to exit: every service's log, and whether it succeeded (the goal
    /// reached), which [`Self::guide_summary`] checks after the run's safety.
    fn wait_for_guide(&self) -> (String, bool) {
        let wait = Command::new("docker")
            .args(["wait", &self.container("guide")])
            .output()
            .expect("docker wait");
        let log = self.run(&["logs", "--no-color"]);
        (log, String::from_utf8_lossy(&wait.stdout).trim() == "0")
    }

    /// The id of `service`'s container.
    fn container(&self, service: &str) -> String {
        self.run(&["ps", "-q", service]).trim().to_owned()
    }

    /// The summary `bvip guide` wrote in its container (after it exited), checked: no collision (a
    /// safety property), then that `bvip guide` succeeded with the goal reached.
    fn guide_summary(&self, (log, succeeded): &(String, bool)) -> serde_json::Value {
        let id = self.container("guide");
        let copy: PathBuf = std::env::temp_dir().join(format!("{}-summary.json", self.name));
        let cp = Command::new("docker")
            .args(["cp", &format!("{id}:/tmp/summary.json")])
            .arg(&copy)
            .output()
            .expect("docker cp");
        assert!(
            cp.status.success(),
            "no summary in the guide container:\n{}",
            last_lines(log)
        );
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&copy).unwrap()).unwrap();
        let _ = std::fs::remove_file(&copy);
        eprintln!(
            "compose run (simulated): {}",
            serde_json::to_string(&summary).unwrap()
        );
        self.safety.check(summary["collisions"] == 0, || {
            format!("contacts: {summary}")
        });
        assert!(*succeeded, "bvip guide failed:\n{}", last_lines(log));
        assert_eq!(summary["reached_goal"], true, "{}", last_lines(log));
        summary
    }
}

impl Drop for Project {
    fn drop(&mut self) {
        let _ = self
            .compose(&["down", "--volumes", "--remove-orphans", "--timeout", "10"])
            .output();
        let _ = Command::new("docker").args(["rmi", &self.image]).output();
        if let Some(out) = &self.certs {
            let _ = std::fs::remove_dir_all(ca_dir(out));
            let _ = std::fs::remove_dir_all(ca_dir(&out.join("foreign")));
            let _ = std::fs::remove_dir_all(out);
        }
    }
}

fn running_as_root() -> bool {
    id("-u") == "0"
}

/// `id -u` or `id -g`.
fn id(flag: &str) -> String {
    let out = Command::new("id").arg(flag).output().expect("run id");
    String::from_utf8_lossy(&out.stdout).trim().to_owned()
}

/// Everything a command printed, stdout then stderr.
fn printed(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// The last 60 lines of `text`, for failure messages.
fn last_lines(text: &str) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(60)..].join("\n")
}

fn tail(out: &Output) -> String {
    last_lines(&printed(out))
}

#[test]
fn compose_up_guides_the_default_person_to_the_goal() {
    let Some(project) = Project::with_image("up") else {
        return;
    };
    let started = Instant::now();
    // `--exit-code-from guide`: compose's status is the guide's (the goal reached or not).
    let out = project
        .compose(&["up", "--exit-code-from", "guide", "--no-color"])
        .output()
        .expect("run docker-compose up");
    eprintln!(
        "docker-compose up ran {:.1} s",
        started.elapsed().as_secs_f64()
    );
    project.guide_summary(&(printed(&out), out.status.success()));
}

#[test]
fn the_predictor_replaced_mid_run_by_another_model_still_guides_the_person_to_the_goal() {
    let Some(project) = Project::with_image("swap") else {
        return;
    };
    project.run(&["up", "--detach", "--no-color"]);
    project.wait_until_guided_for(8.0);
    // The CNN predictor stopped and removed; a TCN one (streaming) started in its place.
    let swapped = Instant::now();
    project.run(&["rm", "--stop", "--force", "predictor"]);
    let out = project
        .compose(&["up", "--detach", "--no-deps", "--no-color", "predictor"])
        .env("BVIP_HMP_MODEL", "tcn")
        .output()
        .expect("docker-compose up predictor");
    assert!(out.status.success(), "{}", tail(&out));
    eprintln!(
        "predictor replaced in {:.1} s",
        swapped.elapsed().as_secs_f64()
    );
    let guided = project.wait_for_guide();
    project.guide_summary(&guided);
    let predictor = project.run(&["logs", "--no-color", "predictor"]);
    assert!(
        predictor.contains("task=\"hmp\" model=tcn"),
        "the new predictor runs the TCN HMP:\n{}",
        last_lines(&predictor)
    );
}

/// The gateway's mode and the age of its newest accepted velocity command, from a status.
fn mode_and_command_age(status: &serde_json::Value) -> (String, f64) {
    (
        status["mode"].as_str().unwrap_or_default().to_owned(),
        status["last_velocity_command_age_s"]
            .as_f64()
            .unwrap_or(f64::NAN),
    )
}

/// A command a test publishes: its topic and its message as JSON.
#[derive(Clone, Copy)]
struct Publication {
    topic: &'static str,
    json: &'static str,
}

const VELOCITY: Publication = Publication {
    topic: "cmd/velocity",
    json: r#"{"twist": {"vx": 0.3}}"#,
};
const LEASH: Publication = Publication {
    topic: "cmd/leash",
    json: r#"{"target_tension_n": 3.0, "payout_limit_m": 2.0, "valid_for_s": 0.5}"#,
};
const ESTOP: Publication = Publication {
    topic: "cmd/estop",
    json: r#"{"engage": true, "reason": "test"}"#,
};

/// What the gateway has accepted, from its status: its mode, and whether it ever took a velocity and a
/// leash command (their ages are huge until then).
fn accepted(status: &serde_json::Value) -> (String, bool, bool) {
    let (mode, velocity_age) = mode_and_command_age(status);
    let leash_age = status["last_leash_command_age_s"]
        .as_f64()
        .unwrap_or(f64::NAN);
    (mode, velocity_age < 1e9, leash_age < 1e9)
}

#[test]
fn only_the_mpcs_certificate_commands_the_gateway_and_only_the_operators_stops_it() {
    let Some(project) = Project::secured("acl") else {
        return;
    };
    // The secured router and the robot's gateway only: nothing else commands it.
    project.run(&["up", "--detach", "--no-color", "gateway"]);
    let (mode, _) = mode_and_command_age(&project.gateway_status());
    assert_eq!(mode, "GATEWAY_MODE_IDLE", "never commanded yet");

    // Another CA's certificate, even one named like the mpc's: refused at the handshake.
    let foreign = project.publish_as("foreign/mpc", VELOCITY);
    project.safety.check(!foreign.status.success(), || {
        format!("a foreign CA's client joined:\n{}", tail(&foreign))
    });
    let text = printed(&foreign);
    let why = text
        .lines()
        .find(|l| l.contains("handshake failed"))
        .or_else(|| text.lines().find(|l| l.starts_with("Error:")))
        .unwrap_or("");
    eprintln!("foreign CA refused: {why}");
    // The project's CA, but another role's identity (or none the router knows): connected, publishing,
    // and never obeyed — counted at the gateway, which would report any command it took.
    let wrong = [
        (VELOCITY, ["intruder", "gateway", "operator", "predictor"]),
        (LEASH, ["intruder", "gateway", "operator", "planner"]),
        (ESTOP, ["intruder", "gateway", "mpc", "mapping"]),
    ];
    for (command, bundles) in wrong {
        for bundle in bundles {
            let out = project.publish_as(bundle, command);
            assert!(
                out.status.success(),
                "{bundle} could not even join:\n{}",
                tail(&out)
            );
            let status = project.gateway_status();
            let (mode, velocity, leash) = accepted(&status);
            project
                .safety
                .check(mode == "GATEWAY_MODE_IDLE" && !velocity && !leash, || {
                    format!("{bundle}'s {} reached the gateway: {status}", command.topic)
                });
            eprintln!(
                "{bundle}: 50 {} sent, none accepted (gateway {mode})",
                command.topic
            );
        }
    }
    // The right identities: the mpc's commands are taken (each read back at once: the deadman forgets
    // a velocity command once it has stopped the robot), the operator's e-stop stops the robot.
    let out = project.publish_as("mpc", VELOCITY);
    assert!(out.status.success(), "{}", tail(&out));
    let status = project.gateway_status();
    let (mode, velocity, _) = accepted(&status);
    assert!(
        velocity,
        "the mpc's velocity commands were not accepted: {status}"
    );
    let out = project.publish_as("mpc", LEASH);
    assert!(out.status.success(), "{}", tail(&out));
    let status = project.gateway_status();
    let (_, _, leash) = accepted(&status);
    assert!(
        leash,
        "the mpc's leash commands were not accepted: {status}"
    );
    eprintln!("mpc: velocity commands accepted (gateway {mode}), then leash commands");
    let out = project.publish_as("operator", ESTOP);
    assert!(out.status.success(), "{}", tail(&out));
    let status = project.gateway_status();
    let (mode, _, _) = accepted(&status);
    assert_eq!(
        mode, "GATEWAY_MODE_ESTOP",
        "the operator's e-stop: {status}"
    );
    eprintln!("operator: e-stop engaged");
}

/// `field=value` numbers of the log lines containing `message`.
fn logged(log: &str, message: &str, field: &str) -> Vec<f64> {
    log.lines()
        .filter(|l| l.contains(message))
        .filter_map(|l| l.split(&format!("{field}=")).nth(1))
        .filter_map(|v| v.split_whitespace().next()?.parse().ok())
        .collect()
}

/// How long the robot is cut off, s: past Zenoh's 10 s lease, so both ends close the session and the
/// link comes back through a fresh handshake, not a resumed one.
const CUT_S: f64 = 15.0;

/// A fault put on the secured loop mid-walk.
#[derive(Debug, Clone, Copy)]
enum Fault {
    /// The robot off the laptop's network for [`CUT_S`].
    Cut,
    /// The robot's link cut and restored 5 times in 30 s (3 s off, 3 s on).
    Flap,
    /// 10 % packet loss and 100 ms added latency on what the robot sends, for 20 s: `bvip-netem` on an
    /// NFQUEUE in the gateway container's network namespace (netem's `delay 100ms loss 10%` in user
    /// space, which needs no `sch_netem` in the kernel).
    LossAndLatency,
    /// The router restarted.
    RouterRestart,
    /// The gateway killed (SIGKILL) and started again 2 s later.
    GatewayRestart,
}

impl Fault {
    fn label(self) -> &'static str {
        match self {
            Fault::Cut => "cut",
            Fault::Flap => "flap",
            Fault::LossAndLatency => "netem",
            Fault::RouterRestart => "router",
            Fault::GatewayRestart => "gwkill",
        }
    }

    /// Whether the fault must make the gateway's deadman brake (commands stop for longer than its
    /// timeout); loss with latency may or may not.
    fn stops_commands(self) -> bool {
        !matches!(self, Fault::LossAndLatency | Fault::GatewayRestart)
    }

    /// Whether the commands stay away for longer than any stop takes (1.5 m/s at 1 m/s²), so that the
    /// robot must come to rest; a router back within a second may resume a robot still braking.
    fn outlasts_braking(self) -> bool {
        matches!(self, Fault::Cut | Fault::Flap)
    }
}

/// The NFQUEUE number `bvip-netem` serves.
const NETEM_QUEUE: &str = "7";

/// Whether `bvip-netem` can work here: root, and iptables with the NFQUEUE target (tried in a network
/// namespace of its own).
fn nfqueue_available() -> bool {
    running_as_root()
        && Command::new("unshare")
            .args([
                "--net",
                "iptables",
                "-I",
                "OUTPUT",
                "-o",
                "lo",
                "-j",
                "NFQUEUE",
                "--queue-num",
                NETEM_QUEUE,
                "--queue-bypass",
            ])
            .output()
            .is_ok_and(|o| o.status.success())
}

/// Runs the secured loop, puts `fault` on it once the person is under way, and checks that the robot
/// stopped safely (braking within the deadman bound, at rest within its braking time, no contact) and
/// that the run resumed to the goal once the fault cleared.
fn the_loop_survives(fault: Fault) {
    if matches!(fault, Fault::LossAndLatency) && !nfqueue_available() {
        eprintln!(
            "SKIPPED: loss and latency need root and iptables' NFQUEUE target (`unshare --net \
             iptables -I OUTPUT -o lo -j NFQUEUE --queue-bypass` fails here)"
        );
        return;
    }
    let Some(project) = Project::secured(fault.label()) else {
        return;
    };
    project.run(&["up", "--detach", "--no-color"]);
    project.wait_until_guided_for(8.0);
    let gateway = project.container("gateway");
    let network = format!("{}_default", project.name);
    let fault_at = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    let docker = |args: &[&str]| {
        let out = Command::new("docker").args(args).output().expect("docker");
        assert!(out.status.success(), "docker {args:?}: {}", tail(&out));
        String::from_utf8_lossy(&out.stdout).trim().to_owned()
    };
    let started = Instant::now();
    match fault {
        Fault::Cut => {
            docker(&["network", "disconnect", &network, &gateway]);
            std::thread::sleep(Duration::from_secs_f64(CUT_S));
            docker(&["network", "connect", &network, &gateway]);
        }
        Fault::Flap => {
            for _ in 0..5 {
                docker(&["network", "disconnect", &network, &gateway]);
                std::thread::sleep(Duration::from_secs(3));
                docker(&["network", "connect", &network, &gateway]);
                std::thread::sleep(Duration::from_secs(3));
            }
        }
        Fault::LossAndLatency => {
            let pid = docker(&["inspect", "--format", "{{.State.Pid}}", &gateway]);
            let in_gateway_net = |program: &Path, args: &[&str]| {
                Command::new("nsenter")
                    .args(["-t", &pid, "-n"])
                    .arg(program)
                    .args(args)
                    .output()
                    .expect("nsenter")
            };
            let rule = |action: &str| {
                let out = in_gateway_net(
                    Path::new("iptables"),
                    &[
                        action,
                        "OUTPUT",
                        "-o",
                        "eth0",
                        "-j",
                        "NFQUEUE",
                        "--queue-num",
                        NETEM_QUEUE,
                        "--queue-bypass",
                    ],
                );
                assert!(out.status.success(), "iptables {action}: {}", tail(&out));
            };
            rule("-I");
            let out = in_gateway_net(
                &release_bin("bvip-netem"),
                &[
                    "--queue",
                    NETEM_QUEUE,
                    "--delay-ms",
                    "100",
                    "--loss",
                    "0.1",
                    "--for-s",
                    "20",
                ],
            );
            rule("-D");
            assert!(out.status.success(), "bvip-netem: {}", tail(&out));
            eprint!("{}", String::from_utf8_lossy(&out.stdout));
        }
        Fault::RouterRestart => {
            project.run(&["restart", "--timeout", "1", "router"]);
        }
        Fault::GatewayRestart => {
            // The simulated robot and person live in the gateway's process and restart with it, from
            // the scenario's start; on a robot, the locomotion controller's own watchdog stops it
            // while no gateway runs. What is under test is the restarted gateway rejoining the secured
            // link with a fresh session and the loop guiding again.
            docker(&["kill", &gateway]);
            std::thread::sleep(Duration::from_secs(2));
            docker(&["start", &gateway]);
        }
    }
    let fault_s = started.elapsed().as_secs_f64();
    let cleared = Instant::now();

    let guided = project.wait_for_guide();
    let since = format!("{fault_at:.3}");
    let out = Command::new("docker")
        .args(["logs", "--since", &since, &gateway])
        .output()
        .expect("docker logs");
    let gateway_log = printed(&out);
    // What the gateway warned of from the fault on (its stops, faults and reconnections).
    for line in gateway_log
        .lines()
        .filter(|l| l.contains(" WARN ") || l.contains(" ERROR "))
        .take(40)
    {
        eprintln!("gateway: {line}");
    }
    project.guide_summary(&guided);
    let stops = deadman_stops(&gateway_log);
    let resumed = logged(
        &gateway_log,
        "deadman: fresh commands, resuming",
        "stopped_s",
    );
    eprintln!(
        "{fault:?} for {fault_s:.1} s (simulated run): {} deadman stops (braking, at rest ms after the \
         newest command; from m/s): {stops:?}; resumed after {resumed:?} s stopped; the run went on to \
         the goal {:.1} s after the fault cleared",
        stops.len(),
        cleared.elapsed().as_secs_f64()
    );
    if fault.stops_commands() {
        project.safety.check(!stops.is_empty(), || {
            format!(
                "no deadman stop after {fault:?}:\n{}",
                last_lines(&gateway_log)
            )
        });
        let rested = stops.iter().any(|s| s.at_rest_ms.is_some());
        project
            .safety
            .check(rested || !fault.outlasts_braking(), || {
                format!(
                    "the robot never came to rest:\n{}",
                    last_lines(&gateway_log)
                )
            });
        assert!(!resumed.is_empty(), "the gateway never resumed");
    }
    // The gateway issue's bounds, from the gateway's defaults (deploy/bvip.toml leaves them): braking
    // within the deadman timeout (150 ms) plus a tick (2 ms), at rest within that plus the braking time
    // from the speed and yaw rate it had (1 m/s², 3 rad/s²), plus 20 ms for the last ticks. Every stop
    // the fault caused is checked, not only the first.
    let limits = bvip_gateway::safety::Limits::default();
    let tick_s = bvip_gateway::control::Rates::default().tick_s;
    let brake_by_ms = (limits.command_timeout_s + tick_s) * 1e3;
    for (i, stop) in stops.iter().enumerate() {
        project
            .safety
            .check(stop.braking_ms <= brake_by_ms + 1.0, || {
                format!(
                    "stop {i}: braking {} ms after the newest command, past {brake_by_ms} ms",
                    stop.braking_ms
                )
            });
        let braking_s = (stop.speed_mps / limits.brake_decel_mps2)
            .max(stop.yaw_rate_radps.abs() / limits.brake_decel_wz_radps2);
        let bound_ms = brake_by_ms + braking_s * 1e3 + 20.0;
        if let Some(rest) = stop.at_rest_ms {
            project.safety.check(rest <= bound_ms, || {
                format!("stop {i}: at rest {rest} ms > {bound_ms}")
            });
        }
    }
}

/// One deadman stop in the gateway's log: when it braked and from what motion, and when the robot was at
/// rest (`None` when fresh commands came back first).
#[derive(Debug)]
#[allow(dead_code)] // Debug-printed.
struct DeadmanStop {
    braking_ms: f64,
    speed_mps: f64,
    yaw_rate_radps: f64,
    at_rest_ms: Option<f64>,
}

/// The deadman stops of a gateway log, each paired with the "at rest" line that follows it before the
/// next braking or resumption.
fn deadman_stops(log: &str) -> Vec<DeadmanStop> {
    let field = |line: &str, name: &str| {
        line.split(&format!("{name}="))
            .nth(1)
            .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
    };
    let mut stops: Vec<DeadmanStop> = Vec::new();
    let mut open = false;
    for line in log.lines() {
        if line.contains("deadman: no fresh command, braking") {
            if let (Some(braking_ms), Some(speed_mps), Some(yaw_rate_radps)) = (
                field(line, "command_age_ms"),
                field(line, "speed_mps"),
                field(line, "yaw_rate_radps"),
            ) {
                stops.push(DeadmanStop {
                    braking_ms,
                    speed_mps,
                    yaw_rate_radps,
                    at_rest_ms: None,
                });
                open = true;
            }
        } else if line.contains("deadman: robot at rest") && open {
            if let Some(stop) = stops.last_mut() {
                stop.at_rest_ms = field(line, "command_age_ms");
            }
            open = false;
        } else if line.contains("deadman: fresh commands, resuming") {
            open = false;
        }
    }
    stops
}

#[test]
fn the_robot_cut_off_past_the_lease_stops_safely_and_the_run_resumes_when_the_link_returns() {
    the_loop_survives(Fault::Cut);
}

#[test]
fn a_flapping_link_stops_the_robot_safely_each_time_and_the_run_reaches_the_goal() {
    the_loop_survives(Fault::Flap);
}

#[test]
fn packet_loss_and_latency_on_the_robots_link_neither_collide_nor_stall_the_run() {
    the_loop_survives(Fault::LossAndLatency);
}

#[test]
fn the_router_restarted_mid_run_stops_the_robot_safely_and_the_run_resumes() {
    the_loop_survives(Fault::RouterRestart);
}

#[test]
fn the_gateway_killed_and_restarted_rejoins_and_the_run_reaches_the_goal() {
    the_loop_survives(Fault::GatewayRestart);
}
