//! One module per command that has its own orchestration.

pub mod emulate;
pub mod midi;
