//! # servoscore: scores played by robots
//!
//! The engine library: it takes the timed notes and keyframes of a score (crate
//! `servoscore-score`) to a robot through the rig's plugins, listens (crate `servoscore-listen`)
//! and judges what was played. Its folders are the pipeline's stages, read top to bottom:
//!
//! 1. [`rig`]: a rig file (instrument, tuning and hardware plugins, the robot, the control
//!    settings) and [`rig::setup::RigSetup`], what every run starts from: the arm built once,
//!    the stem placed, the hardware opened, the gains;
//! 2. [`plan`]: keyframes → the fingertip's path on the stem ([`plan::stem`]) → a joint
//!    trajectory inside the joints' limits ([`plan::trajectory`]);
//! 3. [`run`]: the trajectory through a hardware plugin, cycle by cycle, with the watchdog and
//!    the safe stop ([`run::executor`]);
//! 4. [`judge`]: the run's audio and joint log → the report, plots and WAV ([`judge::report`]);
//! 5. [`perform`]: stages 1–4 as one pipeline, what `servoscore play` runs.
//!
//! Beside the pipeline: [`studies`] (the scale search, system identification, the gains
//! comparison), [`plugins`] (loading plugins, the built-in ones) and [`files`] (atomic writes,
//! the readers of gains and model files, TOML errors as diagnostics).
//!
//! Library errors are typed enums; only the `servoscore` binary (crate `servoscore-cli`) uses
//! `anyhow`.

pub mod files;
pub mod judge;
pub mod perform;
pub mod plan;
pub mod plugins;
pub mod rig;
pub mod run;
pub mod studies;

pub use servoscore_listen as listen;
pub use servoscore_robot as robot;
pub use servoscore_score as score;
pub use servoscore_score::{Diagnostic, Severity, SourceFile};
