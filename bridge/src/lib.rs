//! The bridge: real hardware, or an external simulator, in place of the plant.
//!
//! * [`observation`]: what crosses the bridge in the model's own terms.
//! * [`frames`]: the model's z-up frames against MAVLink's NED/FRD, and the flat-earth origin.
//! * [`mavlink_codec`], [`ardupilot_json`]: the two protocols, each with its bridge side and its
//!   vehicle side; [`codec`] puts them behind one face.
//! * [`wire`]: the links: UDP to a peer, UDP listening for one, a serial port.
//! * [`node`]: the bridge process.
//!
//! The other side of these wires, our plant playing the vehicle (and Betaflight's SITL flying
//! it), is `hil-vehicle`: the bridge does not depend on the simulated body it replaces.

pub mod ardupilot_json;
pub mod codec;
pub mod frames;
pub mod mavlink_codec;
pub mod node;
pub mod observation;
pub mod wire;
