//! # The Dynamixel bus emulator
//!
//! A Protocol 2.0 bus on a pseudo-terminal with one X-series servo per joint of a `dynamixel`
//! rig, so that the `dynamixel` plugin (and any other Protocol 2.0 program) can be run and
//! tested with no servo attached: it opens the pty as it would open `/dev/ttyUSB0`, and cannot
//! tell the difference.
//!
//! * [`protocol`] — packets: CRC-16, byte stuffing, the decoder and encoder.
//! * [`table`] — one servo's control table (XM540-W270 1120, XM540-W150 1130, XM430-W350 1020)
//!   and its write rules (EEPROM write-protected while the torque is on), indirect addressing,
//!   the XM540's external ports.
//! * [`bus`] — what the servos do with each instruction, their status packets, the faults.
//! * [`world`] — their motors: the simulator's joints (`servoscore_sim::Sim`) in real time, and
//!   the simulated otamatone whose sound a rig hears through the audio socket.
//! * [`server`] — the running emulator: the pty, the threads, the sockets, the bus file.
//!
//! `servoscore emulate --rig RIG` runs it from the command line; `port = "emulator"` in the
//! rig's `[hardware.config]` finds it through the bus file (docs/hardware.md).
//!
//! A rig's `[hardware.config.emulator]` table (ignored by the plugin) says what to emulate:
//!
//! ```toml
//! [hardware.config.emulator]
//! world = "sim.toml"            # a `sim` rig whose [hardware.config] is the simulated world
//! [[hardware.config.emulator.faults]]
//! servo = 12
//! kind = "overload"             # silent, crc, slow, overload, overheat, voltage, …
//! after_s = 2.0                 # after the servo's torque is first turned on
//! ```

pub mod bus;
pub mod protocol;
pub mod server;
pub mod table;
pub mod world;

use std::path::{Path, PathBuf};

use serde::Deserialize;
use servoscore_dynamixel::DynamixelConfig;
use servoscore_robot::RobotSpec;
use servoscore_sim::SimConfig;

pub use bus::{FaultKind, FaultSpec};

/// The rate of the emulated otamatone's sound (on the audio socket and to
/// [`Emulator::play_sound_into`]), Hz.
pub const SOUND_RATE_HZ: f64 = servoscore_sim::otamatone::AUDIO_RATE_HZ;
pub use server::{
    Emulator, EmulatorError, EmulatorOptions, ServoStatus, SoundOut, Status, send_command,
};

/// `[hardware.config.emulator]` of a `dynamixel` rig.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatorSection {
    /// A rig file (relative to the rig) whose `[hardware.config]` is the `sim` plugin's
    /// configuration: the simulated world. Default: the built-in simulated rig's.
    #[serde(default)]
    pub world: Option<PathBuf>,
    /// Faults to inject.
    #[serde(default)]
    pub faults: Vec<FaultSpec>,
}

/// The `sim` configuration in a rig file's text (its `[hardware.config]`), with the rig's
/// `[robot]` as the simulated arm where `[hardware.config]` names none. Paths in it are taken as
/// relative to the current directory: see [`world_of_rig_in`].
pub fn world_of_rig(rig_toml: &str, origin: &str) -> Result<SimConfig, String> {
    world_of_rig_in(rig_toml, origin, None)
}

/// [`world_of_rig`] for a rig file in `rig_dir`: the robot's paths are made absolute against it.
pub fn world_of_rig_in(
    rig_toml: &str,
    origin: &str,
    rig_dir: Option<&Path>,
) -> Result<SimConfig, String> {
    let table: toml::Table =
        toml::from_str(rig_toml).map_err(|e| format!("{origin}: {}", e.message().trim()))?;
    let config = table
        .get("hardware")
        .and_then(|h| h.get("config"))
        .cloned()
        .unwrap_or(toml::Value::Table(toml::Table::new()));
    let mut config: SimConfig = config.try_into().map_err(|e: toml::de::Error| {
        format!(
            "{origin}: [hardware.config] is not a simulated world: {}",
            e.message().trim()
        )
    })?;
    if config.robot.is_none()
        && let Some(robot) = table.get("robot")
    {
        let spec: RobotSpec = robot
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| format!("{origin}: [robot]: {}", e.message().trim()))?;
        config.robot = Some(spec);
    }
    config.robot = config.robot.map(|r| r.with_absolute_paths(rig_dir));
    Ok(config)
}

/// The emulator's options for a `dynamixel` rig: its `[hardware.config]` as TOML text, the rig's
/// folder (for `world`), the world to use when the rig names none (a `sim` rig's text), and
/// where to write the bus file.
pub fn options_for_rig(
    hardware_config_toml: &str,
    rig_dir: &Path,
    default_world: &str,
    bus_file: PathBuf,
) -> Result<EmulatorOptions, String> {
    let config: DynamixelConfig = toml::from_str(hardware_config_toml)
        .map_err(|e| format!("the rig's [hardware.config]: {}", e.message().trim()))?;
    config.check()?;
    let table: toml::Table =
        toml::from_str(hardware_config_toml).map_err(|e| e.message().to_string())?;
    let section: EmulatorSection = match table.get("emulator") {
        Some(value) => value.clone().try_into().map_err(|e: toml::de::Error| {
            format!("[hardware.config.emulator]: {}", e.message().trim())
        })?,
        None => EmulatorSection::default(),
    };
    let world = match &section.world {
        Some(path) => {
            let path = rig_dir.join(path);
            let text = std::fs::read_to_string(&path).map_err(|e| {
                format!("[hardware.config.emulator] world = {}: {e}", path.display())
            })?;
            world_of_rig_in(&text, &path.display().to_string(), path.parent())?
        }
        None => world_of_rig(default_world, "the built-in simulated rig")?,
    };
    Ok(EmulatorOptions {
        joints: config.joints,
        host_rate_hz: config.rate_hz,
        world,
        faults: section.faults,
        bus_file,
        baud: config.baud,
        lock_step: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const WORLD: &str = "[hardware]\nplugin = \"sim\"\n[hardware.config]\nseed = 4\n";

    fn config(emulator: &str) -> String {
        format!(
            "port = \"emulator\"\nbaud = 3000000\nrate_hz = 100\n\
             [[joints]]\nname = \"l_arm_joint1\"\nid = 10\nmodel = \"XM540-W270\"\n\
             min_position = -1.0\nmax_position = 1.0\nmax_velocity = 5.0\nmax_effort = 4.0\n{emulator}"
        )
    }

    #[test]
    fn the_rig_s_emulator_table_gives_the_world_and_the_faults() {
        let text = config(
            "[emulator]\n[[emulator.faults]]\nservo = 10\nkind = \"crc\"\ncount = 2\n\
             [[emulator.faults]]\nservo = 10\nkind = \"overheat\"\nafter_s = 1.5\n",
        );
        let o = options_for_rig(&text, Path::new("."), WORLD, "bus.toml".into()).unwrap();
        assert_eq!(o.world.seed, 4, "the default world when the rig names none");
        assert_eq!(o.host_rate_hz, 100.0);
        assert_eq!(o.joints[0].id, 10);
        assert_eq!(
            (o.faults[0].kind, o.faults[0].count),
            (FaultKind::Crc, Some(2))
        );
        assert_eq!(
            (o.faults[1].kind, o.faults[1].after_s),
            (FaultKind::Overheat, 1.5)
        );
        let err = options_for_rig(
            &config("[emulator]\nwrold = \"x.toml\"\n"),
            Path::new("."),
            WORLD,
            "bus.toml".into(),
        )
        .unwrap_err();
        assert!(err.contains("unknown field `wrold`"), "{err}");
        let err = options_for_rig(
            &config("[emulator]\nworld = \"no-such-rig.toml\"\n"),
            Path::new("/nonexistent"),
            WORLD,
            "bus.toml".into(),
        )
        .unwrap_err();
        assert!(
            err.contains("world = /nonexistent/no-such-rig.toml"),
            "{err}"
        );
        let err = world_of_rig("[hardware.config]\npreset = \"cartoon\"\n", "w.toml").unwrap_err();
        assert!(
            err.contains("w.toml: [hardware.config] is not a simulated world"),
            "{err}"
        );
    }

    /// The world's arm is its rig's `[robot]` (paths made absolute against the rig's folder),
    /// unless its `[hardware.config]` names one.
    #[test]
    fn the_world_s_arm_is_its_rig_s_robot() {
        let rig = "[hardware]\nplugin = \"sim\"\n[robot]\nurdf = \"robots/arm.urdf\"\nbase_link = \"b\"\ntip_link = \"t\"\n";
        let world = world_of_rig_in(rig, "w.toml", Some(Path::new("/rigs"))).unwrap();
        let robot = world.robot.unwrap();
        assert_eq!(
            robot.urdf.as_deref(),
            Some(Path::new("/rigs/robots/arm.urdf"))
        );
        let own = format!("{rig}[hardware.config.robot]\nmodel = \"sciurus17_right_arm\"\n");
        let world = world_of_rig_in(&own, "w.toml", Some(Path::new("/rigs"))).unwrap();
        assert_eq!(world.robot, Some(RobotSpec::builtin("sciurus17_right_arm")));
        let none = world_of_rig(WORLD, "w.toml").unwrap();
        assert_eq!(none.robot, None, "no [robot]: the simulator's default arm");
        let err = world_of_rig("[robot]\nmodle = \"x\"\n", "w.toml").unwrap_err();
        assert!(
            err.starts_with("w.toml: [robot]: unknown field `modle`"),
            "{err}"
        );
        let err = world_of_rig("[hardware.config]\npreset = \"cartoon\"\n", "w.toml").unwrap_err();
        assert!(
            err.contains("w.toml: [hardware.config] is not a simulated world"),
            "{err}"
        );
    }
}
