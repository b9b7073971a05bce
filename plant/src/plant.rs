//! The plant: the true model integrated by RK4 at a fixed step, with rotor limits.

use thiserror::Error;

use crate::disturbance::Disturbance;
use crate::gust::Gust;
use crate::mixer::Mixer;
use crate::model::{Model, gyro_speed};
use crate::params::{ParamError, Params};
use crate::sensor::Sensor;
use crate::state::{self, Inputs, RotorSpeeds, State};

/// How a plant is set up beyond its physical parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantOptions {
    /// Integration step (s). Default 1 ms.
    pub dt: f64,
    /// State at t = 0. Default: at rest at the origin.
    pub initial: State,
    pub disturbance: Disturbance,
    /// A floor at z = 0 (see [`Plant::step`]). Off: the paper's free space.
    pub ground: bool,
}

impl Default for PlantOptions {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            initial: [0.0; 12],
            disturbance: Disturbance::default(),
            ground: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlantError {
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error("the integration step must be finite and > 0 s, got {0}")]
    BadStep(f64),
    #[error("the initial state `{name}` is not finite: {value}")]
    BadInitialState { name: &'static str, value: f64 },
}

/// A rotor command the plant will not apply (it keeps the previous one).
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error("rotor command refused: rotor {rotor} speed {value} rad/s is not finite")]
pub struct BadRotorCommand {
    pub rotor: usize,
    pub value: f64,
}

/// The simulated quadrotor. Every method is allocation-free.
#[derive(Debug, Clone)]
pub struct Plant {
    params: Params,
    model: Model,
    mixer: Mixer,
    disturbance: Disturbance,
    dt: f64,
    /// 1/dt: time is `step / rate`, which is exact for whole-Hz rates (2.002, not 2.0020000000000002).
    rate: f64,
    step: u64,
    state: State,
    /// The rotor speeds acting on the body now (with a motor lag, on their way to `lag.cmd`).
    omega: RotorSpeeds,
    inputs: Inputs,
    ground: bool,
    /// The motors' first-order lag, when `params.motor_tau` > 0.
    lag: Option<MotorLag>,
    gust: Gust,
    /// A delayed or noisy measurement, when the disturbance asks for one.
    sensor: Option<Sensor>,
}

/// The rotors' first-order lag: Ω(s) = Ω_cmd + (Ω₀ − Ω_cmd)·e^(−s/τ) over a step with the
/// command held, evaluated exactly at the RK4 stages (s = 0, h/2, h).
#[derive(Debug, Clone, Copy)]
struct MotorLag {
    cmd: RotorSpeeds,
    /// e^(−h/2τ) and e^(−h/τ).
    half: f64,
    full: f64,
    /// Whether a command came yet: the first is taken as reached (the body starts at rest as if
    /// it had been flying on it), later ones are followed with the lag.
    commanded: bool,
}

impl Plant {
    /// A plant with the nominal `params` (rotor limits, mixer) and the mass and inertia errors
    /// of `opts.disturbance`. The rotors start at rest.
    pub fn new(params: Params, opts: PlantOptions) -> Result<Self, PlantError> {
        params.validate()?;
        opts.disturbance.validate()?;
        if !(opts.dt.is_finite() && opts.dt > 0.0) {
            return Err(PlantError::BadStep(opts.dt));
        }
        if let Some(i) = opts.initial.iter().position(|v| !v.is_finite()) {
            return Err(PlantError::BadInitialState {
                name: state::STATE_NAMES[i],
                value: opts.initial[i],
            });
        }
        let dist = &opts.disturbance;
        let lag = (params.motor_tau > 0.0).then(|| MotorLag {
            cmd: [0.0; 4],
            half: (-0.5 * opts.dt / params.motor_tau).exp(),
            full: (-opts.dt / params.motor_tau).exp(),
            commanded: false,
        });
        let sensor = dist
            .measurement_errors()
            .then(|| Sensor::new(dist.noise, dist.delay_steps, dist.seed, &opts.initial));
        Ok(Self {
            lag,
            gust: Gust::new(dist.gust, dist.gust_tau, opts.dt, dist.seed),
            sensor,
            params,
            model: Model::with_errors(&params, &opts.disturbance),
            mixer: Mixer::new(&params),
            disturbance: opts.disturbance,
            dt: opts.dt,
            rate: 1.0 / opts.dt,
            step: 0,
            state: opts.initial,
            omega: [0.0; 4],
            inputs: [0.0; 4],
            ground: opts.ground,
        })
    }

    /// Sets the rotor speeds applied from now on. Each is clamped to `[0, Ω_max]` as a real motor
    /// saturates; the body gets the thrust and moments of the clamped speeds. Returns whether any
    /// was clamped. A non-finite speed is refused and the previous command stays.
    ///
    /// With a motor lag (`plant.motor_tau` > 0) the clamped speeds are the rotors' target, which
    /// they approach over the next steps; the very first command is taken as reached.
    pub fn set_rotor_command(&mut self, cmd: RotorSpeeds) -> Result<bool, BadRotorCommand> {
        if let Some(rotor) = cmd.iter().position(|v| !v.is_finite()) {
            return Err(BadRotorCommand {
                rotor: rotor + 1,
                value: cmd[rotor],
            });
        }
        let mut clamped = false;
        let max = self.params.omega_max;
        let target = cmd.map(|o| {
            let c = o.clamp(0.0, max);
            clamped |= c != o;
            c
        });
        if let Some(lag) = &mut self.lag {
            lag.cmd = target;
            if lag.commanded {
                return Ok(clamped);
            }
            lag.commanded = true;
        }
        self.omega = target;
        self.inputs = self.mixer.forward(&self.omega);
        Ok(clamped)
    }

    /// Advances one RK4 step of `dt` with the rotor speeds held.
    ///
    /// With a ground ([`PlantOptions::ground`]), a step that ends below z = 0 ends on the floor
    /// instead, at rest: the contact is perfectly inelastic and the feet do not slide (z = 0,
    /// every velocity and angle rate 0) and the body stands level on its legs (φ = θ = 0, ψ
    /// kept). So a body whose thrust is below its weight rests on the floor, one whose rotors
    /// stop falls to it and stays there, and one whose vertical thrust exceeds its weight takes
    /// off from it. Nothing changes while z ≥ 0.
    #[inline]
    pub fn step(&mut self) {
        let h = self.dt;
        // The force is held over the step like the rotor speeds, so a force switched on at a step
        // boundary is integrated exactly; the gusts blow from the same time on.
        let t = self.time();
        let mut f = self.disturbance.force_at(t);
        if self.gust.on() && t >= self.disturbance.force_t0 {
            let g = self.gust.force();
            for i in 0..3 {
                f[i] += g[i];
            }
        }
        let (m, x) = (&self.model, &self.state);
        let (k1, k2, k3, k4) = match &self.lag {
            None => {
                let (u, og) = (&self.inputs, gyro_speed(&self.omega));
                let k1 = m.derivative(x, u, og, &f);
                let k2 = m.derivative(&axpy(x, 0.5 * h, &k1), u, og, &f);
                let k3 = m.derivative(&axpy(x, 0.5 * h, &k2), u, og, &f);
                let k4 = m.derivative(&axpy(x, h, &k3), u, og, &f);
                (k1, k2, k3, k4)
            }
            Some(lag) => {
                // The rotor speeds are known in closed form over the step: the body's RK4 takes
                // them at each stage's time.
                let at = |e: f64| -> RotorSpeeds {
                    std::array::from_fn(|i| lag.cmd[i] + (self.omega[i] - lag.cmd[i]) * e)
                };
                let (w_half, w_full) = (at(lag.half), at(lag.full));
                let (u_half, u_full) = (self.mixer.forward(&w_half), self.mixer.forward(&w_full));
                let k1 = m.derivative(x, &self.inputs, gyro_speed(&self.omega), &f);
                let og = gyro_speed(&w_half);
                let k2 = m.derivative(&axpy(x, 0.5 * h, &k1), &u_half, og, &f);
                let k3 = m.derivative(&axpy(x, 0.5 * h, &k2), &u_half, og, &f);
                let k4 = m.derivative(&axpy(x, h, &k3), &u_full, gyro_speed(&w_full), &f);
                self.omega = w_full;
                self.inputs = u_full;
                (k1, k2, k3, k4)
            }
        };
        let w = h / 6.0;
        for i in 0..12 {
            self.state[i] += w * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        self.gust.advance();
        if self.ground && self.state[state::Z] < 0.0 {
            let s = self.state;
            self.state = [0.0; 12];
            for i in [state::X, state::Y, state::PSI] {
                self.state[i] = s[i];
            }
        }
        self.step += 1;
        if let Some(sensor) = &mut self.sensor {
            sensor.observe(&self.state);
        }
    }

    /// Whether the body stands on the ground (z = 0 with a ground).
    pub fn on_ground(&self) -> bool {
        self.ground && self.state[state::Z] <= 0.0
    }

    /// The specific force (m/s²) in the body frame (x toward rotor 1, y toward rotor 4, z up):
    /// what an accelerometer at the centre of mass measures, the acceleration less gravity,
    /// `Rᵀ·(a + g·e_z)`. Standing on the ground the floor holds the body up, so it reads
    /// `+g` along body z (the ground's reaction), as a real accelerometer at rest does; in
    /// free fall it reads 0; hovering, the thrust over the mass.
    pub fn specific_force(&self) -> [f64; 3] {
        use state::*;
        let x = &self.state;
        let f = self.disturbance.force_at(self.time());
        let dx = self
            .model
            .derivative(x, &self.inputs, gyro_speed(&self.omega), &f);
        // On the floor the contact holds the body still (the step puts it back at rest), unless
        // the thrust lifts it off.
        let a = if self.on_ground() && dx[VZ] <= 0.0 {
            [0.0; 3]
        } else {
            [dx[VX], dx[VY], dx[VZ]]
        };
        let w = [a[0], a[1], a[2] + self.model.gravity()];
        // Rᵀ·w with R = Rz(ψ)·Ry(θ)·Rx(φ): undo the yaw, then the pitch, then the roll.
        let (sphi, cphi) = x[PHI].sin_cos();
        let (sth, cth) = x[THETA].sin_cos();
        let (spsi, cpsi) = x[PSI].sin_cos();
        let (x1, y1, z1) = (cpsi * w[0] + spsi * w[1], -spsi * w[0] + cpsi * w[1], w[2]);
        let (x2, y2, z2) = (cth * x1 - sth * z1, y1, sth * x1 + cth * z1);
        [x2, cphi * y2 + sphi * z2, -sphi * y2 + cphi * z2]
    }

    /// Simulated time of the current state, `steps · dt`.
    #[inline]
    pub fn time(&self) -> f64 {
        self.step as f64 / self.rate
    }

    /// Integration steps taken so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    #[inline]
    pub fn state(&self) -> &State {
        &self.state
    }

    /// The state the controller sees at this step: the true state, or, with a measurement
    /// delay or noise (`[disturbance] delay_steps`, `noise`), the true state of `delay_steps`
    /// steps ago plus this step's noise ([`crate::sensor`]). Every process that hands a
    /// controller this plant's State hands it this.
    #[inline]
    pub fn measured_state(&self) -> &State {
        match &self.sensor {
            Some(s) => s.measured(),
            None => &self.state,
        }
    }

    /// The gust force acting over the current step (N, world frame; 0 before `force_t0`).
    pub fn gust_force(&self) -> [f64; 3] {
        if self.gust.on() && self.time() >= self.disturbance.force_t0 {
            self.gust.force()
        } else {
            [0.0; 3]
        }
    }

    /// The rotor speeds acting on the body (after clamping).
    #[inline]
    pub fn rotor_speeds(&self) -> &RotorSpeeds {
        &self.omega
    }

    /// Thrust and moments acting on the body, from the applied rotor speeds.
    #[inline]
    pub fn inputs(&self) -> &Inputs {
        &self.inputs
    }

    /// The run-log row of the current step, against the reference `r` sampled at its time.
    #[inline]
    pub fn log_row(&self, r: &hil_reference::RefSample) -> hil_record::runlog::RunRow {
        hil_record::runlog::RunRow {
            t: self.time(),
            state: self.state,
            reference: [r.p[0], r.p[1], r.p[2], r.psi],
            u: self.inputs,
            w: self.omega,
        }
    }

    /// The nominal parameters (what the controller is told).
    pub fn params(&self) -> &Params {
        &self.params
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// True once the state has left any physical range (non-finite, or beyond 1 km, 1 km/s,
    /// 1000 rad/s): the simulation has blown up.
    #[inline]
    pub fn has_diverged(&self) -> bool {
        use state::*;
        // NaN is out too; `|` rather than `||` keeps it branch-free.
        let out = |v: f64, limit: f64| v.is_nan() | (v.abs() > limit);
        let s = &self.state;
        let mut bad = false;
        for i in [X, Y, Z, VX, VY, VZ, DPHI, DTHETA, DPSI] {
            bad |= out(s[i], 1e3);
        }
        // Angles may wind up (a spinning body), they only have to stay finite.
        for i in [PHI, THETA, PSI] {
            bad |= out(s[i], f64::MAX);
        }
        bad
    }
}

#[inline]
fn axpy(x: &State, a: f64, k: &State) -> State {
    let mut out = *x;
    for i in 0..12 {
        out[i] += a * k[i];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::*;

    fn hovering_plant(params: Params, opts: PlantOptions) -> Plant {
        let mut p = Plant::new(params, opts).unwrap();
        p.set_rotor_command([params.hover_rotor_speed(); 4])
            .unwrap();
        p
    }

    /// Flies 0.5 s with `delta` (rad²/s²) added to the squared hover speed of each rotor.
    fn fly_with(delta: [f64; 4]) -> State {
        let params = Params::default();
        let mut p = Plant::new(params, PlantOptions::default()).unwrap();
        let h2 = params.hover_rotor_speed().powi(2);
        p.set_rotor_command(delta.map(|d| (h2 + d).sqrt())).unwrap();
        for _ in 0..500 {
            p.step();
        }
        *p.state()
    }

    #[test]
    fn hover_is_an_equilibrium() {
        let params = Params::default();
        let mut p = hovering_plant(params, PlantOptions::default());
        for _ in 0..10_000 {
            p.step();
        }
        for (i, v) in p.state().iter().enumerate() {
            assert!(v.abs() < 1e-9, "{} drifted to {v}", STATE_NAMES[i]);
        }
        assert!((p.inputs()[0] - params.m * params.g).abs() < 1e-12);
    }

    #[test]
    fn more_thrust_on_all_rotors_climbs() {
        let s = fly_with([2000.0; 4]);
        assert!(s[Z] > 0.01 && s[VZ] > 0.0);
        assert!(s[X].abs() < 1e-12 && s[Y].abs() < 1e-12 && s[PHI].abs() < 1e-12);
    }

    #[test]
    fn rotor_four_faster_than_two_rolls_positive_and_drifts_to_negative_y() {
        // U2 = l·b·(Ω4² − Ω2²) > 0: positive roll, which tilts the thrust toward −y (ERRATA 18).
        let s = fly_with([0.0, -800.0, 0.0, 800.0]);
        assert!(s[PHI] > 0.0 && s[DPHI] > 0.0);
        assert!(s[Y] < 0.0 && s[VY] < 0.0);
        assert!(s[THETA].abs() < 1e-12 && s[X].abs() < 1e-12);
    }

    #[test]
    fn rotor_three_faster_than_one_pitches_positive_and_drifts_to_positive_x() {
        // U3 = l·b·(Ω3² − Ω1²) > 0: positive pitch, thrust toward +x (ERRATA 5, 17).
        let s = fly_with([-800.0, 0.0, 800.0, 0.0]);
        assert!(s[THETA] > 0.0 && s[DTHETA] > 0.0);
        assert!(s[X] > 0.0 && s[VX] > 0.0);
        assert!(s[PHI].abs() < 1e-12 && s[Y].abs() < 1e-12);
    }

    #[test]
    fn rotors_two_and_four_faster_yaw_positive() {
        // Rotors 1 and 3 spin about +z_body, so their drag turns the body about −z:
        // U4 = d·(−Ω1² + Ω2² − Ω3² + Ω4²) > 0 yaws positive.
        let s = fly_with([-800.0, 800.0, -800.0, 800.0]);
        assert!(s[PSI] > 0.0 && s[DPSI] > 0.0);
        assert!(s[X].abs() < 1e-12 && s[Y].abs() < 1e-12 && s[PHI].abs() < 1e-12);
    }

    #[test]
    fn gyroscopic_coupling_is_skew_and_does_no_work() {
        // With J_TP > 0 and a net rotor speed, a roll rate produces pitch acceleration and a
        // pitch rate the opposite roll acceleration (ERRATA 9): Ix·φ̇·φ̈ + Iy·θ̇·θ̈ = 0.
        let params = Params {
            j_tp: 6e-5,
            ..Params::default()
        };
        let m = Model::new(&params);
        let mut x = [0.0; 12];
        x[DPHI] = 0.3;
        x[DTHETA] = -0.2;
        let dx = m.derivative(&x, &[params.m * params.g, 0.0, 0.0, 0.0], 40.0, &[0.0; 3]);
        assert!(dx[DPHI] != 0.0 && dx[DTHETA] != 0.0);
        let power = params.ix * x[DPHI] * dx[DPHI] + params.iy * x[DTHETA] * dx[DTHETA];
        assert!(power.abs() < 1e-15, "gyroscopic power {power}");
    }

    #[test]
    fn rotor_speeds_are_clamped_and_the_body_gets_the_clamped_thrust() {
        let params = Params::default();
        let mut p = Plant::new(params, PlantOptions::default()).unwrap();
        assert!(p.set_rotor_command([1000.0, -5.0, 100.0, 100.0]).unwrap());
        assert_eq!(p.rotor_speeds(), &[params.omega_max, 0.0, 100.0, 100.0]);
        let expect = Mixer::new(&params).forward(&[params.omega_max, 0.0, 100.0, 100.0]);
        assert_eq!(p.inputs(), &expect);
        assert!(!p.set_rotor_command([10.0; 4]).unwrap());
    }

    #[test]
    fn a_non_finite_command_is_refused_and_the_previous_one_stays() {
        let params = Params::default();
        let mut p = hovering_plant(params, PlantOptions::default());
        let err = p.set_rotor_command([1.0, f64::NAN, 1.0, 1.0]).unwrap_err();
        assert_eq!(err.rotor, 2);
        assert_eq!(p.rotor_speeds(), &[params.hover_rotor_speed(); 4]);
    }

    #[test]
    fn an_external_force_acts_from_t0_only() {
        let params = Params::default();
        let disturbance = Disturbance {
            force: [0.5, 0.0, 0.0],
            force_t0: 0.2,
            ..Default::default()
        };
        let mut p = hovering_plant(
            params,
            PlantOptions {
                disturbance,
                ..Default::default()
            },
        );
        for _ in 0..200 {
            p.step();
        }
        assert_eq!(p.state()[X], 0.0);
        for _ in 0..200 {
            p.step();
        }
        // x = F/(2m)·t² after t0: 0.25·0.04 = 0.01 m.
        assert!((p.state()[X] - 0.01).abs() < 1e-6, "{}", p.state()[X]);
    }

    #[test]
    fn the_gust_force_pushes_the_body_as_a_force_held_over_each_step() {
        let params = Params::default();
        let disturbance = Disturbance {
            gust: [0.3, 0.0, 0.0],
            gust_tau: 0.2,
            force_t0: 0.1,
            seed: 9,
            ..Default::default()
        };
        let mut p = hovering_plant(
            params,
            PlantOptions {
                disturbance,
                ..Default::default()
            },
        );
        // A double integrator under a force held over each step: exact by RK4.
        let (mut x, mut v, h) = (0.0, 0.0, p.dt());
        let mut seen = 0.0f64;
        for _ in 0..2000 {
            let a = p.gust_force()[0] / params.m;
            seen = seen.max(a.abs());
            assert_eq!(p.gust_force()[1], 0.0);
            x += v * h + 0.5 * a * h * h;
            v += a * h;
            p.step();
        }
        assert!(seen > 0.05, "no gust: {seen}");
        assert!((p.state()[X] - x).abs() < 1e-9, "{} vs {x}", p.state()[X]);
        assert!(p.state()[Y].abs() < 1e-12 && p.state()[Z].abs() < 1e-9);
    }

    #[test]
    fn with_a_motor_lag_the_rotors_follow_a_new_command_as_one_minus_e_to_the_minus_t_over_tau() {
        let params = Params {
            motor_tau: 0.02,
            ..Params::default()
        };
        let mut p = hovering_plant(params, PlantOptions::default());
        // The first command is taken as reached: hover stays an equilibrium.
        let hover = params.hover_rotor_speed();
        assert_eq!(p.rotor_speeds(), &[hover; 4]);
        for _ in 0..100 {
            p.step();
        }
        assert!(p.state().iter().all(|v| v.abs() < 1e-12), "{:?}", p.state());
        let target = [hover + 20.0, hover, hover - 20.0, hover];
        p.set_rotor_command(target).unwrap();
        // Not before the next step.
        assert_eq!(p.rotor_speeds(), &[hover; 4]);
        for k in 1..=60 {
            p.step();
            let t = k as f64 * 1e-3;
            let expect = hover + 20.0 * (1.0 - (-t / 0.02).exp());
            assert!((p.rotor_speeds()[0] - expect).abs() < 1e-9, "step {k}");
            assert!((p.rotor_speeds()[2] - (2.0 * hover - expect)).abs() < 1e-9);
            assert_eq!(p.inputs(), &p.mixer.forward(p.rotor_speeds()));
        }
    }

    #[test]
    fn a_lagging_rotor_pitches_the_body_later_than_an_instant_one() {
        let fly = |tau: f64| {
            let params = Params {
                motor_tau: tau,
                ..Params::default()
            };
            let mut p = hovering_plant(params, PlantOptions::default());
            let h = params.hover_rotor_speed();
            p.set_rotor_command([h - 2.0, h, h + 2.0, h]).unwrap();
            for _ in 0..20 {
                p.step();
            }
            p.state()[DTHETA]
        };
        let (instant, lagging) = (fly(0.0), fly(0.02));
        assert!(instant > 0.0 && lagging > 0.0);
        // After one time constant the lagging rotors made about e⁻¹ less of the rate.
        assert!(lagging < 0.5 * instant, "{lagging} vs {instant}");
    }

    #[test]
    fn a_delayed_noisy_measurement_is_what_the_plant_hands_the_controller() {
        let params = Params::default();
        let exact = Plant::new(params, PlantOptions::default()).unwrap();
        assert!(std::ptr::eq(exact.measured_state(), exact.state()));
        let disturbance = Disturbance {
            delay_steps: 10,
            noise: [1e-3; 12],
            seed: 4,
            ..Default::default()
        };
        let mut p = Plant::new(
            params,
            PlantOptions {
                disturbance,
                ..Default::default()
            },
        )
        .unwrap();
        p.set_rotor_command([0.0; 4]).unwrap();
        let mut truth = vec![*p.state()];
        for _ in 0..200 {
            p.step();
            truth.push(*p.state());
        }
        // Falling: the measurement is the state of 10 steps ago, within the noise.
        let late = truth[190][Z];
        assert!((p.measured_state()[Z] - late).abs() < 8e-3);
        assert!((p.measured_state()[Z] - p.state()[Z]).abs() > 0.01);
    }

    #[test]
    fn a_heavier_plant_sinks_at_the_nominal_hover_speed() {
        let params = Params::default();
        let disturbance = Disturbance {
            mass_scale: 1.2,
            ..Default::default()
        };
        let mut p = hovering_plant(
            params,
            PlantOptions {
                disturbance,
                ..Default::default()
            },
        );
        for _ in 0..100 {
            p.step();
        }
        assert!(p.state()[VZ] < 0.0);
    }

    fn grounded(initial_z: f64) -> Plant {
        let mut initial = [0.0; 12];
        initial[Z] = initial_z;
        Plant::new(
            Params::default(),
            PlantOptions {
                initial,
                ground: true,
                ..Default::default()
            },
        )
        .unwrap()
    }

    #[test]
    fn with_a_ground_a_body_without_thrust_falls_to_the_floor_and_rests_there() {
        let mut p = grounded(1.0);
        p.set_rotor_command([0.0; 4]).unwrap();
        // Free fall from 1 m takes 0.45 s; after 2 s it lies on the floor, at rest.
        for _ in 0..2000 {
            p.step();
            assert!(p.state()[Z] >= 0.0, "below the floor at t = {}", p.time());
        }
        assert_eq!(p.state()[Z], 0.0);
        assert_eq!(p.state()[VZ], 0.0);
        assert!(p.on_ground());
    }

    #[test]
    fn with_a_ground_a_body_below_its_weight_rests_and_one_above_it_takes_off() {
        let params = Params::default();
        let hover = params.hover_rotor_speed();
        let mut p = grounded(0.0);
        p.set_rotor_command([0.95 * hover; 4]).unwrap();
        for _ in 0..500 {
            p.step();
        }
        assert_eq!(*p.state(), [0.0; 12], "resting, level and still");
        p.set_rotor_command([1.05 * hover; 4]).unwrap();
        for _ in 0..500 {
            p.step();
        }
        assert!(
            p.state()[Z] > 0.01 && p.state()[VZ] > 0.0,
            "{:?}",
            p.state()
        );
        assert!(!p.on_ground());
    }

    #[test]
    fn a_tilted_landing_ends_level_where_it_touched_down_with_its_heading_kept() {
        let mut initial = [0.0; 12];
        initial[Z] = 0.05;
        initial[VX] = 1.0;
        initial[PHI] = 0.2;
        initial[PSI] = 0.7;
        let mut p = Plant::new(
            Params::default(),
            PlantOptions {
                initial,
                ground: true,
                ..Default::default()
            },
        )
        .unwrap();
        p.set_rotor_command([0.0; 4]).unwrap();
        for _ in 0..1000 {
            p.step();
        }
        let s = p.state();
        assert_eq!((s[Z], s[VX], s[PHI], s[DPHI]), (0.0, 0.0, 0.0, 0.0));
        assert_eq!(s[PSI], 0.7);
        assert!(s[X] > 0.0 && s[X] < 0.2, "it slid on: {s:?}");
    }

    #[test]
    fn the_accelerometer_reads_one_g_up_standing_on_the_ground_and_hovering() {
        let params = Params::default();
        let ground = PlantOptions {
            ground: true,
            ..PlantOptions::default()
        };
        let mut p = Plant::new(params, ground).unwrap();
        for _ in 0..10 {
            p.step();
        }
        assert!(p.on_ground());
        let f = p.specific_force();
        assert!(f[0].abs() < 1e-12 && f[1].abs() < 1e-12, "{f:?}");
        assert!((f[2] - params.g).abs() < 1e-12, "{f:?}");
        let hover = hovering_plant(params, PlantOptions::default());
        assert!((hover.specific_force()[2] - params.g).abs() < 1e-9);
    }

    #[test]
    fn the_accelerometer_reads_nothing_in_free_fall_and_the_thrust_when_climbing() {
        let params = Params::default();
        let mut p = Plant::new(params, PlantOptions::default()).unwrap();
        p.step();
        assert!(p.specific_force().iter().all(|c| c.abs() < 1e-12));
        let mut up = Plant::new(
            params,
            PlantOptions {
                ground: true,
                ..PlantOptions::default()
            },
        )
        .unwrap();
        up.set_rotor_command([params.omega_max; 4]).unwrap();
        // Twice the weight: it lifts off the floor, reading 2 g.
        assert!((up.specific_force()[2] - 2.0 * params.g).abs() < 1e-9);
    }

    #[test]
    fn a_world_force_on_a_rolled_body_reads_in_body_axes() {
        // Rolled by φ, body y points along (0, cos φ, sin φ) in the world: a world force
        // along +y reads F/m·cos φ on body y and −F/m·sin φ on body z, plus the thrust.
        let params = Params::default();
        let phi: f64 = 0.3;
        let mut initial = [0.0; 12];
        initial[state::PHI] = phi;
        initial[state::PSI] = 0.0;
        let p = Plant::new(
            params,
            PlantOptions {
                initial,
                disturbance: Disturbance {
                    force: [0.0, 0.5, 0.0],
                    force_t0: 0.0,
                    ..Default::default()
                },
                ..PlantOptions::default()
            },
        )
        .unwrap();
        let f = p.specific_force();
        let a = 0.5 / params.m;
        assert!(f[0].abs() < 1e-12, "{f:?}");
        assert!((f[1] - a * phi.cos()).abs() < 1e-12, "{f:?}");
        assert!((f[2] + a * phi.sin()).abs() < 1e-12, "{f:?}");
    }

    #[test]
    fn rk4_matches_the_closed_form_of_constant_acceleration() {
        let params = Params::default();
        let mut p = Plant::new(params, PlantOptions::default()).unwrap();
        p.set_rotor_command([0.0; 4]).unwrap();
        for _ in 0..1000 {
            p.step();
        }
        assert!((p.state()[Z] + 0.5 * params.g).abs() < 1e-9);
        assert!((p.time() - 1.0).abs() < 1e-12);
    }
}
