//! The robot belongs to the rig: the Sciurus17's right arm and a URDF arm play Mary in the
//! simulator, and a rig whose robot and hardware disagree, or whose URDF is broken, is refused
//! before anything moves, naming what is wrong.

use std::path::Path;

use servoscore::perform::{PerformError, PerformOptions, perform};
use servoscore::rig::setup::SetupError;
use servoscore::rig::{Rig, RigError};
use servoscore_score::SourceFile;
use servoscore_tests::workspace_root;

fn mary() -> SourceFile {
    let path = workspace_root().join("scores/mary.score");
    SourceFile::new(
        path.display().to_string(),
        std::fs::read_to_string(&path).unwrap(),
    )
}

fn play_mary_on(rig_file: &str) -> servoscore::perform::Performed {
    let rig = Rig::load(&workspace_root().join(rig_file))
        .unwrap_or_else(|e| panic!("{rig_file}: {}", e.render()));
    perform(&mary(), &rig, &PerformOptions::default()).unwrap_or_else(|e| panic!("{rig_file}: {e}"))
}

#[test]
fn the_right_arm_plays_mary_in_the_simulator() {
    let performed = play_mary_on("rigs/sciurus17-right-arm.toml");
    assert_eq!(performed.arm.joints[0].name, "r_arm_joint1");
    assert_eq!(performed.arm.joints[0].servo_id, 2);
    let summary = &performed.report.summary;
    assert_eq!(
        (summary.notes, summary.heard, summary.separated),
        (26, 26, 26)
    );
    // The mirror image of the built-in rig: the same notes, as flat as the left arm plays them
    // with the nominal calibration.
    for note in &performed.report.notes {
        let cents = note.cents_error.unwrap();
        assert!((-70.0..-20.0).contains(&cents), "{note:?}");
        assert!(note.onset_error_ms.unwrap().abs() < 30.0, "{note:?}");
    }
    // The fingertip stays on the right side of the body.
    let last = performed.log.measured.last().unwrap();
    assert!(performed.arm.tool_position(last, &performed.tool).y < 0.0);
}

#[test]
fn a_urdf_arm_plays_mary_in_the_simulator() {
    let performed = play_mary_on("rigs/generic6-urdf.toml");
    assert_eq!(performed.arm.dof(), 6);
    let summary = &performed.report.summary;
    assert_eq!(
        (summary.notes, summary.heard, summary.separated),
        (26, 26, 26)
    );
    for note in &performed.report.notes {
        assert!(note.cents_error.unwrap().abs() < 100.0, "{note:?}");
        assert!(note.onset_error_ms.unwrap().abs() < 50.0, "{note:?}");
    }
}

/// A rig in a temporary folder (the built-in rig with `edit` applied), loaded.
fn rig_with(dir: &Path, edit: impl Fn(String) -> String) -> Result<Rig, RigError> {
    let text = edit(std::fs::read_to_string(workspace_root().join("rigs/sim.toml")).unwrap());
    let path = dir.join("rig.toml");
    std::fs::write(&path, text).unwrap();
    Rig::load(&path)
}

#[test]
fn a_hardware_whose_joints_differ_from_the_robots_is_refused_naming_both_lists() {
    let dir = tempfile::tempdir().unwrap();
    // The engine plans for the right arm; the simulator is told to simulate the left one.
    let rig = rig_with(dir.path(), |t| {
        t.replace(
            "[robot]\nmodel = \"sciurus17_left_arm\"",
            "[robot]\nmodel = \"sciurus17_right_arm\"",
        )
        .replace(
            "[hardware.config.otamatone]",
            "[hardware.config.robot]\nmodel = \"sciurus17_left_arm\"\n[hardware.config.otamatone]",
        )
    })
    .unwrap();
    let err = perform(&mary(), &rig, &PerformOptions::default()).unwrap_err();
    let PerformError::Setup(SetupError::JointMismatch { .. }) = &err else {
        panic!("{err}");
    };
    let message = err.to_string();
    for needle in [
        "l_arm_joint1",
        "r_arm_joint1",
        "built-in plugin 'sim'",
        "sciurus17",
    ] {
        assert!(message.contains(needle), "{needle}: {message}");
    }
}

#[test]
fn a_broken_urdf_is_refused_naming_the_rig_line_the_file_and_the_link() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        workspace_root().join("rigs/robots/generic6.urdf"),
        dir.path().join("arm.urdf"),
    )
    .unwrap();
    let rig = |robot: &str| {
        rig_with(dir.path(), |t| {
            t.replace("[robot]\nmodel = \"sciurus17_left_arm\"", robot)
        })
    };
    // A tip link the file does not have.
    let err =
        rig("[robot]\nurdf = \"arm.urdf\"\nbase_link = \"base_link\"\ntip_link = \"no_such_link\"")
            .unwrap_err();
    let shown = err.render();
    assert!(shown.contains("rig.toml:"), "{shown}");
    assert!(shown.contains("arm.urdf"), "{shown}");
    assert!(shown.contains("no_such_link"), "{shown}");
    // A URDF that is not there: the path, relative to the rig file.
    let err =
        rig("[robot]\nurdf = \"missing.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool0\"")
            .unwrap_err();
    let shown = err.render();
    assert!(shown.contains("missing.urdf"), "{shown}");
    // Not XML at all.
    std::fs::write(dir.path().join("bad.urdf"), "<robot name=\"x\"><link name=").unwrap();
    let err = rig("[robot]\nurdf = \"bad.urdf\"\nbase_link = \"base_link\"\ntip_link = \"tool0\"")
        .unwrap_err();
    assert!(err.render().contains("bad.urdf"), "{}", err.render());
}
