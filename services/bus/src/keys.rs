//! The one place key expressions are built: `bvip/<robot_id>/<topic>`.
//!
//! Every topic and query service of the system is declared in [`topics`] with its message type; nothing else
//! in the code base writes a key string. [`catalog`] lists them for tools (`bvip topics`, `bvip echo`).

use std::marker::PhantomData;

use bvip_msgs as msgs;

use crate::BusError;

/// First chunk of every bvip key expression.
pub const ROOT: &str = "bvip";
/// Chunk under a robot's prefix where liveliness tokens live (a verbatim chunk: `*` and `**` never match it).
pub const ALIVE: &str = "@alive";

/// How a topic's samples are sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TopicQos {
    /// Small, frequent, latency-critical (states, commands): high priority, newest wins under congestion.
    Control,
    /// Large or rare (maps, paths): ordinary priority, the publisher waits rather than drop under congestion.
    Bulk,
    /// The e-stop: Zenoh's real-time priority, ahead of every other sample, and never dropped under
    /// congestion (the publisher waits instead).
    Safety,
    /// For tools only (views, recordings): the lowest data priority, dropped under congestion, so it
    /// never delays or displaces a sample the loop needs.
    Telemetry,
}

/// Who does what on the bus: each service and the operator's tools. When the router enforces access
/// control ([`crate::acl`]) each role has its own certificate, and a role may publish only the topics
/// the catalog gives it, serve only its own services and ask only those it needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// The gateway, on the robot: its sensors, status and simulator truth.
    Gateway,
    /// The mapping service: the map and the localized robot and person.
    Mapping,
    /// The planner: the path, the waypoints, the guide's status.
    Planner,
    /// The predictor: the forecasts.
    Predictor,
    /// The MPC: the only role that commands the robot's motion and the leash.
    Mpc,
    /// A person at the tools (`bvip guide`, `bvip estop`, `bvip call`): the goal, the e-stop and its
    /// reset, the services' queries.
    Operator,
}

impl Role {
    /// Every role, in declaration order.
    pub const ALL: [Role; 6] = [
        Role::Gateway,
        Role::Mapping,
        Role::Planner,
        Role::Predictor,
        Role::Mpc,
        Role::Operator,
    ];

    /// Its name: the service's (its heartbeat instance and liveliness token), or `operator`.
    pub const fn name(self) -> &'static str {
        match self {
            Role::Gateway => "gateway",
            Role::Mapping => "mapping",
            Role::Planner => "planner",
            Role::Predictor => "predictor",
            Role::Mpc => "mpc",
            Role::Operator => "operator",
        }
    }

    /// The host it runs on.
    pub const fn host(self) -> Host {
        match self {
            Role::Gateway => Host::Robot,
            _ => Host::Laptop,
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The two machines of a deployment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Host {
    /// The robot: the gateway only.
    Robot,
    /// The laptop: the planning services and the tools.
    Laptop,
}

/// Who may publish a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Publishers {
    /// These roles only.
    Only(&'static [Role]),
    /// Every role, each under its own instance chunk, its role's name (heartbeats).
    EachUnderItsName,
}

impl Publishers {
    /// Whether `role` may publish (under its own instance, for [`Publishers::EachUnderItsName`]).
    pub fn includes(self, role: Role) -> bool {
        match self {
            Publishers::Only(roles) => roles.contains(&role),
            Publishers::EachUnderItsName => true,
        }
    }
}

/// A pub/sub topic carrying messages of type `M`.
#[derive(Debug)]
pub struct Topic<M> {
    /// Topic name under the robot prefix, e.g. `state/leash`.
    pub name: &'static str,
    /// True when each publisher adds its own last chunk (e.g. `heartbeat/<service>`).
    pub per_instance: bool,
    /// Delivery class.
    pub qos: TopicQos,
    /// Who may publish it.
    pub publishers: Publishers,
    _message: PhantomData<fn() -> M>,
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for Topic<M> {}

impl<M> Topic<M> {
    /// A control-class topic named `name`, published by `publishers` only.
    pub const fn new(name: &'static str, publishers: &'static [Role]) -> Self {
        Self {
            name,
            per_instance: false,
            qos: TopicQos::Control,
            publishers: Publishers::Only(publishers),
            _message: PhantomData,
        }
    }

    /// The same topic in the safety class.
    pub const fn safety(self) -> Self {
        Self {
            qos: TopicQos::Safety,
            ..self
        }
    }

    /// The same topic in the bulk class.
    pub const fn bulk(self) -> Self {
        Self {
            qos: TopicQos::Bulk,
            ..self
        }
    }

    /// The same topic in the telemetry class.
    pub const fn telemetry(self) -> Self {
        Self {
            qos: TopicQos::Telemetry,
            ..self
        }
    }

    /// The same topic with one key chunk per publishing instance, published by every role under its
    /// own name.
    pub const fn per_instance(self) -> Self {
        Self {
            per_instance: true,
            publishers: Publishers::EachUnderItsName,
            ..self
        }
    }
}

/// A query service: requests of type `Req` answered with `Rep`, served by one role and asked by others.
#[derive(Debug)]
pub struct Service<Req, Rep> {
    /// Service name under the robot prefix, e.g. `srv/map`.
    pub name: &'static str,
    /// The role that answers it.
    pub server: Role,
    /// The roles that may ask it.
    pub askers: &'static [Role],
    _types: PhantomData<fn(Req) -> Rep>,
}

impl<Req, Rep> Clone for Service<Req, Rep> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<Req, Rep> Copy for Service<Req, Rep> {}

impl<Req, Rep> Service<Req, Rep> {
    /// A service named `name`, answered by `server`, asked by `askers`.
    pub const fn new(name: &'static str, server: Role, askers: &'static [Role]) -> Self {
        Self {
            name,
            server,
            askers,
            _types: PhantomData,
        }
    }
}

macro_rules! catalog {
    (
        topics { $( $(#[$tdoc:meta])* $tconst:ident : $tty:ty = $tval:expr ; )* }
        services { $( $(#[$sdoc:meta])* $sconst:ident : $req:ty => $rep:ty = $sval:expr ; )* }
    ) => {
        /// Every topic and query service of the system.
        pub mod topics {
            use super::*;
            $( $(#[$tdoc])* pub const $tconst: Topic<$tty> = $tval; )*
            $( $(#[$sdoc])* pub const $sconst: Service<$req, $rep> = $sval; )*
        }

        /// Every topic and service with its message types' full names, in declaration order.
        pub fn catalog() -> Vec<CatalogEntry> {
            vec![
                $( CatalogEntry {
                    name: topics::$tconst.name,
                    kind: EntryKind::Topic { per_instance: topics::$tconst.per_instance },
                    qos: topics::$tconst.qos,
                    access: Access::Topic(topics::$tconst.publishers),
                    message: <$tty as prost::Name>::full_name(),
                    reply: None,
                }, )*
                $( CatalogEntry {
                    name: topics::$sconst.name,
                    kind: EntryKind::Service,
                    qos: TopicQos::Control,
                    access: Access::Service {
                        server: topics::$sconst.server,
                        askers: topics::$sconst.askers,
                    },
                    message: <$req as prost::Name>::full_name(),
                    reply: Some(<$rep as prost::Name>::full_name()),
                }, )*
            ]
        }
    };
}

// Who publishes each topic, in the catalog's words.
const GATEWAY: &[Role] = &[Role::Gateway];
const MAPPING: &[Role] = &[Role::Mapping];
const PLANNER: &[Role] = &[Role::Planner];
const PREDICTOR: &[Role] = &[Role::Predictor];
const MPC: &[Role] = &[Role::Mpc];
const OPERATOR: &[Role] = &[Role::Operator];

catalog! {
    topics {
        /// Raw odometry from the gateway (frame "odom"), at the sensor rate.
        ROBOT_ODOM: msgs::RobotState = Topic::new("state/robot/odom", GATEWAY);
        /// The localized robot (frame "map"), from the mapping service.
        ROBOT_STATE: msgs::RobotState = Topic::new("state/robot", MAPPING);
        /// The located person (frame "map"), from the mapping service.
        HUMAN_STATE: msgs::HumanState = Topic::new("state/human", MAPPING);
        /// The leash as measured on the robot, from the gateway.
        LEASH_STATE: msgs::LeashState = Topic::new("state/leash", GATEWAY);
        /// Planar laser scans, from the gateway.
        LASER_SCAN: msgs::LaserScan = Topic::new("sensor/scan", GATEWAY).bulk();
        /// The person's torso tag as the robot's camera sees it, from the gateway.
        TORSO_DETECTION: msgs::TorsoDetection = Topic::new("sensor/torso", GATEWAY);
        /// The occupancy map, published when it changes (late joiners query `srv/map`).
        MAP: msgs::OccupancyGrid = Topic::new("map", MAPPING).bulk();
        /// Where to guide the person.
        GOAL: msgs::Goal = Topic::new("goal", OPERATOR);
        /// The global analytical path, published when it changes.
        PATH: msgs::Path = Topic::new("plan/path", PLANNER).bulk();
        /// The person's next targets, at the control rate.
        WAYPOINTS: msgs::Waypoints = Topic::new("plan/waypoints", PLANNER);
        /// HMP forecast of the person's velocity.
        HUMAN_FORECAST: msgs::HumanForecast = Topic::new("forecast/human", PREDICTOR);
        /// RDM forecast of the robot's twist.
        ROBOT_FORECAST: msgs::RobotForecast = Topic::new("forecast/robot", PREDICTOR);
        /// Body velocity commands to the gateway.
        VELOCITY_COMMAND: msgs::VelocityCommand = Topic::new("cmd/velocity", MPC);
        /// Leash tension and length commands to the gateway.
        LEASH_COMMAND: msgs::LeashCommand = Topic::new("cmd/leash", MPC);
        /// The plan behind the MPC's commands (its horizons), for tools, every few periods.
        MPC_PLAN: msgs::MpcPlan = Topic::new("plan/mpc", MPC).telemetry();
        /// Emergency stop and its reset.
        ESTOP: msgs::EStop = Topic::new("cmd/estop", OPERATOR).safety();
        /// The gateway's status, at 10 Hz.
        GATEWAY_STATUS: msgs::GatewayStatus = Topic::new("status/gateway", GATEWAY);
        /// What the MPC did in each control period.
        MPC_STATUS: msgs::MpcStatus = Topic::new("status/mpc", MPC);
        /// What the guide does for the current goal (stalls, recoveries), with every waypoints message.
        GUIDE_STATUS: msgs::GuideStatus = Topic::new("status/guide", PLANNER);
        /// One heartbeat per service and second: `heartbeat/<service>`.
        HEARTBEAT: msgs::Heartbeat = Topic::new("heartbeat", &[]).per_instance();
        /// Simulator ground truth of the robot, for evaluation only (never an input of the loop).
        SIM_TRUTH_ROBOT: msgs::RobotState = Topic::new("sim/truth/robot", GATEWAY);
        /// Simulator ground truth of the person, for evaluation only (never an input of the loop).
        SIM_TRUTH_HUMAN: msgs::HumanState = Topic::new("sim/truth/human", GATEWAY);
        /// The simulation backend's account (person, collisions, simulated time), for evaluation only.
        SIM_STATUS: msgs::SimStatus = Topic::new("sim/status", GATEWAY);
    }
    services {
        /// The current map or one of its inflated layers.
        MAP_SERVICE: msgs::MapRequest => msgs::OccupancyGrid =
            Service::new("srv/map", Role::Mapping, &[Role::Planner, Role::Mpc, Role::Operator]);
        /// A global path between two points.
        PLAN_SERVICE: msgs::PlanRequest => msgs::PlanResponse =
            Service::new("srv/plan", Role::Planner, OPERATOR);
        /// Reload the predictor's models from disk, optionally switching architecture.
        RELOAD_MODELS_SERVICE: msgs::ReloadModelsRequest => msgs::ReloadModelsResponse =
            Service::new("srv/predictor/reload", Role::Predictor, OPERATOR);
    }
}

/// Whether a catalog entry is a topic or a query service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntryKind {
    /// A pub/sub topic.
    Topic {
        /// Each publisher adds its own last chunk.
        per_instance: bool,
    },
    /// A query service.
    Service,
}

/// Who may use a catalog entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// A topic's publishers.
    Topic(Publishers),
    /// A service's server and askers.
    Service {
        /// The role that answers it.
        server: Role,
        /// The roles that may ask it.
        askers: &'static [Role],
    },
}

/// One topic or service of the [`catalog`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CatalogEntry {
    /// Name under the robot prefix.
    pub name: &'static str,
    /// Topic or service.
    pub kind: EntryKind,
    /// How its samples are sent (a service's: the control class).
    pub qos: TopicQos,
    /// Who may publish it, or serve and ask it.
    pub access: Access,
    /// Full name of the message (the request, for a service).
    pub message: String,
    /// Full name of the reply message, for a service.
    pub reply: Option<String>,
}

impl CatalogEntry {
    /// The entry whose key (relative to the robot prefix) `relative_key` is or falls under.
    pub fn find<'a>(entries: &'a [CatalogEntry], relative_key: &str) -> Option<&'a CatalogEntry> {
        entries.iter().find(|e| match e.kind {
            EntryKind::Topic { per_instance: true } => relative_key
                .strip_prefix(e.name)
                .is_some_and(|rest| rest.is_empty() || rest.starts_with('/')),
            _ => relative_key == e.name,
        })
    }
}

/// Builds the key expressions of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    robot_id: String,
}

impl Keys {
    /// Keys for `robot_id`, which must be one non-empty key chunk of letters, digits, `-` and `_`.
    pub fn new(robot_id: &str) -> Result<Self, BusError> {
        validate_chunk("robot_id", robot_id)?;
        Ok(Self {
            robot_id: robot_id.to_owned(),
        })
    }

    /// The robot id.
    pub fn robot_id(&self) -> &str {
        &self.robot_id
    }

    /// `bvip/<robot_id>`.
    pub fn prefix(&self) -> String {
        format!("{ROOT}/{}", self.robot_id)
    }

    /// `bvip/<robot_id>/**`: every topic of this robot (liveliness tokens excluded).
    pub fn all_topics(&self) -> String {
        format!("{ROOT}/{}/**", self.robot_id)
    }

    /// The key of a topic; for a per-instance topic, the pattern matching every instance.
    pub fn topic<M>(&self, topic: &Topic<M>) -> String {
        if topic.per_instance {
            format!("{ROOT}/{}/{}/*", self.robot_id, topic.name)
        } else {
            format!("{ROOT}/{}/{}", self.robot_id, topic.name)
        }
    }

    /// The key one instance publishes a per-instance topic on, e.g. `bvip/guide1/heartbeat/mapping`.
    pub fn topic_instance<M>(&self, topic: &Topic<M>, instance: &str) -> Result<String, BusError> {
        validate_chunk("instance", instance)?;
        Ok(format!(
            "{ROOT}/{}/{}/{instance}",
            self.robot_id, topic.name
        ))
    }

    /// The key of a query service.
    pub fn service<Req, Rep>(&self, service: &Service<Req, Rep>) -> String {
        format!("{ROOT}/{}/{}", self.robot_id, service.name)
    }

    /// `bvip/<robot_id>/@alive/<service>`: the liveliness token of a running service.
    pub fn alive(&self, service: &str) -> Result<String, BusError> {
        validate_chunk("service", service)?;
        Ok(format!("{ROOT}/{}/{ALIVE}/{service}", self.robot_id))
    }

    /// `bvip/<robot_id>/@alive/*`: every service of this robot.
    pub fn alive_all(&self) -> String {
        format!("{ROOT}/{}/{ALIVE}/*", self.robot_id)
    }

    /// The key relative to this robot's prefix (`state/leash` for `bvip/guide1/state/leash`), if it is one.
    pub fn relative<'k>(&self, key: &'k str) -> Option<&'k str> {
        key.strip_prefix(ROOT)?
            .strip_prefix('/')?
            .strip_prefix(self.robot_id.as_str())?
            .strip_prefix('/')
    }
}

/// Checks that `value` is one plain key chunk.
fn validate_chunk(what: &'static str, value: &str) -> Result<(), BusError> {
    let ok = !value.is_empty()
        && value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(BusError::InvalidName {
            what,
            value: value.to_owned(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_scheme() {
        let k = Keys::new("guide1").unwrap();
        assert_eq!(k.topic(&topics::LEASH_STATE), "bvip/guide1/state/leash");
        assert_eq!(k.topic(&topics::HEARTBEAT), "bvip/guide1/heartbeat/*");
        assert_eq!(
            k.topic_instance(&topics::HEARTBEAT, "mapping").unwrap(),
            "bvip/guide1/heartbeat/mapping"
        );
        assert_eq!(k.service(&topics::MAP_SERVICE), "bvip/guide1/srv/map");
        assert_eq!(k.alive("gateway").unwrap(), "bvip/guide1/@alive/gateway");
        assert_eq!(k.relative("bvip/guide1/state/leash"), Some("state/leash"));
        assert_eq!(k.relative("bvip/guide2/state/leash"), None);
        assert_eq!(k.relative("bvip/guide1x/state"), None);
    }

    #[test]
    fn bad_names_are_rejected_with_what_they_are() {
        for bad in ["", "a/b", "*", "x y", "@alive", "é"] {
            let err = Keys::new(bad).unwrap_err();
            assert!(err.to_string().contains("robot_id"), "{err}");
        }
        let k = Keys::new("r").unwrap();
        assert!(k.alive("a/b").is_err());
        assert!(k.topic_instance(&topics::HEARTBEAT, "**").is_err());
    }

    #[test]
    fn catalog_names_are_unique_and_resolvable() {
        let entries = catalog();
        let mut names: Vec<_> = entries.iter().map(|e| e.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), entries.len());
        let pool = bvip_msgs::descriptor_pool().unwrap();
        for e in &entries {
            bvip_msgs::message_descriptor(&pool, &e.message).unwrap();
            if let Some(r) = &e.reply {
                bvip_msgs::message_descriptor(&pool, r).unwrap();
            }
        }
        let hb = CatalogEntry::find(&entries, "heartbeat/mapping").unwrap();
        assert_eq!(hb.message, "bvip.v1.Heartbeat");
        let odom = CatalogEntry::find(&entries, "state/robot/odom").unwrap();
        assert_eq!(odom.name, "state/robot/odom");
        assert!(CatalogEntry::find(&entries, "state/robotx").is_none());
    }
}
