//! Running a joint trajectory on a hardware plugin: one write and one read per control cycle,
//! the watchdog and the safe stop ([`executor`]); the rig's microphone on the run's time line
//! ([`microphone`]).

pub mod executor;
pub mod microphone;
pub mod realtime;
pub mod safe_stop;
