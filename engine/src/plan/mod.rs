//! Planning: keyframes (positions along the instrument) → where the fingertip goes in the
//! arm's frame ([`stem`]) → joint angles at the control rate inside every limit
//! ([`trajectory`]). Nothing here moves the robot.

pub mod prefilter;
pub mod stem;
pub mod trajectory;
