//! End to end in the `sim` plugin: the tuner's gains, in the servo's units (counts, PWM, the
//! firmware's 1 ms time unit), make the simulated joint 1 move as the tuner's continuous
//! loop predicts; the same numbers without the 1 ms conversion do not.

mod common;

use common::*;
use servoscore_plugin_sdk::abi::GOAL_POSITION;
use servoscore_plugin_sdk::guest::{TunerPlugin, parse_config};
use servoscore_plugin_sdk::{
    Gains, Hardware, IdentifiedModel, JointGains, JointGoal, JointState, Tuner,
};
use servoscore_sim::{Preset, Sim, SimConfig};
use servoscore_tuner_pmm::{Config, Pmm, Structure};

const STEP: f64 = 0.1;
const MOVE_S: f64 = 1.0;
const END_S: f64 = 4.0;

/// A minimum-jerk move of STEP rad over MOVE_S.
fn r(t: f64) -> f64 {
    let x = (t / MOVE_S).clamp(0.0, 1.0);
    STEP * (10.0 * x.powi(3) - 15.0 * x.powi(4) + 6.0 * x.powi(5))
}

fn rdot(t: f64) -> f64 {
    let x = (t / MOVE_S).clamp(0.0, 1.0);
    STEP * (30.0 * x.powi(2) - 60.0 * x.powi(3) + 30.0 * x.powi(4)) / MOVE_S
}

/// Joint 1's angle (from its start) every 1 ms in the sim with `gains` on joint 1.
fn run_sim(gains: &JointGains) -> Vec<f64> {
    let mut sim = Sim::new(&SimConfig {
        preset: Preset::Paper,
        rate_hz: 1000.0,
        seed: 0,
        noise_pulses: 0.0,
        otamatone: None,
        robot: None,
    })
    .unwrap();
    sim.open().unwrap();
    sim.set_gains(&Gains {
        joints: vec![gains.clone()],
    })
    .unwrap();
    let start = sim.angles();
    let mut states = vec![JointState::default(); start.len()];
    let mut out = vec![0.0];
    for k in 0..(END_S * 1000.0) as usize {
        let t = k as f64 * 1e-3;
        let goals: Vec<JointGoal> = start
            .iter()
            .enumerate()
            .map(|(i, &q)| JointGoal {
                position: if i == 0 { q + r(t) } else { q },
                mode: GOAL_POSITION,
                ..JointGoal::default()
            })
            .collect();
        sim.write_goals(&goals).unwrap();
        sim.read_states(&mut states).unwrap();
        out.push(sim.angles()[0] - start[0]);
    }
    out
}

#[test]
fn the_sims_joint_follows_the_tuned_loop() {
    let (a, b, c, kt, res) = PAPER[0];
    let m = servoscore_plugin_sdk::JointModel {
        joint: "l_arm_joint1".into(),
        ..paper_model(0, true, true, true)
    };
    // The sim's paper preset is exactly this model.
    let p = servoscore_sim::joint_params(Preset::Paper, 0);
    assert_eq!(
        (p.kt, p.resistance, p.kv, p.inductance),
        (kt, res, 0.678, 0.05)
    );
    assert_eq!(
        p.mechanics,
        servoscore_sim::Mechanics::Identified { a, b, c }
    );

    let tuner = Pmm::new(parse_config::<Config>("wm = 2").unwrap()).unwrap();
    let gains = tuner
        .compute_gains(&IdentifiedModel {
            joints: vec![m.clone()],
        })
        .unwrap()
        .joints
        .remove(0);
    // Inside the registers (0–16383 raw), so the sim applies them (rounded) as given.
    assert!(
        gains.kp * 128.0 < 16383.0 && gains.ki * 65536.0 < 16383.0 && gains.kd * 16.0 < 16383.0
    );

    // The tuner's loop, continuous: counts and PWM, Ki per s, Kd in s.
    let g = continuous(&m, gains.kp, gains.ki, gains.kd);
    let dt = 1e-4;
    let predicted = simulate(&m, Structure::Pid, &g, &r, &rdot, 0.0, dt, END_S);
    let every_ms: Vec<f64> = predicted.theta.iter().step_by(10).copied().collect();

    let measured = run_sim(&gains);
    let worst = measured
        .iter()
        .zip(&every_ms)
        .fold(0.0f64, |w, (y, p)| w.max((y - p).abs()));
    assert!(
        worst < 0.02 * STEP,
        "the sim's joint is {worst} rad from the tuner's prediction (gains {gains:?})"
    );
    // It moved where it was sent (at 4 s still 3.7 % beyond: the PMM loop's slow pole next to
    // the controller's zero decays over seconds, in the prediction and in the sim alike).
    let last = *measured.last().unwrap();
    assert!((last - STEP).abs() < 0.05 * STEP, "{last}");

    // Without the 1 ms conversion (ki, kd as continuous Ki, Kd) it is another loop.
    let unconverted = JointGains {
        ki: g.ki,
        kd: g.kd,
        ..gains.clone()
    };
    let wrong = run_sim(&unconverted);
    let off = wrong
        .iter()
        .zip(&every_ms)
        .fold(0.0f64, |w, (y, p)| w.max((y - p).abs()));
    assert!(off > 0.1 * STEP, "{off}");
}
