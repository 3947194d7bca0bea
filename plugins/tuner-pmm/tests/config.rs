//! The configuration: defaults, what it says about itself, and clear errors.

use servoscore_plugin_sdk::guest::{TunerPlugin, parse_config};
use servoscore_plugin_sdk::{JointModel, Tuner};
use servoscore_tuner_pmm::{Config, Pmm, Structure, TestMove, Wm};

fn build(text: &str) -> Result<Pmm, String> {
    let config = parse_config::<Config>(text).map_err(|e| e.0)?;
    Pmm::new(config).map_err(|e| e.0)
}

fn error(text: &str) -> String {
    match build(text) {
        Ok(_) => panic!("{text:?} was accepted"),
        Err(e) => e,
    }
}

#[test]
fn defaults() {
    let t = build("").unwrap();
    let s = t.settings();
    assert_eq!(s.structure, Structure::Pid);
    assert_eq!(s.reference.name, "itae");
    assert_eq!((s.reference.alpha1, s.reference.alpha2), (2.171, 1.782));
    assert_eq!(s.wm, Wm::Auto);
    assert_eq!(
        s.test_move,
        TestMove::MinJerk {
            rad: 0.2,
            seconds: 0.2
        }
    );
    assert!(s.moves.is_empty());
    assert_eq!(s.wm_range, (0.1, 1000.0));
    assert_eq!(s.gain_limits, None);
    assert!(!s.feedforward);
    assert_eq!(s.feedforward_limit, None);
}

#[test]
fn test_moves_and_feedforward() {
    let s = build("step_rad = 0.1").unwrap().settings().clone();
    assert_eq!(s.test_move, TestMove::Step { rad: 0.1 });
    let s = build(
        "move_rad = 0.05\nmove_s = 0.1\nfeedforward = true\ngain_limits = \"dynamixel-x\"\n\
         [moves]\nl_arm_joint1 = [0.02, 0.08]",
    )
    .unwrap()
    .settings()
    .clone();
    assert_eq!(
        s.test_move,
        TestMove::MinJerk {
            rad: 0.05,
            seconds: 0.1
        }
    );
    assert_eq!(
        s.test_move("l_arm_joint1"),
        TestMove::MinJerk {
            rad: 0.02,
            seconds: 0.08
        }
    );
    assert_eq!(s.test_move("l_arm_joint2"), s.test_move);
    assert!(s.feedforward);
    assert_eq!(s.feedforward_limit, Some(16383.0 / 4.0));
    let e = error("step_rad = 0.1\nmove_rad = 0.1");
    assert!(e.contains("either step_rad or move_rad"), "{e}");
    let e = error("move_s = 0");
    assert!(e.contains("move_s = 0 must be a positive number"), "{e}");
    let e = error("[moves]\nl_arm_joint1 = [0.1, -1]");
    assert!(e.contains("moves.l_arm_joint1[1] (s) = -1"), "{e}");
}

#[test]
fn every_key() {
    let t = build(
        "structure = \"i-pd\"\nallow_structure_mismatch = true\nalpha = [2.5, 2.0]\nwm = 4\n\
         step_rad = 0.1\nwm_min = 0.5\nwm_max = 50\ngain_limits = [100, 0.25, 1000]",
    )
    .unwrap();
    let s = t.settings();
    assert_eq!(s.structure, Structure::IPd);
    assert_eq!((s.reference.alpha1, s.reference.alpha2), (2.5, 2.0));
    assert_eq!(s.wm, Wm::Fixed(4.0));
    assert_eq!(s.wm_range, (0.5, 50.0));
    assert_eq!(s.gain_limits, Some([100.0, 0.25, 1000.0]));
    assert_eq!(
        build("gain_limits = \"dynamixel-x\"")
            .unwrap()
            .settings()
            .gain_limits,
        Some([16383.0 / 128.0, 16383.0 / 65536.0, 16383.0 / 16.0])
    );
    assert_eq!(build("wm = 2.5").unwrap().settings().wm, Wm::Fixed(2.5));
    assert_eq!(build("wm = \"auto\"").unwrap().settings().wm, Wm::Auto);
    for form in [
        "itae",
        "itae-gl",
        "binomial",
        "butterworth",
        "bessel",
        "cdm",
    ] {
        assert_eq!(
            build(&format!("form = \"{form}\""))
                .unwrap()
                .settings()
                .reference
                .name,
            form
        );
    }
}

#[test]
fn the_description_names_method_structure_and_form() {
    let d = build("form = \"bessel\"").unwrap().describe();
    assert_eq!(d.name, "pmm");
    for part in [
        "partial model matching",
        "Kitamori",
        "pid",
        "Bessel",
        "2.4662",
        "auto",
    ] {
        assert!(d.description.contains(part), "{part}: {}", d.description);
    }
    let d = build("structure = \"pi-d\"\nallow_structure_mismatch = true\nwm = 3")
        .unwrap()
        .describe();
    for part in ["pi-d", "Kd s y", "ITAE optimum", "ωm = 3 rad/s"] {
        assert!(d.description.contains(part), "{part}: {}", d.description);
    }
}

#[test]
fn errors_are_clear() {
    let e = error("structure = \"pd\"");
    assert!(
        e.contains("unknown variant `pd`") && e.contains("`pi-d`"),
        "{e}"
    );
    let e = error("form = \"chebyshev\"");
    assert!(
        e.contains("unknown form \"chebyshev\"") && e.contains("bessel"),
        "{e}"
    );
    let e = error("wm = -2");
    assert!(e.contains("wm = -2 must be a positive number"), "{e}");
    let e = error("wm = 0");
    assert!(e.contains("wm = 0"), "{e}");
    let e = error("wm = \"fast\"");
    assert!(e.contains("wm = \"fast\"") && e.contains("\"auto\""), "{e}");
    let e = error("wm = true");
    assert!(e.contains("a number of rad/s or \"auto\""), "{e}");
    let e = error("form = \"itae\"\nalpha = [2, 2]");
    assert!(e.contains("either form or alpha"), "{e}");
    let e = error("alpha = [0.5, 1.0]");
    assert!(e.contains("unstable unless α1·α2 > 1"), "{e}");
    let e = error("alpha = [-1, 3]");
    assert!(e.contains("alpha[0] = -1"), "{e}");
    let e = error("omega = 3");
    assert!(e.contains("unknown field `omega`"), "{e}");
    let e = error("step_rad = -0.1");
    assert!(e.contains("step_rad = -0.1"), "{e}");
    let e = error("wm_min = 10\nwm_max = 5");
    assert!(e.contains("wm_min = 10 must be below wm_max = 5"), "{e}");
    let e = error("gain_limits = [1, 0, 1]");
    assert!(e.contains("gain_limits (ki)"), "{e}");
    let e = error("gain_limits = [1, 2]");
    assert!(e.contains("[kp, ki, kd]"), "{e}");
    let e = error("gain_limits = \"xl320\"");
    assert!(
        e.contains("gain_limits = \"xl320\"") && e.contains("dynamixel-x"),
        "{e}"
    );
}

#[test]
fn two_dof_structures_come_with_their_prefilter() {
    // Realised exactly on PID hardware by the prefilter the gains carry, so no consent is
    // needed; the old consent key still loads (older configurations).
    for s in ["pi-d", "i-pd"] {
        for config in [
            format!("structure = \"{s}\""),
            format!("structure = \"{s}\"\nallow_structure_mismatch = true"),
        ] {
            assert!(build(&config).is_ok(), "{config}");
        }
    }
}

#[test]
fn model_errors_name_the_joint() {
    let tuner = build("").unwrap();
    let joint = |a: f64| JointModel {
        joint: "l_arm_joint5".into(),
        a,
        b: 1.5,
        c: 0.9,
        motor: None,
        limits: Some(servoscore_plugin_sdk::ActuatorLimits {
            supply_voltage: 12.0,
            pwm_limit: 885.0,
            current_limit: 1.0,
        }),
        servo_model: None,
        counts_per_rad: None,
        controller_period_s: None,
    };
    let model = |j| servoscore_plugin_sdk::IdentifiedModel { joints: vec![j] };
    let e = tuner.compute_gains(&model(joint(0.2))).unwrap_err().0;
    assert!(
        e.contains("l_arm_joint5") && e.contains("needs the motor"),
        "{e}"
    );
    let e = tuner.compute_gains(&model(joint(-0.2))).unwrap_err().0;
    assert!(e.contains("l_arm_joint5") && e.contains("a = -0.2"), "{e}");
    let mut j = joint(0.2);
    j.limits = None;
    j.counts_per_rad = Some(-3.0);
    let e = tuner.compute_gains(&model(j)).unwrap_err().0;
    assert!(e.contains("counts_per_rad = -3"), "{e}");
}
