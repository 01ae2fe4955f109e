//! `docker-compose up` on this machine, as a user runs it: the image built with no registry
//! (`deploy/docker/build-image.sh` from the release binaries), a router, the five services and
//! `bvip guide` each in their own container; the simulated person reaches the goal. Every figure here is
//! simulated. Runs alone (see `.config/nextest.toml`): the loop needs the machine's cores in real time.
//! Without a Docker engine the test says so and skips.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Instant;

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
            .env("BVIP_IMAGE", &self.image);
        c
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

fn tail(out: &Output) -> String {
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(60)..].join("\n")
}

#[test]
fn compose_up_guides_the_default_person_to_the_goal() {
    if !docker_engine_answers() {
        eprintln!("SKIPPED: no Docker engine answers `docker info`; the compose test needs one");
        return;
    }
    // The image from the release binaries the README's test command built.
    release_bin("bvip");
    let project = Project::new("up");
    let started = Instant::now();
    let build = Command::new(project_root().join("deploy/docker/build-image.sh"))
        .arg(&project.image)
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
        project.image,
        started.elapsed().as_secs_f64(),
        String::from_utf8_lossy(&build.stdout).trim()
    );

    let started = Instant::now();
    let up = project
        .compose(&["up", "--exit-code-from", "guide", "--no-color"])
        .env("BVIP_GUIDE_TIMEOUT", "150")
        .output()
        .expect("run docker-compose");
    let log = tail(&up);
    assert!(
        up.status.success(),
        "docker-compose up failed ({}):\n{log}",
        up.status
    );
    // The guide container's summary, copied out of it.
    let id = project
        .compose(&["ps", "-q", "guide"])
        .output()
        .expect("docker-compose ps");
    let id = String::from_utf8_lossy(&id.stdout).trim().to_owned();
    let copy: PathBuf = std::env::temp_dir().join(format!("{}-summary.json", project.name));
    let cp = Command::new("docker")
        .args(["cp", &format!("{id}:/tmp/summary.json")])
        .arg(&copy)
        .output()
        .expect("docker cp");
    assert!(
        cp.status.success(),
        "no summary in the guide container:\n{log}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&copy).unwrap()).unwrap();
    let _ = std::fs::remove_file(&copy);
    eprintln!(
        "compose run (simulated) in {:.1} s: {}",
        started.elapsed().as_secs_f64(),
        serde_json::to_string(&summary).unwrap()
    );
    assert_eq!(summary["reached_goal"], true, "{log}");
    assert_eq!(summary["collisions"], 0, "{summary}");
}
