//! Judging a run from what was heard and measured: audio files and the level envelope
//! ([`audio`]), note-by-note analysis and the error norm ([`report`]), and plots ([`plots`]).

pub mod audio;
pub mod plots;
pub mod report;
