//! Every map in `../shared/data/maps` loads with the right size, resolution and origin; a few cells are
//! checked against the image bytes; saving and reloading gives the same grid.

use std::path::Path;

use bvip_grid::{FREE, Grid, OCCUPIED, UNKNOWN, movingai, ros};

struct RosCase {
    yaml: &'static str,
    size: (usize, usize),
    resolution_m: f64,
    origin: (f64, f64),
    free_thresh: f64,
}

const ROS_MAPS: [RosCase; 3] = [
    RosCase {
        yaml: "maps/ros/willow_garage/willow-2010-02-18-0.10.yaml",
        size: (566, 608),
        resolution_m: 0.1,
        origin: (0.0, 0.0),
        free_thresh: 0.196,
    },
    RosCase {
        yaml: "maps/ros/nav2_tb3_sandbox/tb3_sandbox.yaml",
        size: (384, 384),
        resolution_m: 0.05,
        origin: (-10.0, -10.0),
        free_thresh: 0.196,
    },
    RosCase {
        yaml: "maps/ros/nav2_depot/depot.yaml",
        size: (604, 307),
        resolution_m: 0.05,
        origin: (0.0, 0.0),
        free_thresh: 0.25,
    },
];

/// The PGM's pixel bytes (maxval 255 binary PGM), read with the simplest possible header skip.
fn pgm_pixels(path: &Path) -> (usize, usize, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap();
    let mut fields = Vec::new();
    let mut pos = 2;
    while fields.len() < 3 {
        while bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if bytes[pos] == b'#' {
            while bytes[pos] != b'\n' {
                pos += 1;
            }
            continue;
        }
        let start = pos;
        while bytes[pos].is_ascii_digit() {
            pos += 1;
        }
        fields.push(
            std::str::from_utf8(&bytes[start..pos])
                .unwrap()
                .parse::<usize>()
                .unwrap(),
        );
    }
    let (w, h) = (fields[0], fields[1]);
    (w, h, bytes[pos + 1..pos + 1 + w * h].to_vec())
}

#[test]
fn ros_maps_load_with_their_metadata_and_pixels() {
    let Some(data) =
        bvip_bench::shared_data_or_skip("ros_maps_load_with_their_metadata_and_pixels")
    else {
        return;
    };
    for case in &ROS_MAPS {
        let yaml = data.join(case.yaml);
        let grid = ros::load(&yaml).unwrap();
        assert_eq!((grid.width(), grid.height()), case.size, "{}", case.yaml);
        assert_eq!(grid.resolution_m(), case.resolution_m);
        assert_eq!((grid.origin().x_m, grid.origin().y_m), case.origin);
        let meta = ros::read_metadata(&yaml).unwrap();
        let (w, h, pixels) = pgm_pixels(&meta.image);
        assert_eq!((w, h), case.size);
        // Image row 0 is the map's top row; p = (255 - v) / 255; > 0.65 occupied, < free_thresh free.
        let mut checked = [0usize; 3];
        for (k, &v) in pixels.iter().enumerate().step_by(97) {
            let (col, row_top) = (k % w, k / w);
            let p = (255.0 - f64::from(v)) / 255.0;
            let expected = if p > 0.65 {
                OCCUPIED
            } else if p < case.free_thresh {
                FREE
            } else {
                UNKNOWN
            };
            let got = grid.value(col as i64, (h - 1 - row_top) as i64).unwrap();
            assert_eq!(
                got, expected,
                "{} pixel ({col}, {row_top}) = {v}",
                case.yaml
            );
            checked[match expected {
                FREE => 0,
                OCCUPIED => 1,
                _ => 2,
            }] += 1;
        }
        assert!(
            checked[0] > 0 && checked[1] > 0,
            "{}: samples cover free and occupied: {checked:?}",
            case.yaml
        );
    }
}

#[test]
fn willow_garage_corners_by_hand() {
    let Some(data) = bvip_bench::shared_data_or_skip("willow_garage_corners_by_hand") else {
        return;
    };
    let grid = ros::load(&data.join(ROS_MAPS[0].yaml)).unwrap();
    // The image's corners are outside the building: unknown grey (205 -> p = 0.196 is not < 0.196).
    for (c, r) in [(0, 0), (565, 0), (0, 607), (565, 607)] {
        assert_eq!(grid.value(c, r), Some(UNKNOWN), "corner ({c}, {r})");
    }
    // Counted independently with a histogram of the PGM's bytes: 109207 pixels below p = 0.196 and 544
    // above p = 0.65 (the walls are mostly drawn in mid greys, which read as unknown).
    let free = grid.cells().iter().filter(|&&v| v == FREE).count();
    let occupied = grid.cells().iter().filter(|&&v| v == OCCUPIED).count();
    assert_eq!((free, occupied), (109_207, 544));
}

#[test]
fn movingai_maps_load() {
    let Some(data) = bvip_bench::shared_data_or_skip("movingai_maps_load") else {
        return;
    };
    for (name, size) in [
        ("arena.map", (49, 49)),
        ("arena2.map", (281, 209)),
        ("maze512-1-0.map", (512, 512)),
        ("8room_000.map", (512, 512)),
    ] {
        let path = data.join("maps/movingai").join(name);
        let grid = movingai::load(&path).unwrap();
        assert_eq!((grid.width(), grid.height()), size, "{name}");
        // Cell (x, y) of the text is row y from the top.
        let text = std::fs::read_to_string(&path).unwrap();
        let rows: Vec<&str> = text.lines().skip(4).take(size.1).collect();
        for (y, row) in rows.iter().enumerate().step_by(7) {
            for (x, ch) in row.chars().enumerate().step_by(5) {
                let (c, r) = movingai::to_grid_cell(grid.height(), x as i64, y as i64);
                let passable = matches!(ch, '.' | 'G' | 'S');
                assert_eq!(grid.is_passable(c, r), passable, "{name} ({x}, {y}) = {ch}");
            }
        }
    }
}

#[test]
fn every_shared_map_round_trips_through_yaml_and_pgm() {
    let Some(data) =
        bvip_bench::shared_data_or_skip("every_shared_map_round_trips_through_yaml_and_pgm")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut grids: Vec<(String, Grid)> = ROS_MAPS
        .iter()
        .map(|c| (c.yaml.to_owned(), ros::load(&data.join(c.yaml)).unwrap()))
        .collect();
    grids.push((
        "arena2".into(),
        movingai::load(&data.join("maps/movingai/arena2.map")).unwrap(),
    ));
    for (name, grid) in grids {
        let yaml = dir.path().join("saved.yaml");
        ros::save(&grid, &yaml).unwrap();
        let back = ros::load(&yaml).unwrap();
        let differing = back
            .cells()
            .iter()
            .zip(grid.cells())
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(differing, 0, "{name}: cells differ after save and reload");
        assert_eq!(
            (
                back.width(),
                back.height(),
                back.resolution_m(),
                back.origin()
            ),
            (
                grid.width(),
                grid.height(),
                grid.resolution_m(),
                grid.origin()
            ),
            "{name}"
        );
    }
}
