//! The safe stop's target: where the finger goes when a run must stop (a fault, the watchdog,
//! Ctrl-C), and how high above the stem measured angles put it. The executor drives the arm
//! there and checks it ([`crate::run::executor`]); every run gets it from
//! [`crate::rig::setup::RigSetup::safety`].

use nalgebra::Vector3;

use crate::plan::stem::Stem;
use crate::robot::RobotModel;
use crate::run::executor::Lift;

/// How far the safe stop lifts the finger off the instrument, mm.
pub const SAFE_LIFT_MM: f64 = 30.0;

/// Joint angles with the finger lifted [`SAFE_LIFT_MM`] along the stem's normal from `q`: where
/// the safe stop takes the arm. The joints in `held` (indices) keep their angles in `q` (a
/// servo that failed may not move: the others do the lift without it); the IK does what the
/// rest can.
pub fn safe_lift(
    arm: &RobotModel,
    stem: &Stem,
    tool: &Vector3<f64>,
    q: &[f64],
    held: &[usize],
) -> Vec<f64> {
    let target = arm.tool_position(q, tool) + stem.normal.into_inner() * (SAFE_LIFT_MM / 1000.0);
    let options = crate::robot::IkOptions::default();
    if held.is_empty() {
        return arm.ik(&target, tool, q, &arm.init_pose, &options).q;
    }
    // The held joints' limits closed onto their angles: the IK locks them.
    let mut arm = arm.clone();
    for &j in held {
        if let (Some(joint), Some(&angle)) = (arm.joints.get_mut(j), q.get(j)) {
            joint.lower = angle;
            joint.upper = angle;
        }
    }
    let mut lifted = arm.ik(&target, tool, q, &arm.init_pose, &options).q;
    for &j in held {
        if let (Some(l), Some(&angle)) = (lifted.get_mut(j), q.get(j)) {
            *l = angle;
        }
    }
    lifted
}

/// The fingertip's height above the stem's surface at joint angles `q`, mm.
pub fn height_above_stem(arm: &RobotModel, stem: &Stem, tool: &Vector3<f64>, q: &[f64]) -> f64 {
    stem.coordinates(&arm.tool_position(q, tool)).height_mm
}

/// The safe stop's [`Lift`] on a rig: its arm model, the stem placed in the arm's frame and the
/// tool point.
#[derive(Debug, Clone)]
pub struct StemLift {
    pub arm: RobotModel,
    pub stem: Stem,
    /// The tool point in the last link's frame (the fingertip), m.
    pub tool: Vector3<f64>,
}

impl Lift for StemLift {
    fn lifted(&self, q: &[f64], held: &[usize]) -> Vec<f64> {
        safe_lift(&self.arm, &self.stem, &self.tool, q, held)
    }

    fn height_mm(&self, q: &[f64]) -> f64 {
        height_above_stem(&self.arm, &self.stem, &self.tool, q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::Rig;

    #[test]
    fn the_lift_raises_the_fingertip_with_a_joint_held_where_it_is() {
        let rig = Rig::builtin();
        let stem = Stem::from_placement(rig.instrument.placement.as_ref().unwrap()).unwrap();
        let (arm, tool) = (&rig.arm.model, rig.arm.tool_point());
        let pressed = arm
            .ik(
                &stem.target(75.0, -3.0),
                &tool,
                &arm.init_pose,
                &arm.init_pose,
                &crate::robot::IkOptions::default(),
            )
            .q;
        let lift = StemLift {
            arm: arm.clone(),
            stem: stem.clone(),
            tool,
        };
        assert!((lift.height_mm(&pressed) + 3.0).abs() < 0.1);
        let free = lift.lifted(&pressed, &[]);
        assert!((lift.height_mm(&free) - 27.0).abs() < 0.1, "{free:?}");
        for held in 0..arm.dof() {
            let q = lift.lifted(&pressed, &[held]);
            assert_eq!(q[held], pressed[held]);
            let height = lift.height_mm(&q);
            assert!(height > 20.0, "joint {held} held: {height:.1} mm");
        }
    }
}
