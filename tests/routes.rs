//! Random routes through real buildings (simulated): `bvip eval` walks the slowest, middle and fastest
//! volunteer along the fixed routes and 10 seeded random routes on every shared ROS map (Willow
//! Garage, the Nav2 depot, the tb3 sandbox), not in real time, and this test holds it to what the
//! guide promises on any route: a stalled person never stands more than 10 s without a recovery, a
//! guide that gives up says so only after trying, no core refuses a message, and the fixed routes are
//! walked to the goal without contact. The random routes' own figures — reached, contacts, stalls and
//! recoveries per map — are printed for the record; the targets for them (95 % reached, no contact)
//! are not met yet and not asserted here.

use bvip_system_tests::{UNANSWERED_MAX_S, eval_walks, num, scratch, shared_ros_maps};
use std::collections::BTreeMap;

/// Random routes per map and person. `bvip eval`'s own default is 20 (the committed results walk
/// that grid); here 10, the first ten of the same seeded draw: 99 walks whose cost on a slow CI
/// machine leaves room under the test's time limit (189 walks ran past 30 minutes there).
const ROUTES_PER_MAP: &str = "10";

#[test]
fn on_random_routes_of_every_shared_map_no_stall_goes_unanswered() {
    if shared_ros_maps().is_none() {
        return;
    }
    let out = scratch("routes");
    let json = eval_walks(
        &out,
        &[
            "--people",
            "v01,v05,v10",
            "--conditions",
            "adaptive",
            "--routes-per-map",
            ROUTES_PER_MAP,
        ],
    );
    let walks = json["walks"].as_array().expect("walks");
    assert_eq!(json["run"]["failed"].as_array().map(Vec::len), Some(0));

    // Per map: walks, reached, with contact, guide stalls, recoveries, given up.
    let mut maps: BTreeMap<String, [u64; 6]> = BTreeMap::new();
    for w in walks {
        let map = w["map"].as_str().expect("map").to_owned();
        let ended = w["ended"].as_str().expect("ended");
        let contacts = num(w, "robot_contacts") + num(w, "person_contacts");
        let m = maps.entry(map).or_default();
        m[0] += 1;
        m[1] += u64::from(w["reached"] == true);
        m[2] += u64::from(contacts > 0.0);
        m[3] += w["guide_stalls"].as_u64().expect("guide_stalls");
        m[4] += w["recoveries"].as_u64().expect("recoveries");
        m[5] += u64::from(ended == "guide-stopped");
    }
    eprintln!(
        "per map (simulated): walks, reached, with contact, stalls seen, recoveries, given up"
    );
    for (map, m) in &maps {
        eprintln!("  {map:24} {m:?}");
    }
    for shared in ["nav2_depot", "nav2_tb3_sandbox", "willow_garage"] {
        assert_eq!(
            maps.get(shared).map(|m| m[0]),
            Some(3 * ROUTES_PER_MAP.parse::<u64>().expect("a count")),
            "{shared}: {maps:?}"
        );
    }

    for w in walks {
        let name = format!("{} on {}", w["person"], w["route"]);
        // The planner's own word that no path starts where the person stands (it keeps the old
        // one) is counted beside the refusals; nothing else may be there.
        let refused = w["refused"].as_str().expect("refused");
        assert!(
            refused
                .split("; ")
                .all(|r| r.is_empty() || r.starts_with("planner: no path from the person")),
            "{name}: a core refused a message: {w}"
        );
        let unanswered = num(w, "longest_still_unanswered_s");
        assert!(
            unanswered <= UNANSWERED_MAX_S,
            "{name}: the person stood {unanswered:.1} s without a recovery: {w}"
        );
        if w["ended"] == "guide-stopped" {
            assert!(
                w["recoveries"].as_u64() >= Some(1),
                "{name}: the guide gave up without trying a recovery: {w}"
            );
            assert!(
                w["stopped_because"]
                    .as_str()
                    .is_some_and(|why| why.starts_with("stopped "))
                    && ["no_progress", "person_ahead", "blocked_pull"]
                        .contains(&w["stop_cause"].as_str().unwrap_or("")),
                "{name}: the guide gave up without saying why: {w}"
            );
        }
        if w["reached"] == true {
            assert!(num(w, "final_distance_to_goal_m") <= 0.5, "{name}: {w}");
        }
        // The fixed routes (a straight hall, an L corridor, the default map's route) are walked
        // to the goal without a contact by everyone.
        if w["route"].as_str().is_some_and(|r| r.starts_with("hall/")) {
            assert!(
                w["reached"] == true && num(w, "robot_contacts") + num(w, "person_contacts") == 0.0,
                "{name}: {w}"
            );
        }
    }
}
