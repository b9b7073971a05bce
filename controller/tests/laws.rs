//! The designs against the paper, the ERRATA and each other.

use hil_controller::config::{ControllerConfig, FlConfig, FlDesign};
use hil_controller::fl::{self, x_loop_cascade, x_loop_eigenvalues};
use hil_controller::law::{Design, Law, LawKind};
use hil_controller::linearize::hover_inputs;
use hil_controller::reference::RefSample;
use hil_plant::Params;
use hil_plant::model::Model;
use hil_plant::state::*;
use nalgebra::DMatrix;

fn design(kind: LawKind, cfg: &ControllerConfig) -> Design {
    Design::new(kind, &Params::default(), cfg).unwrap()
}

fn k_of(d: &Design) -> [[f64; 12]; 4] {
    match d {
        Design::Lqr(d) => d.k,
        Design::Dlqr(d) => d.k,
        Design::Fl { .. } | Design::Lqi(_) => panic!("no 4×12 K"),
    }
}

#[test]
fn centralized_and_decentralized_gains_agree_for_the_papers_diagonal_weights() {
    // ERRATA 19: at hover with ψ = 0 the 12-state pair is block-diagonal in the four subsystems.
    let cfg = ControllerConfig::default();
    let (kc, kd) = (
        k_of(&design(LawKind::Lqr, &cfg)),
        k_of(&design(LawKind::Dlqr, &cfg)),
    );
    let scale = kc.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    for i in 0..4 {
        for j in 0..12 {
            assert!(
                (kc[i][j] - kd[i][j]).abs() <= 1e-12 * scale,
                "K[{i}][{j}]: lqr {} vs dlqr {}",
                kc[i][j],
                kd[i][j]
            );
        }
    }
}

#[test]
fn the_lqr_riccati_residuals_are_below_1e_minus_9() {
    let cfg = ControllerConfig::default();
    let Design::Lqr(c) = design(LawKind::Lqr, &cfg) else {
        unreachable!()
    };
    assert!(c.care.residual < 1e-9, "lqr residual {}", c.care.residual);
    let Design::Dlqr(d) = design(LawKind::Dlqr, &cfg) else {
        unreachable!()
    };
    for s in &d.subsystems {
        assert!(
            s.care.residual < 1e-9,
            "{} residual {}",
            s.name,
            s.care.residual
        );
    }
}

#[test]
fn other_subsystem_weights_give_other_decentralized_gains() {
    let mut cfg = ControllerConfig::default();
    cfg.dlqr.x_theta.q = Some([10.0, 1.0, 1.0, 0.1]);
    cfg.dlqr.x_theta.r = Some(10.0);
    let (kc, kd) = (
        k_of(&design(LawKind::Lqr, &cfg)),
        k_of(&design(LawKind::Dlqr, &cfg)),
    );
    // U3's row (x–θ) moves, the other rows stay the paper's.
    assert!(
        (kc[2][X] - kd[2][X]).abs() > 1e-3 * kc[2][X].abs(),
        "{} vs {}",
        kc[2][X],
        kd[2][X]
    );
    for row in [0, 1, 3] {
        for j in 0..12 {
            assert!((kc[row][j] - kd[row][j]).abs() < 1e-12);
        }
    }
}

#[test]
fn fl_gains_are_table_two_as_printed_by_default() {
    let Design::Fl {
        gains,
        rate_feedforward,
    } = design(LawKind::Fl, &ControllerConfig::default())
    else {
        unreachable!()
    };
    assert!(rate_feedforward);
    assert_eq!(gains.attitude, [10.0, 10.95]);
    assert_eq!(gains.position, [3.16, 4.04]);
}

#[test]
fn fl_gains_designed_by_lqr_are_table_two_unrounded() {
    // ERRATA 30: Q = diag(100, 100), R = 1 and Q = diag(10, 10), R = 1.
    let cfg = ControllerConfig {
        fl: FlConfig {
            design: FlDesign::Lqr,
            ..Default::default()
        },
        ..Default::default()
    };
    let gains = fl::design_gains(&cfg.fl).unwrap();
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    assert!(close(gains.attitude[0], 10.0) && close(gains.attitude[1], 10.954451150103322));
    assert!(close(gains.position[0], 3.1622776601683795));
    assert!(close(gains.position[1], 4.040365740912171));
}

fn poly_of_cascade(m: &DMatrix<f64>) -> [f64; 4] {
    // The characteristic polynomial s⁴ + c3 s³ + c2 s² + c1 s + c0 of a companion-like 4×4,
    // through the Faddeev–LeVerrier recursion.
    let n = 4;
    let mut c = [0.0; 5];
    c[n] = 1.0;
    let mut mk = DMatrix::<f64>::zeros(n, n);
    let ident = DMatrix::<f64>::identity(n, n);
    for k in 1..=n {
        mk = m * &mk + &ident * c[n - k + 1];
        c[n - k] = -(m * &mk).trace() / k as f64;
    }
    [c[3], c[2], c[1], c[0]]
}

#[test]
fn the_linearized_x_loop_has_errata_31s_characteristic_polynomials() {
    let gains = fl::design_gains(&FlConfig::default()).unwrap();
    let g = Params::default().g;
    let close = |a: [f64; 4], b: [f64; 4]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
    let paper = poly_of_cascade(&x_loop_cascade(&gains, g, false));
    assert!(close(paper, [10.95, 10.0, 40.4, 31.6]), "{paper:?}");
    let ff = poly_of_cascade(&x_loop_cascade(&gains, g, true));
    assert!(close(ff, [10.95, 54.238, 75.002, 31.6]), "{ff:?}");

    let eig = x_loop_eigenvalues(&gains, g, false).unwrap();
    let unstable: Vec<_> = eig.iter().filter(|e| e.re > 0.0).collect();
    assert_eq!(unstable.len(), 2);
    assert!((unstable[0].re - 0.0965).abs() < 1e-4 && (unstable[0].im.abs() - 1.9394).abs() < 1e-4);
    assert!(
        x_loop_eigenvalues(&gains, g, true)
            .unwrap()
            .iter()
            .all(|e| e.re < 0.0)
    );
}

/// The Jacobian at hover of the closed loop χ̇ = f(χ, law(χ)) with the reference at rest at the
/// origin, by central differences of the plant model and the law's own step.
fn closed_loop_jacobian(kind: LawKind) -> DMatrix<f64> {
    let params = Params::default();
    let law = Law::new(&params, &design(kind, &ControllerConfig::default()));
    let model = Model::new(&params);
    let omega = [params.hover_rotor_speed(); 4];
    let r = RefSample::default();
    // A fresh copy of the law for each evaluation: its state (lqi's integrals) stays at rest.
    let f = |x: &State| {
        let u = law.clone().inputs(0.0, x, &r, &omega);
        model.derivative(x, &u, 0.0, &[0.0; 3])
    };
    let mut j = DMatrix::zeros(12, 12);
    for c in 0..12 {
        let h = 1e-6;
        let (mut xp, mut xm) = ([0.0; 12], [0.0; 12]);
        xp[c] = h;
        xm[c] = -h;
        let (fp, fm) = (f(&xp), f(&xm));
        for r in 0..12 {
            j[(r, c)] = (fp[r] - fm[r]) / (2.0 * h);
        }
    }
    j
}

#[test]
fn the_nonlinear_fl_laws_linearize_to_the_cascade_gains_reports() {
    // Checks the implemented laws (rate feedforward included) against the analytic cascade.
    let gains = fl::design_gains(&FlConfig::default()).unwrap();
    let g = Params::default().g;
    for (kind, ff) in [(LawKind::Fl, true), (LawKind::FlPaper, false)] {
        let j = closed_loop_jacobian(kind);
        let idx = [X, VX, THETA, DTHETA];
        let sub = DMatrix::from_fn(4, 4, |r, c| j[(idx[r], idx[c])]);
        let expect = x_loop_cascade(&gains, g, ff);
        assert!((&sub - &expect).amax() < 1e-5, "{kind}: {sub} vs {expect}");
    }
}

#[test]
fn the_lqr_law_linearizes_to_a_minus_bk() {
    let Design::Lqr(d) = design(LawKind::Lqr, &ControllerConfig::default()) else {
        unreachable!()
    };
    let p = Params::default();
    let k = DMatrix::from_fn(4, 12, |i, j| d.k[i][j]);
    let expect =
        hil_controller::linearize::hover_a(&p) - hil_controller::linearize::hover_b(&p) * k;
    let j = closed_loop_jacobian(LawKind::Lqr);
    assert!((&j - &expect).amax() < 1e-5);
}

#[test]
fn every_law_asks_for_hover_at_rest_on_the_reference() {
    let params = Params::default();
    for kind in LawKind::ALL {
        let mut law = Law::new(&params, &design(kind, &ControllerConfig::default()));
        let u = law.inputs(
            0.0,
            &[0.0; 12],
            &RefSample::default(),
            &[params.hover_rotor_speed(); 4],
        );
        let hover = hover_inputs(&params);
        for i in 0..4 {
            assert!((u[i] - hover[i]).abs() < 1e-12, "{kind}: {u:?}");
        }
    }
}
