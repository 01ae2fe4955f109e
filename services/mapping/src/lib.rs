//! The mapping service's pure core: no Zenoh here, everything unit-testable; `main.rs` wires it to the bus.
//!
//! - Maps: loading (ROS map_server YAML + PGM/PNG, MovingAI `.map`) and inflation come from `bvip-grid`;
//!   [`MapLayers`] keeps the loaded map and its robot and person inflations.
//! - [`person`]: the person located from the leash (x_h = x_r + l e_l) and the torso tag, with a Kalman
//!   filter for their velocity.

pub mod locator;
pub mod person;

use std::path::PathBuf;

use bvip_grid::{Grid, inflate};
use serde::{Deserialize, Serialize};

/// Name of this service: its liveliness token, heartbeat instance and config table.
pub const SERVICE: &str = "mapping";

/// The `[mapping]` table of the configuration (`BVIP_MAPPING__*` in the environment).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Map file: a ROS map_server `.yaml` or a MovingAI `.map`. None: the service runs without a map and
    /// answers map queries with an error saying so.
    pub map: Option<PathBuf>,
    /// Robot radius for the robot's inflated layer, m (0.30: Go1-class body).
    pub robot_radius_m: f64,
    /// Person radius for the person's inflated layer, m (0.25: shoulder half-width).
    pub person_radius_m: f64,
    /// Leash attachment point in the robot body frame, m (as the leash is mounted).
    pub leash_attach_x_m: f64,
    /// Leash attachment point, lateral, m.
    pub leash_attach_y_m: f64,
    /// Noise of the leash, tag and odometry measurements (`[mapping.noise]`).
    pub noise: person::FixNoise,
    /// Person filter: white acceleration spectral density, (m/s²)²/Hz. 0.05: the lowest velocity error
    /// measured against the simulator among 0.02-1.0 (tests/locate_person.rs).
    pub person_accel_psd: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            map: None,
            robot_radius_m: bvip_msgs::defaults::ROBOT_RADIUS_M,
            person_radius_m: bvip_msgs::defaults::PERSON_RADIUS_M,
            leash_attach_x_m: -0.25,
            leash_attach_y_m: 0.0,
            noise: person::FixNoise::default(),
            person_accel_psd: 0.05,
        }
    }
}

impl Config {
    /// The leash mount.
    pub fn leash_mount(&self) -> person::LeashMount {
        person::LeashMount {
            attach_x_m: self.leash_attach_x_m,
            attach_y_m: self.leash_attach_y_m,
        }
    }
}

/// Loads a map by its extension (`.yaml` ROS map_server, `.map` MovingAI).
pub use bvip_grid::load as load_map;

/// The loaded map and its inflated layers.
#[derive(Debug, Clone)]
pub struct MapLayers {
    /// As loaded.
    pub occupancy: Grid,
    /// Inflated by the robot's radius.
    pub robot: inflate::Inflated,
    /// Inflated by the person's radius.
    pub person: inflate::Inflated,
    /// Where it came from.
    pub source: String,
}

impl MapLayers {
    /// Builds the layers of `grid`.
    pub fn new(grid: Grid, source: String, robot_radius_m: f64, person_radius_m: f64) -> Self {
        let robot = inflate::inflate(&grid, robot_radius_m);
        let person = inflate::inflate(&grid, person_radius_m);
        Self {
            occupancy: grid,
            robot,
            person,
            source,
        }
    }

    /// The layer named `name`: "" or "occupancy", "robot", "person".
    pub fn layer(&self, name: &str) -> Option<&Grid> {
        match name {
            "" | "occupancy" => Some(&self.occupancy),
            "robot" => Some(&self.robot.grid),
            "person" => Some(&self.person.grid),
            _ => None,
        }
    }

    /// True when the robot's centre at (x, y) lies on a cell free in the robot's inflated layer.
    pub fn robot_on_free_cell(&self, x_m: f64, y_m: f64) -> bool {
        self.robot.grid.is_passable_at(x_m, y_m)
    }
}

pub use bvip_grid::message::to_message;

#[cfg(test)]
mod tests {
    use super::*;
    use bvip_grid::{FREE, OCCUPIED, Origin, UNKNOWN};

    #[test]
    fn layers_and_messages() {
        let mut g = Grid::filled(10, 10, 0.1, Origin::default(), FREE).unwrap();
        g.set(5, 5, OCCUPIED);
        g.set(0, 0, UNKNOWN);
        let layers = MapLayers::new(g, "test".into(), 0.3, 0.1);
        assert!(!layers.robot_on_free_cell(0.55 + 0.25, 0.55));
        assert!(layers.robot_on_free_cell(0.95, 0.15));
        assert!(layers.layer("sky").is_none());
        let msg = to_message(
            layers.layer("robot").unwrap(),
            "test",
            bvip_msgs::Header::default(),
        );
        assert_eq!((msg.width, msg.height, msg.data.len()), (10, 10, 100));
        assert_eq!(msg.data[0] as i8, UNKNOWN);
        assert_eq!(msg.data[55] as i8, OCCUPIED);
        let err = load_map(std::path::Path::new("/x/y.png"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("y.png"), "{err}");
    }
}
