//! A rig's `[robot]` table: built-in models, model files, URDFs, the tool, the rest pose, the
//! servos by joint name, and the errors.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use servoscore_robot::{Arm, JointServo, LinkInertia, RobotError, RobotModel, RobotSpec, ToolSpec};

fn spec(text: &str) -> RobotSpec {
    toml::from_str(text).unwrap_or_else(|e| panic!("{text}: {e}"))
}

/// The repository's `rigs/` folder, where rig files live.
fn rigs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../rigs")
}

/// A fresh folder for one test's files.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("robot-spec")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_default_is_the_sciurus17_left_arm_with_the_tool_at_its_tip() {
    let arm = RobotSpec::default().load(None).unwrap();
    assert_eq!(arm.model, RobotModel::sciurus17_left_arm());
    assert_eq!(arm.tool_point(), Vector3::zeros());
    assert_eq!(
        arm.tool_point().map(f64::to_bits),
        Vector3::<f64>::zeros().map(f64::to_bits)
    );
    // The built-in rig's table means the same.
    assert_eq!(
        spec("model = \"sciurus17_left_arm\"").load(None).unwrap(),
        arm
    );
}

#[test]
fn a_built_in_name_a_model_file_and_a_urdf_all_load() {
    let right = spec("model = \"sciurus17_right_arm\"").load(None).unwrap();
    assert_eq!(right.model, RobotModel::sciurus17_right_arm());
    // A model file, relative to the rig's folder.
    let dir = scratch("model-file");
    std::fs::create_dir_all(dir.join("arms")).unwrap();
    let text = servoscore_robot::SCIURUS17_LEFT_ARM_TOML.replacen(
        "effort = 4.0\ndamping",
        "effort = 3.5\ndamping",
        1,
    );
    std::fs::write(dir.join("arms/mine.toml"), text).unwrap();
    let mine = spec("model = \"arms/mine.toml\"").load(Some(&dir)).unwrap();
    assert_eq!(mine.model.joints[0].effort, 3.5);
    // A URDF's chain.
    let arm = spec(
        "urdf = \"robots/generic6.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool_link\"",
    )
    .load(Some(&rigs()))
    .unwrap();
    assert_eq!(arm.model.dof(), 6);
    assert_eq!(arm.model.name, "generic6");
    assert_eq!(arm.model.joints[0].servo_model, "");
}

#[test]
fn the_tool_the_rest_pose_the_inertia_and_the_servos_come_from_the_table() {
    let text = r#"
urdf = "robots/generic6.urdf"
base_link = "base_link"
tip_link = "link6"
tool = { xyz = [0.0, 0.0, 0.04], rpy = [0.0, 0.0, 0.3] }
rest = [0.0, 0.4, 1.2, 0.0, 1.0, 0.0]
inertia = "full"
[joints.joint1]
servo_id = 1
servo_model = "XM540-W270"
[joints.joint6]
servo_id = 6
servo_model = "XM430-W350"
center_tick = 1024
home_tick = 3000
"#;
    let arm: Arm = spec(text).load(Some(&rigs())).unwrap();
    assert_eq!(arm.tool_point(), Vector3::new(0.0, 0.0, 0.04));
    assert!((arm.tool.rotation.angle() - 0.3).abs() < 1e-15);
    assert_eq!(arm.model.init_pose, [0.0, 0.4, 1.2, 0.0, 1.0, 0.0]);
    assert_eq!(arm.model.link_inertia, LinkInertia::Full);
    let j = &arm.model.joints;
    assert_eq!(
        (
            j[0].servo_id,
            j[0].servo_model.as_str(),
            j[0].center_tick,
            j[0].home_tick
        ),
        (1, "XM540-W270", 2048, 2048)
    );
    assert_eq!(
        (
            j[5].servo_id,
            j[5].servo_model.as_str(),
            j[5].center_tick,
            j[5].home_tick
        ),
        (6, "XM430-W350", 1024, 3000)
    );
    assert_eq!((j[2].servo_id, j[2].servo_model.as_str()), (0, ""));
    // The tool on link6 is where the fixed tool_link is: the same fingertip.
    let through_tool_link = spec(
        "urdf = \"robots/generic6.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool_link\"",
    )
    .load(Some(&rigs()))
    .unwrap();
    let q = [0.3, 0.4, 1.2, -0.5, 1.0, 0.7];
    let a = arm.model.tool_position(&q, &arm.tool_point());
    let b = through_tool_link
        .model
        .tool_position(&q, &through_tool_link.tool_point());
    assert!((a - b).norm() < 1e-15, "{a} vs {b}");
    // The built-in model's servos can be overridden too.
    let arm = spec("model = \"sciurus17_left_arm\"\n[joints.l_arm_joint3]\nservo_id = 40")
        .load(None)
        .unwrap();
    assert_eq!(arm.model.joints[2].servo_id, 40);
}

#[test]
fn a_joint_the_chain_lacks_is_named_with_the_chain_s_joints() {
    let e = spec("model = \"sciurus17_left_arm\"\n[joints.l_arm_joint8]\nservo_id = 1")
        .load(None)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "[robot.joints.l_arm_joint8]: the arm has no joint named l_arm_joint8 (its joints: l_arm_joint1, l_arm_joint2, l_arm_joint3, l_arm_joint4, l_arm_joint5, l_arm_joint6, l_arm_joint7)"
    );
    // A joint of the URDF off the chain is not on the arm either.
    let e = spec("urdf = \"robots/generic6.urdf\"\nbase_link = \"base_link\"\ntip_link = \"link3\"\n[joints.joint5]\nservo_id = 5")
        .load(Some(&rigs()))
        .unwrap_err();
    assert!(
        matches!(&e, RobotError::UnknownJoint { joint, joints } if joint == "joint5" && joints == "joint1, joint2, joint3"),
        "{e}"
    );
}

#[test]
fn missing_files_and_their_errors_name_the_path() {
    let dir = scratch("missing");
    let e = spec("model = \"arms/none.toml\"")
        .load(Some(&dir))
        .unwrap_err();
    let text = e.to_string();
    assert!(
        matches!(&e, RobotError::Read { path, .. } if *path == dir.join("arms/none.toml")),
        "{e:?}"
    );
    assert!(
        text.starts_with(&format!(
            "cannot read the robot file {}",
            dir.join("arms/none.toml").display()
        )),
        "{text}"
    );
    assert!(text.contains("relative to the rig's folder"), "{text}");
    let e = spec("urdf = \"none.urdf\"\nbase_link = \"a\"\ntip_link = \"b\"")
        .load(None)
        .unwrap_err();
    assert!(
        e.to_string().contains("none.urdf") && e.to_string().contains("current directory"),
        "{e}"
    );
    // An error inside a file names the file.
    std::fs::write(
        dir.join("bad.urdf"),
        "<robot name=\"x\"><link name=\"a\"/></robot>",
    )
    .unwrap();
    let e = spec("urdf = \"bad.urdf\"\nbase_link = \"a\"\ntip_link = \"b\"")
        .load(Some(&dir))
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "{}: URDF: there is no link named b (tip_link)",
            dir.join("bad.urdf").display()
        )
    );
    std::fs::write(dir.join("bad.toml"), "[robot]\nname = 3\n").unwrap();
    let e = spec("model = \"bad.toml\"").load(Some(&dir)).unwrap_err();
    assert!(
        matches!(&e, RobotError::InFile { path, .. } if *path == dir.join("bad.toml")),
        "{e:?}"
    );
}

#[test]
fn tables_that_do_not_make_sense_are_refused() {
    let err = |text: &str| spec(text).load(Some(&rigs())).unwrap_err().to_string();
    assert!(
        toml::from_str::<RobotSpec>("modle = \"sciurus17_left_arm\"")
            .unwrap_err()
            .to_string()
            .contains("unknown field `modle`")
    );
    assert!(
        toml::from_str::<RobotSpec>("model = \"x\"\ntool = { xyz = [0, 0, 0], rpz = [0, 0, 0] }")
            .is_err()
    );
    assert!(toml::from_str::<RobotSpec>("model = \"x\"\n[joints.a]\nservo = 1").is_err());
    assert_eq!(
        err("model = \"sciurus17_middle_arm\""),
        "[robot] model = \"sciurus17_middle_arm\" is not a built-in model (sciurus17_left_arm, sciurus17_right_arm) nor a path to a model file (….toml)"
    );
    assert!(
        err("model = \"sciurus17_left_arm\"\nurdf = \"robots/generic6.urdf\"").contains("not both")
    );
    assert!(err("tool = { xyz = [0.0, 0.0, 0.01] }").contains("name the arm"));
    assert!(
        err("urdf = \"robots/generic6.urdf\"\nbase_link = \"base_link\"")
            .contains("needs base_link")
    );
    assert!(
        err("model = \"sciurus17_left_arm\"\ntip_link = \"l_link7\"").contains("belong with urdf")
    );
    assert_eq!(
        err("model = \"sciurus17_left_arm\"\nrest = [0.0, 0.0]"),
        "[robot]: rest has 2 angles for the arm's 7 joints (l_arm_joint1, l_arm_joint2, l_arm_joint3, l_arm_joint4, l_arm_joint5, l_arm_joint6, l_arm_joint7)"
    );
    assert!(
        err("model = \"sciurus17_left_arm\"\nrest = [0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0]")
            .contains("l_arm_joint2 = 2 is outside its limits")
    );
}

#[test]
fn absolute_paths_mean_the_same_from_anywhere_and_survive_a_round_trip() {
    let rigs = rigs();
    let relative = RobotSpec {
        tool: Some(ToolSpec {
            xyz: [0.0, 0.0, 0.01],
            rpy: [0.0; 3],
        }),
        joints: [(
            "joint2".to_string(),
            JointServo {
                servo_model: Some("XM540-W270".into()),
                ..JointServo::default()
            },
        )]
        .into(),
        ..RobotSpec::urdf("robots/generic6.urdf", "base_link", "tool_link")
    };
    let absolute = relative.with_absolute_paths(Some(&rigs));
    let path = absolute.urdf.clone().unwrap();
    assert!(
        path.is_absolute() && path.ends_with("rigs/robots/generic6.urdf"),
        "{}",
        path.display()
    );
    assert_eq!(
        absolute.load(None).unwrap(),
        relative.load(Some(&rigs)).unwrap()
    );
    // Through TOML text, as the engine hands it to a plugin.
    let text = toml::to_string(&absolute).unwrap();
    let back: RobotSpec = toml::from_str(&text).unwrap();
    assert_eq!(back, absolute);
    // A built-in name stays a name; a model path becomes absolute.
    assert_eq!(
        RobotSpec::builtin("sciurus17_right_arm").with_absolute_paths(Some(&rigs)),
        RobotSpec::builtin("sciurus17_right_arm")
    );
    let model = RobotSpec::builtin("arms/mine.toml").with_absolute_paths(Some(Path::new("/rigs")));
    assert_eq!(model.model.as_deref(), Some("/rigs/arms/mine.toml"));
    let default_text = toml::to_string(&RobotSpec::default()).unwrap();
    assert_eq!(default_text.trim(), "model = \"sciurus17_left_arm\"");
}
