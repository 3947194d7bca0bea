//! The robot arm: its model (joints, limits, servos, masses) and its kinematics — forward
//! kinematics, the Jacobian, and damped-least-squares inverse kinematics with a posture term.
//!
//! A model is a serial chain from the arm's base frame to its tip: each movable joint's frame
//! is its parent's frame moved by the joint's `origin` (a translation and a rotation, URDF's
//! xyz + rpy with R = Rz(yaw)·Ry(pitch)·Rx(roll)), then by the joint's motion — a rotation
//! about `axis` by q for revolute and continuous joints, a translation along `axis` by q for
//! prismatic ones. Fixed joints are folded into the next movable joint's `origin`, or into
//! [`RobotModel::tip_offset`] after the last one. Positions are in the base frame, in metres.
//!
//! Models come from:
//! * a robot-model TOML ([`RobotModel::from_toml`], `rigs/robots/sciurus17_left_arm.toml` and
//!   `sciurus17_right_arm.toml`, numbers transcribed from RT Corporation's public Sciurus17
//!   description, non-commercial licence; the files keep their attribution);
//! * a URDF ([`RobotModel::from_urdf`], the chain between two links; see [`urdf`]);
//! * a rig's `[robot]` table ([`RobotSpec`]), which names one of those and adds the tool (the
//!   fingertip's offset from the tip), a rest pose and the servos' data.
//!
//! [`servo`] holds what the simulator knows of each servo model (ROBOTIS' datasheet numbers
//! and the study's identified joint models).
//!
//! Invariant: [`RobotModel::ik`] only ever returns joint angles inside the joint limits, whether
//! or not it reached the target.

pub mod servo;
mod spec;
pub mod urdf;

pub use spec::{Arm, JointServo, RobotSpec, ToolSpec};

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Matrix3xX, Point3, Translation3, Unit, UnitQuaternion,
    Vector3,
};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The Sciurus17 left arm's model file, compiled in.
pub const SCIURUS17_LEFT_ARM_TOML: &str =
    include_str!("../../../rigs/robots/sciurus17_left_arm.toml");
/// The Sciurus17 right arm's model file, compiled in.
pub const SCIURUS17_RIGHT_ARM_TOML: &str =
    include_str!("../../../rigs/robots/sciurus17_right_arm.toml");

/// The built-in models a rig's `[robot] model = "…"` may name.
pub const BUILTIN_MODELS: [&str; 2] = ["sciurus17_left_arm", "sciurus17_right_arm"];

/// The most joints [`RobotModel::snap_to_steps`] puts on their grids (the rest keep their angles).
pub const MAX_SNAP_JOINTS: usize = 12;
/// How far [`RobotModel::snap_to_steps`] may move a joint from its angle, in steps.
pub const MAX_SNAP_STEPS: f64 = 3.0;

/// The highest acceleration limit [`RobotModel::acceleration_limits`] gives, rad/s² (m/s² for
/// a prismatic joint).
pub const MAX_ACCELERATION: f64 = 1000.0;

/// What a joint does with its coordinate q.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    /// A rotation by q rad about the axis, within `lower..=upper`.
    #[default]
    Revolute,
    /// A rotation about the axis with no limits: `lower` = −∞, `upper` = +∞ (clamping leaves
    /// q alone, IK never locks it, the servo grid has no end). A continuous joint with no
    /// `<limit>` in its URDF has no velocity or effort limit either (both +∞; its acceleration
    /// limit is then [`MAX_ACCELERATION`]).
    Continuous,
    /// A translation by q m along the axis; its Jacobian column is the axis, its "inertia" the
    /// mass it moves, its limits in m, m/s and N.
    Prismatic,
}

/// One movable joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    /// The joint's frame at q = 0 in its parent's frame (the previous joint's, or the base's):
    /// xyz and rpy, with the fixed joints before it folded in. m.
    pub origin: Isometry3<f64>,
    /// In the joint's own frame.
    pub axis: Unit<Vector3<f64>>,
    /// Limits, rad (m for prismatic); ±∞ for continuous joints.
    pub lower: f64,
    pub upper: f64,
    /// Velocity limit, rad/s (m/s); effort limit, N·m (N).
    pub velocity: f64,
    pub effort: f64,
    /// The servo on the joint (a URDF has none: 0, "", 2048, 2048 until the rig says).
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

    /// The joint's frame for coordinate `q`, given its parent's frame.
    ///
    /// A pure-translation origin takes the same arithmetic as before rotations were allowed
    /// (`parent · translation · rotation`), so that a model without rpy gives bit for bit the
    /// same poses.
    pub fn frame(&self, parent: Isometry3<f64>, q: f64) -> Isometry3<f64> {
        let placed = if self.origin.rotation == UnitQuaternion::identity() {
            parent * self.origin.translation
        } else {
            parent * self.origin
        };
        match self.kind {
            JointKind::Revolute | JointKind::Continuous => {
                placed * UnitQuaternion::from_axis_angle(&self.axis, q)
            }
            JointKind::Prismatic => placed * Translation3::from(self.axis.into_inner() * q),
        }
    }
}

/// Mass, centre of mass and rotational inertia of the rigid body each joint moves on its own
/// (its child link, with everything fixed to it), in that joint's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkMass {
    pub name: String,
    /// kg.
    pub mass: f64,
    /// The centre of mass in the link's frame, m.
    pub com: Vector3<f64>,
    /// The inertia tensor about the centre of mass, in the link frame's axes, kg·m² (the
    /// source's tensor in its inertial frame, rotated by that frame's rpy: R I Rᵀ).
    pub inertia: Matrix3<f64>,
}

/// What [`RobotModel::axis_inertias`] counts of each link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinkInertia {
    /// Each link as a point mass at its centre of mass (the default, and what the planner's
    /// acceleration limits and the simulator's rigid mechanics have always used).
    #[default]
    PointMasses,
    /// Point masses plus each link's own rotational inertia about the axis (parallel-axis
    /// theorem: m·|r⊥|² + aᵀ R I Rᵀ a).
    Full,
}

/// A serial arm.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    pub name: String,
    /// The movable joints, base to tip.
    pub joints: Vec<Joint>,
    /// The bodies the joints move, in chain order: link i after joint i (as many as the source
    /// gives; a TOML may list more, which are ignored, or fewer, which weigh nothing).
    pub links: Vec<LinkMass>,
    /// The rest pose the arm starts from and the IK's posture term pulls toward.
    pub init_pose: Vec<f64>,
    /// The tip link's frame in the last joint's frame (the fixed joints after the last movable
    /// one); identity for a TOML model.
    pub tip_offset: Isometry3<f64>,
    /// What [`Self::axis_inertias`] counts (default: point masses).
    pub link_inertia: LinkInertia,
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

#[derive(Deserialize, Default, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum RawKind {
    #[default]
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

#[derive(Deserialize)]
struct RawJoint {
    name: String,
    #[serde(rename = "type", default)]
    kind: RawKind,
    origin_xyz: [f64; 3],
    #[serde(default)]
    origin_rpy: [f64; 3],
    axis: [f64; 3],
    lower: Option<f64>,
    upper: Option<f64>,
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
    #[serde(default)]
    com_rpy: [f64; 3],
    #[serde(default)]
    inertia: RawInertia,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawInertia {
    #[serde(default)]
    ixx: f64,
    #[serde(default)]
    ixy: f64,
    #[serde(default)]
    ixz: f64,
    #[serde(default)]
    iyy: f64,
    #[serde(default)]
    iyz: f64,
    #[serde(default)]
    izz: f64,
}

#[derive(Deserialize)]
struct RawPoses {
    init: Vec<f64>,
}

/// Why a robot model or a rig's `[robot]` table cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    /// A model TOML that does not parse, or does not add up.
    #[error("robot model: {0}")]
    Format(String),
    #[error("robot model: joint {joint}: {problem}")]
    Joint { joint: String, problem: String },
    /// Malformed XML or URDF (urdf-rs's message).
    #[error("URDF: {0}")]
    Urdf(String),
    /// A link the URDF does not define: `role` says which (`base_link`, `tip_link`, or the
    /// parent of a joint).
    #[error("URDF: there is no link named {link} ({role})")]
    MissingLink { link: String, role: String },
    #[error("URDF: no path from base_link {base} to tip_link {tip}: {reason}")]
    NoPath {
        base: String,
        tip: String,
        reason: String,
    },
    #[error(
        "URDF: joint {joint} (parent of link {link}) is a {kind} joint, which a serial arm's chain cannot hold: only revolute, continuous, prismatic and fixed joints are supported"
    )]
    UnsupportedJoint {
        joint: String,
        link: String,
        kind: String,
    },
    #[error(
        "URDF: joint {joint} (parent of link {link}) is a {kind} joint without <limit>: give it <limit lower=… upper=… velocity=… effort=…/>"
    )]
    MissingLimit {
        joint: String,
        link: String,
        kind: String,
    },
    #[error(
        "URDF: joint {joint} (parent of link {link}) mimics joint {mimicked}: mimic joints on the chain between base_link and tip_link are not supported (every joint of the arm is driven on its own)"
    )]
    Mimic {
        joint: String,
        link: String,
        mimicked: String,
    },
    /// `[robot]` names a model that is neither built in nor a path.
    #[error(
        "[robot] model = \"{name}\" is not a built-in model ({}) nor a path to a model file (….toml)",
        BUILTIN_MODELS.join(", ")
    )]
    UnknownModel { name: String },
    /// `[robot]` as a whole does not make sense.
    #[error("[robot]: {0}")]
    Spec(String),
    /// `[robot.joints.<name>]` for a joint the arm lacks.
    #[error("[robot.joints.{joint}]: the arm has no joint named {joint} (its joints: {joints})")]
    UnknownJoint { joint: String, joints: String },
    /// A file `[robot]` names cannot be read.
    #[error("cannot read the robot file {}{}: {message}", path.display(), relative_note(rig_dir))]
    Read {
        path: PathBuf,
        /// The rig's folder the path was taken relative to (None: the current directory).
        rig_dir: Option<PathBuf>,
        message: String,
    },
    /// An error in a file `[robot]` names.
    #[error("{}: {error}", path.display())]
    InFile {
        path: PathBuf,
        error: Box<RobotError>,
    },
}

fn relative_note(rig_dir: &Option<PathBuf>) -> String {
    match rig_dir {
        Some(dir) => format!(
            " (paths in [robot] are relative to the rig's folder, {})",
            dir.display()
        ),
        None => " (paths in [robot] are relative to the rig's folder; this rig has none, so to the current directory)".into(),
    }
}

/// The isometry of URDF's `xyz` and `rpy` (R = Rz(yaw)·Ry(pitch)·Rx(roll)); zero rpy gives the
/// identity rotation exactly.
pub fn isometry_from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(Vector3::from(xyz)),
        rotation_from_rpy(rpy),
    )
}

/// URDF's rpy as a rotation, R = Rz(yaw)·Ry(pitch)·Rx(roll); exactly the identity for zeros.
pub fn rotation_from_rpy(rpy: [f64; 3]) -> UnitQuaternion<f64> {
    if rpy == [0.0; 3] {
        UnitQuaternion::identity()
    } else {
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2])
    }
}

/// A symmetric inertia tensor from its six entries.
pub fn inertia_matrix(ixx: f64, ixy: f64, ixz: f64, iyy: f64, iyz: f64, izz: f64) -> Matrix3<f64> {
    Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz)
}

/// `inertia` (in a frame rotated by `rotation` from the link frame) in the link frame's axes.
pub(crate) fn rotate_inertia(
    rotation: &UnitQuaternion<f64>,
    inertia: &Matrix3<f64>,
) -> Matrix3<f64> {
    if *rotation == UnitQuaternion::identity() {
        return *inertia;
    }
    let r = rotation.to_rotation_matrix().into_inner();
    r * inertia * r.transpose()
}

impl RobotModel {
    /// The Sciurus17 left arm.
    pub fn sciurus17_left_arm() -> RobotModel {
        RobotModel::from_toml(SCIURUS17_LEFT_ARM_TOML)
            .expect("the shipped robot model is valid (tested)")
    }

    /// The Sciurus17 right arm (the left arm's mirror image about the body's x–z plane).
    pub fn sciurus17_right_arm() -> RobotModel {
        RobotModel::from_toml(SCIURUS17_RIGHT_ARM_TOML)
            .expect("the shipped robot model is valid (tested)")
    }

    /// A built-in model by name ([`BUILTIN_MODELS`]).
    pub fn builtin(name: &str) -> Option<RobotModel> {
        match name {
            "sciurus17_left_arm" => Some(RobotModel::sciurus17_left_arm()),
            "sciurus17_right_arm" => Some(RobotModel::sciurus17_right_arm()),
            _ => None,
        }
    }

    /// Reads a robot-model TOML (the format of `rigs/robots/sciurus17_left_arm.toml`): its
    /// `[[joints]]` in chain order (`type` revolute — the default —, continuous or prismatic;
    /// `origin_xyz`, `origin_rpy`, `axis`, `lower`/`upper` (optional for continuous joints),
    /// `velocity`, `effort`, the servo's `servo_id`, `servo_model`, `center_tick`,
    /// `home_tick`), `[[links]]` (`mass`, `com_xyz`, optional `com_rpy` and `inertia`) and
    /// `[poses] init`.
    pub fn from_toml(text: &str) -> Result<RobotModel, RobotError> {
        let raw: RawModel =
            toml::from_str(text).map_err(|e| RobotError::Format(e.message().trim().to_string()))?;
        let mut joints = Vec::with_capacity(raw.joints.len());
        for j in raw.joints {
            let bad = |problem: &str| RobotError::Joint {
                joint: j.name.clone(),
                problem: problem.to_string(),
            };
            let kind = match j.kind {
                RawKind::Revolute => JointKind::Revolute,
                RawKind::Continuous => JointKind::Continuous,
                RawKind::Prismatic => JointKind::Prismatic,
                RawKind::Fixed => {
                    return Err(bad(
                        "type = \"fixed\" is not supported in a model TOML: fold the fixed frame into the next joint's origin_xyz/origin_rpy, or describe the arm as a URDF",
                    ));
                }
            };
            if j.origin_xyz
                .iter()
                .chain(&j.origin_rpy)
                .any(|v| !v.is_finite())
            {
                return Err(bad("origin_xyz and origin_rpy must be finite numbers"));
            }
            let axis = Vector3::from(j.axis);
            let Some(axis) = Unit::try_new(axis, 1e-9) else {
                return Err(bad("axis is zero"));
            };
            let (lower, upper) = match (kind, j.lower, j.upper) {
                (JointKind::Continuous, lower, upper) => (
                    lower.unwrap_or(f64::NEG_INFINITY),
                    upper.unwrap_or(f64::INFINITY),
                ),
                (_, Some(lower), Some(upper)) => (lower, upper),
                _ => {
                    return Err(bad(
                        "lower and upper are required (only a continuous joint may leave them out)",
                    ));
                }
            };
            if lower.is_nan() || upper.is_nan() || lower > upper {
                return Err(bad("the limits are not numbers, or lower is above upper"));
            }
            joints.push(Joint {
                name: j.name,
                kind,
                origin: isometry_from_xyz_rpy(j.origin_xyz, j.origin_rpy),
                axis,
                lower,
                upper,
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
            .map(|l| {
                let i = &l.inertia;
                let inertia = inertia_matrix(i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz);
                LinkMass {
                    name: l.name,
                    mass: l.mass,
                    com: Vector3::from(l.com_xyz),
                    inertia: rotate_inertia(&rotation_from_rpy(l.com_rpy), &inertia),
                }
            })
            .collect();
        Ok(RobotModel {
            name: raw.robot.name,
            joints,
            links,
            init_pose: raw.poses.init,
            tip_offset: Isometry3::identity(),
            link_inertia: LinkInertia::PointMasses,
        })
    }

    /// Reads the chain from `base_link` to `tip_link` of a URDF (see [`urdf`] for what is
    /// taken and what is refused). The caller adds the file's path to an error.
    pub fn from_urdf(
        text: &str,
        base_link: &str,
        tip_link: &str,
    ) -> Result<RobotModel, RobotError> {
        urdf::read(text, base_link, tip_link)
    }

    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The joints' names, comma-separated (for messages).
    pub fn joint_names(&self) -> String {
        self.joints
            .iter()
            .map(|j| j.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// `q` moved into every joint's limits.
    pub fn clamp(&self, q: &mut [f64]) {
        for (q, joint) in q.iter_mut().zip(&self.joints) {
            *q = joint.clamp(*q);
        }
    }

    /// The frame of every joint after its motion (frame i is link i's frame), in the base frame.
    pub fn frames(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut frame = Isometry3::identity();
        self.joints
            .iter()
            .zip(q)
            .map(|(joint, &q)| {
                frame = joint.frame(frame, q);
                frame
            })
            .collect()
    }

    /// The tip frame, given the last joint's frame.
    fn tip_of(&self, last: Isometry3<f64>) -> Isometry3<f64> {
        if self.tip_offset == Isometry3::identity() {
            last
        } else {
            last * self.tip_offset
        }
    }

    /// The pose of the tip link for joint angles `q`.
    pub fn fk(&self, q: &[f64]) -> Isometry3<f64> {
        self.tip_of(
            self.frames(q)
                .last()
                .copied()
                .unwrap_or_else(Isometry3::identity),
        )
    }

    /// Where a point fixed in the tip frame (`tool`, m) is for joint angles `q`.
    pub fn tool_position(&self, q: &[f64], tool: &Vector3<f64>) -> Vector3<f64> {
        (self.fk(q) * Point3::from(*tool)).coords
    }

    /// The positional Jacobian (3 × dof) of the tool point: column i is axis_i × (p − o_i) for
    /// a revolute or continuous joint, axis_i for a prismatic one (axes in the base frame).
    pub fn jacobian(&self, q: &[f64], tool: &Vector3<f64>) -> Matrix3xX<f64> {
        let frames = self.frames(q);
        let tip = frames.last().map_or(Vector3::zeros(), |f| {
            (self.tip_of(*f) * Point3::from(*tool)).coords
        });
        let mut jacobian = Matrix3xX::zeros(self.dof());
        for (i, (frame, joint)) in frames.iter().zip(&self.joints).enumerate() {
            let axis = frame.rotation * joint.axis.into_inner();
            match joint.kind {
                JointKind::Prismatic => jacobian.set_column(i, &axis),
                JointKind::Revolute | JointKind::Continuous => {
                    let origin = frame.translation.vector;
                    jacobian.set_column(i, &axis.cross(&(tip - origin)));
                }
            }
        }
        jacobian
    }

    /// Each joint's moment of inertia about its axis at joint angles `q`, kg·m²: the links it
    /// moves, as [`Self::link_inertia`] says (point masses at their centres of mass by
    /// default). A prismatic joint's is the mass it moves, kg.
    pub fn axis_inertias(&self, q: &[f64]) -> Vec<f64> {
        self.axis_inertias_with(q, self.link_inertia)
    }

    /// [`Self::axis_inertias`] counting the links as `inertia` says.
    pub fn axis_inertias_with(&self, q: &[f64], inertia: LinkInertia) -> Vec<f64> {
        let frames = self.frames(q);
        let masses: Vec<(f64, Vector3<f64>, &LinkMass, &Isometry3<f64>)> = self
            .links
            .iter()
            .take(self.dof())
            .zip(&frames)
            .map(|(link, frame)| {
                (
                    link.mass,
                    (frame * Point3::from(link.com)).coords,
                    link,
                    frame,
                )
            })
            .collect();
        self.joints
            .iter()
            .enumerate()
            .map(|(j, joint)| {
                let moved = masses.get(j..).unwrap_or(&[]);
                if joint.kind == JointKind::Prismatic {
                    return moved.iter().map(|(m, ..)| m).sum();
                }
                let axis = frames[j].rotation * joint.axis.into_inner();
                let origin = frames[j].translation.vector;
                moved
                    .iter()
                    .map(|(m, p, link, frame)| {
                        let r = p - origin;
                        let point = m * (r - axis * r.dot(&axis)).norm_squared();
                        match inertia {
                            LinkInertia::PointMasses => point,
                            LinkInertia::Full => {
                                // aᵀ R I Rᵀ a with a in the link's own axes.
                                let a = frame.rotation.inverse_transform_vector(&axis);
                                point + a.dot(&(link.inertia * a))
                            }
                        }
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

    /// The generalised force gravity `g` (m/s², base frame) exerts on each joint at `q`, N·m
    /// (N for a prismatic joint): τ_j = Σ axis_j · ((p_k − o_j) × m_k g) over the links k the
    /// joint carries (Σ axis_j · m_k g for a prismatic joint).
    pub fn gravity_torques(&self, q: &[f64], g: &Vector3<f64>) -> Vec<f64> {
        let frames = self.frames(q);
        let coms: Vec<(f64, Vector3<f64>)> = self
            .links
            .iter()
            .zip(&frames)
            .map(|(l, f)| (l.mass, (f * Point3::from(l.com)).coords))
            .collect();
        (0..frames.len())
            .map(|j| {
                let axis = frames[j].rotation * self.joints[j].axis.into_inner();
                let origin = frames[j].translation.vector;
                let carried = coms.get(j..).unwrap_or(&[]);
                match self.joints[j].kind {
                    JointKind::Prismatic => carried.iter().map(|(m, _)| axis.dot(&(g * *m))).sum(),
                    JointKind::Revolute | JointKind::Continuous => carried
                        .iter()
                        .map(|(m, p)| axis.dot(&(p - origin).cross(&(g * *m))))
                        .sum(),
                }
            })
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

    /// The formulas before joint origins could rotate (translation · rotation per joint, point
    /// masses, the simulator's gravity): the Sciurus17's numbers must not change by a bit.
    #[test]
    fn the_sciurus17_kinematics_are_bit_for_bit_what_they_were() {
        let arm = arm();
        let old_frames = |q: &[f64]| -> Vec<Isometry3<f64>> {
            let mut frame = Isometry3::identity();
            arm.joints
                .iter()
                .zip(q)
                .map(|(joint, &angle)| {
                    frame = frame
                        * Translation3::from(joint.origin.translation.vector)
                        * UnitQuaternion::from_axis_angle(&joint.axis, angle);
                    frame
                })
                .collect()
        };
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let tool = Vector3::new(0.0, 0.05, 0.0);
        let g = Vector3::new(0.0, 0.0, -9.81);
        let mut seed = 0x2545_F491_4F6C_DD1Du64;
        for _ in 0..200 {
            let q: Vec<f64> = (0..7)
                .map(|_| {
                    seed ^= seed << 13;
                    seed ^= seed >> 7;
                    seed ^= seed << 17;
                    (seed >> 11) as f64 / (1u64 << 53) as f64 * 6.0 - 3.0
                })
                .collect();
            let old = old_frames(&q);
            for (a, b) in old.iter().zip(&arm.frames(&q)) {
                assert_eq!(
                    bits(a.translation.vector.as_slice()),
                    bits(b.translation.vector.as_slice())
                );
                assert_eq!(
                    bits(a.rotation.coords.as_slice()),
                    bits(b.rotation.coords.as_slice())
                );
            }
            let fk = arm.fk(&q);
            assert_eq!(
                bits(fk.translation.vector.as_slice()),
                bits(old[6].translation.vector.as_slice())
            );
            assert_eq!(
                bits(fk.rotation.coords.as_slice()),
                bits(old[6].rotation.coords.as_slice())
            );
            let tip = (old[6] * Point3::from(tool)).coords;
            let mut jacobian = Matrix3xX::zeros(7);
            let mut inertias = Vec::new();
            let mut gravity = Vec::new();
            for (j, (frame, joint)) in old.iter().zip(&arm.joints).enumerate() {
                let axis = frame.rotation * joint.axis.into_inner();
                let origin = frame.translation.vector;
                jacobian.set_column(j, &axis.cross(&(tip - origin)));
                let carried = arm.links[j..7]
                    .iter()
                    .zip(&old[j..])
                    .map(|(l, f)| (l.mass, (f * Point3::from(l.com)).coords));
                inertias.push(
                    carried
                        .clone()
                        .map(|(m, p)| {
                            let r = p - origin;
                            m * (r - axis * r.dot(&axis)).norm_squared()
                        })
                        .sum::<f64>(),
                );
                gravity.push(
                    carried
                        .map(|(m, p)| axis.dot(&(p - origin).cross(&(g * m))))
                        .sum::<f64>(),
                );
            }
            assert_eq!(
                bits(jacobian.as_slice()),
                bits(arm.jacobian(&q, &tool).as_slice())
            );
            assert_eq!(bits(&inertias), bits(&arm.axis_inertias(&q)));
            assert_eq!(bits(&gravity), bits(&arm.gravity_torques(&q, &g)));
        }
    }

    /// Counting the links' own rotational inertia only adds to each joint's inertia, so it
    /// lowers the acceleration limits of the joints below [`MAX_ACCELERATION`]: on the
    /// Sciurus17 at rest by 11 %, 12 %, 13 % and 4 % (joints 1–4). Point masses stay the default.
    #[test]
    fn the_full_inertia_count_is_behind_its_flag_and_only_adds() {
        let arm = arm();
        assert_eq!(arm.link_inertia, LinkInertia::PointMasses);
        let q = arm.init_pose.clone();
        let point = arm.axis_inertias_with(&q, LinkInertia::PointMasses);
        assert_eq!(arm.axis_inertias(&q), point);
        let full = arm.axis_inertias_with(&q, LinkInertia::Full);
        for (p, f) in point.iter().zip(&full) {
            assert!(f > p, "{f} vs {p}");
        }
        let mut full_arm = arm.clone();
        full_arm.link_inertia = LinkInertia::Full;
        let before = arm.acceleration_limits(&q);
        let after = full_arm.acceleration_limits(&q);
        let expected = [
            (142.31, 126.11),
            (169.51, 148.67),
            (886.83, 773.26),
            (160.91, 155.10),
            (1000.0, 1000.0),
            (1000.0, 1000.0),
            (1000.0, 1000.0),
        ];
        for ((b, a), (eb, ea)) in before.iter().zip(&after).zip(expected) {
            assert!((b - eb).abs() < 0.01 && (a - ea).abs() < 0.01, "{b} → {a}");
        }
    }

    #[test]
    fn the_right_arm_is_the_left_arm_s_mirror_image() {
        let (left, right) = (arm(), RobotModel::sciurus17_right_arm());
        assert_eq!(right.dof(), 7);
        assert_eq!(right.joints[0].name, "r_arm_joint1");
        assert_eq!(
            right.joints.iter().map(|j| j.servo_id).collect::<Vec<_>>(),
            [2, 3, 4, 5, 6, 7, 8]
        );
        let mirror = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
        // The file's derived values: zero pose and rest pose.
        let zero = right.fk(&[0.0; 7]).translation.vector;
        assert!(
            (zero - Vector3::new(0.08083, -0.6796, 0.2885)).norm() < 1e-9,
            "{zero}"
        );
        let rest = right.fk(&right.init_pose).translation.vector;
        assert!(
            (rest - Vector3::new(0.19300, -0.16050, 0.25183)).norm() < 5e-5,
            "{rest}"
        );
        // Pose q of the left arm mirrors pose −q of the right one.
        for q in [
            [0.1, 0.8, -0.2, -1.5, 0.3, 1.2, 0.1],
            [-0.5, 0.2, 0.9, -0.4, -1.0, 0.0, 2.0],
        ] {
            let minus: Vec<f64> = q.iter().map(|x| -x).collect();
            let l = left.fk(&q);
            let r = right.fk(&minus);
            assert!((mirror * l.translation.vector - r.translation.vector).norm() < 1e-12);
            let (lr, rr) = (
                l.rotation.to_rotation_matrix().into_inner(),
                r.rotation.to_rotation_matrix().into_inner(),
            );
            assert!((mirror * lr * mirror - rr).norm() < 1e-12);
        }
        for (l, r) in left.joints.iter().zip(&right.joints) {
            assert_eq!((l.lower, l.upper), (-r.upper, -r.lower), "{}", r.name);
            assert_eq!(l.servo_model, r.servo_model);
        }
    }

    #[test]
    fn a_toml_model_may_rotate_its_origins_and_have_continuous_and_prismatic_joints() {
        let text = r#"
[robot]
name = "test"
[[joints]]
name = "turn"
type = "continuous"
origin_xyz = [0.0, 0.0, 0.1]
origin_rpy = [0.0, 0.0, 1.5707963267948966]
axis = [0.0, 0.0, 1.0]
velocity = 2.0
effort = 3.0
servo_id = 1
center_tick = 2048
home_tick = 2048
[[joints]]
name = "slide"
type = "prismatic"
origin_xyz = [0.2, 0.0, 0.0]
origin_rpy = [0.0, 0.0, 0.0]
axis = [1.0, 0.0, 0.0]
lower = 0.0
upper = 0.1
velocity = 0.2
effort = 30.0
servo_id = 2
center_tick = 2048
home_tick = 2048
[poses]
init = [0.0, 0.05]
"#;
        let arm = RobotModel::from_toml(text).unwrap();
        assert_eq!(
            (arm.joints[0].kind, arm.joints[1].kind),
            (JointKind::Continuous, JointKind::Prismatic)
        );
        assert_eq!(
            (arm.joints[0].lower, arm.joints[0].upper),
            (f64::NEG_INFINITY, f64::INFINITY)
        );
        // The slide runs along the turned frame's x: the base's y, at 0.2 + q along it.
        let p = arm.fk(&[0.0, 0.05]).translation.vector;
        assert!((p - Vector3::new(0.0, 0.25, 0.1)).norm() < 1e-15, "{p}");
        let p = arm
            .fk(&[std::f64::consts::FRAC_PI_2, 0.05])
            .translation
            .vector;
        assert!((p - Vector3::new(-0.25, 0.0, 0.1)).norm() < 1e-15, "{p}");
        let without_limits = text.replacen(
            "lower = 0.0
upper = 0.1
",
            "",
            1,
        );
        let err = RobotModel::from_toml(&without_limits).unwrap_err();
        assert_eq!(
            err.to_string(),
            "robot model: joint slide: lower and upper are required (only a continuous joint may leave them out)"
        );
        let fixed = text.replacen("type = \"prismatic\"", "type = \"fixed\"", 1);
        assert!(
            RobotModel::from_toml(&fixed)
                .unwrap_err()
                .to_string()
                .contains("not supported in a model TOML")
        );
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
