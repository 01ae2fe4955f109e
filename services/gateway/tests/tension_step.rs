//! Step response of the gateway's tension loop on the simulated leash motor (simulated numbers).

use std::sync::Arc;

use bvip_gateway::driver::LeashDriver;
use bvip_gateway::sim::SimBackend;
use bvip_gateway::tension::{TensionGains, TensionLoop};
use bvip_grid::{FREE, Grid, Origin};
use bvip_sim::{PersonParams, Pose, SimParams};

/// The loop period of the sim backend, s (500 Hz).
const DT: f64 = 0.002;

/// The gateway's default gains, with feed-forward and limits matching the simulated motor.
fn gains(params: &SimParams) -> TensionGains {
    TensionGains {
        feedforward_a_per_n: 1.0 / params.leash.newtons_per_amp,
        max_current_a: params.leash.current_limit_a,
        ..TensionGains::default()
    }
}

#[test]
fn tension_step_response_is_fast_and_precise() {
    // A person who stands still under any pull up to 20 N, at the full leash length behind the robot:
    // the line is taut and the loop alone sets its tension.
    let person = PersonParams {
        threshold_n: 20.0,
        comfortable_tension_n: 25.0,
        noise: 0.0,
        ..PersonParams::default()
    };
    let mut params = SimParams {
        step_s: DT,
        person,
        ..SimParams::default()
    };
    params.sensors.lidar_hz = 0.0;
    let dz: f64 = params.leash.hand_height_m - params.leash.attach_height_m;
    let reach = (params.leash.max_length_m.powi(2) - dz * dz).sqrt();
    let grid = Arc::new(Grid::filled(200, 200, 0.05, Origin::default(), FREE).unwrap());
    let robot = Pose {
        x: 5.0,
        y: 5.0,
        yaw: 0.0,
    };
    let mut sim = SimBackend::new(
        params.clone(),
        grid,
        robot,
        Some((5.0 + params.leash.attach_x_m - reach, 5.0)),
    )
    .unwrap();
    let mut pi = TensionLoop::new(gains(&params));
    let (from, to) = (2.0, 12.0);
    let mut trace = Vec::new();
    sim.step();
    for k in 0..1500 {
        let target = if k < 500 { from } else { to };
        let measured = sim.read().unwrap().tension_n;
        let current = pi.step(target, measured, DT);
        sim.set_current(current, 0.0).unwrap();
        let truth = sim.step();
        if k >= 500 {
            trace.push(truth.tension_n);
        }
    }
    let step = to - from;
    let rise_10 = trace.iter().position(|&t| t >= from + 0.1 * step).unwrap();
    let rise_90 = trace.iter().position(|&t| t >= from + 0.9 * step).unwrap();
    let rise_s = (rise_90 - rise_10) as f64 * DT;
    let peak = trace.iter().copied().fold(f64::MIN, f64::max);
    let overshoot = ((peak - to) / step).max(0.0);
    let tail = &trace[trace.len() - 250..];
    let steady = tail.iter().sum::<f64>() / tail.len() as f64;
    let settle = trace
        .iter()
        .rposition(|&t| (t - to).abs() > 0.02 * step)
        .map_or(0, |i| i + 1);
    eprintln!(
        "tension step {from} -> {to} N at 500 Hz (simulated): rise 10-90 % {:.1} ms, overshoot {:.1} %, \
         settling (2 %) {:.0} ms, steady-state error {:.3} N",
        rise_s * 1e3,
        overshoot * 100.0,
        settle as f64 * DT * 1e3,
        (steady - to).abs()
    );
    assert!(rise_s < 0.05, "rise {rise_s} s");
    assert!(overshoot < 0.10, "overshoot {overshoot}");
    assert!((steady - to).abs() < 0.1, "steady {steady} N");
    assert!(
        trace
            .iter()
            .all(|&t| t <= params.leash.max_tension_n() + 1e-9)
    );
}
