//! Flights of `hil sim`'s loop: tracking, settling, the fl-paper finding, rates, disturbances.

use hil::config::Config;
use hil::runlog::RunRow;
use hil::sim::{self, Flight, SimOutcome, Timing};
use hil_controller::reference::{Shape, Waypoint};
use hil_controller::{LawKind, Reference};
use hil_plant::state::*;

fn fly(law: LawKind, reference: Reference, timing: Timing, config: Config) -> SimOutcome {
    let flight = Flight {
        law,
        reference,
        timing,
        config,
    };
    sim::run(&flight, Some(1)).unwrap()
}

fn paper(law: LawKind) -> SimOutcome {
    fly(
        law,
        Reference::paper(),
        Timing::new(1000.0, 1000.0, 30.0).unwrap(),
        Config::default(),
    )
}

#[test]
fn lqr_dlqr_and_fl_follow_the_paper_reference_and_settle_within_a_centimetre() {
    for law in [LawKind::Lqr, LawKind::Dlqr, LawKind::Fl] {
        let s = paper(law).summary;
        assert!(s.figures.stable, "{law}: {:?}", s.figures);
        assert!(
            s.figures.final_position_error_m < 0.01,
            "{law}: {:?}",
            s.figures
        );
        assert_eq!(s.steps, 30_000);
        assert_eq!(s.figures.saturated_control_updates, 0, "{law}");
    }
}

#[test]
fn fl_tracks_far_tighter_than_the_lqrs() {
    let fl = paper(LawKind::Fl).summary.figures.rms_position_error_m;
    for law in [LawKind::Lqr, LawKind::Dlqr] {
        let lqr = paper(law).summary.figures.rms_position_error_m;
        assert!(fl * 10.0 < lqr, "fl rms {fl} vs {law} rms {lqr}");
    }
}

#[test]
fn dlqr_flies_the_same_trajectory_as_lqr_for_the_papers_weights() {
    let (c, d) = (paper(LawKind::Lqr).rows, paper(LawKind::Dlqr).rows);
    assert_eq!(c.len(), d.len());
    let worst = c
        .iter()
        .zip(&d)
        .flat_map(|(a, b)| a.state.iter().zip(&b.state).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "trajectories differ by {worst}");
}

#[test]
fn dlqr_with_other_subsystem_weights_differs_from_lqr_and_still_flies() {
    let config = Config::parse(
        "[dlqr.x_theta]\nq = [10.0, 1.0, 1.0, 0.1]\nr = 10.0\n[dlqr.y_phi]\nq = [10.0, 1.0, 1.0, 0.1]\nr = 1.0\n",
        std::path::Path::new("inline.toml"),
    )
    .unwrap();
    let timing = Timing::new(1000.0, 1000.0, 30.0).unwrap();
    let other = fly(LawKind::Dlqr, Reference::paper(), timing, config);
    let lqr = paper(LawKind::Lqr);
    assert!(other.summary.figures.stable, "{:?}", other.summary.figures);
    assert!(other.summary.figures.final_position_error_m < 0.01);
    // Heavier position weights track x and y tighter than the paper's.
    let (o, l) = (
        other.summary.figures.rms_position_error_m,
        lqr.summary.figures.rms_position_error_m,
    );
    assert!(o < 0.8 * l, "rms {o} vs lqr {l}");
}

/// The peak of |x − x_ref| over [t0, t1).
fn peak_x_error(rows: &[RunRow], t0: f64, t1: f64) -> f64 {
    rows.iter()
        .filter(|r| r.t >= t0 && r.t < t1)
        .map(|r| (r.state[X] - r.reference[0]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn fl_paper_oscillates_with_a_growing_envelope() {
    // ERRATA 31: the x-loop poles 0.0965 ± 1.9394j grow the envelope e^{0.0965·5} ≈ 1.6× every
    // 5 s once the reference holds still (t ≥ 20 s).
    let out = fly(
        LawKind::FlPaper,
        Reference::paper(),
        Timing::new(1000.0, 1000.0, 45.0).unwrap(),
        Config::default(),
    );
    assert!(!out.summary.figures.stable);
    let peaks: Vec<f64> = (0..5)
        .map(|i| 20.0 + 5.0 * i as f64)
        .map(|t| peak_x_error(&out.rows, t, t + 5.0))
        .collect();
    for w in peaks.windows(2) {
        assert!(w[1] > 1.3 * w[0], "envelope does not grow: {peaks:?}");
    }
    // It oscillates at about 1.94 rad/s: count sign changes of x − x_ref over 30..45 s.
    let errs: Vec<f64> = out
        .rows
        .iter()
        .filter(|r| r.t >= 30.0)
        .map(|r| r.state[X] - r.reference[0])
        .collect();
    let crossings = errs
        .windows(2)
        .filter(|w| w[0].signum() != w[1].signum())
        .count();
    let expected = 2.0 * 15.0 * 1.9394 / (2.0 * std::f64::consts::PI);
    assert!(
        (crossings as f64 - expected).abs() <= 2.0,
        "{crossings} crossings, expected ~{expected:.1}"
    );
    // The same law with the rate feedforward settles.
    assert!(paper(LawKind::Fl).summary.figures.stable);
}

#[test]
fn control_at_250_hz_on_a_1_khz_plant_holds_each_command_for_four_steps() {
    let out = fly(
        LawKind::Lqr,
        Reference::paper(),
        Timing::new(1000.0, 250.0, 30.0).unwrap(),
        Config::default(),
    );
    assert!(out.summary.figures.stable);
    assert_eq!(out.summary.figures.control_updates, 7501);
    let mut changes = 0;
    for (k, pair) in out.rows.windows(2).enumerate() {
        if pair[0].w != pair[1].w {
            changes += 1;
            assert_eq!(
                (k + 1) % 4,
                0,
                "the command changed at plant step {}",
                k + 1
            );
        }
    }
    assert!(changes > 1000, "only {changes} command changes");
}

#[test]
fn the_flight_is_deterministic_bit_for_bit() {
    for law in LawKind::ALL {
        let (a, b) = (paper(law).rows, paper(law).rows);
        assert!(
            a.iter()
                .zip(&b)
                .all(|(x, y)| x.values().map(f64::to_bits) == y.values().map(f64::to_bits))
        );
    }
}

#[test]
fn a_plant_heavier_than_the_controller_believes_sags_by_the_predicted_offset() {
    let config = Config::parse(
        "[disturbance]\nmass_scale = 1.05\n",
        std::path::Path::new("t.toml"),
    )
    .unwrap();
    let timing = Timing::new(1000.0, 1000.0, 30.0).unwrap();
    let weight_error = 0.05 * 1.0 * 9.81;
    // No integral action, so a steady offset: lqr's U1 = m·g − K_z·e with K_z = 1 N/m, and fl's
    // ν_z = −k1·e must make up (m_true/m − 1)·g with k1 = 3.16.
    for (law, predicted) in [
        (LawKind::Lqr, weight_error / 1.0),
        (LawKind::Fl, weight_error / 3.16),
    ] {
        let out = fly(law, Reference::paper(), timing, config.clone());
        let last = out.rows.last().unwrap();
        let sag = last.reference[2] - last.state[Z];
        assert!(
            (sag - predicted).abs() < 0.01 * predicted,
            "{law}: sag {sag}, predicted {predicted}"
        );
        assert!(out.summary.figures.stable, "{law}");
    }
}

#[test]
fn a_wind_gust_from_t0_pushes_the_body_downwind_until_the_loop_pushes_back() {
    let config = Config::parse(
        "[disturbance]\nforce = [0.3, 0.0, 0.0]\nforce_t0 = 25.0\n",
        std::path::Path::new("t.toml"),
    )
    .unwrap();
    let timing = Timing::new(1000.0, 1000.0, 30.0).unwrap();
    let calm = paper(LawKind::Fl).rows;
    let windy = fly(LawKind::Fl, Reference::paper(), timing, config).rows;
    let at = |rows: &[RunRow], t: f64| rows.iter().find(|r| r.t >= t).unwrap().state[X];
    assert_eq!(at(&calm, 24.9), at(&windy, 24.9));
    assert!(at(&windy, 26.0) > at(&calm, 26.0) + 1e-3);
}

#[test]
fn the_paper_step_reference_is_flown_and_settles() {
    for law in [LawKind::Lqr, LawKind::Fl] {
        let out = fly(
            law,
            Reference::paper_step(),
            Timing::new(1000.0, 1000.0, 30.0).unwrap(),
            Config::default(),
        );
        assert!(
            out.summary.figures.final_position_error_m < 0.01,
            "{law}: {:?}",
            out.summary.figures
        );
    }
}

fn yaw_to(psi: f64) -> Reference {
    Reference::from_waypoints(
        "yaw",
        Shape::Quintic,
        vec![
            Waypoint {
                t: 0.0,
                p: [0.0, 0.0, 1.0],
                psi: 0.0,
            },
            Waypoint {
                t: 8.0,
                p: [1.0, 0.0, 1.0],
                psi,
            },
        ],
    )
    .unwrap()
}

#[test]
fn a_yaw_waypoint_is_reached_by_every_stable_law() {
    for law in [LawKind::Lqr, LawKind::Dlqr, LawKind::Fl] {
        let timing = Timing::new(1000.0, 1000.0, 30.0).unwrap();
        let out = fly(law, yaw_to(0.5), timing, Config::default());
        let last = out.rows.last().unwrap();
        assert!(
            (last.state[PSI] - 0.5).abs() < 1e-3,
            "{law}: psi {}",
            last.state[PSI]
        );
        assert!(
            out.summary.figures.stable,
            "{law}: {:?}",
            out.summary.figures
        );
    }
}

#[test]
fn lqr_designed_at_zero_yaw_is_lost_at_one_radian_of_yaw_while_fl_holds() {
    // The hover linearization has ψ̄ = 0: at ψ the x–θ and y–φ couplings rotate by ψ, and the
    // fixed gains no longer stabilise them. fl inverts the attitude with the measured ψ.
    let timing = Timing::new(1000.0, 1000.0, 30.0).unwrap();
    let lqr = fly(LawKind::Lqr, yaw_to(1.0), timing, Config::default())
        .summary
        .figures;
    assert!(!lqr.stable && lqr.max_position_error_m > 1.0, "{lqr:?}");
    let fl = fly(LawKind::Fl, yaw_to(1.0), timing, Config::default())
        .summary
        .figures;
    assert!(fl.stable && fl.final_position_error_m < 1e-3, "{fl:?}");
}
