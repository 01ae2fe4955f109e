//! The linearisation made a period ahead is the one made at that period, when the step it foresaw is
//! the step that came: same nominal rollouts and sensitivities, step for step; and one renominalised
//! with kept sensitivities has the rollouts of a fresh one and the kept Jacobians (committed CNN
//! models).

use std::path::Path;

use bvip_models::Architecture;
use bvip_models::contract::Task;
use bvip_models::online::OnlinePredictor;
use bvip_mpc::linearise::{
    Ahead, Nominals, Now, Previous, Shape, linearise, nominals, renominalise,
};
use bvip_types::{Twist, Vector2};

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

/// Rows in each task's order: a walk that speeds up under a growing pull.
fn hmp_row(k: usize) -> Vec<f32> {
    let s = 0.3 + 0.01 * k as f32;
    vec![s, 0.02, 4.0 + 0.05 * k as f32, 0.3]
}

fn rdm_row(k: usize) -> Vec<f32> {
    let s = 0.4 + 0.01 * k as f32;
    vec![s, 0.0, 0.05, s + 0.1, 0.0, 0.05, -4.0, 0.2]
}

/// A period's inputs to a linearisation: both models filled, the shape, the nominals along a plan
/// whose pull grows by `extra_force_n` over the one of the other periods, and the step ahead.
struct Setup {
    hmp: OnlinePredictor,
    rdm: OnlinePredictor,
    shape: Shape,
    forces: Vec<Vector2>,
    now: Now,
    nom: Nominals,
    ahead: Ahead,
}

fn setup(extra_force_n: f64) -> Setup {
    let (mut hmp, mut rdm) = (load(Task::Hmp), load(Task::Rdm));
    fill(&mut hmp, hmp_row);
    fill(&mut rdm, rdm_row);
    let shape = Shape {
        human_steps: 30,
        human_blocks: 3,
        robot_steps: 12,
        robot_blocks: 3,
        force_floor_n: 6.0,
    };
    let forces: Vec<Vector2> = (0..30)
        .map(|k| Vector2::new(5.0 + extra_force_n + 0.1 * k as f64, 0.5))
        .collect();
    let offsets = vec![Vector2::new(1.2, 0.1); 30];
    let commands: Vec<Twist> = (0..12)
        .map(|k| Twist::from_axes([0.6 + 0.01 * k as f64, 0.0, 0.1]))
        .collect();
    let now = Now {
        force: Vector2::new(5.0, 0.5),
        offset: Vector2::new(1.2, 0.1),
        command: commands[0],
        force_on_robot: Vector2::new(-4.5, 0.2),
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
            commands[0].vx,
            commands[0].vy,
            commands[0].wz,
            now.force_on_robot.x,
            now.force_on_robot.y,
        ],
    };
    Setup {
        hmp,
        rdm,
        shape,
        forces,
        now,
        nom,
        ahead,
    }
}

fn assert_close(what: &str, a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b.iter()).enumerate() {
        assert!(
            (x - y).abs() <= 1e-4 * y.abs().max(1.0),
            "{what}[{i}]: {x} against {y}"
        );
    }
}

#[test]
fn a_linearisation_made_ahead_equals_the_one_made_after_the_foreseen_step() {
    let Setup {
        mut hmp,
        mut rdm,
        shape,
        forces,
        now: _,
        nom,
        ahead,
    } = setup(0.0);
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
        assert_close(&format!("{what}, ahead and after the step"), a, b);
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

#[test]
fn renominalising_keeps_the_sensitivities_and_follows_the_new_plan() {
    let linearised =
        |s: &Setup| linearise(&s.hmp, &s.rdm, &s.nom, &s.shape, Some(&s.ahead)).unwrap();
    let s = setup(0.0);
    let kept = linearised(&s);
    let kept_along = |s: &Setup| {
        renominalise(
            &s.hmp,
            &s.rdm,
            &s.nom,
            &s.shape,
            Some(&s.ahead),
            (&kept.0, &kept.1),
        )
    };
    // Along the same nominals: the fresh rollouts, the kept Jacobians.
    let same = kept_along(&s).unwrap();
    assert_close("HMP rollout, same plan", &same.0.nominal, &kept.0.nominal);
    assert_close("RDM rollout, same plan", &same.1.nominal, &kept.1.nominal);
    assert_eq!(same.0.jacobian, kept.0.jacobian);
    assert_eq!(same.1.jacobian, kept.1.jacobian);

    // Along a plan that pulls 2 N more: the rollouts are that plan's, as a fresh linearisation
    // gives them, and differ from the kept ones; the Jacobians stay the kept ones.
    let harder = setup(2.0);
    let (fresh, renominalised) = (linearised(&harder), kept_along(&harder).unwrap());
    assert_close(
        "HMP rollout, harder plan",
        &renominalised.0.nominal,
        &fresh.0.nominal,
    );
    assert_close(
        "RDM rollout, harder plan",
        &renominalised.1.nominal,
        &fresh.1.nominal,
    );
    assert_eq!(renominalised.0.jacobian, kept.0.jacobian);
    let moved = renominalised
        .0
        .nominal
        .iter()
        .zip(&kept.0.nominal)
        .any(|(x, y)| (x - y).abs() > 1e-3);
    assert!(moved, "a harder pull must change the HMP rollout");

    // Sensitivities of another horizon do not fit: the error names the model.
    let longer = Shape {
        human_steps: 40,
        ..s.shape
    };
    let err = kept_along(&Setup {
        nom: nominals(None, &s.now, &longer),
        shape: longer,
        ..s
    })
    .unwrap_err();
    assert!(
        matches!(
            err,
            bvip_mpc::linearise::LinearisationError::KeptMismatch { model: "HMP", .. }
        ),
        "{err}"
    );
    assert!(err.to_string().starts_with("HMP:"), "{err}");
}
