//! The X-series models the plugin knows, their model numbers and the control-table items and
//! units it uses (ROBOTIS e-Manual, XM540-W270 / XM540-W150 / XM430-W350 pages; see
//! `shared/reference/dynamixel.md` for the sources and the checked arithmetic).

use serde::{Deserialize, Serialize};

/// An X-series servo model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Model {
    #[serde(rename = "XM540-W270")]
    Xm540W270,
    #[serde(rename = "XM540-W150")]
    Xm540W150,
    #[serde(rename = "XM430-W350")]
    Xm430W350,
}

impl Model {
    /// Every model, for lookups.
    pub const ALL: [Model; 3] = [Model::Xm540W270, Model::Xm540W150, Model::Xm430W350];

    /// The Model Number item (address 0).
    pub fn number(self) -> u16 {
        match self {
            Model::Xm540W270 => 1120,
            Model::Xm540W150 => 1130,
            Model::Xm430W350 => 1020,
        }
    }

    /// The model with this model number.
    pub fn from_number(number: u16) -> Option<Model> {
        Model::ALL.into_iter().find(|m| m.number() == number)
    }

    /// The name ROBOTIS sells it under.
    pub fn name(self) -> &'static str {
        match self {
            Model::Xm540W270 => "XM540-W270",
            Model::Xm540W150 => "XM540-W150",
            Model::Xm430W350 => "XM430-W350",
        }
    }

    /// Stall torque / stall current at 12 V, N·m/A (2.409, 1.659, 1.783): the default torque
    /// constant that turns Present Current into an effort and an effort goal into Goal Current.
    pub fn torque_constant(self) -> f64 {
        match self {
            Model::Xm540W270 => 10.6 / 4.4,
            Model::Xm540W150 => 7.3 / 4.4,
            Model::Xm430W350 => 4.1 / 2.3,
        }
    }

    /// The factory (and largest) Current Limit (address 38), raw units of 2.69 mA.
    pub fn current_limit(self) -> u16 {
        match self {
            Model::Xm540W270 | Model::Xm540W150 => 2047,
            Model::Xm430W350 => 1193,
        }
    }

    /// The factory Velocity Limit (address 44), raw units of 0.229 rev/min: the current
    /// e-Manual pages' control tables (the ones with Default Value / Range / Unit columns).
    /// (Older revisions of the pages said 350 for the XM430-W350 and 380 for the XM540-W150.)
    pub fn velocity_limit(self) -> u32 {
        match self {
            Model::Xm540W270 => 128,
            Model::Xm540W150 => 230,
            Model::Xm430W350 => 200,
        }
    }
}

impl std::fmt::Display for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Encoder pulses per turn.
pub const PULSES_PER_REV: f64 = 4096.0;
/// One encoder pulse, rad (2π/4096): the position goal's step.
pub const RAD_PER_PULSE: f64 = std::f64::consts::TAU / PULSES_PER_REV;
/// One unit of Present Velocity, rad/s (0.229 rev/min).
pub const RAD_S_PER_VELOCITY_UNIT: f64 = 0.229 * std::f64::consts::TAU / 60.0;
/// One unit of Present/Goal Current, A (2.69 mA).
pub const AMPS_PER_CURRENT_UNIT: f64 = 0.00269;
/// The register gains' scales: raw = controller gain × scale (P, I, D, feedforward 1st/2nd),
/// and the largest value of a gain register (the SDK's, shared with the `sim` plugin).
pub use servoscore_plugin_sdk::x_series::{
    D_SCALE, FF_SCALE, I_SCALE, P_SCALE, REGISTER_MAX as GAIN_MAX,
};
/// The factory Position P Gain.
pub const FACTORY_P_GAIN: u16 = 800;

/// Control-table addresses (X series, Protocol 2.0).
pub mod address {
    pub const MODEL_NUMBER: u16 = 0;
    pub const RETURN_DELAY_TIME: u16 = 9;
    pub const OPERATING_MODE: u16 = 11;
    pub const MAX_POSITION_LIMIT: u16 = 48;
    pub const MIN_POSITION_LIMIT: u16 = 52;
    pub const TORQUE_ENABLE: u16 = 64;
    pub const HARDWARE_ERROR_STATUS: u16 = 70;
    /// Position D (80), I (82), P (84) Gain: one 6-byte write.
    pub const POSITION_D_GAIN: u16 = 80;
    /// Feedforward 2nd (88) and 1st (90) Gain: one 4-byte write.
    pub const FEEDFORWARD_2ND_GAIN: u16 = 88;
    pub const GOAL_CURRENT: u16 = 102;
    /// Profile Acceleration (108) and Profile Velocity (112): one 8-byte write.
    pub const PROFILE_ACCELERATION: u16 = 108;
    pub const GOAL_POSITION: u16 = 116;
    /// Present Current (126, 2 bytes), Velocity (128, 4), Position (132, 4): one 10-byte read.
    pub const PRESENT_CURRENT: u16 = 126;
    pub const PRESENT_POSITION: u16 = 132;
}

/// Operating Mode values.
pub const MODE_CURRENT: u8 = 0;
pub const MODE_POSITION: u8 = 3;

/// Hardware Error Status bits (address 70; the Shutdown item, 63, has the same layout).
pub mod hardware_error {
    pub const INPUT_VOLTAGE: u8 = 0x01;
    pub const OVERHEATING: u8 = 0x04;
    pub const MOTOR_ENCODER: u8 = 0x08;
    pub const ELECTRICAL_SHOCK: u8 = 0x10;
    pub const OVERLOAD: u8 = 0x20;
}

/// The Hardware Error Status bits in words (`"overload and overheating"`).
pub fn hardware_error_words(bits: u8) -> String {
    let words: Vec<&str> = [
        (hardware_error::OVERLOAD, "overload"),
        (hardware_error::ELECTRICAL_SHOCK, "electrical shock"),
        (hardware_error::MOTOR_ENCODER, "motor encoder error"),
        (hardware_error::OVERHEATING, "overheating"),
        (hardware_error::INPUT_VOLTAGE, "input voltage out of range"),
    ]
    .into_iter()
    .filter(|(bit, _)| bits & bit != 0)
    .map(|(_, w)| w)
    .collect();
    if words.is_empty() {
        format!("unknown hardware error bits {bits:#04x}")
    } else {
        words.join(" and ")
    }
}

/// The Baud Rate item's values (address 8) and the rates they select.
pub const BAUD_RATES: [(u8, u32); 8] = [
    (0, 9_600),
    (1, 57_600),
    (2, 115_200),
    (3, 1_000_000),
    (4, 2_000_000),
    (5, 3_000_000),
    (6, 4_000_000),
    (7, 4_500_000),
];

/// The time to send `bytes` at `baud` (8N1: 10 bits a byte), s.
pub fn wire_time_s(bytes: usize, baud: u32) -> f64 {
    bytes as f64 * 10.0 / f64::from(baud)
}

/// The bytes on the wire of one control cycle of `servos` servos: a Sync Write of Goal
/// Position (14 + 5 per servo) and a Sync Read of 10 bytes (14 + 1 per servo, then a 21-byte
/// status per servo); no byte stuffing assumed.
pub fn cycle_bytes(servos: usize) -> usize {
    (14 + 5 * servos) + (14 + servos) + 21 * servos
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_numbers_and_names() {
        assert_eq!(Model::from_number(1120), Some(Model::Xm540W270));
        assert_eq!(Model::from_number(1130), Some(Model::Xm540W150));
        assert_eq!(Model::from_number(1020), Some(Model::Xm430W350));
        assert_eq!(Model::from_number(1030), None);
        assert_eq!(Model::Xm540W150.to_string(), "XM540-W150");
    }

    #[test]
    fn units_match_the_manual() {
        assert!((RAD_PER_PULSE - 0.0015339808).abs() < 1e-10);
        assert!((RAD_S_PER_VELOCITY_UNIT - 0.02398082).abs() < 1e-8);
        assert!((Model::Xm540W270.torque_constant() - 2.409).abs() < 1e-3);
        assert!((Model::Xm430W350.torque_constant() - 1.783).abs() < 1e-3);
        assert!((Model::Xm540W150.torque_constant() - 1.659).abs() < 1e-3);
    }

    /// The figure: about 0.7 ms a cycle for 7 servos at 3 Mbps.
    #[test]
    fn a_seven_servo_cycle_takes_about_0_7_ms_at_3_mbps() {
        assert_eq!(cycle_bytes(7), 49 + 21 + 147);
        let t = wire_time_s(cycle_bytes(7), 3_000_000);
        assert!((t - 0.000723).abs() < 1e-5, "{t}");
    }

    #[test]
    fn hardware_errors_in_words() {
        assert_eq!(
            hardware_error_words(hardware_error::OVERLOAD | hardware_error::OVERHEATING),
            "overload and overheating"
        );
        assert_eq!(
            hardware_error_words(0x40),
            "unknown hardware error bits 0x40"
        );
    }
}
