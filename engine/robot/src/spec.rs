//! A rig's `[robot]` table: which arm plays, with which tool, rest pose and servos.
//!
//! ```toml
//! [robot]
//! model = "sciurus17_left_arm"     # a built-in model, or a model TOML relative to the rig file
//! # or: urdf = "robots/generic6.urdf", base_link = "base_link", tip_link = "tool_link"
//! tool = { xyz = [0.0, 0.0, 0.02], rpy = [0.0, 0.0, 0.0] }   # fingertip in the tip frame
//! rest = [0.0, 0.4, 1.2, 0.0, 1.0, 0.0]                     # overrides the model's rest pose
//! inertia = "point-masses"         # or "full": the links' own rotational inertia counts too
//! [robot.joints.joint1]            # servo data, by joint name
//! servo_id = 1
//! servo_model = "XM540-W270"
//! center_tick = 2048
//! home_tick = 2048
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use crate::{BUILTIN_MODELS, LinkInertia, RobotError, RobotModel, isometry_from_xyz_rpy};

/// The `[robot]` table of a rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// A built-in model ([`BUILTIN_MODELS`]) or the path of a model TOML, relative to the rig's
    /// folder. Exactly one of `model` and `urdf`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// The path of a URDF, relative to the rig's folder; with `base_link` and `tip_link`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub urdf: Option<PathBuf>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_link: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_link: Option<String>,
    /// The fingertip in the tip frame (default: the tip frame's origin).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool: Option<ToolSpec>,
    /// The rest pose, one angle per joint (overrides the model's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest: Option<Vec<f64>>,
    /// What the links' inertia about a joint counts (default: point masses).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<LinkInertia>,
    /// Servo data by joint name.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub joints: BTreeMap<String, JointServo>,
}

/// `tool = { xyz = […], rpy = […] }`: the fingertip's frame in the tip frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolSpec {
    #[serde(default)]
    pub xyz: [f64; 3],
    #[serde(default)]
    pub rpy: [f64; 3],
}

/// `[robot.joints.<name>]`: the servo on a joint (each entry overrides the model's).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointServo {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub servo_id: Option<u8>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub servo_model: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center_tick: Option<i32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub home_tick: Option<i32>,
}

/// The arm a rig plays with: its model and its tool.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    pub model: RobotModel,
    /// The fingertip's frame in the tip frame.
    pub tool: Isometry3<f64>,
}

impl Arm {
    /// The fingertip in the tip frame: the point to pass to
    /// [`RobotModel::tool_position`], [`RobotModel::jacobian`] and [`RobotModel::ik`].
    pub fn tool_point(&self) -> Vector3<f64> {
        self.tool.translation.vector
    }
}

impl Default for RobotSpec {
    /// The Sciurus17 left arm, the tool at its tip.
    fn default() -> RobotSpec {
        RobotSpec {
            model: Some("sciurus17_left_arm".into()),
            urdf: None,
            base_link: None,
            tip_link: None,
            tool: None,
            rest: None,
            inertia: None,
            joints: BTreeMap::new(),
        }
    }
}

/// Whether `model` names a built-in model rather than a file.
fn is_builtin(model: &str) -> bool {
    BUILTIN_MODELS.contains(&model)
}

/// Whether `model` reads as a path (it has a folder or an extension).
fn looks_like_path(model: &str) -> bool {
    let path = Path::new(model);
    path.extension().is_some() || path.components().count() > 1
}

fn resolve(path: &Path, rig_dir: Option<&Path>) -> PathBuf {
    match rig_dir {
        Some(dir) => dir.join(path),
        None => path.to_path_buf(),
    }
}

fn read(path: &Path, rig_dir: Option<&Path>) -> Result<(PathBuf, String), RobotError> {
    let full = resolve(path, rig_dir);
    std::fs::read_to_string(&full)
        .map(|text| (full.clone(), text))
        .map_err(|e| RobotError::Read {
            path: full,
            rig_dir: rig_dir.map(Path::to_path_buf),
            message: e.to_string(),
        })
}

impl RobotSpec {
    /// The spec of a built-in model, nothing else set.
    pub fn builtin(name: &str) -> RobotSpec {
        RobotSpec {
            model: Some(name.into()),
            ..RobotSpec::default()
        }
    }

    /// The spec of a URDF's chain, nothing else set.
    pub fn urdf(path: impl Into<PathBuf>, base_link: &str, tip_link: &str) -> RobotSpec {
        RobotSpec {
            model: None,
            urdf: Some(path.into()),
            base_link: Some(base_link.into()),
            tip_link: Some(tip_link.into()),
            ..RobotSpec::default()
        }
    }

    /// The same spec with its file paths made absolute (joined to `rig_dir`, then to the current
    /// directory where still relative), so that it means the same from any folder or process.
    /// Built-in model names stay as they are.
    pub fn with_absolute_paths(&self, rig_dir: Option<&Path>) -> RobotSpec {
        let absolute = |path: &Path| {
            let joined = resolve(path, rig_dir);
            std::path::absolute(&joined).unwrap_or(joined)
        };
        let mut spec = self.clone();
        if let Some(model) = &self.model
            && !is_builtin(model)
            && looks_like_path(model)
        {
            spec.model = Some(absolute(Path::new(model)).to_string_lossy().into_owned());
        }
        spec.urdf = self.urdf.as_deref().map(absolute);
        spec
    }

    /// The arm: the model read (files relative to `rig_dir`, or to the current directory
    /// without one), the rest pose, the inertia setting and the servo data applied, and the tool.
    pub fn load(&self, rig_dir: Option<&Path>) -> Result<Arm, RobotError> {
        let mut model = match (&self.model, &self.urdf) {
            (Some(_), Some(_)) => {
                return Err(RobotError::Spec(
                    "give either model = … or urdf = …, not both".into(),
                ));
            }
            (None, None) => {
                return Err(RobotError::Spec(format!(
                    "name the arm: model = \"{}\" (a built-in model: {}; or a model file), or urdf = \"….urdf\" with base_link and tip_link",
                    BUILTIN_MODELS[0],
                    BUILTIN_MODELS.join(", ")
                )));
            }
            (Some(model), None) => {
                if self.base_link.is_some() || self.tip_link.is_some() {
                    return Err(RobotError::Spec(
                        "base_link and tip_link belong with urdf = …, not with model = …".into(),
                    ));
                }
                if let Some(builtin) = RobotModel::builtin(model) {
                    builtin
                } else if looks_like_path(model) {
                    let (path, text) = read(Path::new(model), rig_dir)?;
                    RobotModel::from_toml(&text).map_err(|e| RobotError::InFile {
                        path,
                        error: Box::new(e),
                    })?
                } else {
                    return Err(RobotError::UnknownModel {
                        name: model.clone(),
                    });
                }
            }
            (None, Some(urdf)) => {
                let (Some(base), Some(tip)) = (&self.base_link, &self.tip_link) else {
                    return Err(RobotError::Spec(
                        "urdf = … needs base_link = \"…\" and tip_link = \"…\" (the chain's first and last links)".into(),
                    ));
                };
                let (path, text) = read(urdf, rig_dir)?;
                RobotModel::from_urdf(&text, base, tip).map_err(|e| RobotError::InFile {
                    path,
                    error: Box::new(e),
                })?
            }
        };
        if let Some(inertia) = self.inertia {
            model.link_inertia = inertia;
        }
        for (name, servo) in &self.joints {
            let Some(joint) = model.joints.iter_mut().find(|j| &j.name == name) else {
                return Err(RobotError::UnknownJoint {
                    joint: name.clone(),
                    joints: model.joint_names(),
                });
            };
            if let Some(id) = servo.servo_id {
                joint.servo_id = id;
            }
            if let Some(m) = &servo.servo_model {
                joint.servo_model = m.clone();
            }
            if let Some(t) = servo.center_tick {
                joint.center_tick = t;
            }
            if let Some(t) = servo.home_tick {
                joint.home_tick = t;
            }
        }
        if let Some(rest) = &self.rest {
            if rest.len() != model.dof() {
                return Err(RobotError::Spec(format!(
                    "rest has {} angles for the arm's {} joints ({})",
                    rest.len(),
                    model.dof(),
                    model.joint_names()
                )));
            }
            for (q, joint) in rest.iter().zip(&model.joints) {
                if !(q.is_finite() && *q >= joint.lower && *q <= joint.upper) {
                    return Err(RobotError::Spec(format!(
                        "rest: {} = {q} is outside its limits [{}, {}]",
                        joint.name, joint.lower, joint.upper
                    )));
                }
            }
            model.init_pose = rest.clone();
        }
        let tool = self.tool.unwrap_or_default();
        if tool.xyz.iter().chain(&tool.rpy).any(|v| !v.is_finite()) {
            return Err(RobotError::Spec("tool xyz and rpy must be finite".into()));
        }
        Ok(Arm {
            model,
            tool: isometry_from_xyz_rpy(tool.xyz, tool.rpy),
        })
    }
}
