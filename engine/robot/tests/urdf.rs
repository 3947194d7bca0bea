//! URDF models: the same arm as URDF and as TOML, hand-computed poses with rotated frames,
//! prismatic and continuous joints, folded fixed joints, the errors, and the generic 6-axis
//! arm's reach.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use servoscore_robot::{
    IkOptions, JointKind, LinkInertia, RobotError, RobotModel, isometry_from_xyz_rpy,
};
use std::f64::consts::{FRAC_PI_2, PI};

const SCIURUS17_URDF: &str = include_str!("fixtures/sciurus17_left_arm.urdf");
const GENERIC6_URDF: &str = include_str!("../../../rigs/robots/generic6.urdf");

fn urdf_arm(tip: &str) -> RobotModel {
    RobotModel::from_urdf(SCIURUS17_URDF, "body_link", tip).unwrap()
}

fn generic6() -> RobotModel {
    RobotModel::from_urdf(GENERIC6_URDF, "base_link", "tool_link").unwrap()
}

fn assert_close_iso(a: &Isometry3<f64>, b: &Isometry3<f64>, tol: f64) {
    let dt = (a.translation.vector - b.translation.vector).norm();
    let dr = (a.rotation.to_rotation_matrix().into_inner()
        - b.rotation.to_rotation_matrix().into_inner())
    .norm();
    assert!(
        dt < tol && dr < tol,
        "translation off by {dt:e}, rotation by {dr:e}"
    );
}

#[test]
fn the_sciurus17_urdf_reads_as_the_toml_s_chain() {
    let toml = RobotModel::sciurus17_left_arm();
    let urdf = urdf_arm("l_link7");
    let names: Vec<&str> = urdf.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(
        names,
        (1..=7)
            .map(|i| format!("l_arm_joint{i}"))
            .collect::<Vec<_>>(),
        "the waist (above body_link) and the fixed joints are not on the chain"
    );
    for (u, t) in urdf.joints.iter().zip(&toml.joints) {
        assert_eq!(u.kind, JointKind::Revolute);
        assert_eq!(
            (u.lower, u.upper, u.velocity, u.effort),
            (t.lower, t.upper, t.velocity, t.effort)
        );
        assert!((u.axis.into_inner() - t.axis.into_inner()).norm() < 1e-15);
        assert_close_iso(&u.origin, &t.origin, 1e-15);
        assert_eq!(
            (
                u.servo_id,
                u.servo_model.as_str(),
                u.center_tick,
                u.home_tick
            ),
            (0, "", 2048, 2048)
        );
    }
    // The fixed spacer is folded into l_arm_joint3: its origin is the TOML's pure translation
    // again (to rounding), though it was written as two rotated frames.
    assert_eq!(urdf.tip_offset, Isometry3::identity());
    // The URDF's rest pose is zero clamped into the limits.
    assert_eq!(
        urdf.init_pose,
        toml.joints.iter().map(|j| j.clamp(0.0)).collect::<Vec<_>>()
    );
    assert_eq!(urdf.init_pose[3], 0.0);
    assert_eq!(urdf.links.len(), 7);
    for (u, t) in urdf.links.iter().zip(&toml.links) {
        assert_eq!(u.name, t.name);
        assert_eq!(u.mass, t.mass);
        assert!((u.com - t.com).norm() < 1e-15, "{}", u.name);
        assert!((u.inertia - t.inertia).norm() < 1e-15, "{}", u.name);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// FK, the Jacobian and the axis inertias of the URDF and of the TOML agree at any pose.
    #[test]
    fn urdf_and_toml_agree_at_random_poses(q in proptest::collection::vec(-3.0f64..3.0, 7)) {
        let toml = RobotModel::sciurus17_left_arm();
        let urdf = urdf_arm("l_link7");
        let tool = Vector3::new(0.01, 0.03, -0.02);
        let (a, b) = (toml.fk(&q), urdf.fk(&q));
        prop_assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
        prop_assert!(a.rotation.angle_to(&b.rotation) < 1e-12);
        for (fa, fb) in toml.frames(&q).iter().zip(&urdf.frames(&q)) {
            prop_assert!((fa.translation.vector - fb.translation.vector).norm() < 1e-12);
        }
        let (ja, jb) = (toml.jacobian(&q, &tool), urdf.jacobian(&q, &tool));
        prop_assert!((ja - jb).norm() < 1e-12, "{}", (toml.jacobian(&q, &tool) - urdf.jacobian(&q, &tool)).norm());
        for mode in [LinkInertia::PointMasses, LinkInertia::Full] {
            let (ia, ib) = (toml.axis_inertias_with(&q, mode), urdf.axis_inertias_with(&q, mode));
            for (x, y) in ia.iter().zip(&ib) {
                prop_assert!((x - y).abs() < 1e-12, "{mode:?}: {x} vs {y}");
            }
        }
        let g = Vector3::new(0.0, 0.0, -9.81);
        for (x, y) in toml.gravity_torques(&q, &g).iter().zip(&urdf.gravity_torques(&q, &g)) {
            prop_assert!((x - y).abs() < 1e-12);
        }
        // Through a fixed tool link after l_link7: the tip is l_link7's frame times its offset.
        let tool_link = urdf_arm("l_tool_link");
        let offset = isometry_from_xyz_rpy([0.0, 0.05, 0.01], [0.0, 0.0, 0.2]);
        let c = tool_link.fk(&q);
        let expected = a * offset;
        prop_assert!((c.translation.vector - expected.translation.vector).norm() < 1e-12);
        prop_assert!(c.rotation.angle_to(&expected.rotation) < 1e-12);
        let p = offset * nalgebra::Point3::from(tool);
        let jt = tool_link.jacobian(&q, &tool);
        prop_assert!((jt - toml.jacobian(&q, &p.coords)).norm() < 1e-12);
    }
}

#[test]
fn a_fixed_tool_link_after_the_last_joint_becomes_the_tip_offset() {
    let arm = urdf_arm("l_tool_link");
    assert_eq!(arm.dof(), 7);
    let expected = isometry_from_xyz_rpy([0.0, 0.05, 0.01], [0.0, 0.0, 0.2]);
    assert_close_iso(&arm.tip_offset, &expected, 1e-15);
}

/// Two joints with rotated frames, worked by hand: joint a at (0.1, 0, 0.2) turned 90° about z,
/// turning about its z; joint b 0.3 m along a's x, turned 90° about x, turning about its z; the
/// tip 0.2 m along b's x (a fixed joint).
const TWO_JOINTS: &str = r#"<robot name="two">
  <link name="base"/>
  <link name="l1"/>
  <link name="l2">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 1.5707963267948966"/>
      <mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.003"/>
    </inertial>
  </link>
  <link name="tip">
    <inertial>
      <mass value="0.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="a" type="revolute">
    <origin xyz="0.1 0 0.2" rpy="0 0 1.5707963267948966"/>
    <parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="5"/>
  </joint>
  <joint name="b" type="revolute">
    <origin xyz="0.3 0 0" rpy="1.5707963267948966 0 0"/>
    <parent link="l1"/><child link="l2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="5"/>
  </joint>
  <joint name="to_tip" type="fixed">
    <origin xyz="0.2 0 0"/>
    <parent link="l2"/><child link="tip"/>
  </joint>
</robot>"#;

#[test]
fn poses_with_rotated_frames_match_the_hand_computed_ones() {
    let arm = RobotModel::from_urdf(TWO_JOINTS, "base", "tip").unwrap();
    assert_eq!(arm.dof(), 2);
    for (qa, qb) in [(0.0, 0.0), (0.3, 0.7), (-1.1, 2.5)] {
        // By hand: tip = (0.1, 0, 0.2) + Rz(π/2 + qa) (0.3 + 0.2 cos qb, 0, 0.2 sin qb).
        let phi = FRAC_PI_2 + qa;
        let r = 0.3 + 0.2 * f64::cos(qb);
        let expected = Vector3::new(0.1 + r * phi.cos(), r * phi.sin(), 0.2 + 0.2 * qb.sin());
        let pose = arm.fk(&[qa, qb]);
        assert!(
            (pose.translation.vector - expected).norm() < 1e-15,
            "{qa} {qb}: {}",
            pose.translation.vector
        );
        // The tip's x axis: Rz(φ) Rx(π/2) (cos qb, sin qb, 0) = (cos qb cos φ, cos qb sin φ, sin qb).
        let x = pose.rotation * Vector3::x();
        let expected_x = Vector3::new(qb.cos() * phi.cos(), qb.cos() * phi.sin(), qb.sin());
        assert!((x - expected_x).norm() < 1e-15, "{x}");
        // Its z axis is joint b's: Rz(φ) Rx(π/2) z = Rz(φ) (0, −1, 0).
        let z = pose.rotation * Vector3::z();
        assert!(
            (z - Vector3::new(phi.sin(), -phi.cos(), 0.0)).norm() < 1e-15,
            "{z}"
        );
        // The Jacobian by hand: ∂tip/∂qa = z × (tip − o_a); ∂tip/∂qb = −0.2 sin qb (cos φ, sin φ, 0) + (0, 0, 0.2 cos qb).
        let j = arm.jacobian(&[qa, qb], &Vector3::zeros());
        let ja = Vector3::z().cross(&(expected - Vector3::new(0.1, 0.0, 0.2)));
        let jb = Vector3::new(
            -0.2 * qb.sin() * phi.cos(),
            -0.2 * qb.sin() * phi.sin(),
            0.2 * qb.cos(),
        );
        assert!(
            (j.column(0) - ja).norm() < 1e-15 && (j.column(1) - jb).norm() < 1e-15,
            "{j}"
        );
    }
    // The fixed tip link is joint b's body: 1 kg at 0.1 m and 0.5 kg at 0.2 m along l2's x,
    // l2's inertia turned 90° about z (its xx and yy swap), plus the parallel-axis terms.
    let link = &arm.links[1];
    assert_eq!(link.name, "l2");
    assert!((link.mass - 1.5).abs() < 1e-15);
    assert!(
        (link.com - Vector3::new(0.2 / 1.5, 0.0, 0.0)).norm() < 1e-15,
        "{}",
        link.com
    );
    let extra = 1.0 / 300.0;
    let expected = Matrix3::from_diagonal(&Vector3::new(0.002, 0.001 + extra, 0.003 + extra));
    assert!((link.inertia - expected).norm() < 1e-15, "{}", link.inertia);
    assert_eq!(arm.links[0].mass, 0.0);
    // Joint b's axis is l2's z. As one point mass the body counts 1.5 kg at its centre of
    // mass; the full count adds izz of the combined tensor, which holds the two parts' spread,
    // so that it comes to the parts' own sum: 1·0.1² + 0.5·0.2² + 0.003.
    let full = arm.axis_inertias_with(&[0.0, 0.0], LinkInertia::Full)[1];
    let point = arm.axis_inertias_with(&[0.0, 0.0], LinkInertia::PointMasses)[1];
    assert!(
        (point - 1.5 * (0.2f64 / 1.5).powi(2)).abs() < 1e-15,
        "{point}"
    );
    assert!((full - (0.01 + 0.02 + 0.003)).abs() < 1e-15, "{full}");
}

/// A slider along the base's y (its x turned by 90° about z), then an unlimited wheel, then
/// the tip 0.1 m out on the wheel.
const SLIDE_AND_SPIN: &str = r#"<robot name="slider">
  <link name="base"/>
  <link name="carriage">
    <inertial><mass value="2.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <link name="wheel">
    <inertial><origin xyz="0.05 0 0"/><mass value="0.5"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.001"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="slide" type="prismatic">
    <origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/>
    <parent link="base"/><child link="carriage"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.2" velocity="0.5" effort="50"/>
  </joint>
  <joint name="spin" type="continuous">
    <origin xyz="0 0 0.05"/>
    <parent link="carriage"/><child link="wheel"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="pad" type="fixed">
    <origin xyz="0.1 0 0"/>
    <parent link="wheel"/><child link="tip"/>
  </joint>
</robot>"#;

#[test]
fn prismatic_and_continuous_joints_move_as_they_should() {
    let arm = RobotModel::from_urdf(SLIDE_AND_SPIN, "base", "tip").unwrap();
    let (slide, spin) = (&arm.joints[0], &arm.joints[1]);
    assert_eq!(
        (slide.kind, spin.kind),
        (JointKind::Prismatic, JointKind::Continuous)
    );
    assert_eq!(
        (slide.lower, slide.upper, slide.velocity, slide.effort),
        (-0.1, 0.2, 0.5, 50.0)
    );
    // A continuous joint has no limits; without <limit>, no velocity or effort limit either.
    assert_eq!((spin.lower, spin.upper), (f64::NEG_INFINITY, f64::INFINITY));
    assert_eq!((spin.velocity, spin.effort), (f64::INFINITY, f64::INFINITY));
    assert_eq!(spin.clamp(100.0), 100.0);
    assert_eq!(slide.clamp(1.0), 0.2);
    assert_eq!(arm.init_pose, [0.0, 0.0]);
    for (q1, q2) in [(0.0, 0.0), (0.15, 1.0), (-0.05, 7.5)] {
        // By hand: tip = (−0.1 sin q2, q1 + 0.1 cos q2, 0.15).
        let p = arm.tool_position(&[q1, q2], &Vector3::zeros());
        let expected = Vector3::new(-0.1 * f64::sin(q2), q1 + 0.1 * f64::cos(q2), 0.15);
        assert!((p - expected).norm() < 1e-15, "{p}");
        let j = arm.jacobian(&[q1, q2], &Vector3::zeros());
        assert!(
            (j.column(0) - Vector3::y()).norm() < 1e-15,
            "the prismatic column is its axis"
        );
        let j2 = Vector3::new(-0.1 * q2.cos(), -0.1 * q2.sin(), 0.0);
        assert!((j.column(1) - j2).norm() < 1e-15);
    }
    // The slider moves both bodies: its "inertia" is their mass, its limit effort / mass.
    let inertias = arm.axis_inertias(&[0.0, 0.3]);
    assert_eq!(inertias[0], 2.5);
    assert!((inertias[1] - 0.5 * 0.05f64.powi(2)).abs() < 1e-15);
    assert_eq!(
        arm.acceleration_limits(&[0.0, 0.3]),
        [20.0, servoscore_robot::MAX_ACCELERATION]
    );
    // Gravity pulls across the slider (it lies flat) and along neither axis.
    let g = arm.gravity_torques(&[0.0, 0.3], &Vector3::new(0.0, 0.0, -9.81));
    assert!(g.iter().all(|t| t.abs() < 1e-15), "{g:?}");
    let along = arm.gravity_torques(&[0.0, 0.3], &Vector3::new(0.0, -9.81, 0.0));
    assert!((along[0] + 2.5 * 9.81).abs() < 1e-12, "{along:?}");
    // IK uses both, past a full turn of the wheel if it must, and stays inside the slider's limits.
    let target = Vector3::new(0.0, 0.05 + 0.1, 0.15);
    let s = arm.ik(
        &target,
        &Vector3::zeros(),
        &[0.0, 2.0 * PI + 0.5],
        &arm.init_pose,
        &IkOptions::default(),
    );
    assert!(s.reached(), "{s:?}");
    assert!(s.q[0] >= -0.1 && s.q[0] <= 0.2);
    let far = arm.ik(
        &Vector3::new(0.0, 1.0, 0.15),
        &Vector3::zeros(),
        &[0.0, 0.0],
        &arm.init_pose,
        &IkOptions::default(),
    );
    assert!(
        !far.reached() && far.q[0] <= 0.2 && far.q[0] > 0.199,
        "{far:?}"
    );
}

#[test]
fn rotated_origins_follow_urdf_s_rpy_convention() {
    // R = Rz(yaw) Ry(pitch) Rx(roll), by hand for roll = π/2, pitch = π/2, yaw = 0: Ry(π/2) Rx(π/2)
    // takes x to −z, y to x and z to −y.
    let iso = isometry_from_xyz_rpy([1.0, 2.0, 3.0], [FRAC_PI_2, FRAC_PI_2, 0.0]);
    let r = Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, -1.0, -1.0, 0.0, 0.0);
    let got = iso.rotation.to_rotation_matrix().into_inner();
    assert!((got - r).norm() < 1e-15, "{got}");
    // And yaw after pitch after roll, in general.
    let (roll, pitch, yaw) = (0.3, -0.4, 1.1);
    let composed = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll);
    let iso = isometry_from_xyz_rpy([0.0; 3], [roll, pitch, yaw]);
    assert!(iso.rotation.angle_to(&composed) < 1e-15);
    assert_eq!(
        isometry_from_xyz_rpy([1.0, 0.0, 0.0], [0.0; 3]),
        Isometry3::from_parts(Translation3::new(1.0, 0.0, 0.0), UnitQuaternion::identity())
    );
}

fn err(text: &str, base: &str, tip: &str) -> RobotError {
    RobotModel::from_urdf(text, base, tip).unwrap_err()
}

#[test]
fn every_unusable_urdf_is_a_clear_error() {
    // Malformed XML: urdf-rs's message.
    let e = err("<robot name=\"x\"><link name=\"a\"></robot>", "a", "a");
    assert!(matches!(e, RobotError::Urdf(_)), "{e:?}");
    assert!(e.to_string().starts_with("URDF: "), "{e}");
    // Missing links.
    let e = err(SCIURUS17_URDF, "chest", "l_link7");
    assert_eq!(
        e.to_string(),
        "URDF: there is no link named chest (base_link)"
    );
    let e = err(SCIURUS17_URDF, "body_link", "l_link9");
    assert_eq!(
        e.to_string(),
        "URDF: there is no link named l_link9 (tip_link)"
    );
    let orphan = SCIURUS17_URDF.replace("<link name=\"l_link2_spacer\"/>", "");
    let e = err(&orphan, "body_link", "l_link7");
    assert_eq!(
        e.to_string(),
        "URDF: there is no link named l_link2_spacer (the parent of joint l_arm_joint3)"
    );
    // The tip above the base, or on another branch.
    let e = err(SCIURUS17_URDF, "l_link7", "body_link");
    assert!(e.to_string().starts_with("URDF: no path from base_link l_link7 to tip_link body_link: walking up from body_link ends at base_link"), "{e}");
    let e = err(SCIURUS17_URDF, "l_link5_armarker", "l_link7");
    assert!(matches!(e, RobotError::NoPath { .. }), "{e}");
    let e = err(SCIURUS17_URDF, "l_link7", "l_tool_link");
    assert!(
        e.to_string()
            .contains("no revolute, continuous or prismatic joint"),
        "{e}"
    );
    // A revolute or prismatic joint without <limit>.
    let no_limit = TWO_JOINTS.replacen(
        "<limit lower=\"-3\" upper=\"3\" velocity=\"2\" effort=\"5\"/>",
        "",
        1,
    );
    let e = err(&no_limit, "base", "tip");
    assert_eq!(
        e.to_string(),
        "URDF: joint a (parent of link l1) is a revolute joint without <limit>: give it <limit lower=… upper=… velocity=… effort=…/>"
    );
    let no_limit = SLIDE_AND_SPIN.replace(
        "<limit lower=\"-0.1\" upper=\"0.2\" velocity=\"0.5\" effort=\"50\"/>",
        "",
    );
    assert!(
        matches!(err(&no_limit, "base", "tip"), RobotError::MissingLimit { joint, kind, .. } if joint == "slide" && kind == "prismatic")
    );
    // A zero effort limit would leave no acceleration.
    let zero = TWO_JOINTS.replacen("effort=\"5\"", "effort=\"0\"", 1);
    assert_eq!(
        err(&zero, "base", "tip").to_string(),
        "robot model: joint a: <limit> effort must be positive, found 0"
    );
    // A mimic joint on the chain.
    let mimic = TWO_JOINTS.replace("<axis xyz=\"0 0 1\"/>\n    <limit lower=\"-3\" upper=\"3\" velocity=\"2\" effort=\"5\"/>\n  </joint>\n  <joint name=\"to_tip\"",
        "<axis xyz=\"0 0 1\"/>\n    <limit lower=\"-3\" upper=\"3\" velocity=\"2\" effort=\"5\"/>\n    <mimic joint=\"a\" multiplier=\"1\"/>\n  </joint>\n  <joint name=\"to_tip\"");
    assert_ne!(mimic, TWO_JOINTS);
    let e = err(&mimic, "base", "tip");
    assert!(
        e.to_string().starts_with(
            "URDF: joint b (parent of link l2) mimics joint a: mimic joints on the chain"
        ),
        "{e}"
    );
    // ... but a mimic joint off the chain (a gripper's second finger) is fine.
    assert!(RobotModel::from_urdf(&mimic, "base", "l1").is_ok());
    // Floating and planar joints.
    for kind in ["floating", "planar"] {
        let text = TWO_JOINTS.replacen("type=\"revolute\"", &format!("type=\"{kind}\""), 1);
        let e = err(&text, "base", "tip");
        assert_eq!(
            e.to_string(),
            format!(
                "URDF: joint a (parent of link l1) is a {kind} joint, which a serial arm's chain cannot hold: only revolute, continuous, prismatic and fixed joints are supported"
            )
        );
    }
}

/// What `servoscore`'s `Stem::check_reach` does: IK every 10 mm along the stem, lifted and
/// pressed, each solution starting from the last.
fn check_reach(
    arm: &RobotModel,
    top: Vector3<f64>,
    toward: Vector3<f64>,
    normal: Vector3<f64>,
    length_mm: f64,
    lift_mm: f64,
    press_mm: f64,
) -> Result<(), String> {
    let along = (toward - top).normalize();
    let normal = (normal - along * normal.dot(&along)).normalize();
    let options = IkOptions::default();
    let tool = Vector3::zeros();
    let mut q = arm.init_pose.clone();
    let steps = (length_mm / 10.0).ceil() as usize;
    for i in 0..=steps {
        let position_mm = (i as f64 * 10.0).min(length_mm);
        for height in [lift_mm, -press_mm] {
            let target = top + along * (position_mm / 1000.0) + normal * (height / 1000.0);
            let s = arm.ik(&target, &tool, &q, &arm.init_pose, &options);
            if !s.reached() {
                return Err(format!(
                    "at {position_mm} mm, {height} mm: {} mm short",
                    s.error_m * 1000.0
                ));
            }
            q = s.q;
        }
    }
    Ok(())
}

/// The stem placement we give for generic6: 150 mm lying across in front of the base, 0.25 m
/// out, at the base's height.
const GENERIC6_TOP: [f64; 3] = [0.25, -0.075, 0.0];
const GENERIC6_TOWARD: [f64; 3] = [0.25, 0.075, 0.0];
const GENERIC6_NORMAL: [f64; 3] = [0.0, 0.0, 1.0];

#[test]
fn the_generic_six_axis_arm_is_what_its_file_says() {
    let arm = generic6();
    assert_eq!(arm.dof(), 6);
    assert!(
        arm.joints
            .iter()
            .all(|j| j.kind == JointKind::Revolute && j.velocity == 6.0 && j.effort == 10.0)
    );
    let rotated = arm
        .joints
        .iter()
        .filter(|j| j.origin.rotation.angle() > 0.1)
        .count();
    assert!(rotated >= 3, "{rotated} joints with rotated origins");
    let mass: f64 = arm.links.iter().map(|l| l.mass).sum();
    assert!((mass - 0.96).abs() < 1e-9, "{mass}");
    // The fixed fingertip pad is folded into the tip offset and its mass into link6.
    assert_eq!(
        arm.tip_offset.translation.vector,
        Vector3::new(0.0, 0.0, 0.04)
    );
    assert!((arm.links[5].mass - 0.06).abs() < 1e-12);
    // Straight up at rest: 0.67 m tall, and gravity pulls on no joint.
    let tip = arm.fk(&arm.init_pose).translation.vector;
    assert!((tip - Vector3::new(0.0, 0.0, 0.67)).norm() < 1e-12, "{tip}");
    let g = arm.gravity_torques(&arm.init_pose, &Vector3::new(0.0, 0.0, -9.81));
    assert!(g.iter().all(|t| t.abs() < 1e-12), "{g:?}");
    // Joint 2's frame turns the shoulder's axis onto the base's y.
    let frames = arm.frames(&arm.init_pose);
    assert!((frames[1].rotation * Vector3::z() - Vector3::y()).norm() < 1e-12);
}

#[test]
fn the_generic_six_axis_arm_reaches_its_whole_stem_pressed_and_lifted() {
    let arm = generic6();
    let (top, toward, normal) = (
        Vector3::from(GENERIC6_TOP),
        Vector3::from(GENERIC6_TOWARD),
        Vector3::from(GENERIC6_NORMAL),
    );
    // Pressed 4 mm (as the engine checks) and 10 mm; lifted 12 mm and 30 mm.
    for (lift, press) in [(30.0, 4.0), (12.0, 4.0), (30.0, 10.0)] {
        check_reach(&arm, top, toward, normal, 150.0, lift, press)
            .unwrap_or_else(|e| panic!("lift {lift}, press {press}: {e}"));
    }
    // The check can fail: a stem 0.7 m out is beyond the arm.
    let far = Vector3::new(0.45, 0.0, 0.0);
    assert!(check_reach(&arm, top + far, toward + far, normal, 150.0, 30.0, 4.0).is_err());
}
