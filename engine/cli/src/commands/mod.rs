//! One module per command, each with `pub fn run(args) -> anyhow::Result<ExitCode>`.

pub mod calibrate;
pub mod check;
pub mod compare;
pub mod compile;
pub mod devices;
pub mod emulate;
pub mod export;
pub mod identify;
pub mod import;
pub mod listen;
pub mod new_plugin;
pub mod pitch;
pub mod play;
pub mod plugins;
pub mod ros2_sim;
pub mod roundtrip;
pub mod tune;
