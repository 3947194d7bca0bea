//! `wm = "auto"`: never a negative gain, an unstable loop or a PWM peak beyond the limit;
//! explicit ωm that fail are errors naming the joint, the reason and the working range.

mod common;

use common::*;
use proptest::prelude::*;
use servoscore_plugin_sdk::guest::{TunerPlugin, parse_config};
use servoscore_plugin_sdk::{ActuatorLimits, IdentifiedModel, JointModel, MotorParams, Tuner};
use servoscore_tuner_pmm::{Config, Pmm, Structure};

fn tuner(config: &str) -> Pmm {
    Pmm::new(parse_config::<Config>(config).unwrap()).unwrap()
}

fn one(m: &JointModel) -> IdentifiedModel {
    IdentifiedModel {
        joints: vec![m.clone()],
    }
}

/// The peak |u| of the loop for a step of `step` rad, by an independent RK4 run of plant and
/// controller (PID: the derivative's impulse left out, as the tuner's bound does).
fn simulated_peak(
    m: &JointModel,
    s: Structure,
    g: &servoscore_tuner_pmm::Pid,
    wm: f64,
    step: f64,
) -> f64 {
    let fastest = m
        .motor
        .map_or(0.0, |p| p.resistance / p.inductance)
        .max(10.0 * wm);
    let dt = 0.1 / fastest;
    let end = 30.0 / wm;
    let run = simulate(m, s, g, &|_| step, &|_| 0.0, 0.0, dt, end);
    run.u.iter().fold(0.0f64, |a, u| a.max(u.abs()))
}

fn arb_model() -> impl Strategy<Value = JointModel> {
    (
        (0.02f64..1.0, 0.2f64..5.0, 0.05f64..3.0),
        prop::option::weighted(
            0.8,
            (0.5f64..3.0, 0.05f64..3.0, 0.5f64..10.0, 0.005f64..0.1),
        ),
        prop::bool::weighted(0.6),
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(|((a, b, c), motor, limits, counts, period)| JointModel {
            joint: "l_arm_joint3".into(),
            a,
            b,
            c,
            motor: motor.map(|(kt, kv, resistance, inductance)| MotorParams {
                kt,
                kv,
                resistance,
                inductance,
                gear_ratio: Some(100.0),
            }),
            limits: (limits && motor.is_some()).then_some(ActuatorLimits {
                supply_voltage: 12.0,
                pwm_limit: 885.0,
                current_limit: 5.0,
            }),
            servo_model: None,
            counts_per_rad: counts.then_some(PULSES_PER_RAD),
            controller_period_s: period.then_some(0.001),
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

    #[test]
    fn auto_never_returns_a_negative_gain_or_an_unstable_loop(
        m in arb_model(),
        structure in 0usize..3,
        form in 0usize..6,
    ) {
        let config = format!(
            "structure = \"{}\"\nallow_structure_mismatch = true\nform = \"{}\"\nstep_rad = 0.2",
            STRUCTURES[structure], FORMS[form]
        );
        let t = tuner(&config);
        let s = t.settings().structure;
        match t.compute_gains(&one(&m)) {
            Ok(gains) => {
                let j = &gains.joints[0];
                prop_assert!(j.kp >= 0.0 && j.ki >= 0.0 && j.kd >= 0.0, "{:?}", j);
                let g = continuous(&m, j.kp, j.ki, j.kd);
                let (num, den) = plant_polynomials(&m);
                let (_, cd) = closed_loop(&num, &den, s, &g);
                let r = roots(&cd);
                prop_assert!(r.iter().all(|r| r.re < 0.0), "unstable: {:?} {:?}", r, j);
                let d = &t.designs(&one(&m)).unwrap()[0];
                if m.limits.is_some() {
                    let peak = simulated_peak(&m, s, &g, d.wm, 0.2);
                    prop_assert!(peak <= 885.0 * 1.005, "PWM peak {} at wm {}", peak, d.wm);
                }
            }
            Err(e) => {
                // PID on these plants always has a working ωm without limits (gains grow
                // with ωm, the loop stays stable); anything else must say why.
                prop_assert!(
                    !(s == Structure::Pid && m.limits.is_none()),
                    "PID without limits failed: {}", e
                );
                prop_assert!(e.0.contains("l_arm_joint3") && e.0.contains("no wm"), "{}", e);
            }
        }
    }
}

#[test]
fn auto_stays_inside_the_pwm_limit_and_is_the_fastest() {
    for group in 0..3 {
        let m = paper_model(group, true, true, true);
        for structure in STRUCTURES {
            let t = tuner(&format!(
                "structure = \"{structure}\"\nallow_structure_mismatch = true\nstep_rad = 0.2"
            ));
            let d = &t.designs(&one(&m)).unwrap()[0];
            let peak = d.actuator_peak.unwrap();
            // The PWM limit is what stops it: the peak is at the limit, and 1 % faster fails.
            assert!(peak <= 885.0 && peak > 880.0, "{structure}: {peak}");
            let faster = tuner(&format!(
                "structure = \"{structure}\"\nallow_structure_mismatch = true\nstep_rad = 0.2\nwm = {}",
                d.wm * 1.01
            ));
            let err = faster.compute_gains(&one(&m)).unwrap_err().0;
            assert!(
                err.contains("PWM peak") && err.contains("largest wm"),
                "{err}"
            );
            // A smaller step allows a faster ωm.
            let small = tuner(&format!(
                "structure = \"{structure}\"\nallow_structure_mismatch = true\nstep_rad = 0.05"
            ));
            assert!(small.designs(&one(&m)).unwrap()[0].wm > d.wm * 1.2);
        }
    }
}

#[test]
fn gain_limits_bound_auto() {
    // The Dynamixel X registers hold 16383: kd ≤ 16383/16 in the sim's units.
    let m = paper_model(0, true, true, true);
    let free = &tuner("step_rad = 0.2").designs(&one(&m)).unwrap()[0];
    assert!(free.gains.kd > 1023.9, "{:?}", free.gains);
    let bounded = &tuner("step_rad = 0.2\ngain_limits = [127.99, 0.24998, 1023.9]")
        .designs(&one(&m))
        .unwrap()[0];
    assert!(bounded.gains.kd <= 1023.9 && bounded.gains.kd > 1023.0);
    assert!(bounded.wm < free.wm);
    let named = &tuner("step_rad = 0.2\ngain_limits = \"dynamixel-x\"")
        .designs(&one(&m))
        .unwrap()[0];
    let raw = [
        named.gains.kp * 128.0,
        named.gains.ki * 65536.0,
        named.gains.kd * 16.0,
    ];
    assert!(raw.iter().all(|&r| r <= 16383.0), "{raw:?}");
    assert!(raw[2] > 16380.0, "{raw:?}");
    // An explicit ωm beyond the registers is refused.
    let err = tuner("gain_limits = \"dynamixel-x\"\nwm = 3.7")
        .compute_gains(&one(&m))
        .unwrap_err()
        .0;
    assert!(
        err.contains("kd = ") && err.contains("beyond its limit 1023.9375"),
        "{err}"
    );
}

#[test]
fn an_explicit_wm_that_fails_names_the_joint_gain_and_range() {
    let m = JointModel {
        joint: "l_arm_joint4".into(),
        ..paper_model(1, false, false, false)
    };
    let err = tuner("wm = 1").compute_gains(&one(&m)).unwrap_err().0;
    assert!(err.contains("l_arm_joint4"), "{err}");
    assert!(err.contains("Kd = -0.11"), "{err}");
    // The note's ωm_min for joints 3, 5, 6, 7 (PID on M): 1.080.
    assert!(err.contains("smallest wm that works is 1.080"), "{err}");
    // I-PD: Kd ≥ 0 from ωm = B/α2 = 1.532/1.782 on.
    let err = tuner("structure = \"i-pd\"\nallow_structure_mismatch = true\nwm = 0.5")
        .compute_gains(&one(&m))
        .unwrap_err()
        .0;
    assert!(err.contains("smallest wm that works is 0.8597"), "{err}");
    // Too fast for the motor's pole without limits: I-PD is unstable beyond ~31.6 rad/s (j1–2).
    let m = paper_model(0, true, false, false);
    let err = tuner("structure = \"i-pd\"\nallow_structure_mismatch = true\nwm = 40")
        .compute_gains(&one(&m))
        .unwrap_err()
        .0;
    assert!(
        err.contains("unstable") && err.contains("largest wm that works is 31.6"),
        "{err}"
    );
    let ok = tuner("structure = \"i-pd\"\nallow_structure_mismatch = true")
        .designs(&one(&m))
        .unwrap();
    assert!((ok[0].wm - 31.64).abs() < 0.01, "{}", ok[0].wm);
}

#[test]
fn a_joint_with_no_working_wm_is_an_error() {
    // Registers far too small for any ωm in the range.
    let m = JointModel {
        joint: "l_arm_joint2".into(),
        ..paper_model(0, false, false, false)
    };
    let err = tuner("gain_limits = [1e-9, 1e-12, 1e-9]")
        .compute_gains(&one(&m))
        .unwrap_err()
        .0;
    assert!(
        err.contains("l_arm_joint2") && err.contains("no wm") && err.contains("beyond its limit"),
        "{err}"
    );
}

#[test]
fn an_unstable_joint_matches_s2_and_s3_and_is_stable_on_the_true_plant() {
    // A negative spring (gravity tipping the joint): Ki = h0/δ1 would be < 0 at every ωm.
    let m = JointModel {
        joint: "l_arm_joint2".into(),
        c: -0.5,
        ..paper_model(0, false, false, false)
    };
    for structure in ["pid", "pi-d"] {
        let t = tuner(&format!(
            "structure = \"{structure}\"\nallow_structure_mismatch = true\nwm = 5\nmax_integral_time_s = 0"
        ));
        let d = &t.designs(&one(&m)).unwrap()[0];
        assert!(d.unstable_plant);
        let h = d.plant.h();
        assert!(h[0] < 0.0);
        let [d1, d2, d3] = t.settings().reference.deltas(5.0);
        let g = d.continuous;
        assert!(
            (g.ki - (-h[0]) / d1).abs() < 1e-9 * g.ki.abs().max(1.0),
            "{g:?}"
        );
        if structure == "pid" {
            // s h = δ(s)·(Ki + Kp s + Kd s²) in s² and s³.
            assert!((h[1] - (d1 * g.kp + d2 * g.ki)).abs() < 1e-9 * h[1].abs().max(1.0));
            assert!(
                (h[2] - (d1 * g.kd + d2 * g.kp + d3 * g.ki)).abs() < 1e-9 * h[2].abs().max(1.0)
            );
        }
        let (num, den) = plant_polynomials(&m);
        let s = t.settings().structure;
        let (_, cd) = closed_loop(&num, &den, s, &g);
        assert!(
            roots(&cd).iter().all(|r| r.re < 0.0),
            "{structure}: unstable"
        );
    }
    // I-PD needs no change: Ki = h2/δ3 does not depend on the spring.
    let t = tuner("structure = \"i-pd\"\nallow_structure_mismatch = true\nwm = 5");
    let d = &t.designs(&one(&m)).unwrap()[0];
    assert!(d.unstable_plant && d.continuous.kp > 0.0);
}

#[test]
fn no_spring_no_integrator() {
    // C = 0 (h0 = 0): PID gives Ki = 0, a PD; the loop is still checked (its pole at s = 0 is
    // the absent integrator's and cancels).
    let m = JointModel {
        c: 0.0,
        ..paper_model(0, false, false, false)
    };
    let g = &tuner("wm = 3\nmax_integral_time_s = 0")
        .compute_gains(&one(&m))
        .unwrap()
        .joints[0];
    assert_eq!(g.ki, 0.0);
    assert!(g.kp > 0.0 && g.kd > 0.0);
}

#[test]
fn a_slow_matched_integral_is_raised_to_kp_over_the_longest_integral_time() {
    // No spring: the matched Ki is 0. Only when asked (max_integral_time_s = 3) does it become
    // Kp/3 s; the rest of the design is the matched one, and the loop is checked (stable) as
    // it then is. The gains say so, with the moments the loop then has.
    let m = JointModel {
        c: 0.0,
        ..paper_model(0, false, false, false)
    };
    let matched = &tuner("wm = 3\nmax_integral_time_s = 0")
        .designs(&one(&m))
        .unwrap()[0];
    let default = &tuner("wm = 3").designs(&one(&m)).unwrap()[0];
    assert_eq!(default, matched, "the floor is off by default");
    let raised = &tuner("wm = 3\nmax_integral_time_s = 3\nrestore_moments = false")
        .designs(&one(&m))
        .unwrap()[0];
    assert!(!matched.integral_raised && raised.integral_raised);
    let (kept, lost) = (
        matched.gains.design.as_ref().unwrap(),
        raised.gains.design.as_ref().unwrap(),
    );
    assert_eq!(
        (kept.integral_floor_s, lost.integral_floor_s),
        (None, Some(3.0))
    );
    assert!(
        (lost.loop_moments[0] - lost.reference_moments[0]).abs() > 1e-3,
        "{lost:?}"
    );
    assert_eq!(
        raised.gains.prefilter, None,
        "PID without restoring needs no prefilter"
    );
    // By default the raised loop gets a prefilter that restores the matching (same feedback).
    let restored = &tuner("wm = 3\nmax_integral_time_s = 3")
        .designs(&one(&m))
        .unwrap()[0];
    assert_eq!(restored.continuous, raised.continuous);
    let design = restored.gains.design.as_ref().unwrap();
    assert_eq!(design.integral_floor_s, Some(3.0));
    for k in 0..3 {
        let d = design.reference_moments[k];
        assert!(
            (design.loop_moments[k] - d).abs() <= 1e-9 * d.abs(),
            "{design:?}"
        );
    }
    assert_eq!(raised.continuous.kp, matched.continuous.kp);
    assert_eq!(raised.continuous.kd, matched.continuous.kd);
    assert!((raised.continuous.ki - raised.continuous.kp / 3.0).abs() < 1e-12);
    let (num, den) = plant_polynomials(&m);
    let (_, cd) = closed_loop(&num, &den, Structure::Pid, &raised.continuous);
    assert!(roots(&cd).iter().all(|r| r.re < 0.0));
    // A longer limit raises it less; a joint whose matched Ki is fast enough keeps it.
    let longer = &tuner("wm = 3\nmax_integral_time_s = 50")
        .designs(&one(&m))
        .unwrap()[0];
    assert!((longer.continuous.ki - longer.continuous.kp / 50.0).abs() < 1e-12);
    let sprung = paper_model(0, false, false, false);
    let kept = &tuner("wm = 3\nmax_integral_time_s = 5")
        .designs(&one(&sprung))
        .unwrap()[0];
    assert!(!kept.integral_raised, "{:?}", kept.continuous);
    let err = Pmm::new(parse_config::<Config>("max_integral_time_s = -1").unwrap())
        .unwrap_err()
        .0;
    assert!(err.contains("max_integral_time_s = -1"), "{err}");
}
