//! The robot-laptop link secured as deployed: a router with mutual TLS (Zenoh's QUIC transport, TLS 1.3)
//! and access control (certificates from `deploy/tls/make-certs.sh`) and clients with each role's
//! certificate, a stranger's of the same CA, a foreign CA's, and only the CA's, all on loopback. Every
//! identity tries every key of the catalog. Needs openssl (the script's one tool); without it the tests
//! say so and skip.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use std::collections::BTreeSet;

use bvip_bus::{
    Access, AccessControlConfig, Bus, BusConfig, EntryKind, Mode, Publishers, Role, catalog, topics,
};
use bvip_msgs as msgs;
use zenoh::query::{ConsolidationMode, QueryTarget};

const WAIT: Duration = Duration::from_secs(5);
/// How long a message that should not arrive is waited for after an allowed one arrived.
const GRACE: Duration = Duration::from_millis(500);

/// Bundles made by the project's script in a fresh folder: the router's, one per role, a stranger signed
/// by the same CA (`intruder`, CN bvip-intruder) and, in `foreign/`, a whole other CA's bundles named
/// like ours.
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
            &format!("{STRANGER}:bvip-{STRANGER}"),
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

/// Who tries each key: every role with its own certificate, and a stranger the CA signed.
const STRANGER: &str = "intruder";

/// The identities of the test: each role's bundle name, and the stranger's.
fn identities() -> Vec<&'static str> {
    Role::ALL
        .iter()
        .map(|r| r.name())
        .chain([STRANGER])
        .collect()
}

/// The bundle name of the one identity the catalog lets publish the topic under `relative_key`.
fn publisher_of(relative_key: &str) -> Option<&'static str> {
    let entries = catalog();
    let entry = bvip_bus::CatalogEntry::find(&entries, relative_key)?;
    match entry.access {
        Access::Topic(Publishers::Only(roles)) => roles.first().map(|r| r.name()),
        Access::Topic(Publishers::EachUnderItsName) => relative_key
            .rsplit('/')
            .next()
            .and_then(|i| Role::ALL.iter().map(|r| r.name()).find(|name| *name == i)),
        Access::Service { .. } => None,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_identity_publishes_serves_and_asks_only_what_the_catalog_gives_its_role() {
    let Some((certs, router, port)) = secured_router("acl").await else {
        return;
    };
    let mut clients = Vec::new();
    for name in identities() {
        clients.push((name, client(&certs, name, port).await));
    }
    let prefix = "bvip/guide1";
    // Reading is everyone's: the operator listens to every key while all identities write.
    let listener = client(&certs, "operator", port).await;
    let heard = listener
        .session()
        .declare_subscriber(format!("{prefix}/**"))
        .await
        .unwrap();
    // Every topic, and every instance of the per-instance ones, from every identity; the payload says who
    // sent it (the router checks keys and identities, not payloads).
    let mut keys: Vec<String> = Vec::new();
    for entry in catalog() {
        match entry.kind {
            EntryKind::Topic { per_instance: true } => {
                keys.extend(identities().iter().map(|i| format!("{}/{i}", entry.name)))
            }
            EntryKind::Topic { .. } => keys.push(entry.name.to_owned()),
            EntryKind::Service => {}
        }
    }
    let expected: BTreeSet<(String, String)> = keys
        .iter()
        .filter_map(|k| publisher_of(k).map(|p| (format!("{prefix}/{k}"), p.to_owned())))
        .collect();
    assert!(
        expected.contains(&(format!("{prefix}/cmd/velocity"), "mpc".into()))
            && expected.contains(&(format!("{prefix}/cmd/estop"), "operator".into())),
        "{expected:?}"
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    for (name, bus) in &clients {
        for k in &keys {
            bus.session()
                .put(format!("{prefix}/{k}"), name.as_bytes().to_vec())
                .await
                .unwrap();
        }
    }
    let mut got = BTreeSet::new();
    let deadline = tokio::time::Instant::now() + WAIT;
    while !expected.is_subset(&got) && tokio::time::Instant::now() < deadline {
        match tokio::time::timeout(Duration::from_millis(100), heard.recv_async()).await {
            Ok(Ok(sample)) => {
                got.insert((
                    sample.key_expr().as_str().to_owned(),
                    String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned(),
                ));
            }
            Ok(Err(e)) => panic!("the listener's subscriber closed: {e}"),
            Err(_) => {}
        }
    }
    tokio::time::sleep(GRACE).await;
    while let Ok(Some(sample)) = heard.try_recv() {
        got.insert((
            sample.key_expr().as_str().to_owned(),
            String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned(),
        ));
    }
    let unauthorised: Vec<_> = got.difference(&expected).collect();
    assert!(
        unauthorised.is_empty(),
        "{} of {} puts from identities the catalog does not give the key reached a subscriber: {unauthorised:?}",
        unauthorised.len(),
        keys.len() * clients.len() - expected.len()
    );
    let missing: Vec<_> = expected.difference(&got).collect();
    assert!(
        missing.is_empty(),
        "the right identity's puts were lost: {missing:?}"
    );
    eprintln!(
        "{} identities x {} keys: {} puts allowed and heard, {} refused",
        clients.len(),
        keys.len(),
        expected.len(),
        keys.len() * clients.len() - expected.len()
    );

    // Services: every identity answers every service, and every identity asks it; only the askers hear,
    // and only from the server.
    let mut queryables = Vec::new();
    for (name, bus) in &clients {
        for entry in catalog()
            .into_iter()
            .filter(|e| e.kind == EntryKind::Service)
        {
            let key = format!("{prefix}/{}", entry.name);
            let q = bus.session().declare_queryable(key).await.unwrap();
            let name = name.to_string();
            queryables.push(tokio::spawn(async move {
                while let Ok(query) = q.recv_async().await {
                    let _ = query
                        .reply(query.key_expr().clone(), name.as_bytes().to_vec())
                        .await;
                }
            }));
        }
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut answered = 0;
    for entry in catalog()
        .into_iter()
        .filter(|e| e.kind == EntryKind::Service)
    {
        let Access::Service { server, askers } = entry.access else {
            unreachable!("a service's access")
        };
        let key = format!("{prefix}/{}", entry.name);
        for (name, bus) in &clients {
            let replies = bus
                .session()
                .get(&key)
                .target(QueryTarget::All)
                .consolidation(ConsolidationMode::None)
                .timeout(Duration::from_secs(2))
                .await
                .unwrap();
            let mut from = BTreeSet::new();
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    from.insert(String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned());
                }
            }
            // A session's own queryable answers its own query without the router: not a flow the
            // access control sees.
            from.remove(*name);
            let may_ask = askers.iter().any(|r| r.name() == *name);
            let want: BTreeSet<String> = if may_ask {
                [server.name().to_owned()].into()
            } else {
                BTreeSet::new()
            };
            assert_eq!(from, want, "{name} asking {key}");
            answered += from.len();
        }
    }
    eprintln!("services: {answered} answers, each from the server to an asker");
    for q in queryables {
        q.abort();
    }

    // Liveliness: a role's token under its own name is seen, under another's is not.
    let gateway = &clients[0].1;
    let _own = gateway.liveliness_token("gateway").await.unwrap();
    let _forged = gateway.liveliness_token("mpc").await.unwrap();
    let mpc = &clients[4].1;
    let deadline = tokio::time::Instant::now() + WAIT;
    loop {
        // The token reaches the router a moment after it is declared.
        let alive = mpc.alive_services(Duration::from_secs(1)).await.unwrap();
        if alive.iter().any(|s| s == "gateway") {
            assert!(
                !alive.iter().any(|s| s == "mpc"),
                "a forged token was seen: {alive:?}"
            );
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "the mpc never saw the gateway alive: {alive:?}"
        );
    }

    // The typed path, as the services use it: the gateway hears the mpc's command, not the operator's.
    let commands = gateway.subscriber(topics::VELOCITY_COMMAND).await.unwrap();
    let operator = clients[5]
        .1
        .publisher(topics::VELOCITY_COMMAND)
        .await
        .unwrap();
    for _ in 0..5 {
        operator.put(&velocity(9.0)).await.unwrap();
    }
    let allowed = mpc.publisher(topics::VELOCITY_COMMAND).await.unwrap();
    assert!(allowed.wait_for_subscribers(WAIT).await);
    allowed.put(&velocity(0.4)).await.unwrap();
    let got = tokio::time::timeout(WAIT, commands.recv())
        .await
        .expect("the mpc's command never reached the gateway")
        .unwrap();
    assert_eq!(got.message.twist.unwrap().vx, 0.4);
    tokio::time::sleep(GRACE).await;
    assert!(
        commands.try_recv().unwrap().is_none(),
        "the operator's command reached the gateway"
    );

    drop((heard, commands, operator, allowed));
    for (_, bus) in clients {
        bus.close().await.unwrap();
    }
    listener.close().await.unwrap();
    router.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_without_a_certificate_of_the_ca_cannot_join() {
    let Some((certs, router, port)) = secured_router("ca").await else {
        return;
    };
    let endpoint = format!("quic/localhost:{port}");
    // An mpc-named certificate from another CA, and no TLS at all: refused at the handshake.
    let foreign = Bus::open(&client_config(
        Some(certs.bundle("foreign/mpc")),
        endpoint.clone(),
    ))
    .await;
    assert!(foreign.is_err(), "a foreign CA's certificate was accepted");
    let bare = Bus::open(&client_config(None, endpoint.clone())).await;
    assert!(bare.is_err(), "a client without TLS was accepted");
    // The CA's certificate, so the client trusts the router, but no certificate of its own: the router
    // refuses it (the refusal is the router's: this client would go on).
    let mut ca_only = client_config(None, endpoint).to_zenoh().unwrap();
    let ca = certs.bundle("mpc").join("ca.pem");
    ca_only
        .insert_json5(
            "transport/link/tls/root_ca_certificate",
            &serde_json::to_string(ca.to_str().unwrap()).unwrap(),
        )
        .unwrap();
    match zenoh::open(ca_only).await {
        Ok(_) => panic!("a client with only the CA's certificate was accepted"),
        Err(e) => eprintln!("only the CA's certificate: refused ({e})"),
    }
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
