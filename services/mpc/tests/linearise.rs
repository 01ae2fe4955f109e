//! The linearisation made a period ahead is the one made at that period, when the step it foresaw is
//! the step that came: same nominal rollouts and sensitivities, step for step (committed CNN models).

use std::path::Path;

use bvip_mpc::linearise::{Ahead, Now, Previous, Shape, linearise, nominals};
use bvip_predictor::Architecture;
use bvip_predictor::contract::Task;
use bvip_predictor::online::OnlinePredictor;

fn load(task: Task) -> OnlinePredictor {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../onnx/models");
    OnlinePredictor::load(&dir, task, Architecture::Cnn).expect("committed model")
}

/// Fills `model` with a walk that speeds up under a growing pull (rows in the task's order).
fn fill(model: &mut OnlinePredictor, row: impl Fn(usize) -> Vec<f32>) {
    for k in 0..model.needed() + 5 {
        model.push(&row(k)).unwrap();
    }
}

#[test]
fn a_linearisation_made_ahead_equals_the_one_made_after_the_foreseen_step() {
    let (mut hmp, mut rdm) = (load(Task::Hmp), load(Task::Rdm));
    let hmp_row = |k: usize| {
        let s = 0.3 + 0.01 * k as f32;
        vec![s, 0.02, 4.0 + 0.05 * k as f32, 0.3]
    };
    let rdm_row = |k: usize| {
        let s = 0.4 + 0.01 * k as f32;
        vec![s, 0.0, 0.05, s + 0.1, 0.0, 0.05, -4.0, 0.2]
    };
    fill(&mut hmp, hmp_row);
    fill(&mut rdm, rdm_row);
    let shape = Shape {
        human_steps: 30,
        human_blocks: 3,
        robot_steps: 12,
        robot_blocks: 3,
        force_floor_n: 6.0,
    };
    let forces: Vec<[f64; 2]> = (0..30).map(|k| [5.0 + 0.1 * k as f64, 0.5]).collect();
    let offsets = vec![[1.2, 0.1]; 30];
    let commands: Vec<[f64; 3]> = (0..12).map(|k| [0.6 + 0.01 * k as f64, 0.0, 0.1]).collect();
    let now = Now {
        force: [5.0, 0.5],
        offset: [1.2, 0.1],
        command: commands[0],
        force_on_robot: [-4.5, 0.2],
    };
    let previous = Previous {
        forces: &forces,
        offsets: &offsets,
        commands: &commands,
    };
    // The next period's nominals follow this plan, whichever way they are linearised.
    let nom = nominals(Some(previous), &now, &shape);
    let ahead = Ahead {
        force: forces[0],
        robot_row: [
            commands[0][0],
            commands[0][1],
            commands[0][2],
            now.force_on_robot[0],
            now.force_on_robot[1],
        ],
    };
    let (early_h, early_r) = linearise(&hmp, &rdm, &nom, &shape, Some(&ahead)).unwrap();

    // The step comes as foreseen: each model's predicted velocity with the inputs sent.
    let v_h = hmp.next().unwrap();
    hmp.push(&[v_h[0], v_h[1], forces[0][0] as f32, forces[0][1] as f32])
        .unwrap();
    let v_r = rdm.next().unwrap();
    let mut row: Vec<f32> = v_r.clone();
    row.extend(ahead.robot_row.map(|v| v as f32));
    rdm.push(&row).unwrap();
    let (late_h, late_r) = linearise(&hmp, &rdm, &nom, &shape, None).unwrap();

    for (what, a, b) in [
        ("HMP rollout", &early_h.nominal, &late_h.nominal),
        ("HMP sensitivity", &early_h.jacobian, &late_h.jacobian),
        ("RDM rollout", &early_r.nominal, &late_r.nominal),
        ("RDM sensitivity", &early_r.jacobian, &late_r.jacobian),
    ] {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        for (i, (x, y)) in a.iter().zip(b.iter()).enumerate() {
            assert!(
                (x - y).abs() <= 1e-4 * y.abs().max(1.0),
                "{what}[{i}]: {x} ahead, {y} after the step"
            );
        }
    }
    // Sizes: M_h steps of 2 outputs by 3 blocks × 2 controls; M_r of 3 by 3 × 3.
    assert_eq!(late_h.jacobian.len(), 30 * 2 * 6);
    assert_eq!(late_r.jacobian.len(), 12 * 3 * 9);
    // And a step that came otherwise gives another linearisation: the check can fail.
    let mut other = load(Task::Hmp);
    fill(&mut other, hmp_row);
    other
        .push(&[
            v_h[0] + 0.3,
            v_h[1],
            forces[0][0] as f32,
            forces[0][1] as f32,
        ])
        .unwrap();
    let (off_h, _) = linearise(&other, &rdm, &nom, &shape, None).unwrap();
    let differs = off_h
        .nominal
        .iter()
        .zip(&early_h.nominal)
        .any(|(x, y)| (x - y).abs() > 1e-3);
    assert!(differs, "a different step must change the HMP rollout");
}
