//! # servoscore-midi
//!
//! Reading Standard MIDI Files (and RIFF `.rmi`) into timed notes, reducing them to one melody,
//! and writing notes back as a type-1 MIDI file. (Being written: see issue 7.)
