//! # The `dynamixel` hardware plugin
//!
//! X-series servos on a Protocol 2.0 bus (a U2D2 or similar adapter). (Being written: issue 8.)
