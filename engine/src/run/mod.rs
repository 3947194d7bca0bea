//! Running a joint trajectory on a hardware plugin: one write and one read per control cycle,
//! the watchdog and the safe stop ([`executor`]).

pub mod executor;
pub mod realtime;
pub mod safe_stop;
