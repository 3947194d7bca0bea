//! Where the instrument lies in the robot's frame, and what instrument coordinates mean as
//! end-effector targets.
//!
//! The otamatone's stem is a line segment from its top (position 0 mm) toward its head, with a
//! surface normal pointing away from the stem (the finger presses along −normal, the paper's z,
//! where gravity acts). A keyframe's `position_mm` is the paper's y; its press depth and the
//! hover height lift the target along the normal.

use nalgebra::{Unit, Vector3};
use serde::Deserialize;

use crate::robot::{IkOptions, RobotModel};

/// A fingertip point in stem coordinates: how far along the stem from its top end, and how
/// high above its surface (negative: pressed into it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StemPoint {
    pub position_mm: f64,
    pub height_mm: f64,
}

/// A stem placed in the arm's base frame (metres).
#[derive(Debug, Clone, PartialEq)]
pub struct Stem {
    /// The point of the surface at position 0 mm.
    pub top: Vector3<f64>,
    /// Unit vector of increasing position.
    pub along: Unit<Vector3<f64>>,
    /// Unit surface normal, pointing away from the instrument.
    pub normal: Unit<Vector3<f64>>,
    pub length_mm: f64,
    /// How far above the surface the finger hovers when lifted, mm.
    pub lift_mm: f64,
}

/// The `[instrument.placement]` table of a rig.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StemPlacement {
    /// The top of the stem (position 0), m, in the arm base frame.
    pub top: [f64; 3],
    /// A point further along the stem (toward the head), m.
    pub toward: [f64; 3],
    /// The surface normal (any length; it is made perpendicular to the stem).
    pub normal: [f64; 3],
    pub length_mm: f64,
    #[serde(default = "default_lift_mm")]
    pub lift_mm: f64,
}

fn default_lift_mm() -> f64 {
    4.0
}

/// Why a placement cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StemError {
    #[error("the stem placement is degenerate: {0}")]
    Degenerate(&'static str),
    #[error(
        "the stem is out of the arm's reach: at {position_mm:.0} mm along it ({what}) the fingertip stops {miss_mm:.1} mm short; move the instrument closer to the shoulder or shorten the stem"
    )]
    Unreachable {
        position_mm: f64,
        what: &'static str,
        miss_mm: f64,
    },
}

impl Stem {
    /// The stem from its rig placement.
    pub fn from_placement(p: &StemPlacement) -> Result<Stem, StemError> {
        let top = Vector3::from(p.top);
        let along = Unit::try_new(Vector3::from(p.toward) - top, 1e-9)
            .ok_or(StemError::Degenerate("`toward` is the same point as `top`"))?;
        // Keep only the part of the normal perpendicular to the stem.
        let n = Vector3::from(p.normal);
        let normal = Unit::try_new(n - along.into_inner() * n.dot(&along), 1e-9)
            .ok_or(StemError::Degenerate("`normal` is zero or along the stem"))?;
        let valid = p.length_mm > 0.0
            && p.length_mm.is_finite()
            && p.lift_mm >= 0.0
            && p.lift_mm.is_finite();
        if !valid {
            return Err(StemError::Degenerate(
                "length_mm must be positive and lift_mm not negative",
            ));
        }
        Ok(Stem {
            top,
            along,
            normal,
            length_mm: p.length_mm,
            lift_mm: p.lift_mm,
        })
    }

    /// The fingertip target at `position_mm` along the stem, `height_mm` above the surface
    /// (negative: pressed into it).
    pub fn target(&self, position_mm: f64, height_mm: f64) -> Vector3<f64> {
        self.top
            + self.along.into_inner() * (position_mm / 1000.0)
            + self.normal.into_inner() * (height_mm / 1000.0)
    }

    /// Where `p` (m, arm base frame) is in stem coordinates: the inverse of [`Self::target`]
    /// (the part across the stem is dropped).
    pub fn coordinates(&self, p: &Vector3<f64>) -> StemPoint {
        let r = p - self.top;
        StemPoint {
            position_mm: r.dot(&self.along) * 1000.0,
            height_mm: r.dot(&self.normal) * 1000.0,
        }
    }

    /// The weight of a fingertip error, for choosing servo steps
    /// ([`RobotModel::snap_to_steps`]): along the stem (the pitch) it counts fully; along the
    /// normal (the press depth, forgiving by millimetres) and across the stem, a thousandth.
    pub fn snap_metric(&self) -> nalgebra::Matrix3<f64> {
        let along = self.along.into_inner();
        along * along.transpose() + nalgebra::Matrix3::identity() * 1e-3
    }

    /// Checks, before anything moves, that the fingertip reaches the whole stem, lifted and
    /// pressed `press_depth_mm` deep, by inverse kinematics every `step_mm`.
    pub fn check_reach(
        &self,
        arm: &RobotModel,
        tool: &Vector3<f64>,
        press_depth_mm: f64,
        step_mm: f64,
    ) -> Result<(), StemError> {
        let options = IkOptions::default();
        let mut q = arm.init_pose.clone();
        let steps = (self.length_mm / step_mm.max(1.0)).ceil() as usize;
        for i in 0..=steps {
            let position_mm = (i as f64 * step_mm).min(self.length_mm);
            for (height, what) in [(self.lift_mm, "lifted"), (-press_depth_mm, "pressed")] {
                let solution = arm.ik(
                    &self.target(position_mm, height),
                    tool,
                    &q,
                    &arm.init_pose,
                    &options,
                );
                if !solution.reached() {
                    return Err(StemError::Unreachable {
                        position_mm,
                        what,
                        miss_mm: solution.error_m * 1000.0,
                    });
                }
                q = solution.q;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn placement(top: [f64; 3], toward: [f64; 3]) -> StemPlacement {
        StemPlacement {
            top,
            toward,
            normal: [0.0, 0.0, 1.0],
            length_mm: 150.0,
            lift_mm: 15.0,
        }
    }

    #[test]
    fn targets_follow_the_stem_and_its_normal() {
        let stem =
            Stem::from_placement(&placement([0.25, 0.10, 0.15], [0.25, 0.30, 0.15])).unwrap();
        let p = stem.target(100.0, -3.0);
        assert!((p - Vector3::new(0.25, 0.20, 0.147)).norm() < 1e-12, "{p}");
        let back = stem.coordinates(&p);
        assert!((back.position_mm - 100.0).abs() < 1e-9 && (back.height_mm + 3.0).abs() < 1e-9);
    }

    #[test]
    fn a_reachable_stem_passes_and_a_far_one_is_a_clear_error() {
        let builtin = crate::rig::Rig::builtin().arm;
        let (arm, tool) = (&builtin.model, builtin.tool_point());
        let near =
            Stem::from_placement(&placement([0.25, 0.10, 0.15], [0.25, 0.30, 0.15])).unwrap();
        near.check_reach(arm, &tool, 4.0, 10.0).unwrap();
        let far = Stem::from_placement(&placement([0.90, 0.10, 0.15], [0.90, 0.30, 0.15])).unwrap();
        let err = far.check_reach(arm, &tool, 4.0, 10.0).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("out of the arm's reach") && text.contains("at 0 mm"),
            "{text}"
        );
    }

    #[test]
    fn degenerate_placements_are_refused() {
        let mut p = placement([0.2, 0.1, 0.1], [0.2, 0.1, 0.1]);
        assert!(Stem::from_placement(&p).is_err());
        p.toward = [0.2, 0.3, 0.1];
        p.normal = [0.0, 1.0, 0.0];
        assert!(Stem::from_placement(&p).is_err());
    }
}
