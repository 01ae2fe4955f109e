//! `docker-compose up` on this machine, as a user runs it: the image built with no registry
//! (`deploy/docker/build-image.sh` from the release binaries), a router, the five services and
//! `bvip guide` each in their own container; the simulated person reaches the goal, also when the
//! predictor is replaced mid-run. Every figure here is simulated. Runs alone (see `.config/nextest.toml`):
//! the loop needs the machine's cores in real time. Without a Docker engine the tests say so and skip.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use bvip_system_tests::release_bin;

fn project_root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn docker_engine_answers() -> bool {
    Command::new("docker")
        .args(["info", "--format", "{{.ServerVersion}}"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// A compose project of its own (name, image tag), taken down with its image when dropped.
struct Project {
    name: String,
    image: String,
}

impl Project {
    fn new(label: &str) -> Self {
        let id = format!("{}{label}", std::process::id());
        Self {
            name: format!("bvipci{id}"),
            image: format!("bvip:ci{id}"),
        }
    }

    fn compose(&self, args: &[&str]) -> Command {
        let mut c = Command::new("docker-compose");
        c.current_dir(project_root())
            .args(["--project-name", &self.name, "--ansi", "never"])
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

    /// Builds the project's image from the release binaries the README's test command built.
    fn build_image(&self) {
        release_bin("bvip");
        let started = Instant::now();
        let build = Command::new(project_root().join("deploy/docker/build-image.sh"))
            .arg(&self.image)
            .env("BVIP_SKIP_CARGO", "1")
            .output()
            .expect("run deploy/docker/build-image.sh");
        assert!(
            build.status.success(),
            "image build failed:\n{}",
            tail(&build)
        );
        eprintln!(
            "image {} built in {:.1} s: {}",
            self.image,
            started.elapsed().as_secs_f64(),
            String::from_utf8_lossy(&build.stdout).trim()
        );
    }

    /// The id of `service`'s container.
    fn container(&self, service: &str) -> String {
        self.run(&["ps", "-q", service]).trim().to_owned()
    }

    /// The summary `bvip guide` wrote in its container (after it exited), checked: the goal reached,
    /// no collision.
    fn guide_summary(&self, log: &str) -> serde_json::Value {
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
        assert_eq!(summary["reached_goal"], true, "{}", last_lines(log));
        assert_eq!(summary["collisions"], 0, "{summary}");
        summary
    }
}

impl Drop for Project {
    fn drop(&mut self) {
        let _ = self
            .compose(&["down", "--volumes", "--remove-orphans", "--timeout", "10"])
            .output();
        let _ = Command::new("docker").args(["rmi", &self.image]).output();
    }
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
    let log = project.run(&["up", "--exit-code-from", "guide", "--no-color"]);
    eprintln!(
        "docker-compose up ran {:.1} s",
        started.elapsed().as_secs_f64()
    );
    project.guide_summary(&log);
}

#[test]
fn the_predictor_replaced_mid_run_by_another_model_still_guides_the_person_to_the_goal() {
    let Some(project) = Project::with_image("swap") else {
        return;
    };
    project.run(&["up", "--detach", "--no-color"]);
    // Mid-run: once the guide has reported 8 s of guiding.
    let deadline = Instant::now() + Duration::from_secs(120);
    let under_way = |log: &str| {
        log.lines()
            .filter_map(|l| l.split("bvip guide: t").nth(1))
            .filter_map(|t| t.split_whitespace().next()?.parse::<f64>().ok())
            .any(|t| t >= 8.0)
    };
    while !under_way(&project.run(&["logs", "--no-color", "guide"])) {
        assert!(Instant::now() < deadline, "the run never got under way");
        std::thread::sleep(Duration::from_millis(500));
    }
    // The CNN predictor stopped and removed; an LSTM one started in its place.
    let swapped = Instant::now();
    project.run(&["rm", "--stop", "--force", "predictor"]);
    let out = project
        .compose(&["up", "--detach", "--no-deps", "--no-color", "predictor"])
        .env("BVIP_HMP_MODEL", "lstm")
        .output()
        .expect("docker-compose up predictor");
    assert!(out.status.success(), "{}", tail(&out));
    eprintln!(
        "predictor replaced in {:.1} s",
        swapped.elapsed().as_secs_f64()
    );
    let wait = Command::new("docker")
        .args(["wait", &project.container("guide")])
        .output()
        .expect("docker wait");
    let log = project.run(&["logs", "--no-color"]);
    assert_eq!(
        String::from_utf8_lossy(&wait.stdout).trim(),
        "0",
        "bvip guide failed:\n{}",
        last_lines(&log)
    );
    project.guide_summary(&log);
    let predictor = project.run(&["logs", "--no-color", "predictor"]);
    assert!(
        predictor.contains("task=\"hmp\" model=lstm"),
        "the new predictor runs the LSTM HMP:\n{}",
        last_lines(&predictor)
    );
}
