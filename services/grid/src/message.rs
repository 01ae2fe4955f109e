//! The contract's `OccupancyGrid` message to and from a [`Grid`]: the one place where cells cross the
//! bus (signed bytes, ROS convention, row-major from the lower-left).

use bvip_msgs::{Header, OccupancyGrid, Pose2D};

use crate::{Grid, GridError, Origin};

/// The message for `grid`, naming where it came from (`source`).
pub fn to_message(grid: &Grid, source: &str, header: Header) -> OccupancyGrid {
    let o = grid.origin();
    OccupancyGrid {
        header: Some(header),
        resolution_m: grid.resolution_m(),
        width: grid.width() as u32,
        height: grid.height() as u32,
        origin: Some(Pose2D {
            x: o.x_m,
            y: o.y_m,
            yaw: o.yaw_rad,
        }),
        data: grid.cells().iter().map(|&v| v as u8).collect(),
        source: source.to_owned(),
    }
}

/// The grid a message carries; a message whose size, resolution, origin or cell values are inconsistent
/// is refused with the reason.
pub fn from_message(msg: &OccupancyGrid) -> Result<Grid, GridError> {
    let origin = msg.origin.unwrap_or_default();
    Grid::new(
        msg.width as usize,
        msg.height as usize,
        msg.resolution_m,
        Origin {
            x_m: origin.x,
            y_m: origin.y,
            yaw_rad: origin.yaw,
        },
        msg.data.iter().map(|&b| b as i8).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FREE, OCCUPIED, UNKNOWN};

    #[test]
    fn round_trip_and_refusals() {
        let mut g = Grid::filled(
            4,
            3,
            0.1,
            Origin {
                x_m: 1.0,
                y_m: -2.0,
                yaw_rad: 0.5,
            },
            FREE,
        )
        .unwrap();
        g.set(1, 2, OCCUPIED);
        g.set(0, 0, UNKNOWN);
        let msg = to_message(&g, "test", Header::default());
        assert_eq!(msg.data[0] as i8, UNKNOWN);
        assert_eq!(from_message(&msg).unwrap(), g);
        let mut short = msg.clone();
        short.data.pop();
        assert!(
            from_message(&short)
                .unwrap_err()
                .to_string()
                .contains("11 cells")
        );
        let mut bad = msg;
        bad.data[3] = 101;
        assert!(
            from_message(&bad)
                .unwrap_err()
                .to_string()
                .contains("value 101")
        );
    }
}
