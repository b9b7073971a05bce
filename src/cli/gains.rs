//! `hil gains`.

use std::fmt::Write as _;
use std::path::PathBuf;

use crate::config::Config;
use clap::Args;
use hil_controller::gains::GainsReport;
use hil_controller::{Design, LawKind};
use hil_plant::state::STATE_NAMES;

use super::failure::{Failure, input};
use super::flight_args::LawArg;

/// Design a law and print its gains, the closed-loop eigenvalues of the hover linearization and
/// the Riccati residual.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  hil gains --law lqr --json\n  hil gains --law fl-paper")]
pub struct GainsArgs {
    #[arg(long, value_enum, default_value = "lqr")]
    pub law: LawArg,
    /// TOML file overriding Table I, the weights and the gains.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: GainsArgs) -> Result<(), Failure> {
    let config = Config::load(args.config.as_deref()).map_err(input)?;
    let kind: LawKind = args.law.into();
    // Both steps fail only for extreme values of the file's keys: bad input, named.
    let report = |c: &Config| {
        let design = Design::new(kind, &c.params, &c.controller)?;
        GainsReport::new(kind, &c.params, &design)
    };
    let report = report(&config).map_err(|e| input(config.blame(e, |c| report(c).is_ok())))?;
    if args.json {
        super::stdout::json(&report)?;
    } else {
        super::stdout::print(&text(&report))?;
    }
    Ok(())
}

fn eig_line(e: &[f64; 2]) -> String {
    if e[1] == 0.0 {
        format!("{:.6}", e[0])
    } else {
        format!("{:.6} {:+.6}i", e[0], e[1])
    }
}

fn text(r: &GainsReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "hil gains: {}", r.law);
    if let (Some(q), Some(rr)) = (&r.q, &r.r) {
        let _ = writeln!(s, "  Q = diag{q:?}\n  R = diag{rr:?}");
    }
    if let Some(k) = &r.k {
        let columns = r.columns.as_deref().unwrap_or(&STATE_NAMES);
        if r.columns.is_some() {
            let _ = writeln!(
                s,
                "K (U = Ū − K·(χ − χ_ref; ∫ of the x, y, z, ψ errors)), rows u1..u4:"
            );
        } else {
            let _ = writeln!(s, "K (U = Ū − K·(χ − χ_ref)), rows u1..u4:");
        }
        let _ = write!(s, "    ");
        for name in columns {
            let _ = write!(s, "{name:>11}");
        }
        let _ = writeln!(s);
        for (i, row) in k.iter().enumerate() {
            let _ = write!(s, "  u{}", i + 1);
            for v in row {
                let _ = write!(s, "{v:>11.5}");
            }
            let _ = writeln!(s);
        }
    }
    if let Some(subs) = &r.subsystems {
        let _ = writeln!(s, "subsystems (each its own Riccati equation):");
        for sub in subs {
            let _ = writeln!(
                s,
                "  {:<8} {} on ({}): K = {:.6?}, residual {:.2e}",
                sub.name,
                sub.input,
                sub.states.join(", "),
                sub.k,
                sub.riccati_residual
            );
        }
    }
    if let (Some(a), Some(p)) = (r.attitude_gains, r.position_gains) {
        let _ = writeln!(
            s,
            "  design: {}; rate feedforward: {}",
            r.design.unwrap_or("?"),
            if r.rate_feedforward == Some(true) {
                "yes"
            } else {
                "no (as printed)"
            }
        );
        let _ = writeln!(s, "  attitude (φ, θ, ψ) gains k1, k2 = {}, {}", a[0], a[1]);
        let _ = writeln!(s, "  position (x, y, z) gains k1, k2 = {}, {}", p[0], p[1]);
        for (name, poles) in [
            ("attitude", &r.attitude_poles),
            ("position", &r.position_poles),
        ] {
            if let Some(poles) = poles {
                let list: Vec<String> = poles.iter().map(eig_line).collect();
                let _ = writeln!(s, "  {name} loop poles: {}", list.join(", "));
            }
        }
    }
    let what = if r.columns.is_some() {
        "eigenvalues of the augmented loop [A 0; C 0] − [B; 0]·K"
    } else if r.k.is_some() {
        "eigenvalues of A − BK"
    } else {
        "eigenvalues of the linearized x-loop cascade (x, ẋ, θ, θ̇)"
    };
    let _ = writeln!(s, "{what}:");
    for e in &r.eigenvalues {
        let _ = writeln!(s, "  {}", eig_line(e));
    }
    if let Some(res) = r.riccati_residual {
        let _ = writeln!(
            s,
            "Riccati residual ‖AᵀP + PA − PBR⁻¹BᵀP + Q‖_F = {res:.3e}"
        );
    }
    let _ = writeln!(
        s,
        "closed loop: {}",
        if r.stable {
            "stable"
        } else {
            "UNSTABLE (an eigenvalue in the right half-plane)"
        }
    );
    s
}
