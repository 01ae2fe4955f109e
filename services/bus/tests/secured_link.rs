//! The robot-laptop link secured as deployed: a router with mutual TLS (Zenoh's QUIC transport, TLS 1.3)
//! and access control (certificates from `deploy/tls/make-certs.sh`) and clients with the laptop's, the
//! robot's, a stranger's and a foreign CA's certificates, all on loopback. Needs openssl (the script's one
//! tool); without it the tests say so and skip.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use bvip_bus::{AccessControlConfig, Bus, BusConfig, Mode, topics};
use bvip_msgs as msgs;

const WAIT: Duration = Duration::from_secs(5);
/// How long a message that should not arrive is waited for after an allowed one arrived.
const GRACE: Duration = Duration::from_millis(500);

/// Bundles made by the project's script in a fresh folder: router, laptop, robot, a stranger signed by the
/// same CA (`intruder`, CN bvip-intruder) and, in `foreign/`, a whole other CA's laptop-named bundle.
struct Certs {
    dir: PathBuf,
}

impl Certs {
    fn make(label: &str) -> Option<Self> {
        if Command::new("openssl").arg("version").output().is_err() {
            eprintln!("SKIPPED: no openssl; deploy/tls/make-certs.sh needs it");
            return None;
        }
        let dir = std::env::temp_dir().join(format!("bvip-certs-{label}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/tls/make-certs.sh");
        let run = |args: &[&str]| {
            let out = Command::new(&script).args(args).output().unwrap();
            assert!(
                out.status.success(),
                "make-certs.sh {args:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        };
        // The CAs beside the bundles, in this test's own folder (the script's default is the user's
        // data folder).
        let out = dir.to_str().unwrap();
        let ca = dir.join("ca-key");
        let ca = ca.to_str().unwrap();
        run(&["--out", out, "--ca-dir", ca]);
        run(&[
            "--out",
            out,
            "--ca-dir",
            ca,
            "--identity",
            "intruder:bvip-intruder",
        ]);
        let foreign_ca = dir.join("foreign-ca-key");
        run(&[
            "--out",
            dir.join("foreign").to_str().unwrap(),
            "--ca-dir",
            foreign_ca.to_str().unwrap(),
        ]);
        Some(Self { dir })
    }

    fn bundle(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

impl Drop for Certs {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Certificates made for the test `label`, a secured router on a fresh port, and the port; `None` (skip)
/// without openssl.
async fn secured_router(label: &str) -> Option<(Certs, Bus, u16)> {
    let certs = Certs::make(label)?;
    let port = free_port();
    let router = Bus::open(&router_config(&certs, port)).await.unwrap();
    Some((certs, router, port))
}

fn router_config(certs: &Certs, port: u16) -> BusConfig {
    BusConfig {
        mode: Some(Mode::Router),
        listen: Some(vec![format!("quic/localhost:{port}")]),
        connect: Some(vec![]),
        multicast_scouting: Some(false),
        tls: Some(certs.bundle("router")),
        access_control: AccessControlConfig {
            enabled: true,
            ..AccessControlConfig::default()
        },
        ..BusConfig::default()
    }
}

fn client_config(bundle: Option<PathBuf>, endpoint: String) -> BusConfig {
    BusConfig {
        mode: Some(Mode::Client),
        connect: Some(vec![endpoint]),
        listen: Some(vec![]),
        multicast_scouting: Some(false),
        tls: bundle,
        ..BusConfig::default()
    }
}

async fn client(certs: &Certs, name: &str, port: u16) -> Bus {
    Bus::open(&client_config(
        Some(certs.bundle(name)),
        format!("quic/localhost:{port}"),
    ))
    .await
    .unwrap_or_else(|e| panic!("{name} cannot join: {e}"))
}

fn velocity(vx: f64) -> msgs::VelocityCommand {
    msgs::VelocityCommand {
        twist: Some(msgs::Twist2D {
            vx,
            vy: 0.0,
            wz: 0.0,
        }),
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_laptop_commands_the_robot_and_only_the_robot_publishes_its_sensors() {
    let Some((certs, router, port)) = secured_router("acl").await else {
        return;
    };
    let gateway = client(&certs, "robot", port).await;
    let robot_tool = client(&certs, "robot", port).await;
    let mpc = client(&certs, "laptop", port).await;
    let mapping = client(&certs, "laptop", port).await;
    let intruder = client(&certs, "intruder", port).await;

    // Commands: the gateway hears the laptop's, never the stranger's nor the robot's own identity's.
    let commands = gateway.subscriber(topics::VELOCITY_COMMAND).await.unwrap();
    for (bus, vx) in [(&intruder, 9.0), (&robot_tool, 8.0)] {
        let p = bus.publisher(topics::VELOCITY_COMMAND).await.unwrap();
        for _ in 0..5 {
            p.put(&velocity(vx)).await.unwrap();
        }
    }
    let allowed = mpc.publisher(topics::VELOCITY_COMMAND).await.unwrap();
    assert!(allowed.wait_for_subscribers(WAIT).await);
    allowed.put(&velocity(0.4)).await.unwrap();
    let got = tokio::time::timeout(WAIT, commands.recv())
        .await
        .expect("the laptop's command never reached the gateway")
        .unwrap();
    assert_eq!(got.message.twist.unwrap().vx, 0.4);
    tokio::time::sleep(GRACE).await;
    assert!(
        commands.try_recv().unwrap().is_none(),
        "a command from an identity other than the laptop reached the gateway"
    );

    // Sensors: mapping hears the robot's leash, never one the laptop or the stranger made up.
    let leash = mapping.subscriber(topics::LEASH_STATE).await.unwrap();
    for (bus, tension_n) in [(&intruder, 99.0), (&mpc, 98.0)] {
        let p = bus.publisher(topics::LEASH_STATE).await.unwrap();
        for _ in 0..5 {
            p.put(&msgs::LeashState {
                tension_n,
                ..Default::default()
            })
            .await
            .unwrap();
        }
    }
    let sensor = gateway.publisher(topics::LEASH_STATE).await.unwrap();
    assert!(sensor.wait_for_subscribers(WAIT).await);
    sensor
        .put(&msgs::LeashState {
            tension_n: 3.0,
            ..Default::default()
        })
        .await
        .unwrap();
    let got = tokio::time::timeout(WAIT, leash.recv())
        .await
        .expect("the robot's leash state never reached mapping")
        .unwrap();
    assert_eq!(got.message.tension_n, 3.0);
    tokio::time::sleep(GRACE).await;
    assert!(
        leash.try_recv().unwrap().is_none(),
        "a leash state from an identity other than the robot reached mapping"
    );

    // Liveliness works for both hosts (the deployment's healthchecks use it).
    let _token = gateway.liveliness_token("gateway").await.unwrap();
    let deadline = tokio::time::Instant::now() + WAIT;
    loop {
        // The token reaches the router a moment after it is declared.
        let alive = mpc.alive_services(Duration::from_secs(1)).await.unwrap();
        if alive.iter().any(|s| s == "gateway") {
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "the laptop never saw the gateway alive: {alive:?}"
        );
    }

    for bus in [gateway, robot_tool, mpc, mapping, intruder, router] {
        bus.close().await.unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_without_a_certificate_of_the_ca_cannot_join() {
    let Some((certs, router, port)) = secured_router("ca").await else {
        return;
    };
    let endpoint = format!("quic/localhost:{port}");
    // A laptop-named certificate from another CA, and no certificate at all: refused at the handshake.
    let foreign = Bus::open(&client_config(
        Some(certs.bundle("foreign/laptop")),
        endpoint.clone(),
    ))
    .await;
    assert!(foreign.is_err(), "a foreign CA's certificate was accepted");
    let bare = Bus::open(&client_config(None, endpoint)).await;
    assert!(bare.is_err(), "a client without certificate was accepted");
    router.close().await.unwrap();
}

#[test]
fn a_missing_bundle_file_is_named() {
    let dir = std::env::temp_dir().join(format!("bvip-empty-bundle-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let err = client_config(Some(dir.clone()), "tls/localhost:1".into())
        .to_zenoh()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("ca.pem") && err.contains(dir.to_str().unwrap()),
        "{err}"
    );
    let acl_without_tls = BusConfig {
        access_control: AccessControlConfig {
            enabled: true,
            ..AccessControlConfig::default()
        },
        ..BusConfig::default()
    };
    let err = acl_without_tls.to_zenoh().unwrap_err().to_string();
    assert!(err.contains("bus.tls"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
