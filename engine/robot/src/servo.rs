//! What the simulator knows of each servo model, keyed by the model's name (`Joint::servo_model`).
//!
//! * ROBOTIS' specifications at 12 V: gear ratio, stall torque, stall current, no-load speed
//!   (the `datasheet` preset derives Kt = stall torque / stall current, R = 12 V / stall
//!   current, Kv = 12 V / no-load speed from them), and an assumed rotor inertia;
//! * the study's identified joint models (its Tables II and III), which it gives per joint
//!   group of the Sciurus17 — joints 1–2, joint 4, joints 3, 5, 6, 7 — and the groups are
//!   exactly the servo models (XM540-W270, XM540-W150, XM430-W350). They describe those servos
//!   *on the Sciurus17's links*; on another arm they are only a stand-in (the `paper` preset).
//!
//! The study names an "XM540-W350", which does not exist; the Sciurus17's joints 1–2 carry
//! XM540-W270s, joint 4 an XM540-W150, joints 3, 5, 6, 7 XM430-W350s (see the model files).

use std::f64::consts::TAU;

/// Supply voltage, V.
pub const SUPPLY_V: f64 = 12.0;
/// The X series' PWM command at full scale (PWM Limit's highest value, 100 % duty).
pub const PWM_LIMIT: f64 = 885.0;
/// The winding inductance assumed where the datasheet gives none, H.
pub const ASSUMED_INDUCTANCE_H: f64 = 1e-3;

/// A servo's DC motor as the output shaft sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motor {
    /// Torque constant, N·m/A.
    pub kt: f64,
    /// Back-EMF constant, V·s/rad.
    pub kv: f64,
    /// Winding resistance, Ω.
    pub resistance: f64,
    /// Winding inductance, H.
    pub inductance: f64,
    /// Motor turns per output turn.
    pub gear_ratio: f64,
}

/// The study's identified model of a joint driven by this servo (Tables II and III): the DC
/// motor at the output shaft and M(s) = A/(s² + B s + C) from torque to angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StudyModel {
    /// Torque constant, N·m/A.
    pub kt: f64,
    /// Winding resistance, Ω.
    pub resistance: f64,
    /// Back-EMF constant, V·s/rad.
    pub kv: f64,
    /// Winding inductance, H.
    pub inductance: f64,
    pub a: f64,
    pub b: f64,
    pub c: f64,
}

/// One servo model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoSpec {
    /// ROBOTIS' model name, e.g. "XM540-W270".
    pub model: &'static str,
    /// Motor turns per output turn.
    pub gear_ratio: f64,
    /// At 12 V: N·m, A, rev/min.
    pub stall_torque_nm: f64,
    pub stall_current_a: f64,
    pub no_load_rpm: f64,
    /// The motor's rotor inertia, kg·m², at the motor: ROBOTIS publishes none; we assume 1e-7
    /// kg·m² for the XM540's motor and 4e-8 for the XM430's. Reflected through the gear
    /// ([`ServoSpec::reflected_rotor_inertia`], times the gear ratio squared) it dominates the
    /// wrist, whose links weigh almost nothing about their own axes.
    pub rotor_inertia: f64,
    /// The study's identified model, where it has one.
    pub study: Option<StudyModel>,
}

impl ServoSpec {
    /// Torque constant from the datasheet, N·m/A: stall torque / stall current.
    pub fn kt(&self) -> f64 {
        self.stall_torque_nm / self.stall_current_a
    }

    /// Winding resistance from the datasheet, Ω: 12 V / stall current.
    pub fn resistance(&self) -> f64 {
        SUPPLY_V / self.stall_current_a
    }

    /// Back-EMF constant from the datasheet, V·s/rad: 12 V / no-load speed.
    pub fn kv(&self) -> f64 {
        let speed = self.no_load_rpm * TAU / 60.0;
        SUPPLY_V / speed
    }

    /// The motor from the datasheet (its inductance [`ASSUMED_INDUCTANCE_H`]).
    pub fn datasheet_motor(&self) -> Motor {
        Motor {
            kt: self.kt(),
            kv: self.kv(),
            resistance: self.resistance(),
            inductance: ASSUMED_INDUCTANCE_H,
            gear_ratio: self.gear_ratio,
        }
    }

    /// The motor as the study identified it (Table III), where it did.
    pub fn study_motor(&self) -> Option<Motor> {
        self.study.map(|study| Motor {
            kt: study.kt,
            kv: study.kv,
            resistance: study.resistance,
            inductance: study.inductance,
            gear_ratio: self.gear_ratio,
        })
    }

    /// The rotor inertia as the output shaft feels it, kg·m²: rotor inertia × gear ratio².
    pub fn reflected_rotor_inertia(&self) -> f64 {
        self.rotor_inertia * self.gear_ratio.powi(2)
    }
}

/// XM540-W270 (the Sciurus17's joints 1–2).
pub const XM540_W270: ServoSpec = ServoSpec {
    model: "XM540-W270",
    gear_ratio: 272.5,
    stall_torque_nm: 10.6,
    stall_current_a: 4.4,
    no_load_rpm: 30.0,
    rotor_inertia: 1e-7,
    study: Some(StudyModel {
        kt: 2.409,
        resistance: 2.5,
        kv: 0.678,
        inductance: 0.05,
        a: 0.112,
        b: 1.985,
        c: 1.308,
    }),
};

/// XM430-W350 (the Sciurus17's joints 3, 5, 6, 7).
pub const XM430_W350: ServoSpec = ServoSpec {
    model: "XM430-W350",
    gear_ratio: 353.5,
    stall_torque_nm: 4.1,
    stall_current_a: 2.3,
    no_load_rpm: 46.0,
    rotor_inertia: 4e-8,
    study: Some(StudyModel {
        kt: 1.783,
        resistance: 5.2,
        kv: 0.678,
        inductance: 0.05,
        a: 0.264,
        b: 1.532,
        c: 0.897,
    }),
};

/// XM540-W150 (the Sciurus17's joint 4).
pub const XM540_W150: ServoSpec = ServoSpec {
    model: "XM540-W150",
    gear_ratio: 152.3,
    stall_torque_nm: 7.3,
    stall_current_a: 4.4,
    no_load_rpm: 53.0,
    rotor_inertia: 1e-7,
    study: Some(StudyModel {
        kt: 1.659,
        resistance: 2.7,
        kv: 0.678,
        inductance: 0.05,
        a: 0.137,
        b: 1.352,
        c: 0.805,
    }),
};

/// Every servo model known here.
pub static SERVOS: [ServoSpec; 3] = [XM540_W270, XM430_W350, XM540_W150];

/// The servo model named `model` (exactly as ROBOTIS writes it), if known.
pub fn spec(model: &str) -> Option<&'static ServoSpec> {
    SERVOS.iter().find(|s| s.model == model)
}

/// The known models' names, comma-separated (for messages).
pub fn known_models() -> String {
    SERVOS
        .iter()
        .map(|s| s.model)
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_servo_of_the_sciurus17_is_known() {
        for arm in [
            crate::RobotModel::sciurus17_left_arm(),
            crate::RobotModel::sciurus17_right_arm(),
        ] {
            for j in &arm.joints {
                assert!(
                    spec(&j.servo_model).is_some(),
                    "{}: {}",
                    j.name,
                    j.servo_model
                );
            }
        }
        assert_eq!(
            spec("XM540-W350"),
            None,
            "the study's name for a servo that does not exist"
        );
        assert_eq!(known_models(), "XM540-W270, XM430-W350, XM540-W150");
    }
}
