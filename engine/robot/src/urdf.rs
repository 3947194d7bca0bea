//! A [`RobotModel`] from a URDF (through the `urdf-rs` crate): the chain from `base_link` to
//! `tip_link`, found by walking parents up from the tip.
//!
//! * Joints on the chain: `revolute`, `continuous`, `prismatic` and `fixed`. Fixed joints are
//!   folded into the next movable joint's origin, or into [`RobotModel::tip_offset`] after the
//!   last one. `floating` and `planar` (and `spherical`) joints are refused, and so is a joint
//!   with `<mimic>` (the arm's joints are each driven on their own).
//! * Each joint: `<origin xyz rpy>`, `<axis xyz>` (default 1 0 0), `<limit lower upper velocity
//!   effort>` (required for revolute and prismatic joints; a continuous joint has no position
//!   limits, and without `<limit>` no velocity or effort limit either).
//! * Each movable joint's body ([`RobotModel::links`]): its child link's `<inertial>` (mass,
//!   origin xyz rpy, inertia) together with everything attached below it up to the next joint
//!   of the chain — links on fixed joints, and off-chain branches (a gripper's fingers) taken
//!   at their joints' zero — combined into one mass, centre of mass and inertia.
//! * A URDF has no servo data: servo_id 0, servo_model "", center_tick 2048, home_tick 2048
//!   (a rig's `[robot.joints.<name>]` gives them). The rest pose is zero clamped into the
//!   limits (a rig's `[robot] rest` overrides it).

use std::collections::{HashMap, HashSet};

use nalgebra::{Isometry3, Matrix3, Unit, Vector3};
use urdf_rs::JointType;

use crate::{
    Joint, JointKind, LinkInertia, LinkMass, RobotError, RobotModel, inertia_matrix,
    isometry_from_xyz_rpy, rotate_inertia, rotation_from_rpy,
};

/// The default servo data of a URDF joint.
pub const DEFAULT_TICK: i32 = 2048;

fn kind_name(kind: &JointType) -> &'static str {
    match kind {
        JointType::Revolute => "revolute",
        JointType::Continuous => "continuous",
        JointType::Prismatic => "prismatic",
        JointType::Fixed => "fixed",
        JointType::Floating => "floating",
        JointType::Planar => "planar",
        JointType::Spherical => "spherical",
    }
}

/// The names of the joints that have a `<limit>` element (urdf-rs fills a missing one with
/// zeros, which cannot be told from a zero one).
fn joints_with_limit(text: &str) -> Result<HashSet<String>, RobotError> {
    let root: xml::Element = text
        .parse()
        .map_err(|e: xml::BuilderError| RobotError::Urdf(e.to_string()))?;
    Ok(root
        .get_children("joint", None)
        .filter(|j| j.get_child("limit", None).is_some())
        .filter_map(|j| j.get_attribute("name", None).map(str::to_string))
        .collect())
}

fn origin(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    isometry_from_xyz_rpy(*pose.xyz, *pose.rpy)
}

/// One body's mass, centre of mass and inertia about it, in some frame.
#[derive(Clone, Copy)]
struct Body {
    mass: f64,
    com: Vector3<f64>,
    inertia: Matrix3<f64>,
}

/// Several bodies fixed together as one (parallel-axis theorem). One body with mass stays
/// exactly as it is.
fn combine(parts: &[Body]) -> Body {
    let massive: Vec<&Body> = parts.iter().filter(|b| b.mass > 0.0).collect();
    match massive.as_slice() {
        [] => Body {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia: parts.iter().map(|b| b.inertia).sum(),
        },
        [one] => **one,
        _ => {
            let mass: f64 = massive.iter().map(|b| b.mass).sum();
            let com = massive.iter().map(|b| b.com * b.mass).sum::<Vector3<f64>>() / mass;
            let inertia = parts
                .iter()
                .map(|b| {
                    let d = b.com - com;
                    b.inertia
                        + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * b.mass
                })
                .sum();
            Body { mass, com, inertia }
        }
    }
}

/// See the module's documentation.
pub(crate) fn read(text: &str, base_link: &str, tip_link: &str) -> Result<RobotModel, RobotError> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| RobotError::Urdf(e.to_string()))?;
    let limited = joints_with_limit(text)?;
    let links: HashMap<&str, &urdf_rs::Link> =
        robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    for (link, role) in [(base_link, "base_link"), (tip_link, "tip_link")] {
        if !links.contains_key(link) {
            return Err(RobotError::MissingLink {
                link: link.into(),
                role: role.into(),
            });
        }
    }
    // The chain, walking up from the tip.
    let mut chain: Vec<&urdf_rs::Joint> = Vec::new();
    let mut link = tip_link;
    while link != base_link {
        let mut parents = robot.joints.iter().filter(|j| j.child.link == link);
        let Some(joint) = parents.next() else {
            return Err(RobotError::NoPath {
                base: base_link.into(),
                tip: tip_link.into(),
                reason: format!(
                    "walking up from {tip_link} ends at {link}, the root of the tree, without passing {base_link}"
                ),
            });
        };
        if let Some(other) = parents.next() {
            return Err(RobotError::Urdf(format!(
                "link {link} is the child of two joints, {} and {}",
                joint.name, other.name
            )));
        }
        if chain.len() > robot.joints.len() {
            return Err(RobotError::NoPath {
                base: base_link.into(),
                tip: tip_link.into(),
                reason: format!("the joints above {tip_link} form a loop"),
            });
        }
        if !links.contains_key(joint.parent.link.as_str()) {
            return Err(RobotError::MissingLink {
                link: joint.parent.link.clone(),
                role: format!("the parent of joint {}", joint.name),
            });
        }
        chain.push(joint);
        link = &joint.parent.link;
    }
    chain.reverse();

    // The movable joints, fixed ones folded in.
    let mut joints = Vec::new();
    // Index into `chain` of each movable joint.
    let mut movable = Vec::new();
    let mut pending = Isometry3::identity();
    for (index, j) in chain.iter().enumerate() {
        let child = &j.child.link;
        if let Some(mimic) = &j.mimic {
            return Err(RobotError::Mimic {
                joint: j.name.clone(),
                link: child.clone(),
                mimicked: mimic.joint.clone(),
            });
        }
        let kind = match j.joint_type {
            JointType::Fixed => {
                pending *= origin(&j.origin);
                continue;
            }
            JointType::Revolute => JointKind::Revolute,
            JointType::Continuous => JointKind::Continuous,
            JointType::Prismatic => JointKind::Prismatic,
            JointType::Floating | JointType::Planar | JointType::Spherical => {
                return Err(RobotError::UnsupportedJoint {
                    joint: j.name.clone(),
                    link: child.clone(),
                    kind: kind_name(&j.joint_type).into(),
                });
            }
        };
        let has_limit = limited.contains(&j.name);
        if !has_limit && kind != JointKind::Continuous {
            return Err(RobotError::MissingLimit {
                joint: j.name.clone(),
                link: child.clone(),
                kind: kind_name(&j.joint_type).into(),
            });
        }
        let bad = |problem: String| RobotError::Joint {
            joint: j.name.clone(),
            problem,
        };
        let axis = Unit::try_new(Vector3::from(*j.axis.xyz), 1e-9)
            .ok_or_else(|| bad("<axis xyz> is zero".into()))?;
        let l = &j.limit;
        let (lower, upper) = match kind {
            JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
            _ => (l.lower, l.upper),
        };
        if lower.is_nan() || upper.is_nan() || lower > upper {
            return Err(bad(format!(
                "<limit> lower = {lower} is above upper = {upper}"
            )));
        }
        let (velocity, effort) = if has_limit {
            (l.velocity, l.effort)
        } else {
            (f64::INFINITY, f64::INFINITY)
        };
        for (name, value) in [("velocity", velocity), ("effort", effort)] {
            if value.is_nan() || value <= 0.0 {
                return Err(bad(format!(
                    "<limit> {name} must be positive, found {value}"
                )));
            }
        }
        joints.push(Joint {
            name: j.name.clone(),
            kind,
            origin: pending * origin(&j.origin),
            axis,
            lower,
            upper,
            velocity,
            effort,
            servo_id: 0,
            servo_model: String::new(),
            center_tick: DEFAULT_TICK,
            home_tick: DEFAULT_TICK,
        });
        movable.push(index);
        pending = Isometry3::identity();
    }
    if joints.is_empty() {
        return Err(RobotError::NoPath {
            base: base_link.into(),
            tip: tip_link.into(),
            reason: "no revolute, continuous or prismatic joint lies between them".into(),
        });
    }

    // The body each movable joint moves: its child link and everything below it, short of the
    // next movable joint of the chain.
    let mut below: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
    for j in &robot.joints {
        below.entry(j.parent.link.as_str()).or_default().push(j);
    }
    let mut bodies = Vec::with_capacity(movable.len());
    for (k, &index) in movable.iter().enumerate() {
        let stop = movable.get(k + 1).map(|&next| chain[next].name.as_str());
        let root = chain[index].child.link.as_str();
        let mut parts = Vec::new();
        let mut seen = HashSet::new();
        let mut stack = vec![(root, Isometry3::identity())];
        while let Some((name, frame)) = stack.pop() {
            if !seen.insert(name) {
                continue;
            }
            if let Some(link) = links.get(name) {
                let inertial = &link.inertial;
                let i = &inertial.inertia;
                let rotation = frame.rotation * rotation_from_rpy(*inertial.origin.rpy);
                parts.push(Body {
                    mass: inertial.mass.value,
                    com: frame.transform_point(&(*inertial.origin.xyz).into()).coords,
                    inertia: rotate_inertia(
                        &rotation,
                        &inertia_matrix(i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz),
                    ),
                });
            }
            for j in below.get(name).into_iter().flatten() {
                if Some(j.name.as_str()) != stop {
                    stack.push((j.child.link.as_str(), frame * origin(&j.origin)));
                }
            }
        }
        let body = combine(&parts);
        bodies.push(LinkMass {
            name: root.to_string(),
            mass: body.mass,
            com: body.com,
            inertia: body.inertia,
        });
    }

    let init_pose = joints.iter().map(|j| j.clamp(0.0)).collect();
    Ok(RobotModel {
        name: robot.name,
        joints,
        links: bodies,
        init_pose,
        tip_offset: pending,
        link_inertia: LinkInertia::PointMasses,
    })
}
