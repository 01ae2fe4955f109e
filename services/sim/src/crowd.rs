//! Pedestrians: other people walking through the robot's world. They walk fixed routes and never yield —
//! the worst case for a guide that must give way — are seen by the LiDAR like the guided person, and
//! every contact with the robot or the guided person is counted.

use bvip_grid::Grid;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::SimError;

/// One pedestrian on a fixed route.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pedestrian {
    /// Corners of the route, m (map frame): walked from the first, straight between corners.
    pub path_m: Vec<[f64; 2]>,
    /// Walking speed, m/s (1.3: a typical adult's comfortable pace; Bohannon 1997 measured 1.27–1.46
    /// m/s for adults under 60).
    #[serde(default = "default_speed_mps")]
    pub speed_mps: f64,
    /// Body radius, m (as the guided person's).
    #[serde(default = "default_radius_m")]
    pub radius_m: f64,
    /// When they appear at the first corner and set off, s after the robot first moved (the walk's
    /// start: a scripted scene plays the same however long the guide takes to set off).
    #[serde(default)]
    pub start_s: f64,
    /// At the end of the route they turn back, and so on forever; otherwise they leave the scene there.
    #[serde(default)]
    pub back_and_forth: bool,
    /// They wait while the robot or the guided person stands in their way (within
    /// [`YIELD_DISTANCE_M`] ahead, across their body's width), as people do; otherwise they walk on
    /// whatever is ahead — the worst case a scripted crosser tests.
    #[serde(default)]
    pub yields: bool,
}

/// How far ahead a yielding pedestrian looks for the robot or the guided person in their way, m.
pub const YIELD_DISTANCE_M: f64 = 1.0;

fn default_speed_mps() -> f64 {
    1.3
}

fn default_radius_m() -> f64 {
    crate::PersonParams::default().radius_m
}

impl Pedestrian {
    /// The route's length, m.
    pub fn length_m(&self) -> f64 {
        self.path_m
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .sum()
    }

    /// Where they are `t_s` after the walk's start (map frame, m) if they never wait; None before they
    /// appear and after they left.
    pub fn position_at(&self, t_s: f64) -> Option<(f64, f64)> {
        if t_s < self.start_s {
            return None;
        }
        self.position_after((t_s - self.start_s) * self.speed_mps)
            .map(|(p, _)| p)
    }

    /// Where they are, and their unit heading, once they have walked `walked_m` of their route (map
    /// frame); None once they left.
    pub fn position_after(&self, walked_m: f64) -> Option<((f64, f64), (f64, f64))> {
        if self.path_m.is_empty() {
            return None;
        }
        let length = self.length_m();
        let mut s = walked_m;
        let mut back = false;
        if self.back_and_forth && length > 0.0 {
            s = s.rem_euclid(2.0 * length);
            if s > length {
                s = 2.0 * length - s;
                back = true;
            }
        } else if s > length {
            return None;
        }
        for w in self.path_m.windows(2) {
            let leg = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            if s <= leg && leg > 0.0 {
                let f = s / leg;
                let (ux, uy) = ((w[1][0] - w[0][0]) / leg, (w[1][1] - w[0][1]) / leg);
                let heading = if back { (-ux, -uy) } else { (ux, uy) };
                return Some((
                    (
                        w[0][0] + f * (w[1][0] - w[0][0]),
                        w[0][1] + f * (w[1][1] - w[0][1]),
                    ),
                    heading,
                ));
            }
            s -= leg;
        }
        None
    }

    /// Whether a body of `radius_m` at `at` stands in the way of this pedestrian at `position`
    /// walking along `heading`.
    pub fn blocked_by(
        &self,
        position: (f64, f64),
        heading: (f64, f64),
        at: (f64, f64),
        radius_m: f64,
    ) -> bool {
        let (dx, dy) = (at.0 - position.0, at.1 - position.1);
        let ahead = dx * heading.0 + dy * heading.1;
        let across = (dx * heading.1 - dy * heading.0).abs();
        ahead > 0.0 && ahead <= YIELD_DISTANCE_M + radius_m && across < self.radius_m + radius_m
    }

    /// Checks the route and pace of pedestrian `index`, naming the first bad field.
    pub fn validate(&self, index: usize) -> Result<(), SimError> {
        let field = |name: &str| format!("crowd[{index}].{name}");
        let bad = |name: &str, message: String| SimError::Parameter {
            field: field(name),
            message,
        };
        if self.path_m.len() < 2 {
            return Err(bad(
                "path_m",
                format!("needs at least 2 corners, has {}", self.path_m.len()),
            ));
        }
        if let Some(p) = self
            .path_m
            .iter()
            .find(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(bad("path_m", format!("corner {p:?} is not finite")));
        }
        if self.length_m() <= 0.0 {
            return Err(bad("path_m", "the route has no length".into()));
        }
        for (name, v, lo, hi) in [
            ("speed_mps", self.speed_mps, 0.05, 3.0),
            ("radius_m", self.radius_m, 0.05, 1.0),
            ("start_s", self.start_s, 0.0, 1e6),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(bad(name, format!("{v} is outside [{lo}, {hi}]")));
            }
        }
        Ok(())
    }
}

/// `n` pedestrians walking back and forth between random free points of `grid` that see each other (a
/// straight route their body fits along), 4–15 m apart, at 0.8–1.4 m/s, setting off within the first
/// 10 s of the walk, yielding to the robot and the guided person; the same `seed` gives the same crowd.
pub fn random_crowd(grid: &Grid, n: usize, seed: u64) -> Result<Vec<Pedestrian>, SimError> {
    const TRIES: usize = 10_000;
    let radius_m = default_radius_m();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xc40d_5eed);
    let res = grid.resolution_m();
    let (w, h) = (grid.width() as f64 * res, grid.height() as f64 * res);
    let free = |x: f64, y: f64| grid.disc_is_free(x, y, radius_m);
    let mut crowd = Vec::with_capacity(n);
    for index in 0..n {
        let route = (0..TRIES).find_map(|_| {
            let mut point =
                || grid.from_grid_frame(rng.random::<f64>() * w, rng.random::<f64>() * h);
            let (a, b) = (point(), point());
            let length = (b.0 - a.0).hypot(b.1 - a.1);
            if !(4.0..=15.0).contains(&length) {
                return None;
            }
            let steps = (length / (0.5 * res)).ceil() as usize;
            (0..=steps)
                .map(|k| k as f64 / steps as f64)
                .all(|f| free(a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)))
                .then_some((a, b))
        });
        let Some((a, b)) = route else {
            return Err(SimError::Parameter {
                field: format!("crowd[{index}]"),
                message: format!(
                    "no straight free route of 4-15 m for a pedestrian found in {TRIES} tries"
                ),
            });
        };
        crowd.push(Pedestrian {
            path_m: vec![[a.0, a.1], [b.0, b.1]],
            speed_mps: rng.random_range(0.8..1.4),
            radius_m,
            start_s: rng.random_range(0.0..10.0),
            back_and_forth: true,
            yields: true,
        });
    }
    Ok(crowd)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crosser() -> Pedestrian {
        Pedestrian {
            path_m: vec![[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]],
            speed_mps: 1.0,
            radius_m: 0.25,
            start_s: 2.0,
            back_and_forth: false,
            yields: false,
        }
    }

    #[test]
    fn a_pedestrian_walks_their_route_once_or_back_and_forth() {
        let p = crosser();
        assert_eq!(p.length_m(), 7.0);
        assert_eq!(p.position_at(1.0), None, "not there yet");
        assert_eq!(p.position_at(2.0), Some((0.0, 0.0)));
        assert_eq!(p.position_at(4.0), Some((2.0, 0.0)));
        assert_eq!(p.position_at(7.0), Some((3.0, 2.0)));
        assert_eq!(p.position_at(9.5), None, "gone at the end");
        let p = Pedestrian {
            back_and_forth: true,
            ..crosser()
        };
        assert_eq!(p.position_at(9.0), Some((3.0, 4.0)));
        assert_eq!(p.position_at(11.0), Some((3.0, 2.0)), "on the way back");
        assert_eq!(p.position_at(16.0), Some((0.0, 0.0)));
        assert_eq!(
            p.position_after(8.0).unwrap().1,
            (0.0, -1.0),
            "heading back"
        );
        // Someone a metre ahead blocks them; someone beside or behind does not.
        let (at, heading) = p.position_after(1.0).unwrap();
        assert!(p.blocked_by(at, heading, (2.0, 0.1), 0.25));
        assert!(!p.blocked_by(at, heading, (1.0, 0.6), 0.25));
        assert!(!p.blocked_by(at, heading, (0.5, 0.0), 0.25));
    }

    #[test]
    fn bad_routes_and_paces_are_named() {
        let short = Pedestrian {
            path_m: vec![[1.0, 1.0]],
            ..crosser()
        };
        let e = short.validate(3).unwrap_err().to_string();
        assert!(e.contains("crowd[3].path_m"), "{e}");
        let nan = Pedestrian {
            speed_mps: f64::NAN,
            ..crosser()
        };
        let e = nan.validate(0).unwrap_err().to_string();
        assert!(e.contains("crowd[0].speed_mps"), "{e}");
        let still = Pedestrian {
            path_m: vec![[1.0, 1.0], [1.0, 1.0]],
            ..crosser()
        };
        assert!(still.validate(0).is_err());
        assert!(crosser().validate(0).is_ok());
    }

    #[test]
    fn a_random_crowd_walks_free_routes_and_repeats_for_a_seed() {
        let mut grid = Grid::filled(200, 100, 0.1, Default::default(), 0).unwrap();
        for row in 0..100 {
            grid.set(100, row, 100);
        }
        let crowd = random_crowd(&grid, 5, 7).unwrap();
        assert_eq!(crowd, random_crowd(&grid, 5, 7).unwrap());
        assert_ne!(crowd, random_crowd(&grid, 5, 8).unwrap());
        for (i, p) in crowd.iter().enumerate() {
            p.validate(i).unwrap();
            for k in 0..=100 {
                let (x, y) = p.position_at(p.start_s + k as f64 * 0.2).unwrap();
                assert!(grid.disc_is_free(x, y, p.radius_m), "{i}: ({x}, {y})");
            }
        }
        let walled = Grid::filled(20, 20, 0.1, Default::default(), 100).unwrap();
        assert!(random_crowd(&walled, 1, 1).is_err());
    }
}
