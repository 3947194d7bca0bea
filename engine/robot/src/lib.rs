//! The robot arm: its model (joints, limits, servos, masses) and its kinematics — forward
//! kinematics, the Jacobian, and damped-least-squares inverse kinematics with a posture term.
//!
//! The model is read from a robot-model TOML (`rigs/robots/sciurus17_left_arm.toml`, numbers
//! transcribed from RT Corporation's public Sciurus17 description, non-commercial licence; the
//! file keeps its attribution). Every joint frame is its parent translated by `origin_xyz` and
//! rotated about `axis` by q (the source's `rpy` are all zero), so the chain is a product of
//! (translate, rotate) pairs. Positions are in the arm base frame (`body_link`), in metres.
//!
//! Invariant: [`RobotModel::ik`] only ever returns joint angles inside the joint limits, whether
//! or not it reached the target.

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Matrix3xX, Translation3, Unit, UnitQuaternion, Vector3,
};
use serde::Deserialize;

/// The Sciurus17 left arm's model file, compiled in.
pub const SCIURUS17_LEFT_ARM_TOML: &str =
    include_str!("../../../rigs/robots/sciurus17_left_arm.toml");

/// The most joints [`RobotModel::snap_to_steps`] puts on their grids (the rest keep their angles).
pub const MAX_SNAP_JOINTS: usize = 12;
/// How far [`RobotModel::snap_to_steps`] may move a joint from its angle, in steps.
pub const MAX_SNAP_STEPS: f64 = 3.0;

/// The highest acceleration limit [`RobotModel::acceleration_limits`] gives, rad/s².
pub const MAX_ACCELERATION: f64 = 1000.0;

/// One revolute joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    /// Translation from the parent frame, m.
    pub origin: Vector3<f64>,
    pub axis: Unit<Vector3<f64>>,
    /// Limits, rad.
    pub lower: f64,
    pub upper: f64,
    /// Velocity limit, rad/s; effort limit, N·m.
    pub velocity: f64,
    pub effort: f64,
    pub servo_id: u8,
    pub servo_model: String,
    pub center_tick: i32,
    pub home_tick: i32,
}

impl Joint {
    /// `q` moved into the joint's limits.
    pub fn clamp(&self, q: f64) -> f64 {
        q.clamp(self.lower, self.upper)
    }
}

/// Mass and centre of mass of a link (in its joint's frame), for gravity torques.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkMass {
    pub name: String,
    pub mass: f64,
    pub com: Vector3<f64>,
}

/// A serial arm.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    pub name: String,
    pub joints: Vec<Joint>,
    /// Masses of the links after each joint, in chain order (as many as the file gives).
    pub links: Vec<LinkMass>,
    /// The rest pose the arm starts from and the IK's posture term pulls toward.
    pub init_pose: Vec<f64>,
}

#[derive(Deserialize)]
struct RawModel {
    robot: RawRobot,
    joints: Vec<RawJoint>,
    #[serde(default)]
    links: Vec<RawLink>,
    poses: RawPoses,
}

#[derive(Deserialize)]
struct RawRobot {
    name: String,
}

#[derive(Deserialize)]
struct RawJoint {
    name: String,
    origin_xyz: [f64; 3],
    origin_rpy: [f64; 3],
    axis: [f64; 3],
    lower: f64,
    upper: f64,
    velocity: f64,
    effort: f64,
    servo_id: u8,
    #[serde(default)]
    servo_model: String,
    center_tick: i32,
    home_tick: i32,
}

#[derive(Deserialize)]
struct RawLink {
    name: String,
    mass: f64,
    com_xyz: [f64; 3],
}

#[derive(Deserialize)]
struct RawPoses {
    init: Vec<f64>,
}

/// Why a robot model cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    #[error("robot model: {0}")]
    Format(String),
    #[error("robot model: joint {joint}: {problem}")]
    Joint { joint: String, problem: String },
}

impl RobotModel {
    /// The Sciurus17 left arm.
    pub fn sciurus17_left_arm() -> RobotModel {
        RobotModel::from_toml(SCIURUS17_LEFT_ARM_TOML)
            .expect("the shipped robot model is valid (tested)")
    }

    /// Reads a robot-model TOML (the format of `rigs/robots/sciurus17_left_arm.toml`).
    pub fn from_toml(text: &str) -> Result<RobotModel, RobotError> {
        let raw: RawModel =
            toml::from_str(text).map_err(|e| RobotError::Format(e.message().trim().to_string()))?;
        let mut joints = Vec::with_capacity(raw.joints.len());
        for j in raw.joints {
            let bad = |problem: &str| RobotError::Joint {
                joint: j.name.clone(),
                problem: problem.to_string(),
            };
            if j.origin_rpy != [0.0; 3] {
                return Err(bad(
                    "origin_rpy must be zero (joint frames are pure translations)",
                ));
            }
            let axis = Vector3::from(j.axis);
            let Some(axis) = Unit::try_new(axis, 1e-9) else {
                return Err(bad("axis is zero"));
            };
            if j.lower.is_nan() || j.upper.is_nan() || j.lower > j.upper {
                return Err(bad("the limits are not numbers, or lower is above upper"));
            }
            joints.push(Joint {
                name: j.name,
                origin: Vector3::from(j.origin_xyz),
                axis,
                lower: j.lower,
                upper: j.upper,
                velocity: j.velocity,
                effort: j.effort,
                servo_id: j.servo_id,
                servo_model: j.servo_model,
                center_tick: j.center_tick,
                home_tick: j.home_tick,
            });
        }
        if raw.poses.init.len() != joints.len() {
            return Err(RobotError::Format(format!(
                "poses.init has {} angles for {} joints",
                raw.poses.init.len(),
                joints.len()
            )));
        }
        let links = raw
            .links
            .into_iter()
            .map(|l| LinkMass {
                name: l.name,
                mass: l.mass,
                com: Vector3::from(l.com_xyz),
            })
            .collect();
        Ok(RobotModel {
            name: raw.robot.name,
            joints,
            links,
            init_pose: raw.poses.init,
        })
    }

    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// `q` moved into every joint's limits.
    pub fn clamp(&self, q: &mut [f64]) {
        for (q, joint) in q.iter_mut().zip(&self.joints) {
            *q = joint.clamp(*q);
        }
    }

    /// The frame of every joint after its rotation (frame i is link i's frame), in the base frame.
    pub fn frames(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut frame = Isometry3::identity();
        self.joints
            .iter()
            .zip(q)
            .map(|(joint, &angle)| {
                frame = frame
                    * Translation3::from(joint.origin)
                    * UnitQuaternion::from_axis_angle(&joint.axis, angle);
                frame
            })
            .collect()
    }

    /// The pose of the last link (the tip) for joint angles `q`.
    pub fn fk(&self, q: &[f64]) -> Isometry3<f64> {
        self.frames(q)
            .last()
            .copied()
            .unwrap_or_else(Isometry3::identity)
    }

    /// Where a point fixed in the tip frame (`tool`, m) is for joint angles `q`.
    pub fn tool_position(&self, q: &[f64], tool: &Vector3<f64>) -> Vector3<f64> {
        (self.fk(q) * nalgebra::Point3::from(*tool)).coords
    }

    /// The positional Jacobian (3 × dof) of the tool point: column i is axis_i × (p − o_i).
    pub fn jacobian(&self, q: &[f64], tool: &Vector3<f64>) -> Matrix3xX<f64> {
        let frames = self.frames(q);
        let tip = frames.last().map_or(Vector3::zeros(), |f| {
            (f * nalgebra::Point3::from(*tool)).coords
        });
        let mut jacobian = Matrix3xX::zeros(self.dof());
        for (i, (frame, joint)) in frames.iter().zip(&self.joints).enumerate() {
            let axis = frame.rotation * joint.axis.into_inner();
            let origin = frame.translation.vector;
            jacobian.set_column(i, &axis.cross(&(tip - origin)));
        }
        jacobian
    }

    /// Each joint's moment of inertia about its axis at joint angles `q`, kg·m²: the links it
    /// moves, as point masses at their centres of mass.
    pub fn axis_inertias(&self, q: &[f64]) -> Vec<f64> {
        let frames = self.frames(q);
        let masses: Vec<(f64, Vector3<f64>)> = self
            .links
            .iter()
            .take(self.dof())
            .zip(&frames)
            .map(|(link, frame)| (link.mass, (frame * nalgebra::Point3::from(link.com)).coords))
            .collect();
        self.joints
            .iter()
            .enumerate()
            .map(|(j, joint)| {
                let axis = frames[j].rotation * joint.axis.into_inner();
                let origin = frames[j].translation.vector;
                masses[j..]
                    .iter()
                    .map(|(m, p)| {
                        let r = p - origin;
                        m * (r - axis * r.dot(&axis)).norm_squared()
                    })
                    .sum()
            })
            .collect()
    }

    /// Each joint's acceleration limit, rad/s²: its effort limit over [`Self::axis_inertias`]
    /// (gravity ignored), and at most [`MAX_ACCELERATION`] (the point masses of the wrist sit
    /// almost on its axes). The model gives no acceleration limits; this is the bound the servos'
    /// effort limit sets.
    pub fn acceleration_limits(&self, q: &[f64]) -> Vec<f64> {
        self.axis_inertias(q)
            .iter()
            .zip(&self.joints)
            .map(|(inertia, joint)| (joint.effort / inertia.max(1e-9)).min(MAX_ACCELERATION))
            .collect()
    }

    /// `q` moved onto the servos' step grids (`steps[i]` rad per step for joint `i`; 0 leaves the
    /// joint continuous), choosing the steps of all joints together so that the tool point
    /// moves least, measured as `eᵀ·metric·e` for the tool's displacement `e` (to first order,
    /// through the Jacobian).
    ///
    /// A servo rounds its goal to its own grid anyway; rounding each joint on its own leaves the
    /// tool up to a few tenths of a millimetre off (one step of a shoulder joint moves the hand
    /// that much). A redundant arm can do better: a wrist step moves the hand far less, so a
    /// combination of steps lands much closer. The search: the best of "below or above" for
    /// every joint (all combinations), then single-joint moves of ±1 or ±2 steps and two-joint
    /// moves of ±1 step each while they help, each joint staying within [`MAX_SNAP_STEPS`] of
    /// `q`. Always inside the joint limits; no allocation beyond the result.
    pub fn snap_to_steps(
        &self,
        q: &[f64],
        tool: &Vector3<f64>,
        steps: &[f64],
        metric: &Matrix3<f64>,
    ) -> Vec<f64> {
        let n = self.dof().min(q.len()).min(MAX_SNAP_JOINTS);
        let jacobian = self.jacobian(q, tool);
        let step_of = |i: usize| {
            let step = steps.get(i).copied().unwrap_or(0.0);
            (step > 0.0 && step.is_finite()).then_some(step)
        };
        // Joint i's grid index k gives the angle k·step; `base[i]` is the index just below q.
        let mut base = [0i64; MAX_SNAP_JOINTS];
        let mut offset = [0i64; MAX_SNAP_JOINTS];
        let mut column = [Vector3::zeros(); MAX_SNAP_JOINTS];
        let mut stepped = [false; MAX_SNAP_JOINTS];
        for i in 0..n {
            if let Some(step) = step_of(i) {
                base[i] = (q[i] / step).floor() as i64;
                column[i] = jacobian.column(i).into_owned();
                stepped[i] = true;
            }
        }
        let angle = |i: usize, k: i64| -> Option<f64> {
            let step = step_of(i)?;
            let a = k as f64 * step;
            let joint = &self.joints[i];
            (a >= joint.lower && a <= joint.upper && (a - q[i]).abs() <= MAX_SNAP_STEPS * step)
                .then_some(a)
        };
        let displacement = |offset: &[i64; MAX_SNAP_JOINTS]| -> Option<Vector3<f64>> {
            let mut e = Vector3::zeros();
            for i in (0..n).filter(|&i| stepped[i]) {
                e += column[i] * (angle(i, base[i] + offset[i])? - q[i]);
            }
            Some(e)
        };
        let cost = |offset: &[i64; MAX_SNAP_JOINTS]| {
            displacement(offset).map_or(f64::INFINITY, |e| e.dot(&(metric * e)))
        };
        // Below or above, every combination.
        let free: Vec<usize> = (0..n).filter(|&i| stepped[i]).collect();
        let mut best = f64::INFINITY;
        for mask in 0..(1usize << free.len()) {
            let mut candidate = [0i64; MAX_SNAP_JOINTS];
            for (bit, &i) in free.iter().enumerate() {
                candidate[i] = ((mask >> bit) & 1) as i64;
            }
            let c = cost(&candidate);
            if c < best {
                best = c;
                offset = candidate;
            }
        }
        // Then local moves while they help.
        loop {
            let mut improved = None;
            let mut try_move = |moves: &[(usize, i64)], best: &mut f64| {
                let mut candidate = offset;
                for &(i, d) in moves {
                    candidate[i] += d;
                }
                let c = cost(&candidate);
                if c < *best {
                    *best = c;
                    improved = Some(candidate);
                }
            };
            for &i in &free {
                for d in [-2, -1, 1, 2] {
                    try_move(&[(i, d)], &mut best);
                }
            }
            for (a, &i) in free.iter().enumerate() {
                for &j in &free[a + 1..] {
                    for (di, dj) in [(-1, -1), (-1, 1), (1, -1), (1, 1)] {
                        try_move(&[(i, di), (j, dj)], &mut best);
                    }
                }
            }
            match improved {
                Some(candidate) => offset = candidate,
                None => break,
            }
        }
        let mut snapped = q.to_vec();
        for &i in &free {
            // A joint with no grid point in reach (a limit between) keeps its own angle.
            snapped[i] =
                angle(i, base[i] + offset[i]).unwrap_or_else(|| self.joints[i].clamp(q[i]));
        }
        snapped
    }

    /// Joint angles that put the tool point at `target`, starting from `start` and pulled toward
    /// `posture` in the null space of the task. Always inside the joint limits.
    pub fn ik(
        &self,
        target: &Vector3<f64>,
        tool: &Vector3<f64>,
        start: &[f64],
        posture: &[f64],
        options: &IkOptions,
    ) -> IkSolution {
        let n = self.dof();
        let mut q = start.to_vec();
        self.clamp(&mut q);
        for iteration in 0..options.max_iterations {
            let position = self.tool_position(&q, tool);
            let e = target - position;
            let error = e.norm();
            let on_target = error <= options.tolerance_m;
            if on_target && iteration >= options.posture_steps_on_target {
                return IkSolution {
                    q,
                    error_m: error,
                    iterations: iteration,
                    converged: true,
                };
            }
            let full = self.jacobian(&q, tool);
            // Task step, limited in size so that a far target is approached steadily.
            let step = e * (options.max_step_m / error.max(options.max_step_m));
            let pull = DVector::from_iterator(
                n,
                q.iter()
                    .zip(posture)
                    .map(|(q, p)| options.posture_gain * (p - q)),
            );
            // Joints held at a limit the step would push them past are locked (their column
            // removed) and the step recomputed, so that the others do the work: clamping the
            // step afterwards instead would stall the arm against its limits.
            let mut locked = vec![false; n];
            let mut delta = DVector::zeros(n);

            for _ in 0..=n {
                let mut j = full.clone();
                for (i, &lock) in locked.iter().enumerate() {
                    if lock {
                        j.column_mut(i).fill(0.0);
                    }
                }
                let jt = j.transpose();
                let damping = options.damping * options.damping;
                let Some(inverse) =
                    (&j * &jt + nalgebra::Matrix3::identity() * damping).try_inverse()
                else {
                    break;
                };
                let task: DVector<f64> = &jt * inverse * step;
                // The posture pull acts in the task's null space (exact pseudo-inverse: the damped
                // one would leak it into the tool's position), on unlocked joints only.
                let mut free_pull = pull.clone();
                for (i, &lock) in locked.iter().enumerate() {
                    if lock {
                        free_pull[i] = 0.0;
                    }
                }
                delta = match (&j * &jt).try_inverse() {
                    Some(exact) => {
                        task + (DMatrix::<f64>::identity(n, n) - &jt * exact * &j) * free_pull
                    }
                    None => task,
                };
                let mut changed = false;
                for (i, joint) in self.joints.iter().enumerate() {
                    let next = q[i] + delta[i];
                    if !locked[i] && (next < joint.lower || next > joint.upper) {
                        locked[i] = true;
                        changed = true;
                    }
                }
                if !changed {
                    break;
                }
            }
            for (i, joint) in self.joints.iter().enumerate() {
                q[i] = joint.clamp(q[i] + delta[i]);
            }
        }
        // Out of iterations: on target (the posture still settling) counts as converged.
        let error = (target - self.tool_position(&q, tool)).norm();
        IkSolution {
            q,
            error_m: error,
            iterations: options.max_iterations,
            converged: error <= options.tolerance_m,
        }
    }
}

/// Settings of [`RobotModel::ik`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    /// Converged when the tool is this close to the target, m.
    pub tolerance_m: f64,
    pub max_iterations: usize,
    /// Damping λ of the least-squares step, m (keeps steps finite near singularities).
    pub damping: f64,
    /// The largest Cartesian step per iteration, m.
    pub max_step_m: f64,
    /// How strongly the posture term pulls, per iteration (0–1).
    pub posture_gain: f64,
    /// Iterations each call makes at least, even when the tool is already on target, so that
    /// the posture term keeps pulling (0: return at once when on target). Called once per
    /// sample, as the planner does, a still target then relaxes the arm toward the one posture
    /// closest to `posture` by a factor (1 − `posture_gain`) per sample (at 200 Hz and 0.1:
    /// a 48 ms time constant), so that it stands the same way at a held note (the same servo
    /// steps, the same sag) however it arrived, and a calibration measured one way holds when
    /// a score arrives another. While the target moves, the task needs these iterations anyway,
    /// so fast passages are as before.
    pub posture_steps_on_target: usize,
}

impl Default for IkOptions {
    fn default() -> IkOptions {
        IkOptions {
            tolerance_m: 1e-5,
            max_iterations: 500,
            damping: 0.01,
            max_step_m: 0.02,
            posture_gain: 0.1,
            posture_steps_on_target: 1,
        }
    }
}

/// The result of [`RobotModel::ik`].
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// Inside the joint limits.
    pub q: Vec<f64>,
    /// Distance from the target, m.
    pub error_m: f64,
    pub iterations: usize,
    pub converged: bool,
}

/// How far from its target a solution may stop and still count as reaching it, m: a tenth of a
/// millimetre, well inside what a finger press notices.
pub const REACH_TOLERANCE_M: f64 = 1e-4;

impl IkSolution {
    /// Whether the tool got to the target: converged, or within [`REACH_TOLERANCE_M`].
    pub fn reached(&self) -> bool {
        self.converged || self.error_m <= REACH_TOLERANCE_M
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn arm() -> RobotModel {
        RobotModel::sciurus17_left_arm()
    }

    #[test]
    fn forward_kinematics_matches_hand_computed_poses() {
        let arm = arm();
        // Zero pose: the arm straight out along +y: joint 1 at (0.08083, 0.0965, 0.2885) plus
        // 0.064 + 0.065 + 0.185 + 0.121 + 0.129 + 0.0191 = 0.5831 m along y.
        let zero = arm.fk(&[0.0; 7]).translation.vector;
        assert!(
            (zero - Vector3::new(0.08083, 0.6796, 0.2885)).norm() < 1e-9,
            "{zero}"
        );
        // The init pose, by hand from the table (see the model file's derived values).
        let init = arm.fk(&arm.init_pose);
        let p = init.translation.vector;
        assert!(
            (p - Vector3::new(0.19300, 0.16050, 0.25183)).norm() < 5e-5,
            "{p}"
        );
        let r = init.rotation.to_rotation_matrix();
        let expected = [
            [0.8070, 0.5906, 0.0],
            [0.0, 0.0, 1.0],
            [0.5906, -0.8070, 0.0],
        ];
        for (i, row) in expected.iter().enumerate() {
            for (j, value) in row.iter().enumerate() {
                assert!(
                    (r[(i, j)] - value).abs() < 5e-4,
                    "R[{i}][{j}] = {}",
                    r[(i, j)]
                );
            }
        }
    }

    #[test]
    fn joint_one_alone_rotates_about_y() {
        // With only joint 1 at +90°, the straight arm (along +y, on joint 1's axis) stays put.
        let arm = arm();
        let mut q = [0.0; 7];
        q[0] = std::f64::consts::FRAC_PI_2;
        let p = arm.fk(&q).translation.vector;
        assert!((p - Vector3::new(0.08083, 0.6796, 0.2885)).norm() < 1e-9);
        // Joint 2 at 90° about −x swings the arm from +y down to −z.
        let mut q = [0.0; 7];
        q[1] = std::f64::consts::FRAC_PI_2;
        let p = arm.fk(&q).translation.vector;
        let reach = 0.5831 - 0.064;
        assert!(
            (p - Vector3::new(0.08083, 0.0965 + 0.064, 0.2885 - reach)).norm() < 1e-9,
            "{p}"
        );
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let arm = arm();
        let tool = Vector3::new(0.0, 0.05, 0.0);
        let q = [0.1, 0.8, -0.2, -1.5, 0.3, 1.2, 0.1];
        let j = arm.jacobian(&q, &tool);
        let h = 1e-7;
        for i in 0..7 {
            let mut qp = q;
            qp[i] += h;
            let mut qm = q;
            qm[i] -= h;
            let d = (arm.tool_position(&qp, &tool) - arm.tool_position(&qm, &tool)) / (2.0 * h);
            assert!(
                (d - j.column(i)).norm() < 1e-6,
                "column {i}: {d} vs {}",
                j.column(i)
            );
        }
    }

    /// A stem 150 mm long in front of the robot, within easy reach of the left hand.
    fn stem_points() -> Vec<Vector3<f64>> {
        let a = Vector3::new(0.30, 0.12, 0.20);
        let b = Vector3::new(0.30, 0.27, 0.20);
        (0..=30).map(|i| a + (b - a) * (i as f64 / 30.0)).collect()
    }

    #[test]
    fn ik_reaches_every_point_of_a_stem_within_a_tenth_of_a_millimetre() {
        let arm = arm();
        let tool = Vector3::zeros();
        let mut q = arm.init_pose.clone();
        for target in stem_points() {
            let solution = arm.ik(&target, &tool, &q, &arm.init_pose, &IkOptions::default());
            let reached = arm.tool_position(&solution.q, &tool);
            assert!(
                (reached - target).norm() < 1e-4,
                "{target}: off by {} m",
                (reached - target).norm()
            );
            assert!(solution.converged);
            q = solution.q;
        }
    }

    #[test]
    fn a_held_target_relaxes_to_the_same_posture_whatever_the_path_that_led_there() {
        let arm = arm();
        let tool = Vector3::zeros();
        let points = stem_points();
        let target = points[15];
        // Walk up the stem to the middle point, or down to it from the far end, then hold it
        // for `hold` samples (one IK call each, as the planner makes).
        let arrive = |options: &IkOptions, up: bool, hold: usize| {
            let mut q = arm.init_pose.clone();
            let path: Vec<&Vector3<f64>> = if up {
                points[..15].iter().collect()
            } else {
                points[16..].iter().rev().collect()
            };
            for p in path {
                q = arm.ik(p, &tool, &q, &arm.init_pose, options).q;
            }
            for _ in 0..hold {
                q = arm.ik(&target, &tool, &q, &arm.init_pose, options).q;
            }
            q
        };
        let apart = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        let options = IkOptions::default();
        let on_arrival = apart(&arrive(&options, true, 1), &arrive(&options, false, 1));
        // After a 0.5 s hold at 200 Hz the two ways agree far below one Dynamixel step
        // (2π/4096 = 1.5e-3 rad).
        let held = apart(&arrive(&options, true, 100), &arrive(&options, false, 100));
        assert!(
            held < 1e-5,
            "after the hold the two ways differ by {held:e} rad"
        );
        assert!(on_arrival > 20.0 * held, "{on_arrival:e} vs {held:e}");
        // Without the pull on target the posture never relaxes (so this test can fail).
        let frozen = IkOptions {
            posture_steps_on_target: 0,
            ..IkOptions::default()
        };
        let still = apart(&arrive(&frozen, true, 100), &arrive(&frozen, false, 100));
        assert!(still > 1e-4, "{still:e}");
    }

    #[test]
    fn snapping_to_servo_steps_lands_the_tool_far_closer_than_rounding_each_joint() {
        let arm = arm();
        let tool = Vector3::zeros();
        let step = std::f64::consts::TAU / 4096.0;
        let steps = vec![step; arm.dof()];
        let points = stem_points();
        // What matters is the error along the stem (the pitch); across it, a little.
        let along = (points[1] - points[0]).normalize();
        let metric = along * along.transpose() + Matrix3::identity() * 1e-3;
        let (mut snapped_worst, mut rounded_sum, mut snapped_sum) = (0.0f64, 0.0, 0.0);
        let mut q = arm.init_pose.clone();
        for target in points {
            q = arm
                .ik(&target, &tool, &q, &arm.init_pose, &IkOptions::default())
                .q;
            let snapped = arm.snap_to_steps(&q, &tool, &steps, &metric);
            for ((s, q), joint) in snapped.iter().zip(&q).zip(&arm.joints) {
                let k = s / step;
                assert!(
                    (k - k.round()).abs() < 1e-9,
                    "{} = {s} is off the grid",
                    joint.name
                );
                assert!(
                    (s - q).abs() <= MAX_SNAP_STEPS * step,
                    "{}: moved too far",
                    joint.name
                );
                assert!(*s >= joint.lower && *s <= joint.upper);
            }
            let rounded: Vec<f64> = q.iter().map(|q| (q / step).round() * step).collect();
            let along_off = |qq: &[f64]| (arm.tool_position(qq, &tool) - target).dot(&along).abs();
            let off = (arm.tool_position(&snapped, &tool) - target).norm();
            assert!(off < 5e-4, "{off:e}");
            snapped_worst = snapped_worst.max(along_off(&snapped));
            snapped_sum += along_off(&snapped);
            rounded_sum += along_off(&rounded);
        }
        // Rounding each joint leaves the hand a tenth of a millimetre off along the stem on
        // average; choosing the steps together, a hundredth or so.
        assert!(snapped_worst < 2e-5, "{snapped_worst:e}");
        assert!(
            snapped_sum * 20.0 < rounded_sum,
            "{snapped_sum:e} vs {rounded_sum:e}"
        );
    }

    #[test]
    fn the_shipped_model_rejects_nothing_and_a_broken_one_is_refused() {
        let broken =
            SCIURUS17_LEFT_ARM_TOML.replacen("axis = [0.0, 1.0, 0.0]", "axis = [0.0, 0.0, 0.0]", 1);
        let err = RobotModel::from_toml(&broken).unwrap_err();
        assert!(err.to_string().contains("l_arm_joint1"), "{err}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Whatever it is asked — reachable or not — IK answers inside the joint limits.
        #[test]
        fn ik_never_leaves_the_joint_limits(
            x in -0.8f64..0.8, y in -0.8f64..0.8, z in -0.6f64..0.9,
            start in proptest::collection::vec(-3.5f64..3.5, 7),
        ) {
            let arm = arm();
            let options = IkOptions { max_iterations: 60, ..IkOptions::default() };
            let solution = arm.ik(&Vector3::new(x, y, z), &Vector3::zeros(), &start, &arm.init_pose, &options);
            for (q, joint) in solution.q.iter().zip(&arm.joints) {
                prop_assert!(*q >= joint.lower && *q <= joint.upper, "{} = {q}", joint.name);
            }
        }
    }
}
