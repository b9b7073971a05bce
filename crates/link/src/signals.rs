//! The message of a run whose plant is any model (an FMU, a Rust model): `Signals/v1`, the
//! header of a State and up to [`MAX_SIGNALS`] named f64 values. One type carries both ways:
//! the model's outputs from the plant (`hil/<run-id>/signals`) and its inputs from the
//! controller (`hil/<run-id>/inputs`), which also says which Signals it answers.
//!
//! The names and their order are fixed for a run and travel beside the messages (the contract,
//! `HIL_MODEL_OUTPUTS` and `HIL_MODEL_INPUTS`); each message carries their hash, `layout`, so
//! that a peer that was told other names is refused on its first sample instead of flying the
//! model on the wrong values.
//!
//! ```
//! use hil_link::signals::{SignalNames, Signals};
//!
//! let names = SignalNames::new(vec!["theta".into(), "omega".into()], vec!["u".into()]).unwrap();
//! let mut s = Signals::empty(names.layout());
//! s.set_values(&[0.3, 0.0]);
//! assert!(s.check(names.outputs().len(), names.layout()).is_ok());
//! assert_eq!(names.output("omega"), Some(1));
//! ```

use iceoryx2::prelude::ZeroCopySend;
use thiserror::Error;

use crate::messages::BadSample;

/// The most values one Signals holds: 48 keeps the message (472 bytes) within the socket
/// links' 512-byte datagram.
pub const MAX_SIGNALS: usize = 48;

/// Published by a model's plant every step (its outputs), and by its controller in answer (its
/// inputs).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hil::Signals/v1")]
pub struct Signals {
    /// Publication counter of this session, from 0.
    pub seq: u64,
    /// Identifies the publishing process instance.
    pub session: u64,
    /// The plant step k (t = k · step); an answer: the step of the Signals answered.
    pub step: u64,
    /// Simulated time (s); an answer: that of the Signals answered.
    pub sim_time: f64,
    /// CLOCK_MONOTONIC at publication (ns).
    pub publish_ns: u64,
    /// The flags of State and RotorCommand (`messages::flags`).
    pub flags: u32,
    /// How many of `values` are used.
    pub count: u32,
    /// [`layout_hash`] of the run's names: the same both ways.
    pub layout: u64,
    /// An answer: `seq`, `session` and `publish_ns` of the Signals it answers (0 from the plant).
    pub answer_seq: u64,
    pub answer_session: u64,
    pub answer_publish_ns: u64,
    /// An answer: Signals read → this answer written, inside the controller (ns).
    pub compute_ns: u64,
    /// The values, in the run's order; those from `count` on are 0.
    pub values: [f64; MAX_SIGNALS],
}

impl Signals {
    /// A message of layout `layout` with no values and every field 0.
    pub fn empty(layout: u64) -> Self {
        Self {
            seq: 0,
            session: 0,
            step: 0,
            sim_time: 0.0,
            publish_ns: 0,
            flags: 0,
            count: 0,
            layout,
            answer_seq: 0,
            answer_session: 0,
            answer_publish_ns: 0,
            compute_ns: 0,
            values: [0.0; MAX_SIGNALS],
        }
    }

    /// Sets `count` and the first values (at most [`MAX_SIGNALS`], the names guarantee it).
    #[inline]
    pub fn set_values(&mut self, v: &[f64]) {
        let n = v.len().min(MAX_SIGNALS);
        self.values[..n].copy_from_slice(&v[..n]);
        self.values[n..].fill(0.0);
        self.count = n as u32;
    }

    /// The values in use.
    #[inline]
    pub fn values(&self) -> &[f64] {
        &self.values[..(self.count as usize).min(MAX_SIGNALS)]
    }

    /// Refuses a message of another layout or count, or with a value or a time that is not a
    /// number; names the first fault.
    #[inline]
    pub fn check(&self, count: usize, layout: u64) -> Result<(), BadSample> {
        if self.layout != layout {
            return Err(BadSample::WrongLayout);
        }
        if self.count as usize != count || count > MAX_SIGNALS {
            return Err(BadSample::WrongCount {
                got: self.count,
                want: count as u32,
            });
        }
        if !self.sim_time.is_finite() {
            return Err(BadSample::NotFinite("sim_time"));
        }
        if self.sim_time < 0.0 {
            return Err(BadSample::OutOfRange("sim_time"));
        }
        match self.values().iter().position(|v| !v.is_finite()) {
            Some(i) => Err(BadSample::SignalNotFinite(i as u32)),
            None => Ok(()),
        }
    }
}

/// FNV-1a (64 bits) of `outputs` joined by `,`, a `;`, and `inputs` joined by `,`: a hash any
/// language computes in a few lines (docs/contract.md).
pub fn layout_hash<S: AsRef<str>>(outputs: &[S], inputs: &[S]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |b: u8| {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    };
    let join = |names: &[S], eat: &mut dyn FnMut(u8)| {
        for (i, n) in names.iter().enumerate() {
            if i > 0 {
                eat(b',');
            }
            n.as_ref().bytes().for_each(&mut *eat);
        }
    };
    join(outputs, &mut eat);
    eat(b';');
    join(inputs, &mut eat);
    h
}

/// Why a run's names cannot be its signals.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum BadNames {
    #[error("the model has {count} {which}; a Signals message holds at most {MAX_SIGNALS}")]
    TooMany { which: &'static str, count: usize },
    #[error("the {which} name `{name}` is empty, repeated or holds a `,` or `;`")]
    BadName { which: &'static str, name: String },
}

/// The names of a run's signals: the model's outputs (what the controller sees) and inputs
/// (what it sets), in message order, and their [`layout_hash`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SignalNames {
    outputs: Vec<String>,
    inputs: Vec<String>,
    layout: u64,
}

impl SignalNames {
    pub fn new(outputs: Vec<String>, inputs: Vec<String>) -> Result<Self, BadNames> {
        for (which, names) in [("outputs", &outputs), ("inputs", &inputs)] {
            if names.len() > MAX_SIGNALS {
                return Err(BadNames::TooMany {
                    which,
                    count: names.len(),
                });
            }
            for (i, n) in names.iter().enumerate() {
                if n.is_empty() || n.contains([',', ';']) || names[..i].contains(n) {
                    return Err(BadNames::BadName {
                        which,
                        name: n.clone(),
                    });
                }
            }
        }
        let layout = layout_hash(&outputs, &inputs);
        Ok(Self {
            outputs,
            inputs,
            layout,
        })
    }

    /// From two comma-separated lists (`HIL_MODEL_OUTPUTS`, `HIL_MODEL_INPUTS`).
    pub fn parse(outputs: &str, inputs: &str) -> Result<Self, BadNames> {
        let split = |s: &str| -> Vec<String> {
            s.split(',')
                .map(str::trim)
                .filter(|n| !n.is_empty())
                .map(str::to_owned)
                .collect()
        };
        Self::new(split(outputs), split(inputs))
    }

    pub fn outputs(&self) -> &[String] {
        &self.outputs
    }
    pub fn inputs(&self) -> &[String] {
        &self.inputs
    }
    pub fn layout(&self) -> u64 {
        self.layout
    }
    /// The index of output `name` in the plant's Signals.
    pub fn output(&self, name: &str) -> Option<usize> {
        self.outputs.iter().position(|n| n == name)
    }
    /// The index of input `name` in the controller's answer.
    pub fn input(&self, name: &str) -> Option<usize> {
        self.inputs.iter().position(|n| n == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_hash_is_fnv1a_of_the_joined_names() {
        // FNV-1a's published values: "" and "a".
        let none: [&str; 0] = [];
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        h ^= u64::from(b';');
        h = h.wrapping_mul(0x100_0000_01b3);
        assert_eq!(layout_hash(&none, &none), h);
        let a = SignalNames::parse("theta,omega", "u").unwrap();
        let b = SignalNames::parse("omega,theta", "u").unwrap();
        let c = SignalNames::parse("theta", "omega,u").unwrap();
        assert_ne!(a.layout(), b.layout());
        assert_ne!(a.layout(), c.layout());
        assert_eq!(a.layout(), layout_hash(&["theta", "omega"], &["u"]));
    }

    #[test]
    fn signals_of_another_layout_count_or_with_a_nan_are_refused_naming_it() {
        let n = SignalNames::parse("theta,omega", "u").unwrap();
        let mut s = Signals::empty(n.layout());
        s.set_values(&[1.0, 2.0]);
        assert_eq!(s.check(2, n.layout()), Ok(()));
        assert_eq!(s.check(2, n.layout() ^ 1), Err(BadSample::WrongLayout));
        assert_eq!(
            s.check(1, n.layout()),
            Err(BadSample::WrongCount { got: 2, want: 1 })
        );
        s.values[1] = f64::NAN;
        assert_eq!(s.check(2, n.layout()), Err(BadSample::SignalNotFinite(1)));
        let mut s = Signals::empty(n.layout());
        s.count = 1000;
        assert!(s.check(1000, n.layout()).is_err());
        assert_eq!(s.values().len(), MAX_SIGNALS);
    }

    #[test]
    fn names_that_cannot_be_told_apart_are_refused() {
        assert!(SignalNames::parse("a,a", "u").is_err());
        assert!(SignalNames::new(vec!["a;b".into()], vec![]).is_err());
        let many: Vec<String> = (0..49).map(|i| format!("s{i}")).collect();
        assert!(matches!(
            SignalNames::new(many, vec![]),
            Err(BadNames::TooMany { count: 49, .. })
        ));
    }

    #[test]
    fn the_message_fits_a_socket_datagram_without_padding() {
        assert_eq!(
            size_of::<Signals>(),
            8 * 5 + 4 * 2 + 8 * 5 + 8 * MAX_SIGNALS
        );
        assert!(size_of::<Signals>() <= 512);
    }
}
