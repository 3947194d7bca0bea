//! # The `dynamixel` hardware plugin
//!
//! X-series servos (XM540-W270, XM540-W150, XM430-W350) on a Protocol 2.0 bus: a U2D2 or a
//! similar USB–RS-485 adapter, or the bus of `servoscore emulate` on a pseudo-terminal. It speaks
//! the protocol through the `dynamixel2` crate (over `serial2`).
//!
//! * **Open** ([`Dynamixel::open`]): ping every servo and check its model number (a missing or
//!   wrong servo is an error naming its id and joint); refuse (or, with `reboot_on_error`,
//!   reboot) a servo that reports a hardware error; with the torque off, Return Delay Time 0,
//!   Operating Mode 3 (position) and the rig's position limits; factory gains, no profile;
//!   Goal Position = Present Position, torque on; then each joint with a `rest_tick` moves there
//!   slowly. A USB latency timer above 1 ms is reported (it adds milliseconds to every read).
//! * **Each cycle**: one Sync Write of Goal Position (ticks, clamped to the joint's limits) for
//!   all joints; one Sync Read of Present Current, Velocity and Position (addresses 126–135) of
//!   all servos; a servo whose status has the alert bit set has its Hardware Error Status read
//!   and reported in `JointState::flags`. A status that times out or fails its CRC is asked for
//!   again (the servos still missing, [`DynamixelConfig::retries`] times) within the cycle;
//!   only then does the cycle fail, with a [`HardwareError`] naming the servo, its joint and the
//!   port. Effort goals switch a joint to current mode (Operating Mode 0: the torque is off for
//!   the few milliseconds of the switch) and write Goal Current.
//! * **Close**: by default back to the rest ticks slowly, then torque off
//!   ([`CloseMode`]).
//!
//! Units: q = (tick − center_tick) · 2π/4096 · direction; velocity 0.229 rev/min per unit;
//! current 2.69 mA per unit, times the torque constant for an effort.
//!
//! Audio: a real rig has none unless `audio_socket` names a Unix socket streaming sound (the
//! emulator streams the simulated otamatone's; the framing is [`AUDIO_RESTART`]'s doc).
//!
//! Thread rules: as the [`Hardware`] trait says. The plugin starts no thread; the control-loop
//! functions reuse buffers made at `open` and allocate only to describe an error.

pub mod config;
pub mod model;

use std::io::Read;
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use dynamixel2::instructions::{SyncWriteData, instruction_id, packet_id};
use dynamixel2::{Bus, ReadError, TransferError};
use servoscore_plugin_sdk::abi::{
    GOAL_EFFORT, STATE_FAULT, STATE_OVERHEAT, STATE_OVERLOAD, STATE_VOLTAGE,
};
use servoscore_plugin_sdk::guest::HardwarePlugin;
use servoscore_plugin_sdk::{
    Gains, Hardware, HardwareError, HardwareInfo, JointGoal, JointInfo, JointState, PluginError,
};

pub use config::{BusFile, CloseMode, DynamixelConfig, EMULATOR_ENV, EMULATOR_PORT, JointConfig};
pub use model::Model;
use model::{
    AMPS_PER_CURRENT_UNIT, FACTORY_P_GAIN, MODE_CURRENT, MODE_POSITION, RAD_PER_PULSE,
    RAD_S_PER_VELOCITY_UNIT, address, hardware_error,
};

/// Why the bus or a servo failed. Every message names the port and, where one is concerned,
/// the servo's id and joint, and says what to check.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DynamixelError {
    #[error("cannot open the servo bus at {port}: {reason}")]
    Open { port: String, reason: String },
    #[error("{0}")]
    Emulator(String),
    #[error(
        "servo {id} ({joint}) did not answer {what} on {port} at {baud} baud after {tries} tries ({reason}){others}; check its id, the bus's baud rate, its cable and its power"
    )]
    NoAnswer {
        id: u8,
        joint: String,
        what: &'static str,
        port: String,
        baud: u32,
        tries: u32,
        reason: String,
        /// The other servos of the same read that did not answer either (`"; nor did servo
        /// 13 (l_arm_joint4)"`), empty when it was the only one: the safe stop names them all.
        others: String,
    },
    #[error(
        "servo {id} ({joint}) on {port} is model number {number} ({found}), but the rig says {expected} ({expected_number}); fix the rig's model or the servo's id"
    )]
    WrongModel {
        id: u8,
        joint: String,
        port: String,
        number: u16,
        found: String,
        expected: Model,
        expected_number: u16,
    },
    #[error("servo {id} ({joint}) on {port} refused {what}: {reason}")]
    Refused {
        id: u8,
        joint: String,
        port: String,
        what: String,
        reason: String,
    },
    #[error(
        "servo {id} ({joint}) on {port} reports a hardware error: {what}; power it off and on (or set reboot_on_error = true) after removing the cause"
    )]
    HardwareErrorAtOpen {
        id: u8,
        joint: String,
        port: String,
        what: String,
    },
    #[error("writing to the servo bus at {port} failed: {reason}")]
    Write { port: String, reason: String },
    #[error("the audio socket {path}: {reason}")]
    Audio { path: String, reason: String },
    #[error("{0}")]
    Goal(String),
}

impl From<DynamixelError> for HardwareError {
    fn from(e: DynamixelError) -> HardwareError {
        match e {
            DynamixelError::HardwareErrorAtOpen { .. } => HardwareError::Fault(e.to_string()),
            _ => HardwareError::Other(e.to_string()),
        }
    }
}

/// One joint's fixed facts, worked out from the configuration once.
#[derive(Debug, Clone)]
struct JointFacts {
    config: JointConfig,
    min_tick: i32,
    max_tick: i32,
    kt: f64,
    current_limit: i32,
}

/// What a servo answered to the state read of one cycle.
#[derive(Debug, Clone, Copy, Default)]
struct RawState {
    current: i16,
    velocity: i32,
    position: i32,
    alert: bool,
}

/// The open bus and everything the control loop reuses.
struct Link {
    bus: Bus<Vec<u8>, Vec<u8>>,
    port: String,
    ids: Vec<u8>,
    /// The Operating Mode each servo is in now.
    modes: Vec<u8>,
    positions: Vec<SyncWriteData<[u8; 4]>>,
    currents: Vec<SyncWriteData<[u8; 2]>>,
    raw: Vec<Option<RawState>>,
    pending: Vec<u8>,
    /// Whether the next `write_goals` is the first cycle (the audio read so far is dropped).
    first_cycle: bool,
    /// Lock-step: goals were written whose period the emulator has not run yet (it runs it at
    /// the next packet that is not a goal Sync Write of the same cycle).
    cycle_pending: bool,
    /// Whether the last Sync Read of the states missed a servo.
    failed_last: bool,
}

/// The audio stream of `audio_socket`: 8 bytes of sample rate (f64 LE), then frames of
/// `epoch: u32 LE, count: u32 LE, count × f32 LE` samples. A byte 0x01 sent back is "start
/// again": the server drops what it has not sent and numbers the frames after it with the
/// next epoch, so that the client can tell the sound of the run from what came before.
struct AudioInput {
    stream: UnixStream,
    path: String,
    rate_hz: f64,
    /// The epoch whose samples are kept (older frames are dropped).
    epoch: u32,
    bytes: Vec<u8>,
    pos: usize,
    len: usize,
    header: [u8; 8],
    header_len: usize,
    /// Samples left in the frame being read, and whether they are kept.
    frame_left: u32,
    frame_keep: bool,
    sample: [u8; 4],
    sample_len: usize,
    /// Lock-step: the emulator sends one frame per control cycle; the frames of this epoch
    /// whose cycles have run (`due`) and those read whole (`done`). A read waits for the due
    /// ones, so that it returns exactly the sound of the cycles run so far.
    lock_step: bool,
    due: u64,
    done: u64,
    /// Since when a lock-step read has waited for a due frame.
    waited: Option<Instant>,
}

/// The byte a client of an audio socket sends to start the recording again. The stream is 8
/// bytes of sample rate (f64 LE), then frames of `epoch: u32 LE, count: u32 LE, count × f32 LE`
/// mono samples (−1..1); after a restart the server drops the sound it has not sent and numbers
/// the frames after it with the next epoch (from 0), so that the client keeps exactly the sound
/// from its restart on.
pub const AUDIO_RESTART: u8 = 1;

/// The `dynamixel` hardware plugin.
pub struct Dynamixel {
    config: DynamixelConfig,
    joints: Vec<JointFacts>,
    link: Option<Link>,
    audio: Option<AudioInput>,
    epoch: Instant,
    /// Whether the bus is a lock-step emulator's (the bus file's `lock_step`, or the config's):
    /// decided at `new`, since `describe` (before `open`) tells the engine which clock to run.
    lock_step: bool,
}

impl std::fmt::Debug for Dynamixel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dynamixel")
            .field("port", &self.config.port)
            .field("joints", &self.joints.len())
            .field("open", &self.link.is_some())
            .finish_non_exhaustive()
    }
}

/// The fastest control rate the bus allows at `baud` for `servos` servos, Hz: one cycle's
/// bytes on the wire plus 1 ms of USB latency (the adapter's latency timer at its best), at
/// most 1 kHz.
pub fn max_rate_hz(baud: u32, servos: usize) -> f64 {
    let cycle = model::wire_time_s(model::cycle_bytes(servos), baud) + 0.001;
    (1.0 / cycle).min(1000.0)
}

/// How close to its rest tick a joint must come before a move to rest counts as done, ticks
/// (the factory gains leave a few under gravity).
const SETTLED_TICKS: i32 = 12;
/// The shortest status timeout in lock-step (see `read_raw_states`).
const LOCK_STEP_TIMEOUT: Duration = Duration::from_millis(500);
/// The longest wait for the arm to settle at rest, s.
const SETTLE_S: f64 = 2.0;

/// Byte stuffing undone: the 0xFD after each FF FF FD removed (Protocol 2.0).
fn unstuff(bytes: &[u8]) -> Vec<u8> {
    let mut out: Vec<u8> = Vec::with_capacity(bytes.len());
    for &b in bytes {
        if b == 0xFD && out.ends_with(&[0xFF, 0xFF, 0xFD]) {
            continue;
        }
        out.push(b);
    }
    out
}

/// The minimum-jerk blend 10x³ − 15x⁴ + 6x⁵ (0 at 0, 1 at 1, at rest at both ends).
fn min_jerk(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)
}

fn io_reason(e: &ReadError) -> String {
    match e {
        ReadError::Io(io) if io.kind() == std::io::ErrorKind::TimedOut => "timed out".into(),
        ReadError::InvalidMessage(dynamixel2::InvalidMessage::InvalidChecksum(_)) => {
            "a status packet with a bad CRC".into()
        }
        other => other.to_string(),
    }
}

fn is_timeout(e: &ReadError) -> bool {
    matches!(e, ReadError::Io(io) if io.kind() == std::io::ErrorKind::TimedOut)
}

impl Dynamixel {
    /// A plugin for `config` (checked); nothing is opened yet. `[setup]`
    pub fn new(config: DynamixelConfig) -> Result<Dynamixel, PluginError> {
        config
            .check()
            .map_err(|e| PluginError(format!("configuration: {e}")))?;
        let joints = config
            .joints
            .iter()
            .map(|j| {
                let (min_tick, max_tick) = j.tick_limits();
                JointFacts {
                    config: j.clone(),
                    min_tick,
                    max_tick,
                    kt: j.kt(),
                    current_limit: i32::from(j.model.current_limit()),
                }
            })
            .collect();
        // A lock-step emulator found through its bus file (one that is not there, or not
        // running, is reported by `open`).
        let lock_step = config.lock_step
            || (config.port == EMULATOR_PORT
                && BusFile::read_running(&config::bus_file_path()).is_ok_and(|f| f.lock_step));
        Ok(Dynamixel {
            lock_step,
            config,
            joints,
            link: None,
            audio: None,
            epoch: Instant::now(),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &DynamixelConfig {
        &self.config
    }

    /// The serial port `port` names: itself, or for `"emulator"` the emulator's pty.
    fn resolve_port(&self) -> Result<(String, Option<BusFile>), DynamixelError> {
        if self.config.port == EMULATOR_PORT {
            let file = BusFile::read_running(&config::bus_file_path())
                .map_err(DynamixelError::Emulator)?;
            Ok((file.port.clone(), Some(file)))
        } else {
            Ok((self.config.port.clone(), None))
        }
    }

    fn joint_name(&self, j: usize) -> String {
        self.joints[j].config.name.clone()
    }

    fn no_answer(
        &self,
        j: usize,
        what: &'static str,
        tries: u32,
        reason: String,
    ) -> DynamixelError {
        let link = self.link.as_ref();
        DynamixelError::NoAnswer {
            id: self.joints[j].config.id,
            joint: self.joint_name(j),
            what,
            port: link.map_or_else(|| self.config.port.clone(), |l| l.port.clone()),
            baud: self.config.baud,
            tries,
            reason,
            others: String::new(),
        }
    }

    fn refused(&self, j: usize, what: impl Into<String>, reason: String) -> DynamixelError {
        DynamixelError::Refused {
            id: self.joints[j].config.id,
            joint: self.joint_name(j),
            port: self
                .link
                .as_ref()
                .map_or_else(String::new, |l| l.port.clone()),
            what: what.into(),
            reason,
        }
    }

    fn link(&mut self) -> Result<&mut Link, DynamixelError> {
        self.link.as_mut().ok_or_else(|| {
            DynamixelError::Goal("the servo bus is not open (the engine calls open first)".into())
        })
    }

    /// One Write to servo `j`, tried again on a timeout or a bad CRC.
    fn write_item(
        &mut self,
        j: usize,
        address: u16,
        data: &[u8],
        what: &str,
    ) -> Result<(), DynamixelError> {
        let id = self.joints[j].config.id;
        let tries = self.setup_tries();
        let mut last = String::new();
        for _ in 0..tries {
            let link = self.link()?;
            match link.bus.write(id, address, data) {
                Ok(_) => return Ok(()),
                Err(TransferError::WriteError(e)) => {
                    return Err(DynamixelError::Write {
                        port: link.port.clone(),
                        reason: e.to_string(),
                    });
                }
                Err(TransferError::ReadError(ReadError::MotorError(m))) => {
                    return Err(self.refused(j, what.to_string(), motor_error_words(m.raw)));
                }
                Err(TransferError::ReadError(e)) => last = io_reason(&e),
            }
        }
        Err(self.no_answer(j, "a Write", tries, last))
    }

    /// One Read of servo `j`, tried again on a timeout or a bad CRC.
    fn read_item<const N: usize>(
        &mut self,
        j: usize,
        address: u16,
    ) -> Result<[u8; N], DynamixelError> {
        let id = self.joints[j].config.id;
        let tries = self.setup_tries();
        let mut last = String::new();
        for _ in 0..tries {
            let link = self.link()?;
            match link.bus.read(id, address, N as u16) {
                Ok(response) if response.data.len() == N => {
                    let mut out = [0u8; N];
                    out.copy_from_slice(&response.data);
                    return Ok(out);
                }
                Ok(response) => last = format!("{} bytes instead of {N}", response.data.len()),
                Err(TransferError::WriteError(e)) => {
                    return Err(DynamixelError::Write {
                        port: link.port.clone(),
                        reason: e.to_string(),
                    });
                }
                Err(TransferError::ReadError(ReadError::MotorError(m))) => {
                    return Err(self.refused(
                        j,
                        format!("a Read of address {address}"),
                        motor_error_words(m.raw),
                    ));
                }
                Err(TransferError::ReadError(e)) => last = io_reason(&e),
            }
        }
        Err(self.no_answer(j, "a Read", tries, last))
    }

    /// Pings servo `j` and checks its model; returns whether its alert bit is set.
    fn ping_and_check(&mut self, j: usize) -> Result<bool, DynamixelError> {
        let facts = self.joints[j].config.clone();
        let tries = self.setup_tries();
        let mut last = String::new();
        for _ in 0..tries {
            let link = self.link()?;
            match link.bus.ping(facts.id) {
                Ok(response) => {
                    let number = response.data.model;
                    if number != facts.model.number() {
                        return Err(DynamixelError::WrongModel {
                            id: facts.id,
                            joint: facts.name.clone(),
                            port: link.port.clone(),
                            number,
                            found: Model::from_number(number).map_or_else(
                                || "a model this plugin does not know".into(),
                                |m| m.name().to_string(),
                            ),
                            expected: facts.model,
                            expected_number: facts.model.number(),
                        });
                    }
                    return Ok(response.alert);
                }
                Err(TransferError::WriteError(e)) => {
                    return Err(DynamixelError::Write {
                        port: link.port.clone(),
                        reason: e.to_string(),
                    });
                }
                Err(TransferError::ReadError(e)) => last = io_reason(&e),
            }
        }
        Err(self.no_answer(j, "a ping", tries, last))
    }

    /// How many times a setup transfer (ping, Read, Write) is tried: `retries` + 1, and in
    /// lock-step at least 10 (`dynamixel2` waits 34 ms beyond the transfer time for each; a
    /// busy machine must not fail a deterministic run).
    fn setup_tries(&self) -> u32 {
        if self.lock_step {
            (self.config.retries + 1).max(10)
        } else {
            self.config.retries + 1
        }
    }

    /// Lock-step: the next packet on the bus makes the emulator run the period of goals
    /// written before it, and send its sound: one more frame due.
    fn cycle_ran(link: &mut Link, audio: Option<&mut AudioInput>) {
        if link.cycle_pending {
            link.cycle_pending = false;
            if let Some(audio) = audio {
                audio.due += 1;
            }
        }
    }

    /// The bus file's emulator must run the mode `describe` told the engine (it may have been
    /// restarted in between), and in lock-step step the rig's control period.
    fn check_mode(&self, file: &BusFile) -> Result<(), DynamixelError> {
        let path = config::bus_file_path();
        let mode = |lock_step: bool| if lock_step { "lock-step" } else { "wall-clock" };
        if file.lock_step != self.lock_step {
            return Err(DynamixelError::Emulator(format!(
                "the emulator named by {} runs in {} mode, but the run was set up for {} (was it restarted?); run again",
                path.display(),
                mode(file.lock_step),
                mode(self.lock_step)
            )));
        }
        if let (true, Some(rate)) = (file.lock_step, file.rate_hz)
            && (rate - self.config.rate_hz).abs() > 1e-9 * rate
        {
            return Err(DynamixelError::Emulator(format!(
                "the lock-step emulator named by {} steps {rate} Hz control periods, but this rig's rate_hz is {}; start the emulator with the same rig",
                path.display(),
                self.config.rate_hz
            )));
        }
        Ok(())
    }

    /// The Sync Read of present current, velocity and position of every servo into
    /// `link.raw`, asking again for those missing. `[control]`
    fn read_raw_states(&mut self) -> Result<(), DynamixelError> {
        let tries = self.config.retries + 1;
        let mut timeout = Duration::from_secs_f64(self.config.timeout_ms / 1000.0);
        let baud = self.config.baud;
        let lock_step = self.lock_step;
        let Some(link) = self.link.as_mut() else {
            return Err(DynamixelError::Goal("the servo bus is not open".into()));
        };
        if lock_step && !link.failed_last {
            // Time does not run on while a lock-step emulator is late (a busy machine): only a
            // servo that does not answer at all (a fault) should time out. After a failed
            // cycle the rig's own timeout applies again, so that a silent servo costs little.
            timeout = timeout.max(LOCK_STEP_TIMEOUT);
        }
        // A lock-step emulator runs the written cycle's period before it answers this read.
        let mut wrote_goals = link.cycle_pending;
        Self::cycle_ran(link, self.audio.as_mut());
        link.raw.fill(None);
        let mut last = String::from("timed out");
        let mut bad_crcs = 0;
        for _ in 0..tries {
            link.pending.clear();
            for (id, raw) in link.ids.iter().zip(&link.raw) {
                if raw.is_none() {
                    link.pending.push(*id);
                }
            }
            if link.pending.is_empty() {
                break;
            }
            let pending = &link.pending;
            let written = link.bus.write_instruction(
                packet_id::BROADCAST,
                instruction_id::SYNC_READ,
                4 + pending.len(),
                |buffer| {
                    buffer[0..2].copy_from_slice(&address::PRESENT_CURRENT.to_le_bytes());
                    buffer[2..4].copy_from_slice(&10u16.to_le_bytes());
                    buffer[4..].copy_from_slice(pending);
                },
            );
            if let Err(e) = written {
                return Err(DynamixelError::Write {
                    port: link.port.clone(),
                    reason: e.to_string(),
                });
            }
            // The read and its answers; the first try also waits for the cycle's Sync Write
            // of goals still on the wire ahead of it (the port takes it at once).
            let mut bytes = 14 + pending.len() * 22;
            if wrote_goals {
                bytes += 14 + 5 * link.ids.len();
                wrote_goals = false;
            }
            let deadline =
                Instant::now() + Duration::from_secs_f64(model::wire_time_s(bytes, baud)) + timeout;
            let mut answered = 0;
            while answered < link.pending.len() {
                match link.bus.read_status_response_deadline(deadline) {
                    Ok(status) => {
                        let id = status.packet_id();
                        let raw_params = status.parameters();
                        // `dynamixel2` 0.9 leaves the stuffing in where FF FF FF FD occurs
                        // (current −1 and velocity −2 at rest give FF FF FE FF FF FF FD …).
                        let unstuffed;
                        let params = if raw_params.len() != 10 {
                            unstuffed = unstuff(raw_params);
                            &unstuffed[..]
                        } else {
                            raw_params
                        };
                        let Some(j) = link.ids.iter().position(|&i| i == id) else {
                            continue;
                        };
                        if params.len() != 10 || link.raw[j].is_some() {
                            last = format!("servo {id} sent {} bytes instead of 10", params.len());
                            continue;
                        }
                        link.raw[j] = Some(RawState {
                            current: i16::from_le_bytes([params[0], params[1]]),
                            velocity: i32::from_le_bytes([
                                params[2], params[3], params[4], params[5],
                            ]),
                            position: i32::from_le_bytes([
                                params[6], params[7], params[8], params[9],
                            ]),
                            alert: status.alert(),
                        });
                        answered += 1;
                    }
                    Err(e) if is_timeout(&e) => {
                        last = "timed out".into();
                        break;
                    }
                    Err(ReadError::InvalidMessage(
                        dynamixel2::InvalidMessage::InvalidChecksum(_),
                    )) => {
                        bad_crcs += 1;
                    }
                    Err(e) => last = io_reason(&e),
                }
            }
        }
        link.failed_last = link.raw.iter().any(Option::is_none);
        let silent: Vec<usize> = (0..link.raw.len())
            .filter(|&j| link.raw[j].is_none())
            .collect();
        if let [j, ref rest @ ..] = silent[..] {
            // A corrupted status is the likelier story than the timeout that followed it.
            let reason = if bad_crcs > 0 {
                format!("{bad_crcs} status packet(s) with a bad CRC, then {last}")
            } else {
                last
            };
            let mut error = self.no_answer(j, "the Sync Read of its present state", tries, reason);
            if let DynamixelError::NoAnswer { others, .. } = &mut error
                && !rest.is_empty()
            {
                let names: Vec<String> = rest
                    .iter()
                    .map(|&k| {
                        format!(
                            "servo {} ({})",
                            self.joints[k].config.id,
                            self.joint_name(k)
                        )
                    })
                    .collect();
                *others = format!("; nor did {}", names.join(", "));
            }
            return Err(error);
        }
        Ok(())
    }

    /// The joint states from `link.raw`, reading Hardware Error Status where the alert bit is
    /// set. `[control]`
    fn fill_states(&mut self, states: &mut [JointState]) -> Result<usize, DynamixelError> {
        let stamp_ns = self.epoch.elapsed().as_nanos() as u64;
        let n = states.len().min(self.joints.len());
        for (j, state) in states.iter_mut().enumerate().take(n) {
            let Some(raw) = self.link.as_ref().and_then(|l| l.raw[j]) else {
                continue;
            };
            let facts = &self.joints[j];
            let direction = f64::from(facts.config.direction);
            let mut flags = 0;
            if raw.alert {
                let [bits] = self.read_item::<1>(j, address::HARDWARE_ERROR_STATUS)?;
                flags = error_flags(bits);
            }
            let facts = &self.joints[j];
            *state = JointState {
                position: facts.config.angle(raw.position),
                velocity: f64::from(raw.velocity) * RAD_S_PER_VELOCITY_UNIT * direction,
                effort: f64::from(raw.current) * AMPS_PER_CURRENT_UNIT * facts.kt * direction,
                stamp_ns,
                flags,
                reserved: 0,
            };
        }
        Ok(n)
    }

    /// The present position of every servo, ticks. `[setup]`
    fn present_ticks(&mut self) -> Result<Vec<i32>, DynamixelError> {
        self.read_raw_states()?;
        let link = self.link()?;
        Ok(link
            .raw
            .iter()
            .map(|r| r.map_or(0, |r| r.position))
            .collect())
    }

    /// One Sync Write of Goal Position, ticks (already inside the limits). `[control]`
    fn write_ticks(&mut self, ticks: &[i32]) -> Result<(), DynamixelError> {
        let Some(link) = self.link.as_mut() else {
            return Err(DynamixelError::Goal("the servo bus is not open".into()));
        };
        Self::cycle_ran(link, self.audio.as_mut());
        for (slot, &tick) in link.positions.iter_mut().zip(ticks) {
            slot.data = tick.to_le_bytes();
        }
        link.bus
            .sync_write(address::GOAL_POSITION, 4, &link.positions)
            .map_err(|e| DynamixelError::Write {
                port: link.port.clone(),
                reason: e.to_string(),
            })?;
        link.cycle_pending = true;
        Ok(())
    }

    /// Moves every joint with a rest tick there along a minimum-jerk path no faster than
    /// `rest_speed`, the others holding. `[setup]`: blocks for the move (seconds).
    fn move_to_rest(&mut self) -> Result<(), DynamixelError> {
        if self.joints.iter().all(|j| j.config.rest_tick.is_none()) {
            return Ok(());
        }
        let start = self.present_ticks()?;
        let start: Vec<i32> = start
            .iter()
            .zip(&self.joints)
            .map(|(&t, j)| t.clamp(j.min_tick, j.max_tick))
            .collect();
        let target: Vec<i32> = self
            .joints
            .iter()
            .zip(&start)
            .map(|(j, &s)| j.config.rest_tick.unwrap_or(s))
            .collect();
        let farthest = start
            .iter()
            .zip(&target)
            .map(|(a, b)| f64::from((a - b).abs()) * RAD_PER_PULSE)
            .fold(0.0, f64::max);
        // A minimum-jerk move's top speed is 1.875 × distance / duration.
        let duration = (1.875 * farthest / self.config.rest_speed).max(0.2);
        let period = Duration::from_secs_f64(1.0 / self.config.rate_hz);
        let steps = (duration * self.config.rate_hz).ceil().max(1.0) as u32;
        let began = Instant::now();
        let mut ticks = start.clone();
        for k in 1..=steps {
            let x = min_jerk(f64::from(k) / f64::from(steps));
            for ((t, &a), &b) in ticks.iter_mut().zip(&start).zip(&target) {
                *t = a + (f64::from(b - a) * x).round() as i32;
            }
            self.write_ticks(&ticks)?;
            let due = began + period * k;
            if let Some(wait) = due.checked_duration_since(Instant::now())
                && !self.lock_step
            {
                std::thread::sleep(wait);
            }
        }
        // Hold there until every joint has arrived (a loaded arm lags its goal), so that
        // what comes next starts from the rest pose; at most SETTLE_S.
        let settle = Instant::now();
        let mut cycles = 0u32;
        loop {
            // The target again each period: a lock-step emulator's time goes on with the
            // host's goal writes (on servos it changes nothing).
            self.write_ticks(&target)?;
            cycles += 1;
            let now = self.present_ticks()?;
            let off = now
                .iter()
                .zip(&target)
                .map(|(a, b)| (a - b).abs())
                .max()
                .unwrap_or(0);
            if off <= SETTLED_TICKS {
                break;
            }
            let waited_s = if self.lock_step {
                f64::from(cycles) / self.config.rate_hz
            } else {
                settle.elapsed().as_secs_f64()
            };
            if waited_s > SETTLE_S {
                log::warn!(
                    "dynamixel: the arm is still {off} tick(s) from its rest pose after {SETTLE_S} s"
                );
                break;
            }
            if !self.lock_step {
                std::thread::sleep(period);
            }
        }
        Ok(())
    }

    /// Torque off on every servo: a Sync Write (all at once), then each one checked. `[setup]`
    fn torque_off_all(&mut self) -> Result<(), DynamixelError> {
        let link = self.link()?;
        let data: Vec<SyncWriteData<[u8; 1]>> = link
            .ids
            .iter()
            .map(|&id| SyncWriteData {
                motor_id: id,
                data: [0],
            })
            .collect();
        let _ = link.bus.sync_write(address::TORQUE_ENABLE, 1, &data);
        for j in 0..self.joints.len() {
            self.write_item(j, address::TORQUE_ENABLE, &[0], "torque off")?;
        }
        Ok(())
    }

    /// Goal Position = Present Position (inside the limits), so that turning the torque on
    /// or changing mode does not move the joint. `[setup]`
    fn goal_where_it_is(&mut self, j: usize) -> Result<(), DynamixelError> {
        let present = i32::from_le_bytes(self.read_item::<4>(j, address::PRESENT_POSITION)?);
        let facts = &self.joints[j];
        let tick = present.clamp(facts.min_tick, facts.max_tick);
        self.write_item(
            j,
            address::GOAL_POSITION,
            &tick.to_le_bytes(),
            "a Goal Position",
        )
    }

    /// Sets joint `j`'s Operating Mode (torque off, the mode, torque on again); back in
    /// position mode the goal starts where the joint is. `[control]`, but blocks for a few
    /// round trips.
    fn switch_mode(&mut self, j: usize, mode: u8) -> Result<(), DynamixelError> {
        self.write_item(
            j,
            address::TORQUE_ENABLE,
            &[0],
            "torque off to change its operating mode",
        )?;
        self.write_item(j, address::OPERATING_MODE, &[mode], "an Operating Mode")?;
        if mode == MODE_POSITION {
            self.goal_where_it_is(j)?;
        } else {
            self.write_item(
                j,
                address::GOAL_CURRENT,
                &0i16.to_le_bytes(),
                "a Goal Current",
            )?;
        }
        self.write_item(j, address::TORQUE_ENABLE, &[1], "torque on")?;
        self.link()?.modes[j] = mode;
        Ok(())
    }

    /// Everything `open` does once the port is open. `[setup]`
    fn prepare(&mut self) -> Result<(), DynamixelError> {
        for j in 0..self.joints.len() {
            let alert = self.ping_and_check(j)?;
            if alert {
                let [bits] = self.read_item::<1>(j, address::HARDWARE_ERROR_STATUS)?;
                if bits != 0 {
                    if !self.config.reboot_on_error {
                        return Err(DynamixelError::HardwareErrorAtOpen {
                            id: self.joints[j].config.id,
                            joint: self.joint_name(j),
                            port: self.link()?.port.clone(),
                            what: model::hardware_error_words(bits),
                        });
                    }
                    let id = self.joints[j].config.id;
                    log::warn!(
                        "servo {id} ({}) reported {}: rebooting it (reboot_on_error)",
                        self.joint_name(j),
                        model::hardware_error_words(bits)
                    );
                    let link = self.link()?;
                    link.bus.reboot(id).map_err(|e| DynamixelError::Refused {
                        id,
                        joint: String::new(),
                        port: link.port.clone(),
                        what: "a Reboot".into(),
                        reason: e.to_string(),
                    })?;
                    // An X servo takes about half a second to boot.
                    std::thread::sleep(Duration::from_millis(600));
                    self.ping_and_check(j)?;
                }
            }
        }
        for j in 0..self.joints.len() {
            // Return Delay Time (9) … Torque Enable (64) in one read.
            let block = self.read_item::<56>(j, address::RETURN_DELAY_TIME)?;
            let at = |a: u16| usize::from(a - address::RETURN_DELAY_TIME);
            let word = |a: u16| {
                i32::from_le_bytes([
                    block[at(a)],
                    block[at(a) + 1],
                    block[at(a) + 2],
                    block[at(a) + 3],
                ])
            };
            let facts = &self.joints[j];
            let (lo, hi) = (facts.min_tick, facts.max_tick);
            let eeprom_ok = block[at(address::RETURN_DELAY_TIME)] == 0
                && block[at(address::OPERATING_MODE)] == MODE_POSITION
                && word(address::MAX_POSITION_LIMIT) == hi
                && word(address::MIN_POSITION_LIMIT) == lo;
            if !eeprom_ok {
                // The EEPROM items take writes only with the torque off.
                if block[at(address::TORQUE_ENABLE)] != 0 {
                    self.write_item(
                        j,
                        address::TORQUE_ENABLE,
                        &[0],
                        "torque off to configure it",
                    )?;
                }
                self.write_item(j, address::RETURN_DELAY_TIME, &[0], "Return Delay Time 0")?;
                self.write_item(
                    j,
                    address::OPERATING_MODE,
                    &[MODE_POSITION],
                    "Operating Mode 3 (position)",
                )?;
                self.write_item(
                    j,
                    address::MAX_POSITION_LIMIT,
                    &hi.to_le_bytes(),
                    format!("Max Position Limit {hi}").as_str(),
                )?;
                self.write_item(
                    j,
                    address::MIN_POSITION_LIMIT,
                    &lo.to_le_bytes(),
                    format!("Min Position Limit {lo}").as_str(),
                )?;
            }
            // Factory position gains, no feedforward, no profile: the host streams the
            // trajectory and `set_gains` sets the run's gains.
            let mut gains = [0u8; 6];
            gains[4..6].copy_from_slice(&FACTORY_P_GAIN.to_le_bytes());
            self.write_item(
                j,
                address::POSITION_D_GAIN,
                &gains,
                "the factory position gains",
            )?;
            self.write_item(
                j,
                address::FEEDFORWARD_2ND_GAIN,
                &[0; 4],
                "feedforward gains 0",
            )?;
            self.write_item(j, address::PROFILE_ACCELERATION, &[0; 8], "no profile")?;
            self.goal_where_it_is(j)?;
            self.write_item(j, address::TORQUE_ENABLE, &[1], "torque on")?;
        }
        self.move_to_rest()
    }
}

/// A status packet's error number in words.
fn motor_error_words(raw: u8) -> String {
    let what = match raw & 0x7F {
        1 => "result fail",
        2 => "instruction error",
        3 => "CRC error",
        4 => "data range error",
        5 => "data length error",
        6 => "data limit error",
        7 => "access error (an EEPROM item while the torque is on, or a read-only item)",
        _ => "an unknown error",
    };
    format!("status error {} ({what})", raw & 0x7F)
}

/// The state flags of Hardware Error Status bits.
fn error_flags(bits: u8) -> u32 {
    let mut flags = 0;
    if bits & hardware_error::OVERLOAD != 0 {
        flags |= STATE_OVERLOAD;
    }
    if bits & hardware_error::OVERHEATING != 0 {
        flags |= STATE_OVERHEAT;
    }
    if bits & hardware_error::INPUT_VOLTAGE != 0 {
        flags |= STATE_VOLTAGE;
    }
    if bits & (hardware_error::ELECTRICAL_SHOCK | hardware_error::MOTOR_ENCODER) != 0 || flags == 0
    {
        flags |= STATE_FAULT;
    }
    flags
}

/// The USB latency timer of the adapter behind `port`, ms, where the kernel has one (FTDI
/// `ttyUSB*` adapters such as the U2D2).
pub fn latency_timer_ms(port: &str) -> Option<u32> {
    let real = std::fs::canonicalize(port).ok()?;
    let name = real.file_name()?.to_str()?;
    let path = format!("/sys/bus/usb-serial/devices/{name}/latency_timer");
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

impl AudioInput {
    fn connect(path: &str, lock_step: bool) -> Result<AudioInput, DynamixelError> {
        let fail = |reason: String| DynamixelError::Audio {
            path: path.to_string(),
            reason,
        };
        let mut stream = UnixStream::connect(path).map_err(|e| {
            fail(format!(
                "cannot connect ({e}); is `servoscore emulate` running?"
            ))
        })?;
        stream
            .set_read_timeout(Some(Duration::from_secs(2)))
            .map_err(|e| fail(e.to_string()))?;
        let mut header = [0u8; 8];
        stream
            .read_exact(&mut header)
            .map_err(|e| fail(format!("no sample rate from the stream ({e})")))?;
        let rate_hz = f64::from_le_bytes(header);
        if !(rate_hz > 0.0 && rate_hz < 1e6) {
            return Err(fail(format!("a sample rate of {rate_hz} Hz")));
        }
        stream
            .set_nonblocking(true)
            .map_err(|e| fail(e.to_string()))?;
        Ok(AudioInput {
            stream,
            path: path.to_string(),
            rate_hz,
            epoch: 0,
            bytes: vec![0; 1 << 16],
            pos: 0,
            len: 0,
            header: [0; 8],
            header_len: 0,
            frame_left: 0,
            frame_keep: false,
            sample: [0; 4],
            sample_len: 0,
            lock_step,
            due: 0,
            done: 0,
            waited: None,
        })
    }

    /// Asks the server to start again: from here on only the sound after this call is kept.
    fn restart(&mut self) -> Result<(), DynamixelError> {
        use std::io::Write;
        loop {
            match self.stream.write(&[AUDIO_RESTART]) {
                Ok(1) => break,
                Ok(_) => return Err(self.closed()),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    std::thread::sleep(Duration::from_micros(100));
                }
                Err(e) => return Err(self.failed(e)),
            }
        }
        self.epoch = self.epoch.wrapping_add(1);
        (self.due, self.done) = (0, 0);
        Ok(())
    }

    fn closed(&self) -> DynamixelError {
        DynamixelError::Audio {
            path: self.path.clone(),
            reason: "the stream ended (the emulator stopped?)".into(),
        }
    }

    fn failed(&self, e: std::io::Error) -> DynamixelError {
        DynamixelError::Audio {
            path: self.path.clone(),
            reason: e.to_string(),
        }
    }

    /// As many samples of the current epoch as have arrived, at most `out.len()`; never
    /// waits. `[control]`
    fn read(&mut self, out: &mut [f32]) -> Result<usize, DynamixelError> {
        self.waited = None;
        let mut n = 0;
        while n < out.len() {
            if self.pos == self.len {
                if self.lock_step && self.done >= self.due && self.frame_left == 0 {
                    // Every cycle's sound is in: nothing more belongs to this read.
                    break;
                }
                match self.stream.read(&mut self.bytes) {
                    Ok(0) => return Err(self.closed()),
                    Ok(got) => {
                        (self.pos, self.len) = (0, got);
                        self.waited = None;
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock && self.lock_step => {
                        // The emulator sends a cycle's frame before it answers the cycle's
                        // Sync Read: it is on its way (or the emulator is stuck).
                        if self.waited.get_or_insert_with(Instant::now).elapsed()
                            > Duration::from_secs(2)
                        {
                            return Err(self.failed(std::io::Error::new(
                                std::io::ErrorKind::TimedOut,
                                format!(
                                    "the lock-step emulator sent the sound of {} of {} cycle(s) in 2 s",
                                    self.done, self.due
                                ),
                            )));
                        }
                        std::thread::sleep(Duration::from_micros(50));
                        continue;
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    Err(e) => return Err(self.failed(e)),
                }
            }
            if self.frame_left == 0 {
                while self.header_len < 8 && self.pos < self.len {
                    self.header[self.header_len] = self.bytes[self.pos];
                    self.header_len += 1;
                    self.pos += 1;
                }
                if self.header_len == 8 {
                    let h = self.header;
                    let epoch = u32::from_le_bytes([h[0], h[1], h[2], h[3]]);
                    self.frame_left = u32::from_le_bytes([h[4], h[5], h[6], h[7]]);
                    self.frame_keep = epoch == self.epoch;
                    self.header_len = 0;
                    if self.frame_keep && self.frame_left == 0 {
                        self.done += 1;
                    }
                }
                continue;
            }
            while self.frame_left > 0 && self.pos < self.len && n < out.len() {
                self.sample[self.sample_len] = self.bytes[self.pos];
                self.sample_len += 1;
                self.pos += 1;
                if self.sample_len == 4 {
                    self.sample_len = 0;
                    self.frame_left -= 1;
                    if self.frame_keep {
                        out[n] = f32::from_le_bytes(self.sample);
                        n += 1;
                        if self.frame_left == 0 {
                            self.done += 1;
                        }
                    }
                }
            }
        }
        Ok(n)
    }
}

impl Hardware for Dynamixel {
    /// `[any]`: from the configuration only, so it is cheap and the same before `open`.
    fn describe(&self) -> HardwareInfo {
        HardwareInfo {
            name: "dynamixel".into(),
            joints: self
                .joints
                .iter()
                .map(|j| JointInfo {
                    name: j.config.name.clone(),
                    min_position: j.config.min_position,
                    max_position: j.config.max_position,
                    max_velocity: j.config.max_velocity,
                    max_effort: j.config.max_effort,
                    resolution_rad: RAD_PER_PULSE,
                    // Present Current counts AMPS_PER_CURRENT_UNIT, through the torque constant.
                    effort_resolution: AMPS_PER_CURRENT_UNIT * j.kt,
                })
                .collect(),
            max_rate_hz: max_rate_hz(self.config.baud, self.joints.len()),
            supports_effort: true,
            has_audio: self.config.audio_socket.is_some(),
            // A lock-step emulator keeps simulated time: the engine runs as fast as it can.
            simulated: self.lock_step,
        }
    }

    /// `[setup]`: opens the port, checks and configures every servo, turns the torque on and
    /// moves to the rest ticks (blocks for that move).
    fn open(&mut self) -> Result<(), HardwareError> {
        if self.link.is_some() {
            return Ok(());
        }
        let (port, bus_file) = self.resolve_port()?;
        if let Some(file) = &bus_file {
            self.check_mode(file)?;
        }
        if let Some(ms) = latency_timer_ms(&port)
            && ms > 1
        {
            log::warn!(
                "the USB latency timer of {port} is {ms} ms: every read waits for it; set it to 1 ms (docs/hardware.md: `echo 1 | sudo tee /sys/bus/usb-serial/devices/<tty>/latency_timer` or the udev rule)"
            );
        }
        let bus = Bus::open_with_buffers(&port, self.config.baud, vec![0; 1024], vec![0; 1024])
            .map_err(|e| DynamixelError::Open {
                port: port.clone(),
                reason: format!(
                    "{e}{}",
                    if self.config.port == EMULATOR_PORT {
                        " (is the emulator still running?)"
                    } else {
                        " (is the adapter plugged in, and may you use it? see docs/hardware.md)"
                    }
                ),
            })?;
        let n = self.joints.len();
        self.link = Some(Link {
            bus,
            port: port.clone(),
            ids: self.joints.iter().map(|j| j.config.id).collect(),
            modes: vec![MODE_POSITION; n],
            positions: self
                .joints
                .iter()
                .map(|j| SyncWriteData {
                    motor_id: j.config.id,
                    data: [0; 4],
                })
                .collect(),
            currents: Vec::with_capacity(n),
            raw: vec![None; n],
            pending: Vec::with_capacity(n),
            first_cycle: true,
            cycle_pending: false,
            failed_last: false,
        });
        if let Err(e) = self.prepare() {
            self.link = None;
            return Err(e.into());
        }
        let audio_path = match self.config.audio_socket.as_deref() {
            Some(EMULATOR_PORT) => match &bus_file {
                Some(file) => Some(file.audio_socket.clone()),
                None => Some(
                    BusFile::read_running(&config::bus_file_path())
                        .map_err(DynamixelError::Emulator)?
                        .audio_socket,
                ),
            },
            other => other.map(str::to_string),
        };
        if let Some(path) = audio_path {
            match AudioInput::connect(&path, self.lock_step) {
                Ok(audio) => self.audio = Some(audio),
                Err(e) => {
                    let _ = self.close();
                    return Err(e.into());
                }
            }
        }
        log::info!(
            "dynamixel: {n} servo(s) on {port} at {} baud ready",
            self.config.baud
        );
        Ok(())
    }

    /// `[setup]`: as [`CloseMode`] says (the default moves to the rest ticks, blocking for
    /// the move, then turns the torque off); the port is closed in every case.
    fn close(&mut self) -> Result<(), HardwareError> {
        if self.link.is_none() {
            return Ok(());
        }
        // Effort-mode joints go back to position mode first, so that the arm is held.
        let mut result = Ok(());
        for j in 0..self.joints.len() {
            if self
                .link
                .as_ref()
                .is_some_and(|l| l.modes[j] != MODE_POSITION)
                && let Err(e) = self.switch_mode(j, MODE_POSITION)
            {
                result = Err(e);
            }
        }
        if result.is_ok() {
            result = match self.config.close {
                CloseMode::Rest => self.move_to_rest().and_then(|()| self.torque_off_all()),
                CloseMode::RestHold => self.move_to_rest(),
                CloseMode::TorqueOff => self.torque_off_all(),
                CloseMode::Hold => Ok(()),
            };
        } else {
            let _ = self.torque_off_all();
        }
        self.link = None;
        self.audio = None;
        result.map_err(HardwareError::from)
    }

    /// `[setup]`: writes each joint's Position P/I/D Gain and Feedforward 1st/2nd Gain
    /// (raw = gain × 128, × 65536, × 16, × 4, × 4, rounded, within 0–16383).
    fn set_gains(&mut self, gains: &Gains) -> Result<(), HardwareError> {
        for g in &gains.joints {
            let Some(j) = self.joints.iter().position(|j| j.config.name == g.joint) else {
                return Err(HardwareError::Other(format!(
                    "gains for joint {}, which the rig's [[hardware.config.joints]] do not list",
                    g.joint
                )));
            };
            let r = g.x_series();
            let mut pid = [0u8; 6];
            pid[0..2].copy_from_slice(&r.d.to_le_bytes());
            pid[2..4].copy_from_slice(&r.i.to_le_bytes());
            pid[4..6].copy_from_slice(&r.p.to_le_bytes());
            let mut ff = [0u8; 4];
            ff[0..2].copy_from_slice(&r.ff2.to_le_bytes());
            ff[2..4].copy_from_slice(&r.ff1.to_le_bytes());
            self.write_item(j, address::POSITION_D_GAIN, &pid, "its position gains")?;
            self.write_item(
                j,
                address::FEEDFORWARD_2ND_GAIN,
                &ff,
                "its feedforward gains",
            )?;
        }
        Ok(())
    }

    /// `[control]`: one Sync Write of Goal Position (and of Goal Current for effort goals).
    fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError> {
        if goals.len() != self.joints.len() {
            return Err(HardwareError::Other(format!(
                "{} goals for {} joints",
                goals.len(),
                self.joints.len()
            )));
        }
        for (j, goal) in goals.iter().enumerate() {
            let mode = if goal.mode == GOAL_EFFORT {
                MODE_CURRENT
            } else {
                MODE_POSITION
            };
            let value = if mode == MODE_CURRENT {
                goal.effort
            } else {
                goal.position
            };
            if !value.is_finite() {
                return Err(DynamixelError::Goal(format!(
                    "the goal for {} is {value}, not a number",
                    self.joint_name(j)
                ))
                .into());
            }
            if self.link()?.modes[j] != mode {
                self.switch_mode(j, mode)?;
            }
        }
        if let Some(link) = self.link.as_mut() {
            // A cycle written before without a read: this one's Sync Write runs its period.
            Self::cycle_ran(link, self.audio.as_mut());
        }
        if let (Some(link), Some(audio)) = (self.link.as_mut(), self.audio.as_mut())
            && link.first_cycle
        {
            // The recording starts with the first cycle.
            audio.restart()?;
        }
        let joints = &self.joints;
        let link = self.link.as_mut().ok_or_else(|| {
            DynamixelError::Goal("the servo bus is not open (the engine calls open first)".into())
        })?;
        link.first_cycle = false;
        link.currents.clear();
        let mut any_position = false;
        for ((slot, goal), facts) in link.positions.iter_mut().zip(goals).zip(joints) {
            if goal.mode == GOAL_EFFORT {
                let effort = goal
                    .effort
                    .clamp(-facts.config.max_effort, facts.config.max_effort);
                let raw = (effort / facts.kt / AMPS_PER_CURRENT_UNIT
                    * f64::from(facts.config.direction))
                .round() as i32;
                let raw = raw.clamp(-facts.current_limit, facts.current_limit) as i16;
                link.currents.push(SyncWriteData {
                    motor_id: facts.config.id,
                    data: raw.to_le_bytes(),
                });
            } else {
                any_position = true;
                // Inside the joint's limits whatever the engine sends: the servo's own
                // position limits refuse a goal beyond them.
                let q = goal
                    .position
                    .clamp(facts.config.min_position, facts.config.max_position);
                let tick = facts.config.tick(q).clamp(facts.min_tick, facts.max_tick);
                slot.data = tick.to_le_bytes();
            }
        }
        let port = link.port.clone();
        let failed = |e: dynamixel2::WriteError| DynamixelError::Write {
            port: port.clone(),
            reason: e.to_string(),
        };
        if any_position {
            if link.currents.is_empty() {
                link.bus
                    .sync_write(address::GOAL_POSITION, 4, &link.positions)
                    .map_err(failed)?;
            } else {
                let ids: Vec<u8> = link.currents.iter().map(|c| c.motor_id).collect();
                let only: Vec<&SyncWriteData<[u8; 4]>> = link
                    .positions
                    .iter()
                    .filter(|p| !ids.contains(&p.motor_id))
                    .collect();
                link.bus
                    .sync_write(address::GOAL_POSITION, 4, only)
                    .map_err(failed)?;
            }
        }
        if !link.currents.is_empty() {
            link.bus
                .sync_write(address::GOAL_CURRENT, 2, &link.currents)
                .map_err(failed)?;
        }
        link.cycle_pending = true;
        Ok(())
    }

    /// `[control]`: one Sync Read of addresses 126–135 of every servo (asking again for those
    /// that did not answer), Hardware Error Status where the alert bit is set.
    fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
        self.read_raw_states()?;
        Ok(self.fill_states(states)?)
    }

    /// `[control]`: the sound that arrived on `audio_socket` since the last call.
    fn read_audio(&mut self, samples: &mut [f32]) -> Result<(usize, f64), HardwareError> {
        let Some(audio) = self.audio.as_mut() else {
            return Err(HardwareError::Unsupported(
                "this rig has no audio input (set audio_socket)".into(),
            ));
        };
        let n = audio.read(samples)?;
        Ok((n, audio.rate_hz))
    }
}

impl HardwarePlugin for Dynamixel {
    const NAME: &'static str = "dynamixel";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = DynamixelConfig;

    fn new(config: DynamixelConfig) -> Result<Self, PluginError> {
        Dynamixel::new(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bus_allows_about_580_hz_for_seven_servos_at_3_mbps() {
        let hz = max_rate_hz(3_000_000, 7);
        assert!((hz - 580.0).abs() < 5.0, "{hz}");
        assert!(max_rate_hz(57_600, 7) < 30.0);
    }

    #[test]
    fn hardware_error_bits_become_state_flags() {
        assert_eq!(error_flags(hardware_error::OVERLOAD), STATE_OVERLOAD);
        assert_eq!(error_flags(hardware_error::OVERHEATING), STATE_OVERHEAT);
        assert_eq!(error_flags(hardware_error::INPUT_VOLTAGE), STATE_VOLTAGE);
        assert_eq!(error_flags(hardware_error::ELECTRICAL_SHOCK), STATE_FAULT);
        assert_eq!(error_flags(0), STATE_FAULT);
    }

    #[test]
    fn stuffing_is_undone_where_dynamixel2_leaves_it() {
        let stuffed = [
            0xFF, 0xFF, 0xFE, 0xFF, 0xFF, 0xFF, 0xFD, 0xFD, 0x07, 0x00, 0x00,
        ];
        assert_eq!(
            unstuff(&stuffed),
            [0xFF, 0xFF, 0xFE, 0xFF, 0xFF, 0xFF, 0xFD, 0x07, 0x00, 0x00]
        );
        assert_eq!(unstuff(&[1, 2, 0xFD, 0xFD]), [1, 2, 0xFD, 0xFD]);
    }

    #[test]
    fn min_jerk_starts_and_ends_at_rest() {
        assert_eq!(min_jerk(0.0), 0.0);
        assert_eq!(min_jerk(1.0), 1.0);
        assert!((min_jerk(0.5) - 0.5).abs() < 1e-12);
        assert!(min_jerk(0.01) < 1e-4);
    }
}
