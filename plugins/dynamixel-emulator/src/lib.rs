//! # The Dynamixel bus emulator
//!
//! Serves a Protocol 2.0 bus on a pseudo-terminal. (Being written: issue 8.)
