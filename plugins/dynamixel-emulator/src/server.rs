//! The running emulator: the pseudo-terminal with the bus on it, the physics clock, the audio
//! and control sockets, and the bus file that tells a rig where they are.
//!
//! Threads (all stopped and joined by [`Emulator::stop`] or drop):
//! * **bus** — reads the pty's master side, decodes packets, answers them under the state lock
//!   and writes the answers after each servo's delay (outside the lock);
//! * **physics** — every millisecond of wall time, one millisecond of simulation (when late it
//!   catches up, so that the sound keeps the wall clock's time line);
//! * **audio** — accepts listeners on the audio socket; the physics thread streams the
//!   simulated otamatone's sound to each, one frame a millisecond, framed as
//!   `servoscore_dynamixel::AUDIO_RESTART` says (a listener that does not keep up loses whole
//!   frames beyond 2 s of backlog; its restart byte drops what it has not been sent);
//! * **control** — accepts one-line commands on the control socket (see [`Emulator::command`]).

use std::io::{BufRead, BufReader, Write};
use std::os::fd::AsRawFd;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use servoscore_dynamixel::{AUDIO_RESTART, BusFile, JointConfig};
use servoscore_sim::SimConfig;
use servoscore_sim::otamatone::AUDIO_RATE_HZ;

use crate::bus::{FaultSpec, Servo, Servos};
use crate::protocol::{BROADCAST, Decoded, Decoder, instruction};
use crate::table::address;
use crate::world::{Finger, STEP_S, World};

/// Why the emulator could not start.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EmulatorError {
    #[error("cannot make a pseudo-terminal: {0}")]
    Pty(String),
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("{0}")]
    Config(String),
}

/// What to emulate.
#[derive(Debug, Clone)]
pub struct EmulatorOptions {
    /// The rig's servos (its `[[hardware.config.joints]]`).
    pub joints: Vec<JointConfig>,
    /// The rig's control rate, Hz (the feedforward registers are per host period).
    pub host_rate_hz: f64,
    /// The simulated world (a `sim` rig's `[hardware.config]`).
    pub world: SimConfig,
    /// Faults armed when each servo's torque is first turned on.
    pub faults: Vec<FaultSpec>,
    /// Where to write the bus file; the sockets go beside it (`<file>.audio`, `<file>.control`).
    pub bus_file: PathBuf,
    /// The bus's rate (the rig's `baud`): every byte takes 10 bits of it on the wire.
    pub baud: u32,
    /// Lock-step: the simulated time advances one host period per control cycle of the host
    /// (its Sync Write of goals), not with the wall clock; see [`crate::server`].
    pub lock_step: bool,
}

/// A snapshot of the emulator for people and tests.
#[derive(Debug, Clone, PartialEq)]
pub struct Status {
    /// Simulated time since the start, s.
    pub time_s: f64,
    pub finger: Option<Finger>,
    pub servos: Vec<ServoStatus>,
    /// Whether the emulator runs in lock-step.
    pub lock_step: bool,
    /// The host's control cycles so far (Sync Writes of goals that began one).
    pub cycles: u64,
    /// The wire time of the last cycle's bytes (both ways) at the bus's baud rate, s.
    pub cycle_wire_s: f64,
    /// The longest cycle's wire time, s.
    pub max_cycle_wire_s: f64,
    /// Cycles whose bytes took longer on the wire than the host's period: a real bus at this
    /// baud rate could not have kept the rate.
    pub overruns: u64,
}

/// One servo in a [`Status`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServoStatus {
    pub id: u8,
    pub joint: String,
    pub torque: bool,
    pub hardware_error: u8,
    pub present_tick: i64,
    pub faults: Vec<String>,
}

impl std::fmt::Display for Status {
    /// One line: `t=12.345 finger=lifted height_mm=… force_n=… position_mm=… servos=10:on …`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "t={:.3}", self.time_s)?;
        match &self.finger {
            Some(finger) => write!(
                f,
                " finger={} height_mm={:.2} force_n={:.3} position_mm={:.2}",
                if finger.pressing() {
                    "pressing"
                } else {
                    "lifted"
                },
                finger.height_mm,
                finger.force_n,
                finger.position_mm
            )?,
            None => write!(f, " finger=none")?,
        }
        write!(f, " servos=")?;
        for (k, s) in self.servos.iter().enumerate() {
            let sep = if k == 0 { "" } else { "," };
            write!(
                f,
                "{sep}{}:{}:{}",
                s.id,
                if s.torque { "on" } else { "off" },
                s.present_tick
            )?;
            if s.hardware_error != 0 {
                write!(f, ":error={:#04x}", s.hardware_error)?;
            }
            for fault in &s.faults {
                write!(f, ":{fault}")?;
            }
        }
        write!(
            f,
            " clock={} cycles={} cycle_wire_ms={:.3} max_cycle_wire_ms={:.3} overruns={}",
            if self.lock_step { "lock-step" } else { "wall" },
            self.cycles,
            self.cycle_wire_s * 1000.0,
            self.max_cycle_wire_s * 1000.0,
            self.overruns
        )
    }
}

struct State {
    servos: Servos,
    world: World,
    /// Physics steps so far (the servos' Realtime Tick).
    ticks: u64,
    /// Bytes on the wire (both ways) since the last cycle began.
    cycle_bytes: usize,
    cycles: u64,
    cycle_wire_s: f64,
    max_cycle_wire_s: f64,
    overruns: u64,
}

/// A listener of the audio socket, with what it has not taken yet.
struct Listener {
    stream: UnixStream,
    /// Whole frames not sent yet (the first maybe in part).
    pending: Vec<u8>,
    /// The length of each frame in `pending`.
    frames: std::collections::VecDeque<usize>,
    /// Bytes of the first frame already sent.
    sent: usize,
    epoch: u32,
}

impl Listener {
    fn new(stream: UnixStream) -> Listener {
        Listener {
            stream,
            pending: Vec::new(),
            frames: std::collections::VecDeque::new(),
            sent: 0,
            epoch: 0,
        }
    }

    /// Takes the listener's restart requests: what is not sent is dropped (except the rest of
    /// a frame already begun: the stream must stay whole) and the epoch goes up. Returns
    /// false when the listener has gone.
    fn take_requests(&mut self) -> bool {
        let mut request = [0u8; 16];
        loop {
            match std::io::Read::read(&mut self.stream, &mut request) {
                Ok(0) => return false,
                Ok(n) => {
                    for _ in request[..n].iter().filter(|&&b| b == AUDIO_RESTART) {
                        let begun = self.frames.front().map_or(0, |&f| f - self.sent);
                        if self.sent > 0 {
                            self.pending.truncate(begun);
                            self.frames = std::iter::once(begun).collect();
                            self.sent = 0;
                        } else {
                            self.pending.clear();
                            self.frames.clear();
                        }
                        self.epoch = self.epoch.wrapping_add(1);
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return true,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(_) => return false,
            }
        }
    }

    /// Queues one frame of `samples` (dropped whole when the backlog is full) and sends what
    /// it can. Returns false when the listener has gone.
    fn send(&mut self, samples: &[u8]) -> bool {
        if self.pending.len() + samples.len() + 8 <= MAX_BACKLOG {
            self.pending.extend_from_slice(&self.epoch.to_le_bytes());
            self.pending
                .extend_from_slice(&((samples.len() / 4) as u32).to_le_bytes());
            self.pending.extend_from_slice(samples);
            self.frames.push_back(samples.len() + 8);
        }
        self.flush()
    }

    /// Sends what it can of the backlog. Returns false when the listener has gone.
    fn flush(&mut self) -> bool {
        while !self.pending.is_empty() {
            match std::io::Write::write(&mut self.stream, &self.pending) {
                Ok(0) => return false,
                Ok(n) => {
                    self.pending.drain(..n);
                    self.sent += n;
                    while let Some(&f) = self.frames.front()
                        && self.sent >= f
                    {
                        self.sent -= f;
                        self.frames.pop_front();
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return true,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(_) => return false,
            }
        }
        true
    }
}

struct Shared {
    state: Mutex<State>,
    stop: AtomicBool,
    listeners: Mutex<Vec<Listener>>,
    /// Where else the sound goes (a loudspeaker, a sound server's sink), set by
    /// [`Emulator::play_sound_into`]; the wall clock only.
    sound_out: Mutex<Option<SoundOut>>,
    /// Samples of sound made so far (sample `n` is the simulated time `n / rate`: on the wall
    /// clock, `origin + n / rate`).
    sound_index: std::sync::atomic::AtomicU64,
    /// Where the next click starts in the sound out (`click`), `u64::MAX` for none.
    click_at: std::sync::atomic::AtomicU64,
    lock_step: bool,
    baud: u32,
    /// The host's control period, s.
    host_period_s: f64,
    /// When the emulator started: in lock-step, the simulated time is counted from it.
    origin: Instant,
}

impl Shared {
    /// The emulator's time: the wall clock, or in lock-step the simulated time (as an instant
    /// `time_s` after the start, so that faults' `after_s` count simulated seconds).
    fn now(&self, state: &State) -> Instant {
        if self.lock_step {
            self.origin + Duration::from_secs_f64(state.world.time_s())
        } else {
            Instant::now()
        }
    }

    /// The time `bytes` take on the wire, s (10 bits a byte: start, 8 data, stop).
    fn wire_s(&self, bytes: usize) -> f64 {
        servoscore_dynamixel::model::wire_time_s(bytes, self.baud)
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A thread that panicked with the lock held left a consistent table (each item is
        // written whole): keep serving.
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// Takes each millisecond of the otamatone's sound (mono f32 at
/// [`servoscore_sim::otamatone::AUDIO_RATE_HZ`]) as the physics thread makes it: it must not
/// block (push into a lock-free ring).
pub type SoundOut = Box<dyn FnMut(&[f32]) + Send>;

/// How long after its start a click may still be sounding, samples (it is 5 ms).
const CLICK_SAMPLES: u64 = 2_000;

/// The audio a slow listener may fall behind by, bytes (2 s).
const MAX_BACKLOG: usize = 2 * 44_100 * 4;

/// A running emulator.
pub struct Emulator {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
    port: PathBuf,
    bus_file: PathBuf,
    audio_socket: PathBuf,
    control_socket: PathBuf,
    /// The pty's slave side, held open so that the bus survives a client closing it.
    _slave: serial2::SerialPort,
}

impl std::fmt::Debug for Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("port", &self.port)
            .field("bus_file", &self.bus_file)
            .finish_non_exhaustive()
    }
}

fn file_error(path: &Path, e: impl std::fmt::Display) -> EmulatorError {
    EmulatorError::File {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(suffix);
    PathBuf::from(s)
}

fn bind(path: &Path) -> Result<UnixListener, EmulatorError> {
    // A socket file left by an emulator that was killed.
    let _ = std::fs::remove_file(path);
    let listener = UnixListener::bind(path).map_err(|e| file_error(path, e))?;
    listener
        .set_nonblocking(true)
        .map_err(|e| file_error(path, e))?;
    Ok(listener)
}

impl Emulator {
    /// Starts the emulator: the servos at the simulated arm's rest pose with the torque off,
    /// the threads, then the bus file (written last, so that a rig that finds it finds a
    /// working bus). `[setup]`
    pub fn start(options: EmulatorOptions) -> Result<Emulator, EmulatorError> {
        for fault in &options.faults {
            fault.check().map_err(EmulatorError::Config)?;
            if !options.joints.iter().any(|j| j.id == fault.servo) {
                return Err(EmulatorError::Config(format!(
                    "a fault on servo {}, which the rig does not have",
                    fault.servo
                )));
            }
        }
        let mut servos = Servos {
            servos: options
                .joints
                .iter()
                .map(|j| Servo::new(j.clone(), j.center_tick))
                .collect(),
        };
        let mut world = World::new(&options.world, &servos, options.host_rate_hz)
            .map_err(EmulatorError::Config)?;
        let rest = world.rest_ticks(&servos);
        for (servo, &tick) in servos.servos.iter_mut().zip(&rest) {
            *servo = Servo::new(servo.joint.clone(), tick);
        }
        for fault in &options.faults {
            if let Some(i) = servos.index_of(fault.servo) {
                servos.servos[i].add_fault(fault.clone(), None);
            }
        }
        world.apply_goals(&servos);

        let (master, slave) =
            serial2::SerialPort::pair().map_err(|e| EmulatorError::Pty(e.to_string()))?;
        let port = std::fs::read_link(format!("/proc/self/fd/{}", slave.as_raw_fd()))
            .map_err(|e| EmulatorError::Pty(format!("cannot name the pseudo-terminal: {e}")))?;
        let audio_socket = with_suffix(&options.bus_file, ".audio");
        let control_socket = with_suffix(&options.bus_file, ".control");
        let audio_listener = bind(&audio_socket)?;
        let control_listener = bind(&control_socket)?;

        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                servos,
                world,
                ticks: 0,
                cycle_bytes: 0,
                cycles: 0,
                cycle_wire_s: 0.0,
                max_cycle_wire_s: 0.0,
                overruns: 0,
            }),
            stop: AtomicBool::new(false),
            listeners: Mutex::new(Vec::new()),
            sound_out: Mutex::new(None),
            sound_index: std::sync::atomic::AtomicU64::new(0),
            click_at: std::sync::atomic::AtomicU64::new(u64::MAX),
            lock_step: options.lock_step,
            baud: options.baud,
            host_period_s: 1.0 / options.host_rate_hz,
            origin: Instant::now(),
        });
        let mut threads = Vec::new();
        let spawn = |name: &str, f: Box<dyn FnOnce() + Send>| {
            std::thread::Builder::new()
                .name(name.to_string())
                .spawn(f)
                .map_err(|e| EmulatorError::Pty(format!("cannot start the {name} thread: {e}")))
        };
        {
            let shared = shared.clone();
            threads.push(spawn(
                "emulator-bus",
                Box::new(move || serve_bus(&shared, master)),
            )?);
        }
        if !options.lock_step {
            let shared = shared.clone();
            threads.push(spawn(
                "emulator-physics",
                Box::new(move || run_physics(&shared)),
            )?);
        }
        {
            let shared = shared.clone();
            threads.push(spawn(
                "emulator-audio",
                Box::new(move || accept_audio(&shared, audio_listener)),
            )?);
        }
        {
            let shared = shared.clone();
            threads.push(spawn(
                "emulator-control",
                Box::new(move || serve_control(&shared, control_listener)),
            )?);
        }
        let emulator = Emulator {
            shared,
            threads,
            port,
            bus_file: options.bus_file.clone(),
            audio_socket,
            control_socket,
            _slave: slave,
        };
        emulator.write_bus_file()?;
        Ok(emulator)
    }

    fn write_bus_file(&self) -> Result<(), EmulatorError> {
        let file = BusFile {
            port: self.port.display().to_string(),
            audio_socket: self.audio_socket.display().to_string(),
            control_socket: self.control_socket.display().to_string(),
            pid: std::process::id(),
            lock_step: self.shared.lock_step,
            rate_hz: Some(1.0 / self.shared.host_period_s),
        };
        let text = toml::to_string(&file).map_err(|e| file_error(&self.bus_file, e))?;
        let partial = with_suffix(&self.bus_file, ".partial");
        std::fs::write(&partial, text).map_err(|e| file_error(&partial, e))?;
        std::fs::rename(&partial, &self.bus_file).map_err(|e| file_error(&self.bus_file, e))
    }

    /// Plays the otamatone's sound into `out` as well as onto the audio socket: each
    /// millisecond of it as the physics thread makes it, on the wall clock (so that a rig can
    /// hear the emulated instrument through a real output and its microphone). Refused in
    /// lock-step, whose time is not the wall clock's. `[setup]`
    pub fn play_sound_into(&self, out: SoundOut) -> Result<(), EmulatorError> {
        if self.shared.lock_step {
            return Err(EmulatorError::Config(
                "sound out to a device needs the wall clock: lock-step time is not real time (drop --lock-step)".into(),
            ));
        }
        if !self.shared.lock().world.has_audio() {
            return Err(EmulatorError::Config(
                "the emulated world has no instrument, so no sound to play".into(),
            ));
        }
        *self
            .shared
            .sound_out
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(out);
        Ok(())
    }

    /// The pseudo-terminal a rig opens (`/dev/pts/N`).
    pub fn port(&self) -> &Path {
        &self.port
    }

    pub fn bus_file(&self) -> &Path {
        &self.bus_file
    }

    pub fn audio_socket(&self) -> &Path {
        &self.audio_socket
    }

    pub fn control_socket(&self) -> &Path {
        &self.control_socket
    }

    /// Whether a `quit` command (or [`Emulator::stop`]) asked it to stop.
    pub fn stopping(&self) -> bool {
        self.shared.stop.load(Ordering::Relaxed)
    }

    /// A snapshot of the servos and the finger.
    pub fn status(&self) -> Status {
        status_of(&self.shared, &self.shared.lock())
    }

    /// Whether it runs in lock-step.
    pub fn lock_step(&self) -> bool {
        self.shared.lock_step
    }

    /// The value of servo `id`'s control-table item at `address` (for tests and tools).
    pub fn item(&self, id: u8, address: u16) -> Option<i64> {
        let state = self.shared.lock();
        let i = state.servos.index_of(id)?;
        let table = &state.servos.servos[i].table;
        table.item(address)?;
        Some(table.get(address))
    }

    /// Runs one command, as the control socket does:
    /// * `status` — the [`Status`] line;
    /// * `fault ID KIND [after_s=S] [count=N] [every=N] [delay_ms=MS]` — injects a fault now;
    /// * `clear ID` — removes servo ID's faults (hardware error bits stay until a Reboot);
    /// * `quit` — stops the emulator.
    pub fn command(&self, line: &str) -> Result<String, String> {
        command(&self.shared, line)
    }

    /// Stops the threads and removes the bus file and the sockets.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        // Only our own bus file: another emulator may have replaced it.
        if BusFile::read(&self.bus_file)
            .is_ok_and(|f| f.pid == std::process::id() && Path::new(&f.port) == self.port)
        {
            let _ = std::fs::remove_file(&self.bus_file);
        }
        let _ = std::fs::remove_file(&self.audio_socket);
        let _ = std::fs::remove_file(&self.control_socket);
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        if !self.threads.is_empty() {
            self.shutdown();
        }
    }
}

fn status_of(shared: &Shared, state: &State) -> Status {
    Status {
        lock_step: shared.lock_step,
        cycles: state.cycles,
        cycle_wire_s: state.cycle_wire_s,
        max_cycle_wire_s: state.max_cycle_wire_s,
        overruns: state.overruns,
        time_s: state.world.time_s(),
        finger: state.world.finger(),
        servos: state
            .servos
            .servos
            .iter()
            .map(|s| ServoStatus {
                id: s.id(),
                joint: s.joint.name.clone(),
                torque: s.torque_on(),
                hardware_error: s.hardware_error(),
                present_tick: s.table.get(crate::table::address::PRESENT_POSITION),
                faults: s.fault_words(),
            })
            .collect(),
    }
}

fn command(shared: &Shared, line: &str) -> Result<String, String> {
    let line = line.trim();
    let (word, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
    match word {
        "status" => Ok(status_of(shared, &shared.lock()).to_string()),
        "fault" => {
            let spec = FaultSpec::parse(rest)?;
            let mut state = shared.lock();
            let i = state
                .servos
                .index_of(spec.servo)
                .ok_or_else(|| format!("no servo {} on this bus", spec.servo))?;
            let now = shared.now(&state);
            state.servos.servos[i].add_fault(spec, Some(now));
            Ok("ok".into())
        }
        "clear" => {
            let id: u8 = rest.trim().parse().map_err(|_| format!("`clear ID`, not {line:?}"))?;
            let mut state = shared.lock();
            let i = state
                .servos
                .index_of(id)
                .ok_or_else(|| format!("no servo {id} on this bus"))?;
            state.servos.servos[i].clear_faults();
            Ok("ok".into())
        }
        "click" => {
            let playing = shared
                .sound_out
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .is_some();
            if shared.lock_step || !playing {
                return Err(
                    "click is for measuring the sound out's round trip: start the emulator with --sound-out (the wall clock)"
                        .into(),
                );
            }
            // 10 ms ahead of the sound made so far, so that the physics thread has not passed it.
            let at = shared.sound_index.load(Ordering::Relaxed) + (AUDIO_RATE_HZ / 100.0) as u64;
            shared.click_at.store(at, Ordering::Relaxed);
            let made = shared.origin + Duration::from_secs_f64(at as f64 / AUDIO_RATE_HZ);
            Ok(format!(
                "click sample={at} at_ns={}",
                servoscore_capture::clock::monotonic_ns(made)
            ))
        }
        "quit" => {
            shared.stop.store(true, Ordering::Relaxed);
            Ok("bye".into())
        }
        "help" | "" => Ok("commands: status | fault ID KIND [after_s=S] [count=N] [every=N] [delay_ms=MS] | clear ID | click | quit".into()),
        other => Err(format!("unknown command {other:?} (try help)")),
    }
}

/// The address of a broadcast Sync Write of Goal Position or Goal Current: the host's goals
/// of a control cycle (the `dynamixel` plugin sends one of Goal Position, and one of Goal
/// Current after it when some joints take effort goals).
fn goal_sync_write(decoded: &Decoded) -> Option<u16> {
    let Decoded::Packet(p) = decoded else {
        return None;
    };
    if p.instruction != instruction::SYNC_WRITE || p.id != BROADCAST || p.params.len() < 4 {
        return None;
    }
    let at = u16::from_le_bytes([p.params[0], p.params[1]]);
    matches!(at, address::GOAL_POSITION | address::GOAL_CURRENT).then_some(at)
}

/// The bytes a decoded packet took on the wire (0 for one with a bad CRC: its length is not
/// known for sure).
fn wire_len(decoded: &Decoded) -> usize {
    match decoded {
        Decoded::Packet(p) => crate::protocol::encode(p.id, p.instruction, &p.params).len(),
        Decoded::BadCrc { .. } => 0,
    }
}

/// How long the bus waits for the host's bytes when no status is due sooner.
const BUS_READ_TIMEOUT: Duration = Duration::from_millis(20);

/// A status due later than this is queued and the bus goes on reading the host's packets;
/// sooner ones (a Return Delay Time) are slept to, which keeps their timing exact.
const QUEUE_BEYOND: Duration = Duration::from_millis(2);

/// The most statuses a late servo holds back; more requests than that are not answered (a
/// real servo's receive buffer is a few packets, not a backlog of seconds).
const LATE_STATUSES_HELD: usize = 64;

/// Status packets made but not yet sent, in bus order: each goes out once it is `ready` (a
/// `slow` fault's delay, the Return Delay Time) and the wire is free. A late servo holds back
/// the statuses after its own (in a Sync Read the next servo answers after it), but the bus
/// goes on taking the host's packets meanwhile: writes reach the servos on time, and a
/// backlog of requests cannot pile up behind a slow servo without end.
#[derive(Default)]
struct Outgoing {
    queue: std::collections::VecDeque<(Instant, Vec<u8>)>,
}

impl Outgoing {
    /// Queues a status made from a packet whose last byte reached the servos at `arrived`.
    fn push(&mut self, arrived: Instant, reply: crate::bus::Reply) {
        if self.queue.len() >= LATE_STATUSES_HELD {
            return;
        }
        let after = self
            .queue
            .back()
            .map_or(arrived, |&(ready, _)| ready.max(arrived));
        self.queue.push_back((after + reply.delay, reply.bytes));
    }

    /// How long until the first status is ready (None when none is queued).
    fn wait(&self, now: Instant) -> Option<Duration> {
        self.queue
            .front()
            .map(|&(ready, _)| ready.saturating_duration_since(now))
    }

    /// Sends every status ready within [`QUEUE_BEYOND`], in order. In wall-clock mode each
    /// takes its wire time after the bus is free (`wire_free`, updated); in lock-step wire
    /// time is simulated time only.
    fn send_ready(
        &mut self,
        shared: &Shared,
        master: &mut serial2::SerialPort,
        wire_free: &mut Instant,
    ) {
        while self
            .wait(Instant::now())
            .is_some_and(|wait| wait <= QUEUE_BEYOND)
        {
            let Some((ready, bytes)) = self.queue.pop_front() else {
                break;
            };
            let send_at = if shared.lock_step {
                ready
            } else {
                *wire_free =
                    (*wire_free).max(ready) + Duration::from_secs_f64(shared.wire_s(bytes.len()));
                *wire_free
            };
            if let Some(wait) = send_at.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            let _ = master.write_all(&bytes);
        }
    }
}

/// The SCHED_FIFO priority of the lock-step bus thread: below the engine's control loop (50),
/// above everything at normal priority.
const LOCK_STEP_BUS_PRIORITY: i32 = 40;

/// Lock-step: the bus thread asks for real-time priority where the system allows (as root). A
/// servo answers within microseconds whatever the host computer is doing; an emulator thread at
/// normal priority on a machine loaded to twice its cores was seen to miss the 34 ms status
/// timeout of ROBOTIS's SDK (`tests/sdk.rs`). It only ever blocks on the pty, so it cannot
/// starve the machine. Wall-clock mode keeps the normal scheduler: its timing is what the load
/// benchmark measures. Silent when refused (the tests then only wait longer).
fn promote_lock_step_bus_thread() {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param {
            sched_priority: LOCK_STEP_BUS_PRIORITY,
        };
        // SAFETY: a plain system call on the calling thread with valid arguments.
        let _ =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    }
}

fn serve_bus(shared: &Shared, mut master: serial2::SerialPort) {
    if shared.lock_step {
        promote_lock_step_bus_thread();
    }
    let _ = master.set_read_timeout(BUS_READ_TIMEOUT);
    let mut outgoing = Outgoing::default();
    let mut decoder = Decoder::new();
    let mut buffer = [0u8; 1024];
    let mut last_byte = Instant::now();
    // Wall clock: when the wire is free again, the last byte received or sent gone over it.
    let mut wire_free = Instant::now();
    // The goal Sync Writes of the cycle so far (bit 0 Goal Position, bit 1 Goal Current), and
    // whether the packet before was one of them.
    let mut cycle_goals = 0u8;
    let mut after_goal = false;
    // Lock-step: a cycle has begun whose period has not run yet.
    let mut pending = false;
    let mut sound = Vec::with_capacity(8192);
    while !shared.stop.load(Ordering::Relaxed) {
        outgoing.send_ready(shared, &mut master, &mut wire_free);
        let timeout = outgoing
            .wait(Instant::now())
            .map_or(BUS_READ_TIMEOUT, |wait| {
                wait.clamp(Duration::from_millis(1), BUS_READ_TIMEOUT)
            });
        let _ = master.set_read_timeout(timeout);
        match master.read(&mut buffer) {
            Ok(0) => std::thread::sleep(Duration::from_millis(1)),
            Ok(n) => {
                last_byte = Instant::now();
                decoder.push(&buffer[..n]);
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                // A packet cut off and then silence: a servo drops it (its own timeout).
                if !decoder.is_empty() && last_byte.elapsed() > Duration::from_millis(20) {
                    decoder.clear();
                }
                continue;
            }
            // EIO while no client holds the slave side open (we hold it, but be safe).
            Err(_) => {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
        }
        while let Some(decoded) = decoder.next_packet() {
            let bit = match goal_sync_write(&decoded) {
                Some(address::GOAL_POSITION) => 1,
                Some(_) => 2,
                None => 0,
            };
            // A goal Sync Write begins a cycle unless it is the other one of the same cycle.
            let begins = bit != 0 && !(after_goal && cycle_goals & bit == 0);
            after_goal = bit != 0;
            // Lock-step: the cycle's period runs once its goals are all written, before the
            // next packet that is not one of them (the Sync Read reads its end).
            if pending && (bit == 0 || begins) {
                run_period(shared, &mut sound);
                pending = false;
            }
            let len = wire_len(&decoded);
            // The host's packet is the servos' once its last byte is over the wire.
            wire_free = wire_free.max(last_byte) + Duration::from_secs_f64(shared.wire_s(len));
            let replies = {
                let mut state = shared.lock();
                if begins {
                    cycle_goals = 0;
                    let wire_s = shared.wire_s(state.cycle_bytes);
                    if state.cycles > 0 {
                        state.cycle_wire_s = wire_s;
                        state.max_cycle_wire_s = state.max_cycle_wire_s.max(wire_s);
                        if wire_s > shared.host_period_s {
                            state.overruns += 1;
                        }
                    }
                    state.cycles += 1;
                    state.cycle_bytes = 0;
                    pending = shared.lock_step;
                }
                cycle_goals |= bit;
                let now = shared.now(&state);
                let (replies, changes) = state.servos.handle(&decoded, now);
                let State { servos, world, .. } = &mut *state;
                if changes.gains {
                    world.set_gains(servos);
                }
                if changes.goals || changes.modes {
                    world.apply_goals(servos);
                }
                state.cycle_bytes += len + replies.iter().map(|r| r.bytes.len()).sum::<usize>();
                replies
            };
            // After its Return Delay Time (and a slow fault's delay) a status goes over the
            // wire; the host has it when its last byte has arrived.
            let arrived = if shared.lock_step {
                Instant::now()
            } else {
                wire_free.max(Instant::now())
            };
            for reply in replies {
                outgoing.push(arrived, reply);
            }
            outgoing.send_ready(shared, &mut master, &mut wire_free);
        }
    }
}

/// One millisecond of physics under the lock (faults, the simulator's step, a shutdown's new
/// goals); the step's sound appended to `sound` as f32 LE bytes.
fn physics_step(shared: &Shared, state: &mut State, sound: &mut Vec<u8>) {
    let now = shared.now(state);
    let State {
        servos,
        world,
        ticks,
        ..
    } = state;
    let mut shutdown = false;
    for s in servos.servos.iter_mut() {
        shutdown |= s.update_faults(now);
    }
    shutdown |= world.step(servos, *ticks, |samples| {
        for s in samples {
            sound.extend_from_slice(&s.to_le_bytes());
        }
    });
    if shutdown {
        world.apply_goals(servos);
    }
    *ticks += 1;
}

/// Lock-step: one host period of physics (whole milliseconds, the remainder carried to the
/// next), then its sound as one frame to every listener, sent whole before the bus answers
/// the next packet.
fn run_period(shared: &Shared, sound: &mut Vec<u8>) {
    sound.clear();
    {
        let mut state = shared.lock();
        let target = state.cycles as f64 * shared.host_period_s;
        // Steps until the simulated time has reached the end of this cycle's period.
        while state.world.time_s() + STEP_S / 2.0 <= target {
            physics_step(shared, &mut state, sound);
        }
    }
    let mut listeners = shared
        .listeners
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    listeners.retain_mut(|l| {
        if !(l.take_requests() && l.send(sound)) {
            return false;
        }
        // The host reads this cycle's sound right after its Sync Read: it must be there.
        let began = Instant::now();
        while !l.pending.is_empty() && began.elapsed() < Duration::from_millis(500) {
            std::thread::sleep(Duration::from_micros(50));
            if !l.flush() {
                return false;
            }
        }
        true
    });
}

fn run_physics(shared: &Shared) {
    let step = Duration::from_secs_f64(STEP_S);
    // Simulated time 0 is the origin on the wall clock, so that sound sample n was made at
    // origin + n / rate (what `click` tells).
    let mut next = shared.origin;
    let mut sound = Vec::with_capacity(8192);
    let mut samples: Vec<f32> = Vec::with_capacity(2048);
    while !shared.stop.load(Ordering::Relaxed) {
        next += step;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else if now - next > Duration::from_secs(2) {
            // Stopped for seconds (a debugger, a suspended process): start the clock again.
            next = now;
        }
        // Otherwise a late step runs at once, and the next ones until the simulated time has
        // caught up with the wall clock: the sound keeps the wall clock's time line, which is
        // the one the host's control loop keeps (a step takes tens of microseconds).
        sound.clear();
        physics_step(shared, &mut shared.lock(), &mut sound);
        let first = shared
            .sound_index
            .fetch_add((sound.len() / 4) as u64, Ordering::Relaxed);
        // A click asked for (`click`) goes on top of the instrument, in the sound out and on
        // the audio socket alike.
        let click = shared.click_at.load(Ordering::Relaxed);
        let made = first + (sound.len() / 4) as u64;
        if click < made && first < click.saturating_add(CLICK_SAMPLES) {
            for (k, b) in sound.chunks_exact_mut(4).enumerate() {
                let i = first + k as u64;
                if i >= click {
                    let s = f32::from_le_bytes([b[0], b[1], b[2], b[3]])
                        + servoscore_capture::roundtrip::click_sample(
                            (i - click) as usize,
                            AUDIO_RATE_HZ as u32,
                        );
                    b.copy_from_slice(&s.to_le_bytes());
                }
            }
        }
        if !sound.is_empty()
            && let Some(out) = shared
                .sound_out
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .as_mut()
        {
            samples.clear();
            samples.extend(
                sound
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            );
            out(&samples);
        }
        if !sound.is_empty() {
            let mut listeners = shared
                .listeners
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            listeners.retain_mut(|l| l.take_requests() && l.send(&sound));
        }
    }
}

fn accept_audio(shared: &Shared, listener: UnixListener) {
    while !shared.stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((mut stream, _)) => {
                let has_audio = shared.lock().world.has_audio();
                // Listed before the header goes out: a client that has the header gets every
                // frame after it (in lock-step, its first cycle's).
                let mut listeners = shared
                    .listeners
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
                if !has_audio || stream.write_all(&AUDIO_RATE_HZ.to_le_bytes()).is_err() {
                    continue;
                }
                if stream.set_nonblocking(true).is_ok() {
                    listeners.push(Listener::new(stream));
                }
            }
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

fn serve_control(shared: &Shared, listener: UnixListener) {
    while !shared.stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                let _ = stream.set_nonblocking(false);
                let _ = stream.set_read_timeout(Some(Duration::from_secs(5)));
                let Ok(mut writer) = stream.try_clone() else {
                    continue;
                };
                for line in BufReader::new(stream).lines() {
                    let Ok(line) = line else {
                        break;
                    };
                    let answer = match command(shared, &line) {
                        Ok(text) => text,
                        Err(text) => format!("error: {text}"),
                    };
                    if writeln!(writer, "{answer}").is_err() || shared.stop.load(Ordering::Relaxed)
                    {
                        break;
                    }
                }
            }
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

/// Sends one command to a running emulator's control socket and returns its answer (for
/// tests and tools). `[setup]`
pub fn send_command(control_socket: &Path, line: &str) -> std::io::Result<String> {
    let mut stream = UnixStream::connect(control_socket)?;
    stream.set_read_timeout(Some(Duration::from_secs(5)))?;
    writeln!(stream, "{line}")?;
    let mut answer = String::new();
    BufReader::new(stream).read_line(&mut answer)?;
    Ok(answer.trim_end().to_string())
}
