//! Feedforward from the inverse model, the loop's ramp lag and the move-based actuator check.

mod common;

use common::*;
use servoscore_plugin_sdk::guest::{TunerPlugin, parse_config};
use servoscore_plugin_sdk::{ActuatorLimits, IdentifiedModel, JointModel, MotorParams, Tuner};
use servoscore_tuner_pmm::{Config, Pmm, lti, poly};

fn tuner(config: &str) -> Pmm {
    Pmm::new(parse_config::<Config>(config).unwrap()).unwrap()
}

fn one(m: &JointModel) -> IdentifiedModel {
    IdentifiedModel {
        joints: vec![m.clone()],
    }
}

/// A rigid link on an XM540-W270 as `servoscore identify` finds it on the `datasheet` preset
/// (joint 1: A 33.1, B ≈ 0, C 50), with the servo's motor, limits and units.
fn datasheet_joint(a: f64) -> JointModel {
    JointModel {
        joint: "l_arm_joint1".into(),
        a,
        b: 0.0,
        c: 50.0,
        motor: Some(MotorParams {
            kt: 2.409,
            kv: 3.8197,
            resistance: 2.727,
            inductance: 0.001,
            gear_ratio: Some(272.5),
        }),
        limits: Some(ActuatorLimits {
            supply_voltage: 12.0,
            pwm_limit: 885.0,
            current_limit: 1.66,
        }),
        servo_model: Some("XM540-W270".into()),
        counts_per_rad: Some(PULSES_PER_RAD),
        controller_period_s: Some(0.001),
    }
}

/// The peak tracking error |r − y| of the loop (gains `g`, feedforward `ff`, continuous units)
/// for a minimum-jerk move of `size` counts in `seconds`.
fn peak_error(
    m: &JointModel,
    g: &servoscore_tuner_pmm::Pid,
    ff: [f64; 2],
    size: f64,
    seconds: f64,
) -> f64 {
    let (num, den) = plant_polynomials(m);
    let ry = [g.ki, g.kp, g.kd];
    let forward = poly::add(&ry, &[0.0, 0.0, ff[0], ff[1]]);
    let cden = poly::add(&poly::shift(&den), &poly::mul(&num, &ry));
    let e_num = poly::add(&cden, &poly::scale(&poly::mul(&num, &forward), -1.0));
    let input = |t: f64| lti::min_jerk(size, seconds, t);
    lti::smooth_input_peak(&e_num, &cden, &input, seconds, 5.0).unwrap()
}

#[test]
fn feedforward_is_the_inverse_model_in_hardware_units_and_cuts_the_tracking_error() {
    for (group, m) in [datasheet_joint(33.1), paper_model(1, true, false, true)]
        .iter()
        .enumerate()
    {
        let wm = [100.0, 3.0][group];
        let config = format!("wm = {wm}\nmove_rad = 0.02");
        let plain = &tuner(&config).designs(&one(m)).unwrap()[0];
        let ff = &tuner(&format!("{config}\nfeedforward = true"))
            .designs(&one(m))
            .unwrap()[0];
        // The same feedback gains; u_ff = h1 ṙ + h2 r̈ in counts per T and per T² (T = 1 ms).
        assert_eq!(plain.continuous, ff.continuous);
        let h = ff.plant.h();
        let t = 0.001;
        assert!((ff.gains.feedforward_velocity - h[1] / t).abs() < 1e-9 * (h[1] / t));
        assert!(
            (ff.gains.feedforward_acceleration - h[2] / (t * t)).abs() < 1e-9 * (h[2] / (t * t))
        );
        assert_eq!(plain.gains.feedforward_velocity, 0.0);
        // The ramp lag is δ1 = α1/ωm with and without feedforward (u_ff leaves the spring out).
        let d1 = 2.171 / wm;
        assert!(
            (plain.gains.lag_s - d1).abs() < 1e-6,
            "{}",
            plain.gains.lag_s
        );
        assert!((ff.gains.lag_s - d1).abs() < 1e-6, "{}", ff.gains.lag_s);
        // A 0.05 rad move in 1 s: the feedforward leaves a small fraction of the error.
        let size = 0.05 * m.counts_per_rad.unwrap();
        let without = peak_error(m, &plain.continuous, [0.0, 0.0], size, 1.0);
        let with = peak_error(m, &ff.continuous, ff.feedforward, size, 1.0);
        // The spring h0 is not fed forward: the paper's stiff joints keep more of the error.
        let bound = [0.25, 0.5][group];
        assert!(with < bound * without, "group {group}: {with} vs {without}");
    }
}

#[test]
fn the_move_check_bounds_what_the_motor_can_do_and_the_sampling_bounds_wm() {
    let m = datasheet_joint(33.1);
    // 0.45 rad in 0.3 s peaks at 2.8 rad/s: the back-EMF alone takes 10.7 of the 12 V.
    let ok = &tuner("move_rad = 0.45\nmove_s = 0.3")
        .designs(&one(&m))
        .unwrap()[0];
    let peak = ok.actuator_peak.unwrap();
    assert!(peak > 700.0 && peak <= 885.0, "{peak}");
    // The fastest ωm is the sampling bound: ωm·T ≤ 0.3 at T = 1 ms.
    assert!((ok.wm - 300.0).abs() < 1e-3, "{}", ok.wm);
    let err = tuner("wm = 400").compute_gains(&one(&m)).unwrap_err().0;
    assert!(
        err.contains("sampled every 1 ms") && err.contains("largest wm that works is 300"),
        "{err}"
    );
    // 0.6 rad in 0.3 s (3.75 rad/s) needs more than 12 V at every ωm.
    let err = tuner("move_rad = 0.6\nmove_s = 0.3")
        .compute_gains(&one(&m))
        .unwrap_err()
        .0;
    assert!(
        err.contains("no wm")
            && err.contains("PWM peak")
            && err.contains("0.6000 rad move in 0.300 s"),
        "{err}"
    );
    // The per-joint move overrides the default.
    let err = tuner(&format!(
        "move_rad = 0.45\nmove_s = 0.3\n[moves]\n{} = [0.6, 0.3]",
        m.joint
    ))
    .compute_gains(&one(&m))
    .unwrap_err()
    .0;
    assert!(err.contains("0.6000 rad move"), "{err}");
}

#[test]
fn feedforward_beyond_the_registers_is_held_at_the_limit() {
    // A heavier link (A = 20) asks for more acceleration feedforward than the X series'
    // register holds (h2/T² = R/(A Kt) · 885/12 / (4096/2π) / T² ≈ 6400 > 4095.75).
    let config = "wm = 100\nmove_rad = 0.02\nfeedforward = true\ngain_limits = \"dynamixel-x\"";
    let fits = &tuner(config).designs(&one(&datasheet_joint(33.1))).unwrap()[0];
    assert!(fits.gains.feedforward_acceleration < 4095.75);
    let heavy = datasheet_joint(20.0);
    let d = &tuner(config).designs(&one(&heavy)).unwrap()[0];
    assert_eq!(d.gains.feedforward_acceleration, 4095.75);
    assert!(d.plant.h()[2] / 1e-6 > 6000.0);
    // The design's continuous feedforward is what the register holds.
    assert!((d.feedforward[1] - 4095.75e-6).abs() < 1e-12);
    let free = &tuner("wm = 100\nmove_rad = 0.02\nfeedforward = true")
        .designs(&one(&heavy))
        .unwrap()[0];
    assert!(free.gains.feedforward_acceleration > 6000.0);
}
