//! Our quadrotor as a [`hil_model::Model`]: the same plant, seen as a model with named signals,
//! so that anything written for any model (the model plant node, a controller by name) can fly
//! the paper's body too. Outputs: the measured state, named as the run log's columns (`x` ...
//! `dpsi`); inputs: the rotor speed commands `w1`..`w4` (rad/s), as the exported FMU's.
//!
//! ```
//! use hil_model::Model;
//! use hil_plant::quadrotor_model::QuadrotorModel;
//! use hil_plant::{Params, Plant, PlantOptions};
//!
//! let params = Params::default();
//! let mut m = QuadrotorModel::new(Plant::new(params, PlantOptions::default()).unwrap());
//! assert_eq!(m.outputs()[2], "z");
//! let mut y = [0.0; 12];
//! m.step(&[params.hover_rotor_speed(); 4], &mut y).unwrap();
//! assert!(y[2].abs() < 1e-12);
//! ```

use hil_link::state::STATE_NAMES;
use hil_model::Model;

use crate::plant::{BadRotorCommand, Plant};

/// The quadrotor behind the names of a model.
#[derive(Debug, Clone)]
pub struct QuadrotorModel {
    plant: Plant,
    outputs: Vec<String>,
    inputs: Vec<String>,
}

impl QuadrotorModel {
    pub fn new(plant: Plant) -> Self {
        Self {
            plant,
            outputs: STATE_NAMES.iter().map(|s| (*s).to_owned()).collect(),
            inputs: (1..=4).map(|i| format!("w{i}")).collect(),
        }
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }
}

impl Model for QuadrotorModel {
    type Error = BadRotorCommand;
    fn name(&self) -> &str {
        "quadrotor"
    }
    fn outputs(&self) -> &[String] {
        &self.outputs
    }
    fn inputs(&self) -> &[String] {
        &self.inputs
    }
    fn input_starts(&self) -> Vec<f64> {
        self.plant.rotor_speeds().to_vec()
    }
    fn step_s(&self) -> f64 {
        self.plant.dt()
    }
    fn steps(&self) -> u64 {
        self.plant.steps()
    }
    fn time(&self) -> f64 {
        self.plant.time()
    }
    fn read_outputs(&mut self, y: &mut [f64]) -> Result<(), BadRotorCommand> {
        y.copy_from_slice(self.plant.measured_state());
        Ok(())
    }
    fn step(&mut self, u: &[f64], y: &mut [f64]) -> Result<(), BadRotorCommand> {
        let mut w = [0.0; 4];
        w.copy_from_slice(u);
        self.plant.set_rotor_command(w)?;
        self.plant.step();
        self.read_outputs(y)
    }
}
