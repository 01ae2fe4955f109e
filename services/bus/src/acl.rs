//! Zenoh access control for the robot-laptop link, built from the [`catalog`](crate::catalog): what the
//! router lets each [`Role`] do, a role being known by the common name of its TLS certificate
//! ([`Identities`]). Everything not allowed here is denied, the admin space `@/**` explicitly.
//!
//! - A role may publish only the topics the catalog gives it (the MPC alone commands motion and the
//!   leash, the operator alone the goal and the e-stop), its own heartbeat and its own liveliness token.
//! - A service is answered only by its server and asked only by its askers.
//! - Every role may subscribe to every topic and watch liveliness: reading never drives the robot.
//!
//! The router checks each message on the connection it arrives on (ingress, the sender's identity) and
//! on the one it leaves by (egress, the receiver's), so each allowed flow has both.

use serde_json::{Value, json};

use crate::config::AccessControlConfig;
use crate::keys::{Access, Keys, Role, catalog, topics};
use crate::{BusError, EntryKind};

/// The key expression of Zenoh's admin space, which no identity may query or write.
pub const ADMIN_SPACE: &str = "@/**";

/// The `access_control` section of a router's Zenoh configuration for the robot `keys` serves, with the
/// identities of `config`; an error when the identities are not a valid assignment.
pub fn access_control(keys: &Keys, config: &AccessControlConfig) -> Result<Value, BusError> {
    config.identities.validate()?;
    let prefix = keys.prefix();
    let mut rules = vec![
        json!({
            "id": "admin-space",
            "messages": ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply"],
            "flows": ["ingress", "egress"],
            "permission": "deny",
            "key_exprs": [ADMIN_SPACE],
        }),
        allow(
            "everyone-receives",
            &["put"],
            &["egress"],
            &[format!("{prefix}/**")],
        ),
        allow(
            "everyone-subscribes",
            &["declare_subscriber"],
            &["ingress", "egress"],
            &[format!("{prefix}/**")],
        ),
        allow(
            "everyone-watches-liveliness",
            &[
                "declare_liveliness_subscriber",
                "liveliness_query",
                "liveliness_token",
                "reply",
            ],
            &["egress"],
            &[keys.alive_all()],
        ),
        allow(
            "everyone-asks-liveliness",
            &["declare_liveliness_subscriber", "liveliness_query"],
            &["ingress"],
            &[keys.alive_all()],
        ),
    ];
    let common = [
        "admin-space",
        "everyone-receives",
        "everyone-subscribes",
        "everyone-watches-liveliness",
        "everyone-asks-liveliness",
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for role in Role::ALL {
        let mut own: Vec<String> = common.iter().map(|r| r.to_string()).collect();
        let mut add = |rules: &mut Vec<Value>, rule: Value| {
            own.push(rule["id"].as_str().unwrap_or_default().to_owned());
            rules.push(rule);
        };
        let mut puts = vec![keys.topic_instance(&topics::HEARTBEAT, role.name())?];
        let (mut serves, mut asks) = (Vec::new(), Vec::new());
        for entry in catalog() {
            let key = format!("{prefix}/{}", entry.name);
            match (entry.kind, entry.access) {
                (
                    EntryKind::Topic {
                        per_instance: false,
                    },
                    Access::Topic(p),
                ) if p.includes(role) => puts.push(key),
                (EntryKind::Service, Access::Service { server, askers }) => {
                    if server == role {
                        serves.push(key.clone());
                    }
                    if askers.contains(&role) {
                        asks.push(key);
                    }
                }
                _ => {}
            }
        }
        let name = role.name();
        add(
            &mut rules,
            allow(&format!("{name}-publishes"), &["put"], &["ingress"], &puts),
        );
        add(
            &mut rules,
            allow(
                &format!("{name}-is-seen-alive"),
                &["liveliness_token"],
                &["ingress"],
                &[keys.alive(name)?],
            ),
        );
        if !serves.is_empty() {
            add(
                &mut rules,
                allow(
                    &format!("{name}-serves"),
                    &["declare_queryable", "reply"],
                    &["ingress"],
                    &serves,
                ),
            );
            add(
                &mut rules,
                allow(
                    &format!("{name}-is-asked"),
                    &["query"],
                    &["egress"],
                    &serves,
                ),
            );
        }
        if !asks.is_empty() {
            add(
                &mut rules,
                allow(&format!("{name}-asks"), &["query"], &["ingress"], &asks),
            );
            add(
                &mut rules,
                allow(
                    &format!("{name}-is-answered"),
                    &["declare_queryable", "reply"],
                    &["egress"],
                    &asks,
                ),
            );
        }
        subjects.push(json!({ "id": name, "cert_common_names": config.identities.of(role) }));
        policies.push(json!({ "id": name, "subjects": [name], "rules": own }));
    }
    Ok(json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }))
}

/// An allowing rule of Zenoh's access control.
fn allow(id: &str, messages: &[&str], flows: &[&str], key_exprs: &[String]) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": flows,
        "permission": "allow",
        "key_exprs": key_exprs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Identities;
    use crate::keys::Publishers;

    fn acl() -> Value {
        let keys = Keys::new("guide1").unwrap();
        access_control(&keys, &AccessControlConfig::default()).unwrap()
    }

    /// The key expressions of rule `id`; empty when there is no such rule.
    fn rule_keys(acl: &Value, id: &str) -> Vec<String> {
        acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["id"] == id)
            .flat_map(|r| r["key_exprs"].as_array().unwrap().clone())
            .map(|k| k.as_str().unwrap().to_owned())
            .collect()
    }

    fn policy_rules(acl: &Value, role: Role) -> Vec<String> {
        let policy = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["id"] == role.name())
            .unwrap();
        policy["rules"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_str().unwrap().to_owned())
            .collect()
    }

    #[test]
    fn only_the_mpc_commands_motion_and_only_the_operator_the_goal_and_the_estop() {
        let acl = acl();
        let publishes = |role: Role| rule_keys(&acl, &format!("{}-publishes", role.name()));
        let only = [
            (topics::VELOCITY_COMMAND.name, Role::Mpc),
            (topics::LEASH_COMMAND.name, Role::Mpc),
            (topics::ESTOP.name, Role::Operator),
            (topics::GOAL.name, Role::Operator),
            (topics::ROBOT_ODOM.name, Role::Gateway),
            (topics::LEASH_STATE.name, Role::Gateway),
            (topics::LASER_SCAN.name, Role::Gateway),
            (topics::ROBOT_STATE.name, Role::Mapping),
            (topics::HUMAN_STATE.name, Role::Mapping),
            (topics::WAYPOINTS.name, Role::Planner),
            (topics::HUMAN_FORECAST.name, Role::Predictor),
        ];
        for (topic, owner) in only {
            let key = format!("bvip/guide1/{topic}");
            for role in Role::ALL {
                assert_eq!(
                    publishes(role).contains(&key),
                    role == owner,
                    "{role} {key}"
                );
            }
        }
        // Every topic is exactly one role's, and each role beats only its own heartbeat.
        for entry in catalog().iter().filter(|e| e.kind != EntryKind::Service) {
            let Access::Topic(Publishers::Only(_)) = entry.access else {
                continue;
            };
            let key = format!("bvip/guide1/{}", entry.name);
            let holders = Role::ALL
                .into_iter()
                .filter(|r| publishes(*r).contains(&key))
                .count();
            assert_eq!(holders, 1, "{key}");
        }
        for role in Role::ALL {
            let keys = publishes(role);
            let beats: Vec<_> = keys.iter().filter(|k| k.contains("heartbeat")).collect();
            assert_eq!(beats, [&format!("bvip/guide1/heartbeat/{}", role.name())]);
            assert!(keys.iter().all(|k| !k.contains('*')), "{keys:?}");
            assert_eq!(
                rule_keys(&acl, &format!("{}-is-seen-alive", role.name())),
                [format!("bvip/guide1/@alive/{}", role.name())]
            );
        }
    }

    #[test]
    fn each_service_is_answered_by_its_server_and_asked_by_its_askers_only() {
        let acl = acl();
        let keys = |role: Role, what: &str| rule_keys(&acl, &format!("{}-{what}", role.name()));
        let reload = "bvip/guide1/srv/predictor/reload".to_owned();
        let map = "bvip/guide1/srv/map".to_owned();
        for role in Role::ALL {
            assert_eq!(
                keys(role, "serves").contains(&reload),
                role == Role::Predictor
            );
            assert_eq!(keys(role, "asks").contains(&reload), role == Role::Operator);
            assert_eq!(keys(role, "serves").contains(&map), role == Role::Mapping);
            assert_eq!(
                keys(role, "asks").contains(&map),
                matches!(role, Role::Planner | Role::Mpc | Role::Operator),
                "{role}"
            );
        }
        // The gateway serves and asks nothing.
        assert!(keys(Role::Gateway, "serves").is_empty() && keys(Role::Gateway, "asks").is_empty());
    }

    #[test]
    fn the_admin_space_is_denied_to_every_role_whatever_else_allows() {
        let acl = acl();
        let admin = acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == "admin-space")
            .unwrap();
        assert_eq!(admin["permission"], "deny");
        assert_eq!(admin["key_exprs"][0], ADMIN_SPACE);
        for role in Role::ALL {
            assert!(
                policy_rules(&acl, role).contains(&"admin-space".to_owned()),
                "{role}"
            );
        }
    }

    #[test]
    fn it_is_a_zenoh_configuration_denying_by_default() {
        let keys = Keys::new("guide1").unwrap();
        let config = AccessControlConfig {
            enabled: true,
            identities: Identities {
                gateway: vec!["dog-7".into()],
                operator: vec!["ops-desk".into(), "ops-tablet".into()],
                ..Identities::default()
            },
        };
        let acl = access_control(&keys, &config).unwrap();
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["subjects"][0]["id"], "gateway");
        assert_eq!(acl["subjects"][0]["cert_common_names"][0], "dog-7");
        assert_eq!(acl["subjects"][5]["cert_common_names"][1], "ops-tablet");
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

    #[test]
    fn a_name_given_to_two_roles_or_an_empty_name_is_refused_naming_it() {
        let keys = Keys::new("guide1").unwrap();
        let twice = AccessControlConfig {
            enabled: true,
            identities: Identities {
                mpc: vec!["bvip-laptop".into()],
                operator: vec!["bvip-laptop".into()],
                ..Identities::default()
            },
        };
        let err = access_control(&keys, &twice).unwrap_err().to_string();
        assert!(
            err.contains("bvip-laptop") && err.contains("mpc") && err.contains("operator"),
            "{err}"
        );
        let empty = AccessControlConfig {
            enabled: true,
            identities: Identities {
                planner: vec![" ".into()],
                ..Identities::default()
            },
        };
        let err = access_control(&keys, &empty).unwrap_err().to_string();
        assert!(err.contains("identities.planner"), "{err}");
    }
}
