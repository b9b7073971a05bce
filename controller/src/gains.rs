//! The report of `hil gains`: the designed gains, the closed-loop eigenvalues, the residual.

use hil_plant::Params;
use nalgebra::DMatrix;
use serde::Serialize;

use crate::config::FlDesign;
use crate::eigen::{as_pairs, eigenvalues};
use crate::error::DesignError;
use crate::fl::{loop_poles, x_loop_eigenvalues};
use crate::law::{Design, LawKind};
use crate::linearize::{hover_a, hover_b};

#[derive(Debug, Clone, Serialize)]
pub struct SubsystemReport {
    pub name: &'static str,
    /// `u1`..`u4`.
    pub input: String,
    /// The state names of this subsystem, in the order of `K`.
    pub states: Vec<&'static str>,
    #[serde(rename = "K")]
    pub k: Vec<f64>,
    pub eigenvalues: Vec<[f64; 2]>,
    pub riccati_residual: f64,
    pub q: Vec<f64>,
    pub r: f64,
}

/// The plant parameters a design used, for a controller of another language that mixes its
/// own rotor speeds (the mixer of eq. 25 and the rotor limit).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ParamsReport {
    pub m: f64,
    pub g: f64,
    pub ix: f64,
    pub iy: f64,
    pub iz: f64,
    pub b: f64,
    pub d: f64,
    pub l: f64,
    pub j_tp: f64,
    pub omega_max: f64,
}

impl From<&Params> for ParamsReport {
    fn from(p: &Params) -> Self {
        Self {
            m: p.m,
            g: p.g,
            ix: p.ix,
            iy: p.iy,
            iz: p.iz,
            b: p.b,
            d: p.d,
            l: p.l,
            j_tp: p.j_tp,
            omega_max: p.omega_max,
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct GainsReport {
    pub law: &'static str,
    /// The plant parameters of the design.
    pub params: ParamsReport,
    /// Ū: the thrust and moments at hover (m·g, 0, 0, 0), about which the LQRs act.
    pub hover_inputs: [f64; 4],
    /// 4 rows (u1..u4) × 12 columns (state order), for lqr and dlqr.
    /// 4 rows (u1..u4) × 12 columns (state order), for lqr and dlqr; × 16 for lqi (the
    /// states, then the integrals of the x, y, z and ψ errors: see `columns`).
    #[serde(rename = "K", skip_serializing_if = "Option::is_none")]
    pub k: Option<Vec<Vec<f64>>>,
    /// The names of K's columns, for lqi.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub columns: Option<Vec<&'static str>>,
    /// lqr, dlqr: of A − BK (12); lqi: of the augmented loop (16); fl, fl-paper: of the
    /// linearized x-loop cascade (4).
    pub eigenvalues: Vec<[f64; 2]>,
    /// ‖AᵀP + PA − PBR⁻¹BᵀP + Q‖_F; for dlqr the largest of the four.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub riccati_residual: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub r: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub subsystems: Option<Vec<SubsystemReport>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attitude_gains: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position_gains: Option<[f64; 2]>,
    /// `table` or `lqr`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub design: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_feedforward: Option<bool>,
    /// Poles of one attitude loop, s² + k2 s + k1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attitude_poles: Option<Vec<[f64; 2]>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position_poles: Option<Vec<[f64; 2]>>,
    /// Whether every eigenvalue is in the open left half-plane.
    pub stable: bool,
}

fn rows(k: &[[f64; 12]; 4]) -> Vec<Vec<f64>> {
    k.iter().map(|r| r.to_vec()).collect()
}

fn closed_loop(params: &Params, k: &[[f64; 12]; 4]) -> Result<Vec<[f64; 2]>, DesignError> {
    let kd = DMatrix::from_fn(4, 12, |i, j| k[i][j]);
    let acl = hover_a(params) - hover_b(params) * kd;
    Ok(as_pairs(
        &eigenvalues(&acl).ok_or(DesignError::Eigenvalues)?,
    ))
}

impl GainsReport {
    pub fn new(kind: LawKind, params: &Params, design: &Design) -> Result<Self, DesignError> {
        let mut report = GainsReport {
            law: kind.name(),
            params: params.into(),
            hover_inputs: crate::linearize::hover_inputs(params),
            k: None,
            columns: None,
            eigenvalues: vec![],
            riccati_residual: None,
            q: None,
            r: None,
            subsystems: None,
            attitude_gains: None,
            position_gains: None,
            design: None,
            rate_feedforward: None,
            attitude_poles: None,
            position_poles: None,
            stable: false,
        };
        match design {
            Design::Lqr(d) => {
                report.k = Some(rows(&d.k));
                report.eigenvalues = as_pairs(&d.care.closed_loop_eigenvalues);
                report.riccati_residual = Some(d.care.residual);
                report.q = Some(d.q.to_vec());
                report.r = Some(d.r.to_vec());
            }
            Design::Lqi(d) => {
                report.k = Some(d.k.iter().map(|r| r.to_vec()).collect());
                report.columns = Some(crate::lqi::COLUMNS.to_vec());
                report.eigenvalues = as_pairs(&d.care.closed_loop_eigenvalues);
                report.riccati_residual = Some(d.care.residual);
                report.q = Some(d.q.to_vec());
                report.r = Some(d.r.to_vec());
            }
            Design::Dlqr(d) => {
                report.k = Some(rows(&d.k));
                report.eigenvalues = closed_loop(params, &d.k)?;
                report.riccati_residual = Some(
                    d.subsystems
                        .iter()
                        .map(|s| s.care.residual)
                        .fold(0.0, f64::max),
                );
                report.subsystems = Some(
                    d.subsystems
                        .iter()
                        .map(|s| SubsystemReport {
                            name: s.name,
                            input: format!("u{}", s.input + 1),
                            states: s
                                .states
                                .iter()
                                .map(|&i| hil_plant::state::STATE_NAMES[i])
                                .collect(),
                            k: s.gains(),
                            eigenvalues: as_pairs(&s.care.closed_loop_eigenvalues),
                            riccati_residual: s.care.residual,
                            q: s.q.clone(),
                            r: s.r,
                        })
                        .collect(),
                );
            }
            Design::Fl {
                gains,
                rate_feedforward,
            } => {
                report.attitude_gains = Some(gains.attitude);
                report.position_gains = Some(gains.position);
                report.design = Some(match gains.design {
                    FlDesign::Table => "table",
                    FlDesign::Lqr => "lqr",
                });
                report.rate_feedforward = Some(*rate_feedforward);
                report.eigenvalues =
                    as_pairs(&x_loop_eigenvalues(gains, params.g, *rate_feedforward)?);
                report.attitude_poles = Some(as_pairs(&loop_poles(gains.attitude)?));
                report.position_poles = Some(as_pairs(&loop_poles(gains.position)?));
            }
        }
        report.stable = report.eigenvalues.iter().all(|e| e[0] < 0.0);
        Ok(report)
    }
}
