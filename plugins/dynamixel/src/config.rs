//! The plugin's configuration, the rig's `[hardware.config]` table, and how it is checked.
//!
//! ```toml
//! [hardware]
//! plugin = "dynamixel"
//! [hardware.config]
//! port = "/dev/ttyUSB0"        # or "emulator": the bus of a running `servoscore emulate`
//! baud = 3000000
//! rate_hz = 200
//! [[hardware.config.joints]]
//! name = "l_arm_joint1"         # the robot model's joint name
//! id = 10
//! model = "XM540-W270"
//! center_tick = 2048            # the tick at q = 0
//! rest_tick = 2048              # where open and close bring the joint (optional)
//! min_position = -1.5707963268  # rad
//! max_position = 1.5707963268
//! max_velocity = 5.969211435    # rad/s
//! max_effort = 4.0              # N·m
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde::de::IgnoredAny;

use crate::model::{BAUD_RATES, Model, PULSES_PER_REV, RAD_PER_PULSE};

/// `port = "emulator"`: the bus of a running `servoscore emulate`, found through its bus file.
pub const EMULATOR_PORT: &str = "emulator";
/// The environment variable naming the emulator's bus file (overrides the default place).
pub const EMULATOR_ENV: &str = "SERVOSCORE_EMULATOR";

/// `[hardware.config]` of a rig with `plugin = "dynamixel"`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamixelConfig {
    /// The serial port (`/dev/ttyUSB0`, a udev name such as `/dev/sciurus17spine`), or
    /// `"emulator"` for the bus of a running `servoscore emulate` (see [`bus_file_path`]).
    pub port: String,
    /// The bus's baud rate; every servo's Baud Rate item must select it (Sciurus17: 3 Mbps).
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// The control rate, Hz (the engine's loop; at most [`crate::max_rate_hz`]).
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// How long to wait for a servo's status packet beyond its transfer time, ms.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: f64,
    /// How many times a read that timed out or failed its CRC is tried again within the
    /// cycle before the cycle fails.
    #[serde(default = "default_retries")]
    pub retries: u32,
    /// Where the rig's sound comes from: a Unix socket streaming it (`servoscore emulate`
    /// serves the simulated otamatone's there), or `"emulator"` for the emulator's. None: no
    /// audio input.
    #[serde(default)]
    pub audio_socket: Option<String>,
    /// What `close` does.
    #[serde(default)]
    pub close: CloseMode,
    /// The fastest a joint moves on the way to its rest tick (open, close), rad/s.
    #[serde(default = "default_rest_speed")]
    pub rest_speed: f64,
    /// Reboot a servo that reports a hardware error at open (instead of refusing to start).
    #[serde(default)]
    pub reboot_on_error: bool,
    /// The port is a `servoscore emulate --lock-step` emulator's pseudo-terminal, named by its
    /// path (`/dev/pts/N`; tests): the plugin describes itself as simulated. With
    /// `port = "emulator"` the bus file says so and this is not needed. Refused for any other
    /// port: a real bus must be driven in real time.
    #[serde(default)]
    pub lock_step: bool,
    /// Accepted so that `servoscore play --seed` works on every rig; real servos have no
    /// noise seed, so it changes nothing.
    #[serde(default)]
    pub seed: Option<u64>,
    /// The joints, in the robot model's order.
    pub joints: Vec<JointConfig>,
    /// `servoscore emulate`'s own table (the simulated world, faults); the plugin ignores it.
    #[serde(default)]
    pub emulator: Option<IgnoredAny>,
    /// The rig's `[robot]`, passed by the engine to every hardware plugin
    /// ([`servoscore_plugin_sdk::ROBOT_CONFIG_KEY`]); the servos' joints are `joints` above,
    /// which the engine matches with the robot's by name.
    #[serde(default)]
    pub robot: Option<IgnoredAny>,
}

/// One joint: which servo drives it and how its ticks map to radians.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointConfig {
    /// The robot model's joint name.
    pub name: String,
    /// The servo's id on the bus (0–252).
    pub id: u8,
    pub model: Model,
    /// The tick at q = 0: q = (tick − center_tick) · 2π/4096 · direction.
    #[serde(default = "default_center")]
    pub center_tick: i32,
    /// 1, or −1 for a servo mounted the other way round.
    #[serde(default = "default_direction")]
    pub direction: i32,
    /// The tick of the rest pose: `open` brings the joint there slowly, and so does `close`
    /// with `close = "rest"`. None: the joint stays where it is.
    #[serde(default)]
    pub rest_tick: Option<i32>,
    /// Joint limits, rad, rad/s, N·m. The position limits are written into the servo
    /// (Min/Max Position Limit), and goals are clamped to them.
    pub min_position: f64,
    pub max_position: f64,
    pub max_velocity: f64,
    pub max_effort: f64,
    /// N·m per A for effort goals and readings; default: the model's stall torque / current.
    #[serde(default)]
    pub torque_constant: Option<f64>,
}

/// What `close` leaves the arm doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CloseMode {
    /// Move slowly to the rest ticks, then turn the torque off (the default).
    #[default]
    Rest,
    /// Move slowly to the rest ticks and hold them (the torque stays on).
    RestHold,
    /// Turn the torque off where the arm is: it falls unless something holds it.
    TorqueOff,
    /// Leave the torque on, holding the last goal.
    Hold,
}

fn default_baud() -> u32 {
    57_600
}
fn default_rate() -> f64 {
    200.0
}
fn default_timeout_ms() -> f64 {
    10.0
}
fn default_retries() -> u32 {
    2
}
fn default_rest_speed() -> f64 {
    0.5
}
fn default_center() -> i32 {
    2048
}
fn default_direction() -> i32 {
    1
}

/// The tick range of position mode (Operating Mode 3).
pub const TICK_RANGE: std::ops::RangeInclusive<i32> = 0..=4095;

impl JointConfig {
    /// The joint angle of a tick, rad.
    pub fn angle(&self, tick: i32) -> f64 {
        f64::from(tick - self.center_tick) * RAD_PER_PULSE * f64::from(self.direction)
    }

    /// The nearest tick of an angle (not clamped).
    pub fn tick(&self, angle: f64) -> i32 {
        (angle * f64::from(self.direction) / RAD_PER_PULSE).round() as i32 + self.center_tick
    }

    /// The ticks inside the joint's limits, (lowest, highest): rounded inward, so that no tick
    /// in the range is outside a limit.
    pub fn tick_limits(&self) -> (i32, i32) {
        let scale = PULSES_PER_REV / std::f64::consts::TAU * f64::from(self.direction);
        let a = self.min_position * scale + f64::from(self.center_tick);
        let b = self.max_position * scale + f64::from(self.center_tick);
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        // A limit that sits on a tick (up to rounding noise) keeps that tick.
        ((lo - 1e-6).ceil() as i32, (hi + 1e-6).floor() as i32)
    }

    /// The torque constant in use, N·m/A.
    pub fn kt(&self) -> f64 {
        self.torque_constant
            .unwrap_or_else(|| self.model.torque_constant())
    }
}

impl DynamixelConfig {
    /// Checks the values that serde cannot: every error names the key, the joint and the value.
    pub fn check(&self) -> Result<(), String> {
        if self.port.trim().is_empty() {
            return Err(
                "port is empty: give the serial port (/dev/ttyUSB0) or \"emulator\"".into(),
            );
        }
        if !BAUD_RATES.iter().any(|&(_, b)| b == self.baud) {
            let rates: Vec<String> = BAUD_RATES.iter().map(|(_, b)| b.to_string()).collect();
            return Err(format!(
                "baud = {}: an X-series servo runs at one of {}",
                self.baud,
                rates.join(", ")
            ));
        }
        if self.lock_step && self.port != EMULATOR_PORT && !self.port.starts_with("/dev/pts/") {
            return Err(format!(
                "lock_step = true on port {}: only an emulator's pseudo-terminal (/dev/pts/N, or \"emulator\") runs in lock-step; a real bus runs in real time",
                self.port
            ));
        }
        if !(self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return Err(format!("rate_hz = {} must be in (0, 1000]", self.rate_hz));
        }
        if !(self.timeout_ms > 0.0 && self.timeout_ms <= 1000.0) {
            return Err(format!(
                "timeout_ms = {} must be in (0, 1000]",
                self.timeout_ms
            ));
        }
        if self.retries > 10 {
            return Err(format!("retries = {}: at most 10", self.retries));
        }
        if !(self.rest_speed > 0.0 && self.rest_speed.is_finite()) {
            return Err(format!("rest_speed = {} must be positive", self.rest_speed));
        }
        if self.joints.is_empty() {
            return Err("joints: the rig lists no joint ([[hardware.config.joints]])".into());
        }
        for (i, j) in self.joints.iter().enumerate() {
            let at = format!("joints[{i}] ({})", j.name);
            if j.id > 252 {
                return Err(format!("{at}: id = {} must be 0–252", j.id));
            }
            if let Some(other) = self.joints[..i].iter().find(|o| o.id == j.id) {
                return Err(format!("{at}: id {} is also {}'s", j.id, other.name));
            }
            if self.joints[..i].iter().any(|o| o.name == j.name) {
                return Err(format!("{at}: the joint is listed twice"));
            }
            if j.direction != 1 && j.direction != -1 {
                return Err(format!("{at}: direction = {} must be 1 or -1", j.direction));
            }
            if !TICK_RANGE.contains(&j.center_tick) {
                return Err(format!(
                    "{at}: center_tick = {} must be 0–4095",
                    j.center_tick
                ));
            }
            let finite = [j.min_position, j.max_position, j.max_velocity, j.max_effort]
                .iter()
                .all(|v| v.is_finite());
            if !finite || j.min_position >= j.max_position {
                return Err(format!(
                    "{at}: min_position = {} must be below max_position = {}",
                    j.min_position, j.max_position
                ));
            }
            if j.max_velocity <= 0.0 || j.max_effort <= 0.0 {
                return Err(format!(
                    "{at}: max_velocity and max_effort must be positive"
                ));
            }
            let (lo, hi) = j.tick_limits();
            if !TICK_RANGE.contains(&lo) || !TICK_RANGE.contains(&hi) || lo > hi {
                return Err(format!(
                    "{at}: the limits {}..{} rad are ticks {lo}..{hi} around center_tick {}, outside one turn (0–4095) of position mode",
                    j.min_position, j.max_position, j.center_tick
                ));
            }
            if let Some(rest) = j.rest_tick
                && !(lo..=hi).contains(&rest)
            {
                return Err(format!(
                    "{at}: rest_tick = {rest} is outside the joint's limits (ticks {lo}..{hi})"
                ));
            }
            if let Some(kt) = j.torque_constant
                && !(kt > 0.0 && kt.is_finite())
            {
                return Err(format!("{at}: torque_constant = {kt} must be positive"));
            }
        }
        Ok(())
    }
}

/// Where `servoscore emulate` writes its bus file, and where `port = "emulator"` looks:
/// `$SERVOSCORE_EMULATOR` when set, else `servoscore-emulator.toml` in `$XDG_RUNTIME_DIR`, else
/// `servoscore-emulator-<uid>.toml` in the temporary folder.
pub fn bus_file_path() -> PathBuf {
    if let Some(path) = std::env::var_os(EMULATOR_ENV).filter(|p| !p.is_empty()) {
        return PathBuf::from(path);
    }
    if let Some(dir) = std::env::var_os("XDG_RUNTIME_DIR").filter(|p| !p.is_empty()) {
        return Path::new(&dir).join("servoscore-emulator.toml");
    }
    use std::os::unix::fs::MetadataExt;
    let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    std::env::temp_dir().join(format!("servoscore-emulator-{uid}.toml"))
}

/// What a running emulator's bus file says.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct BusFile {
    /// The pseudo-terminal the bus is on.
    pub port: String,
    /// The Unix socket streaming the simulated otamatone's sound.
    pub audio_socket: String,
    /// The Unix socket taking commands (`status`, `fault …`).
    pub control_socket: String,
    /// The emulator's process id.
    pub pid: u32,
    /// Whether the emulator runs in lock-step (`servoscore emulate --lock-step`): its simulated
    /// time advances one control period per control cycle of the host, not with the wall
    /// clock, so the plugin describes itself as simulated and the engine runs as fast as it
    /// can. Absent (an older emulator): false.
    #[serde(default)]
    pub lock_step: bool,
    /// The control rate the emulator steps its time by in lock-step (the rig's `rate_hz`), Hz.
    #[serde(default)]
    pub rate_hz: Option<f64>,
}

impl BusFile {
    /// Reads the bus file at `path`.
    pub fn read(path: &Path) -> Result<BusFile, String> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            format!(
                "no emulator bus file at {} ({e}): start `servoscore emulate --rig RIG` first (or set {EMULATOR_ENV} to its --bus-file)",
                path.display()
            )
        })?;
        toml::from_str(&text).map_err(|e| format!("{}: {}", path.display(), e.message().trim()))
    }

    /// Reads the bus file at `path` and checks that the emulator it names is running: a bus
    /// file left by one that was killed names a pseudo-terminal nobody serves.
    pub fn read_running(path: &Path) -> Result<BusFile, String> {
        let file = BusFile::read(path)?;
        if !process_running(file.pid) {
            return Err(format!(
                "the emulator named by {} is not running (pid {}): the file was left by one that did not stop cleanly; start it with `servoscore emulate --rig RIG --bus-file {}` (it replaces the file), or remove the file",
                path.display(),
                file.pid,
                path.display()
            ));
        }
        Ok(file)
    }
}

/// Whether process `pid` is alive: `/proc/<pid>` is there and not a zombie. Where there is no
/// `/proc`, every process is taken as alive.
pub fn process_running(pid: u32) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // `pid (comm) state …`; comm may hold spaces and parentheses.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| !matches!(state, "Z" | "X" | "x")),
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joint(name: &str, center: i32, direction: i32, min: f64, max: f64) -> JointConfig {
        JointConfig {
            name: name.into(),
            id: 1,
            model: Model::Xm430W350,
            center_tick: center,
            direction,
            rest_tick: None,
            min_position: min,
            max_position: max,
            max_velocity: 5.0,
            max_effort: 4.0,
            torque_constant: None,
        }
    }

    #[test]
    // 1.5707963268 is the ROS 1 driver's limit as the rig writes it (a hair above π/2).
    #[allow(clippy::approx_constant)]
    fn ticks_and_angles_follow_the_sciurus17_convention() {
        let j = joint("j2", 2048, 1, 0.0, 1.5707963268);
        assert_eq!(j.tick(std::f64::consts::FRAC_PI_2), 3072);
        assert!((j.angle(3072) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(j.tick_limits(), (2048, 3072));
        // Joint 4's ROS 1 limit −2.726204 rad is tick 270.79: the range starts at 271.
        let j4 = joint("j4", 2048, 1, -2.726204, 0.0);
        assert_eq!(j4.tick_limits(), (271, 2048));
        let reversed = joint("r", 2048, -1, -0.1, 0.5);
        assert_eq!(reversed.tick(0.5), 2048 - 326);
        let (lo, hi) = reversed.tick_limits();
        assert_eq!((lo, hi), (2048 - 325, 2048 + 65));
        assert!(reversed.angle(lo) <= 0.5 && reversed.angle(hi) >= -0.1);
    }

    #[test]
    fn bad_values_are_refused_naming_the_key() {
        let base = DynamixelConfig {
            port: "/dev/ttyUSB0".into(),
            baud: 3_000_000,
            rate_hz: 200.0,
            timeout_ms: 10.0,
            retries: 2,
            audio_socket: None,
            close: CloseMode::Rest,
            rest_speed: 0.5,
            reboot_on_error: false,
            lock_step: false,
            seed: None,
            joints: vec![
                joint("a", 2048, 1, -1.0, 1.0),
                joint("b", 2048, 1, -1.0, 1.0),
            ],
            emulator: None,
            robot: None,
        };
        let err = base.check().unwrap_err();
        assert!(err.contains("id 1 is also a's"), "{err}");
        let mut c = base.clone();
        c.joints[1].id = 2;
        assert_eq!(c.check(), Ok(()));
        c.baud = 1_500_000;
        assert!(c.check().unwrap_err().contains("baud = 1500000"));
        // Lock-step is an emulator's: never a real adapter's port.
        let mut c = base.clone();
        c.joints[1].id = 2;
        c.lock_step = true;
        assert!(
            c.check()
                .unwrap_err()
                .contains("lock_step = true on port /dev/ttyUSB0")
        );
        c.port = "/dev/pts/3".into();
        assert_eq!(c.check(), Ok(()));
        let mut c = base.clone();
        c.joints[1].id = 2;
        c.joints[1].max_position = 4.0;
        assert!(c.check().unwrap_err().contains("outside one turn"));
        let mut c = base;
        c.joints[1].id = 2;
        c.joints[1].rest_tick = Some(4000);
        assert!(c.check().unwrap_err().contains("rest_tick = 4000"));
    }

    /// A pid that was a process and is not any more (a child that exited and was reaped).
    fn dead_pid() -> u32 {
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        pid
    }

    #[test]
    fn a_bus_file_of_an_emulator_that_is_not_running_is_refused_naming_it() {
        let dir = std::env::temp_dir().join(format!("servoscore-busfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bus.toml");
        let mut file = BusFile {
            port: "/dev/pts/999".into(),
            audio_socket: "a".into(),
            control_socket: "c".into(),
            pid: dead_pid(),
            lock_step: false,
            rate_hz: None,
        };
        std::fs::write(&path, toml::to_string(&file).unwrap()).unwrap();
        let err = BusFile::read_running(&path).unwrap_err();
        assert!(
            err.contains(&format!(
                "the emulator named by {} is not running (pid {})",
                path.display(),
                file.pid
            )) && err.contains("start it with `servoscore emulate --rig RIG --bus-file"),
            "{err}"
        );
        assert!(BusFile::read(&path).is_ok(), "the file itself reads");
        file.pid = std::process::id();
        std::fs::write(&path, toml::to_string(&file).unwrap()).unwrap();
        assert_eq!(BusFile::read_running(&path), Ok(file));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_zombie_is_not_running() {
        assert!(process_running(std::process::id()));
        assert!(!process_running(dead_pid()));
        let mut child = std::process::Command::new("true").spawn().unwrap();
        // Exited, not reaped yet: a zombie (however long the exit takes on a busy machine).
        let stat = format!("/proc/{}/stat", child.id());
        while !std::fs::read_to_string(&stat).unwrap().contains(") Z") {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(!process_running(child.id()));
        child.wait().unwrap();
    }
}
