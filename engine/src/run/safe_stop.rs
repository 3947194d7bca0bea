//! The safe stop's target: where the finger goes when a run must stop (a fault, the watchdog,
//! Ctrl-C). The executor drives the arm there ([`crate::run::executor`]); every run gets it
//! from [`crate::rig::setup::RigSetup::safety`].

use nalgebra::Vector3;

use crate::plan::stem::Stem;
use crate::robot::RobotModel;

/// How far the safe stop lifts the finger off the instrument, mm.
pub const SAFE_LIFT_MM: f64 = 30.0;

/// Joint angles with the finger lifted [`SAFE_LIFT_MM`] along the stem's normal from `q`: where
/// the safe stop takes the arm.
pub fn safe_lift(arm: &RobotModel, stem: &Stem, tool: &Vector3<f64>, q: &[f64]) -> Vec<f64> {
    let target = arm.tool_position(q, tool) + stem.normal.into_inner() * (SAFE_LIFT_MM / 1000.0);
    arm.ik(
        &target,
        tool,
        q,
        &arm.init_pose,
        &crate::robot::IkOptions::default(),
    )
    .q
}
