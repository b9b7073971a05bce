//! A user's own controller, in Rust: a cascaded PID that flies the paper's trajectory. It is a
//! whole controller process of the rig in a few lines: the law implements
//! [`hil_controller::Controller`], and [`hil::controller_main`] gives it every option (and
//! environment variable) of `hil controller`, its events, its report and its exit codes.
//!
//! ```sh
//! cargo build --release -p hil-pid-controller
//! hil run --sync lockstep --controller-cmd target/release/pid-controller
//! hil plant --sync free &  target/release/pid-controller --sync free --json   # by hand
//! ```
//!
//! The law: position errors (with an integral, which takes out a steady force or a mass error)
//! to the acceleration wanted, that to a thrust and a tilt (small angles about hover), tilt and
//! yaw errors to moments (PD), then the inverse mixer with the rotor limits.

use hil_controller::{Command, Controller, RefSample, Reference};
use hil_plant::{Mixer, Params, RotorSpeeds, State};

/// The counting allocator of the rig: the loop's allocations are reported (and must be 0).
#[global_allocator]
static ALLOC: hil_loop::alloc_count::CountingAllocator = hil_loop::alloc_count::CountingAllocator;

/// Gains of the outer (position) and inner (attitude) loops: the inner about 7× faster.
const KP: f64 = 2.0;
const KI: f64 = 0.5;
const KD: f64 = 2.8;
const KP_ATT: f64 = 100.0;
const KD_ATT: f64 = 20.0;
const KP_YAW: f64 = 25.0;
const KD_YAW: f64 = 10.0;
/// The integral stops growing past this acceleration (m/s²): no wind-up while saturated.
const I_LIMIT: f64 = 2.0;

struct CascadedPid {
    params: Params,
    mixer: Mixer,
    reference: Reference,
    /// ∫ position error dt, per axis, and when it was last updated.
    integral: [f64; 3],
    last_t: Option<f64>,
}

impl Controller for CascadedPid {
    fn name(&self) -> &str {
        "pid"
    }

    fn step(&mut self, t: f64, x: &State, _omega: &RotorSpeeds) -> Command {
        let r = self.reference.sample(t);
        let dt = self.last_t.map_or(0.0, |last| (t - last).max(0.0));
        self.last_t = Some(t);
        let mut a = [0.0; 3];
        for i in 0..3 {
            let e = r.p[i] - x[i];
            self.integral[i] = (self.integral[i] + e * dt).clamp(-I_LIMIT / KI, I_LIMIT / KI);
            a[i] = r.a[i] + KP * e + KI * self.integral[i] + KD * (r.v[i] - x[3 + i]);
        }
        let Params {
            m, g, ix, iy, iz, ..
        } = self.params;
        let (s, c) = x[8].sin_cos();
        // Near hover ẍ = g(θ cos ψ + φ sin ψ), ÿ = g(θ sin ψ − φ cos ψ).
        let theta_d = (a[0] * c + a[1] * s) / g;
        let phi_d = (a[0] * s - a[1] * c) / g;
        let requested = [
            m * (g + a[2]) / (x[6].cos() * x[7].cos()),
            ix * (KP_ATT * (phi_d - x[6]) - KD_ATT * x[9]),
            iy * (KP_ATT * (theta_d - x[7]) - KD_ATT * x[10]),
            iz * (KP_YAW * (r.psi - x[8]) + KD_YAW * (r.dpsi - x[11])),
        ];
        let (omega, saturated) = self.mixer.rotor_speeds(&requested, self.params.omega_max);
        Command {
            omega,
            requested,
            saturated,
        }
    }

    fn reference(&self, t: f64) -> Option<RefSample> {
        Some(self.reference.sample(t))
    }
}

fn main() -> std::process::ExitCode {
    hil::controller_main("pid-controller", |course| {
        let params = course.config.params;
        Ok(CascadedPid {
            params,
            mixer: Mixer::new(&params),
            reference: course.reference.clone(),
            integral: [0.0; 3],
            last_t: None,
        })
    })
}
