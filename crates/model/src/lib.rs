//! A plant is a model with named inputs and outputs, stepped at a fixed step: that is all the
//! rig needs to put it in a loop. An FMU is one (`hil-fmu`), our quadrotor is another
//! (`hil-plant`), and a user's model in Rust is a third: implement [`Model`] and the model
//! plant node steps it beside any controller, in lockstep or in real time.
//!
//! ```
//! use hil_model::Model;
//!
//! /// A first-order lag, dx/dt = (u - x) / tau, stepped exactly.
//! struct Lag { tau: f64, x: f64, k: u64, names: [Vec<String>; 2] }
//!
//! impl Model for Lag {
//!     type Error = std::convert::Infallible;
//!     fn name(&self) -> &str { "lag" }
//!     fn outputs(&self) -> &[String] { &self.names[0] }
//!     fn inputs(&self) -> &[String] { &self.names[1] }
//!     fn input_starts(&self) -> Vec<f64> { vec![0.0] }
//!     fn step_s(&self) -> f64 { 0.001 }
//!     fn steps(&self) -> u64 { self.k }
//!     fn read_outputs(&mut self, y: &mut [f64]) -> Result<(), Self::Error> {
//!         y[0] = self.x;
//!         Ok(())
//!     }
//!     fn step(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), Self::Error> {
//!         let a = (-self.step_s() / self.tau).exp();
//!         self.x = a * self.x + (1.0 - a) * u[0];
//!         self.k += 1;
//!         self.read_outputs(y)
//!     }
//! }
//!
//! let mut m = Lag { tau: 0.1, x: 0.0, k: 0, names: [vec!["x".into()], vec!["u".into()]] };
//! let mut y = [0.0];
//! for _ in 0..1000 {
//!     m.step(&[1.0], &mut y).unwrap();
//! }
//! assert!((y[0] - (1.0 - (-10.0f64).exp())).abs() < 1e-9);
//! assert_eq!(m.time(), 1.0);
//! ```

/// A plant the rig can step: named outputs (what a controller sees), named inputs (what it
/// sets), a fixed step. Every method of the loop (`read_outputs`, `step`) must not allocate,
/// lock or log when it succeeds.
pub trait Model {
    type Error: std::error::Error + Send + Sync + 'static;

    /// A short name for the reports (the FMU's model name, `quadrotor`, ...).
    fn name(&self) -> &str;
    /// The outputs, in the order `read_outputs` and `step` write them.
    fn outputs(&self) -> &[String];
    /// The inputs, in the order `step` takes them.
    fn inputs(&self) -> &[String];
    /// What the inputs are before a controller sets them.
    fn input_starts(&self) -> Vec<f64>;
    /// The step (s).
    fn step_s(&self) -> f64;
    /// Steps taken.
    fn steps(&self) -> u64;
    /// The time of the current step: k · step (not a running sum).
    fn time(&self) -> f64 {
        self.steps() as f64 * self.step_s()
    }
    /// The outputs at the current step.
    fn read_outputs(&mut self, y: &mut [f64]) -> Result<(), Self::Error>;
    /// One step with the inputs `u` held over it; the outputs at its end into `y`. After an
    /// error the model is not stepped again.
    fn step(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), Self::Error>;
}

/// A controller of any model: the inputs answering each set of outputs. It learns where each
/// signal is by name once, before the flight (`hil_link::signals::SignalNames::output`), and
/// reads and writes them by index in the loop. [`ModelController::step`] is called once per
/// answered sample, in order, from one thread; it must not allocate, lock, block or log.
///
/// ```
/// use hil_model::ModelController;
///
/// /// u = -k (theta - theta_ref), theta at index `theta` of the outputs.
/// struct P { k: f64, theta_ref: f64, theta: usize }
///
/// impl ModelController for P {
///     fn name(&self) -> &str { "p" }
///     fn step(&mut self, _t: f64, y: &[f64], u: &mut [f64]) -> bool {
///         u[0] = -self.k * (y[self.theta] - self.theta_ref);
///         false
///     }
/// }
///
/// let mut c = P { k: 2.0, theta_ref: 1.0, theta: 1 };
/// let mut u = [0.0];
/// c.step(0.0, &[0.0, 0.5], &mut u);
/// assert_eq!(u[0], 1.0);
/// ```
pub trait ModelController {
    /// A short name for the reports.
    fn name(&self) -> &str;
    /// Writes into `u` (the model's inputs, in the run's order) the answer to the outputs `y`
    /// measured at simulated time `t` (s). Every value must be finite: the plant refuses
    /// anything else. Returns whether the answer was clamped to a limit (flagged SATURATED).
    fn step(&mut self, t: f64, y: &[f64], u: &mut [f64]) -> bool;

    /// Why the last step could not answer (a controller FMU whose step failed): asked, off the
    /// loop, when an answer is not finite, and quoted in the error that ends the run.
    fn failure(&mut self) -> Option<String> {
        None
    }
}
