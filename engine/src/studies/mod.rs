//! The studies a rig is put through besides playing: the scale search that measures the
//! instrument's pitch map ([`calibrate`]), identification of each joint's model ([`identify`]),
//! and a score played with factory, tuned and feedforward gains side by side ([`compare`]).

pub mod calibrate;
pub mod compare;
pub mod identify;
