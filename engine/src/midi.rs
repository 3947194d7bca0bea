//! MIDI files as scores: the glue between `servoscore-midi` and the compiler's notes.
//! (Being written: see issue 7.)
