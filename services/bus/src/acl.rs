//! Zenoh access control for the robot-laptop link, built from the [`catalog`](crate::catalog): what the
//! router lets each host's identity (the common name of its TLS certificate) do. Everything not allowed
//! here is denied.
//!
//! - The robot may publish only what the catalog marks [`Side::Robot`] (its sensors, status and simulator
//!   truth), plus its heartbeat and liveliness token.
//! - The laptop may publish only [`Side::Laptop`] topics (states, plans, forecasts, commands, the goal,
//!   the e-stop), plus heartbeats and liveliness tokens; only it serves and asks the query services.
//! - Both may subscribe to every topic and watch liveliness: reading never drives the robot.
//!
//! The router checks each message on the connection it arrives on (ingress, the sender's identity) and
//! on the one it leaves by (egress, the receiver's), so each allowed flow has both.

use serde_json::{Value, json};

use crate::keys::{ALIVE, Keys, Side, catalog};
use crate::{EntryKind, config::AccessControlConfig};

/// The `access_control` section of a router's Zenoh configuration for the robot `keys` serves, with the
/// identities of `config`.
pub fn access_control(keys: &Keys, config: &AccessControlConfig) -> Value {
    let prefix = keys.prefix();
    let mut robot_puts = Vec::new();
    let mut laptop_puts = Vec::new();
    let mut services = Vec::new();
    for entry in catalog() {
        let key = match entry.kind {
            EntryKind::Topic { per_instance: true } => format!("{prefix}/{}/*", entry.name),
            EntryKind::Topic { .. } => format!("{prefix}/{}", entry.name),
            EntryKind::Service => {
                services.push(format!("{prefix}/{}", entry.name));
                continue;
            }
        };
        match entry.side {
            Side::Robot => robot_puts.push(key),
            Side::Laptop => laptop_puts.push(key),
            Side::Each => {
                robot_puts.push(key.clone());
                laptop_puts.push(key);
            }
        }
    }
    let both = ["ingress", "egress"];
    let rule = |id: &str, messages: &[&str], flows: &[&str], key_exprs: &[String]| {
        json!({
            "id": id,
            "messages": messages,
            "flows": flows,
            "permission": "allow",
            "key_exprs": key_exprs,
        })
    };
    let rules = vec![
        rule("robot-publishes", &["put"], &["ingress"], &robot_puts),
        rule("laptop-publishes", &["put"], &["ingress"], &laptop_puts),
        rule(
            "everyone-receives",
            &["put"],
            &["egress"],
            &[format!("{prefix}/**")],
        ),
        rule(
            "everyone-subscribes",
            &["declare_subscriber"],
            &both,
            &[format!("{prefix}/**")],
        ),
        rule(
            "laptop-serves-and-asks",
            &["declare_queryable", "query", "reply"],
            &both,
            &services,
        ),
        rule(
            "everyone-is-seen-alive",
            &[
                "liveliness_token",
                "declare_liveliness_subscriber",
                "liveliness_query",
                "reply",
            ],
            &both,
            &[format!("{prefix}/{ALIVE}/*")],
        ),
    ];
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [
            { "id": "robot", "cert_common_names": config.robot_names },
            { "id": "laptop", "cert_common_names": config.laptop_names },
        ],
        "policies": [
            {
                "id": "robot",
                "subjects": ["robot"],
                "rules": [
                    "robot-publishes",
                    "everyone-receives",
                    "everyone-subscribes",
                    "everyone-is-seen-alive",
                ],
            },
            {
                "id": "laptop",
                "subjects": ["laptop"],
                "rules": [
                    "laptop-publishes",
                    "everyone-receives",
                    "everyone-subscribes",
                    "laptop-serves-and-asks",
                    "everyone-is-seen-alive",
                ],
            },
        ],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topics;

    fn rule_keys(acl: &Value, id: &str) -> Vec<String> {
        let rule = acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == id)
            .unwrap();
        rule["key_exprs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap().to_owned())
            .collect()
    }

    #[test]
    fn only_the_laptop_commands_and_only_the_robot_senses() {
        let keys = Keys::new("guide1").unwrap();
        let acl = access_control(&keys, &AccessControlConfig::default());
        let robot = rule_keys(&acl, "robot-publishes");
        let laptop = rule_keys(&acl, "laptop-publishes");
        let commands = [
            topics::VELOCITY_COMMAND.name,
            topics::LEASH_COMMAND.name,
            topics::ESTOP.name,
            topics::GOAL.name,
        ];
        let sensors = [
            topics::ROBOT_ODOM.name,
            topics::LEASH_STATE.name,
            topics::LASER_SCAN.name,
            topics::TORSO_DETECTION.name,
            topics::GATEWAY_STATUS.name,
        ];
        let sides = commands.map(|t| (t, Side::Laptop));
        for (topic, side) in sides.into_iter().chain(sensors.map(|t| (t, Side::Robot))) {
            let key = format!("bvip/guide1/{topic}");
            assert_eq!(laptop.contains(&key), side == Side::Laptop, "{key}");
            assert_eq!(robot.contains(&key), side == Side::Robot, "{key}");
        }
        // Every topic is someone's, and nothing is published under a wildcard but the heartbeats.
        assert_eq!(
            robot.len() + laptop.len(),
            catalog()
                .iter()
                .filter(|e| e.kind != EntryKind::Service)
                .count()
                + 1
        );
        assert!(
            robot
                .iter()
                .chain(&laptop)
                .filter(|k| k.contains('*'))
                .all(|k| k == "bvip/guide1/heartbeat/*")
        );
    }

    #[test]
    fn it_is_a_zenoh_configuration_denying_by_default() {
        let keys = Keys::new("guide1").unwrap();
        let config = AccessControlConfig {
            enabled: true,
            laptop_names: vec!["ops-laptop".into()],
            robot_names: vec!["dog-7".into()],
        };
        let acl = access_control(&keys, &config);
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["subjects"][0]["cert_common_names"][0], "dog-7");
        let mut zenoh = zenoh::Config::default();
        zenoh
            .insert_json5("access_control", &acl.to_string())
            .unwrap();
        assert_eq!(
            zenoh.get_json("access_control/enabled").unwrap(),
            "true",
            "zenoh takes the section as written"
        );
    }
}
