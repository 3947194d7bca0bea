//! The servos on the emulated bus: what each does with an instruction packet, the status
//! packets it answers with, and the faults it can be given.
//!
//! Instructions: Ping (a broadcast ping is answered by every servo in id order), Read, Write,
//! Reg Write and Action, Factory Reset (a broadcast one with option 0xFF, reset all, is not
//! carried out, as from X-series firmware 42), Reboot, Clear, Sync Read and Sync Write, Bulk
//! Read and Bulk Write. A packet with a bad CRC addressed to a servo is answered with the CRC
//! error; an unknown instruction with the instruction error. Status Return Level 0 answers only pings, 1
//! also reads, 2 everything. Each answer waits the servo's Return Delay Time (2 µs a unit,
//! factory 250 = 0.5 ms) first.
//!
//! Hardware errors (Hardware Error Status, 70) set the alert bit of every status packet; one in
//! the Shutdown mask (63; factory: overload, electrical shock, overheating) turns the torque
//! off and keeps it off — a Torque Enable of 1 is refused with Result Fail — until a Reboot.

use std::time::{Duration, Instant};

use serde::Deserialize;
use servoscore_dynamixel::JointConfig;
use servoscore_dynamixel::model::hardware_error;

use crate::protocol::{BROADCAST, Decoded, Packet, encode_status, error, instruction};
use crate::table::{ControlTable, address};

/// What goes wrong with a servo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// It stops answering (and executing) anything: a broken cable or a dead servo.
    Silent,
    /// Its status packets arrive with a wrong CRC.
    Crc,
    /// It answers `delay_ms` late.
    Slow,
    /// Hardware Error Status bits (shutdown behaviour as the Shutdown item says).
    Overload,
    Overheat,
    Voltage,
    ElectricalShock,
    Encoder,
}

impl FaultKind {
    /// The Hardware Error Status bit of a hardware fault.
    pub fn error_bit(self) -> Option<u8> {
        match self {
            FaultKind::Overload => Some(hardware_error::OVERLOAD),
            FaultKind::Overheat => Some(hardware_error::OVERHEATING),
            FaultKind::Voltage => Some(hardware_error::INPUT_VOLTAGE),
            FaultKind::ElectricalShock => Some(hardware_error::ELECTRICAL_SHOCK),
            FaultKind::Encoder => Some(hardware_error::MOTOR_ENCODER),
            FaultKind::Silent | FaultKind::Crc | FaultKind::Slow => None,
        }
    }

    fn parse(word: &str) -> Option<FaultKind> {
        Some(match word {
            "silent" => FaultKind::Silent,
            "crc" => FaultKind::Crc,
            "slow" => FaultKind::Slow,
            "overload" => FaultKind::Overload,
            "overheat" => FaultKind::Overheat,
            "voltage" => FaultKind::Voltage,
            "electrical-shock" => FaultKind::ElectricalShock,
            "encoder" => FaultKind::Encoder,
            _ => return None,
        })
    }
}

/// A fault to inject: `[[hardware.config.emulator.faults]]`, `--fault`, or the control
/// socket's `fault` command.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// The servo's id.
    pub servo: u8,
    pub kind: FaultKind,
    /// Seconds after the servo's torque is first turned on (from the rig or `--fault`), or
    /// after the command (at run time).
    #[serde(default)]
    pub after_s: f64,
    /// `crc`: how many status packets to corrupt (default: all).
    #[serde(default)]
    pub count: Option<u32>,
    /// `crc`: corrupt one status packet in `every` (default 1: each).
    #[serde(default)]
    pub every: Option<u32>,
    /// `slow`: how late each answer is, ms.
    #[serde(default)]
    pub delay_ms: Option<f64>,
}

impl FaultSpec {
    /// Reads `ID KIND [key=value …]` (`12 crc count=3`, `13 overload after_s=1.5`).
    pub fn parse(text: &str) -> Result<FaultSpec, String> {
        let mut words = text.split_whitespace();
        let usage = "a fault is `ID KIND [after_s=S] [count=N] [every=N] [delay_ms=MS]`, KIND one of silent, crc, slow, overload, overheat, voltage, electrical-shock, encoder";
        let servo = words
            .next()
            .and_then(|w| w.parse::<u8>().ok())
            .ok_or_else(|| format!("{text:?}: {usage}"))?;
        let kind = words
            .next()
            .and_then(FaultKind::parse)
            .ok_or_else(|| format!("{text:?}: {usage}"))?;
        let mut spec = FaultSpec {
            servo,
            kind,
            after_s: 0.0,
            count: None,
            every: None,
            delay_ms: None,
        };
        for word in words {
            let bad = || format!("{text:?}: cannot read {word:?}; {usage}");
            let (key, value) = word.split_once('=').ok_or_else(bad)?;
            match key {
                "after_s" => spec.after_s = value.parse().map_err(|_| bad())?,
                "count" => spec.count = Some(value.parse().map_err(|_| bad())?),
                "every" => spec.every = Some(value.parse().map_err(|_| bad())?),
                "delay_ms" => spec.delay_ms = Some(value.parse().map_err(|_| bad())?),
                _ => return Err(bad()),
            }
        }
        spec.check()?;
        Ok(spec)
    }

    /// Checks the values.
    pub fn check(&self) -> Result<(), String> {
        if !(self.after_s >= 0.0 && self.after_s.is_finite()) {
            return Err(format!(
                "fault on servo {}: after_s = {} must not be negative",
                self.servo, self.after_s
            ));
        }
        if self.every == Some(0) {
            return Err(format!("fault on servo {}: every = 0", self.servo));
        }
        if let Some(d) = self.delay_ms
            && !(0.0..=10_000.0).contains(&d)
        {
            return Err(format!(
                "fault on servo {}: delay_ms = {d} must be 0–10000",
                self.servo
            ));
        }
        if self.kind == FaultKind::Slow && self.delay_ms.is_none() {
            return Err(format!(
                "fault on servo {}: a slow servo needs delay_ms",
                self.servo
            ));
        }
        Ok(())
    }
}

/// A fault on its way or in force.
#[derive(Debug, Clone)]
struct ActiveFault {
    spec: FaultSpec,
    /// From when `after_s` counts; `None` until the servo's torque is first turned on.
    armed_at: Option<Instant>,
    /// Status packets seen and corrupted so far (`crc`).
    seen: u32,
    corrupted: u32,
}

impl ActiveFault {
    fn in_force(&self, now: Instant) -> bool {
        self.armed_at
            .is_some_and(|t| now.duration_since(t).as_secs_f64() >= self.spec.after_s)
    }
}

/// One emulated servo.
#[derive(Debug, Clone)]
pub struct Servo {
    /// Its joint in the rig (and so in the simulated arm).
    pub joint: JointConfig,
    pub table: ControlTable,
    registered: Option<(u16, Vec<u8>)>,
    faults: Vec<ActiveFault>,
    /// Until its torque is first turned on, the joint rests where the emulator started it
    /// (the arm on its stand at power-on); after that, torque off lets it fall.
    pub supported: bool,
}

impl Servo {
    /// A factory-fresh servo of `joint`'s model with `joint`'s id, standing at `tick`.
    pub fn new(joint: JointConfig, tick: i32) -> Servo {
        let mut table = ControlTable::new(joint.model, joint.id);
        table.set(address::PRESENT_POSITION, i64::from(tick));
        table.set(address::GOAL_POSITION, i64::from(tick));
        table.set(address::POSITION_TRAJECTORY, i64::from(tick));
        Servo {
            joint,
            table,
            registered: None,
            faults: Vec::new(),
            supported: true,
        }
    }

    /// Its id now (the ID item).
    pub fn id(&self) -> u8 {
        self.table.get(address::ID) as u8
    }

    pub fn torque_on(&self) -> bool {
        self.table.get(address::TORQUE_ENABLE) != 0
    }

    pub fn hardware_error(&self) -> u8 {
        self.table.get(address::HARDWARE_ERROR_STATUS) as u8
    }

    fn silent(&self, now: Instant) -> bool {
        self.faults
            .iter()
            .any(|f| f.spec.kind == FaultKind::Silent && f.in_force(now))
    }

    /// Adds a fault; `armed` starts its clock now, otherwise at the next torque on.
    pub fn add_fault(&mut self, spec: FaultSpec, armed: Option<Instant>) {
        let armed_at = armed.or_else(|| self.torque_on().then(Instant::now));
        self.faults.push(ActiveFault {
            spec,
            armed_at,
            seen: 0,
            corrupted: 0,
        });
    }

    /// Removes every fault (not the hardware error bits already set: those need a Reboot).
    pub fn clear_faults(&mut self) {
        self.faults.clear();
    }

    /// The faults in words, for the status line.
    pub fn fault_words(&self) -> Vec<String> {
        self.faults
            .iter()
            .map(|f| format!("{:?}", f.spec.kind).to_lowercase())
            .collect()
    }

    /// Sets the hardware error bits of faults whose time has come (once each), and applies
    /// the Shutdown mask. Returns whether the torque was turned off. Called by the physics.
    pub fn update_faults(&mut self, now: Instant) -> bool {
        let mut bits = 0u8;
        self.faults.retain(|f| match f.spec.kind.error_bit() {
            Some(bit) if f.in_force(now) => {
                bits |= bit;
                false
            }
            _ => true,
        });
        if bits & hardware_error::OVERHEATING != 0 {
            let limit = self.table.get(address::TEMPERATURE_LIMIT);
            self.table.set(address::PRESENT_TEMPERATURE, limit + 5);
        }
        if bits & hardware_error::INPUT_VOLTAGE != 0 {
            let max = self.table.get(address::MAX_VOLTAGE_LIMIT);
            self.table.set(address::PRESENT_INPUT_VOLTAGE, max + 10);
        }
        self.raise(bits)
    }

    /// Sets hardware error bits; a bit in the Shutdown mask turns the torque off. Returns
    /// whether it did.
    pub fn raise(&mut self, bits: u8) -> bool {
        if bits == 0 {
            return false;
        }
        let now = self.hardware_error() | bits;
        self.table
            .set(address::HARDWARE_ERROR_STATUS, i64::from(now));
        let shutdown = self.table.get(address::SHUTDOWN) as u8;
        if now & shutdown != 0 && self.torque_on() {
            self.table.set(address::TORQUE_ENABLE, 0);
            return true;
        }
        false
    }

    fn error_byte(&self, number: u8) -> u8 {
        if self.hardware_error() != 0 {
            number | error::ALERT
        } else {
            number
        }
    }

    /// Applies a checked write. Returns what it changed.
    fn apply(&mut self, writes: &[(u16, i64)], changes: &mut Changes, now: Instant) {
        for &(a, value) in writes {
            if a == address::TORQUE_ENABLE && value == 1 && !self.torque_on() {
                // The goal starts where the joint is, and the rig's faults start counting.
                let present = self.table.get(address::PRESENT_POSITION);
                if !writes.iter().any(|(w, _)| *w == address::GOAL_POSITION) {
                    self.table.set(address::GOAL_POSITION, present);
                }
                self.supported = false;
                for f in self.faults.iter_mut().filter(|f| f.armed_at.is_none()) {
                    f.armed_at = Some(now);
                }
            }
            self.table.store(a, value);
            match a {
                address::GOAL_POSITION | address::GOAL_CURRENT => changes.goals = true,
                address::TORQUE_ENABLE | address::OPERATING_MODE => changes.modes = true,
                address::POSITION_D_GAIN..=address::FEEDFORWARD_1ST_GAIN => changes.gains = true,
                _ => {}
            }
        }
    }

    /// Checks and applies a host write of `data` at `address_`; the status error number.
    fn write(&mut self, at: u16, data: &[u8], changes: &mut Changes, now: Instant) -> u8 {
        match self.table.check_write(at, data) {
            Ok(writes) => {
                let enabling = writes
                    .iter()
                    .any(|&(a, v)| a == address::TORQUE_ENABLE && v == 1);
                if enabling && self.hardware_error() & self.table.get(address::SHUTDOWN) as u8 != 0
                {
                    // Shut down: only a Reboot brings the torque back.
                    return error::RESULT_FAIL;
                }
                self.apply(&writes, changes, now);
                error::NONE
            }
            Err(e) => e,
        }
    }

    /// A Reboot: the RAM back to its factory values (torque off, errors cleared), the EEPROM
    /// kept, the joint where it is.
    fn reboot(&mut self, changes: &mut Changes) {
        let present = self.table.get(address::PRESENT_POSITION);
        self.table.reset_ram();
        self.table.set(address::PRESENT_POSITION, present);
        self.table.set(address::GOAL_POSITION, present);
        self.registered = None;
        changes.modes = true;
        changes.gains = true;
    }
}

/// What a packet changed that the physics must hear about.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Changes {
    /// A Goal Position or Goal Current was written (the simulator takes new goals).
    pub goals: bool,
    /// Torque or operating mode.
    pub modes: bool,
    pub gains: bool,
}

/// One status packet to send, after `delay`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    pub bytes: Vec<u8>,
    pub delay: Duration,
}

/// The servos on the bus.
#[derive(Debug, Clone)]
pub struct Servos {
    pub servos: Vec<Servo>,
}

impl Servos {
    /// The servo with id `id` (its index).
    pub fn index_of(&self, id: u8) -> Option<usize> {
        self.servos.iter().position(|s| s.id() == id)
    }

    /// Answers one decoded packet: the status packets to send, in order, and what changed.
    pub fn handle(&mut self, decoded: &Decoded, now: Instant) -> (Vec<Reply>, Changes) {
        let mut changes = Changes::default();
        let mut replies = Vec::new();
        match decoded {
            Decoded::BadCrc { id, .. } => {
                if let Some(i) = self.index_of(*id)
                    && !self.servos[i].silent(now)
                {
                    self.status(i, error::CRC, &[], now, &mut replies);
                }
            }
            Decoded::Packet(p) if p.instruction != instruction::STATUS => {
                self.instruction(p, now, &mut replies, &mut changes);
            }
            // Status packets are other servos' answers: not for us.
            Decoded::Packet(_) => {}
        }
        (replies, changes)
    }

    /// Queues servo `i`'s status packet, if its Status Return Level answers `instruction`.
    fn answer(
        &mut self,
        i: usize,
        inst: u8,
        number: u8,
        params: &[u8],
        now: Instant,
        replies: &mut Vec<Reply>,
    ) {
        let level = self.servos[i].table.get(address::STATUS_RETURN_LEVEL);
        let reads = matches!(
            inst,
            instruction::READ | instruction::SYNC_READ | instruction::BULK_READ
        );
        let answers = inst == instruction::PING || level >= 2 || (level == 1 && reads);
        if answers {
            self.status(i, number, params, now, replies);
        }
    }

    /// Servo `i`'s answer to a read of `len` bytes at `at` (Sync Read, Bulk Read).
    fn answer_read(
        &mut self,
        i: usize,
        inst: u8,
        at: u16,
        len: u16,
        now: Instant,
        replies: &mut Vec<Reply>,
    ) {
        match self.servos[i].table.read(at, len) {
            Some(data) => self.answer(i, inst, error::NONE, &data, now, replies),
            None => self.answer(i, inst, error::ACCESS, &[], now, replies),
        }
    }

    /// Queues servo `i`'s status packet whatever the level (with its faults applied).
    fn status(
        &mut self,
        i: usize,
        number: u8,
        params: &[u8],
        now: Instant,
        replies: &mut Vec<Reply>,
    ) {
        let servo = &mut self.servos[i];
        let mut bytes = encode_status(servo.id(), servo.error_byte(number), params);
        let mut delay =
            Duration::from_micros(2 * servo.table.get(address::RETURN_DELAY_TIME) as u64);
        for f in servo.faults.iter_mut().filter(|f| f.in_force(now)) {
            match f.spec.kind {
                FaultKind::Crc => {
                    f.seen += 1;
                    let due = (f.seen - 1) % f.spec.every.unwrap_or(1) == 0;
                    if due && f.spec.count.is_none_or(|c| f.corrupted < c) {
                        f.corrupted += 1;
                        if let Some(last) = bytes.last_mut() {
                            *last ^= 0xA5;
                        }
                    }
                }
                FaultKind::Slow => {
                    delay += Duration::from_secs_f64(f.spec.delay_ms.unwrap_or(0.0) / 1000.0);
                }
                _ => {}
            }
        }
        replies.push(Reply { bytes, delay });
    }

    fn instruction(
        &mut self,
        p: &Packet,
        now: Instant,
        replies: &mut Vec<Reply>,
        changes: &mut Changes,
    ) {
        let params = &p.params;
        let u16_at = |k: usize| u16::from_le_bytes([params[k], params[k + 1]]);
        match p.instruction {
            instruction::SYNC_READ
            | instruction::SYNC_WRITE
            | instruction::BULK_READ
            | instruction::BULK_WRITE
                if p.id != BROADCAST =>
            {
                // Only meaningful as broadcasts; a real servo ignores them otherwise.
            }
            instruction::SYNC_READ => {
                if params.len() < 4 {
                    return;
                }
                let (at, len) = (u16_at(0), u16_at(2));
                for &id in &params[4..] {
                    let Some(i) = self.index_of(id).filter(|&i| !self.servos[i].silent(now)) else {
                        continue;
                    };
                    self.answer_read(i, p.instruction, at, len, now, replies);
                }
            }
            instruction::SYNC_WRITE => {
                if params.len() < 4 {
                    return;
                }
                let (at, len) = (u16_at(0), usize::from(u16_at(2)));
                for chunk in params[4..].chunks_exact(1 + len) {
                    if let Some(i) = self
                        .index_of(chunk[0])
                        .filter(|&i| !self.servos[i].silent(now))
                    {
                        // No status is sent to a broadcast; a refused write is dropped.
                        self.servos[i].write(at, &chunk[1..], changes, now);
                    }
                }
            }
            instruction::BULK_READ => {
                for chunk in params.chunks_exact(5) {
                    let (id, at, len) = (
                        chunk[0],
                        u16::from_le_bytes([chunk[1], chunk[2]]),
                        u16::from_le_bytes([chunk[3], chunk[4]]),
                    );
                    let Some(i) = self.index_of(id).filter(|&i| !self.servos[i].silent(now)) else {
                        continue;
                    };
                    self.answer_read(i, p.instruction, at, len, now, replies);
                }
            }
            instruction::BULK_WRITE => {
                let mut k = 0;
                while k + 5 <= params.len() {
                    let (id, at, len) = (params[k], u16_at(k + 1), usize::from(u16_at(k + 3)));
                    let Some(data) = params.get(k + 5..k + 5 + len) else {
                        break;
                    };
                    if let Some(i) = self.index_of(id).filter(|&i| !self.servos[i].silent(now)) {
                        self.servos[i].write(at, data, changes, now);
                    }
                    k += 5 + len;
                }
            }
            _ => {
                let targets: Vec<usize> = if p.id == BROADCAST {
                    (0..self.servos.len()).collect()
                } else {
                    self.index_of(p.id).into_iter().collect()
                };
                // A broadcast ping is answered in id order.
                let mut targets: Vec<usize> = targets
                    .into_iter()
                    .filter(|&i| !self.servos[i].silent(now))
                    .collect();
                targets.sort_by_key(|&i| self.servos[i].id());
                for i in targets {
                    self.single(i, p, now, replies, changes);
                }
            }
        }
    }

    /// An instruction to one servo (directly or broadcast).
    fn single(
        &mut self,
        i: usize,
        p: &Packet,
        now: Instant,
        replies: &mut Vec<Reply>,
        changes: &mut Changes,
    ) {
        let params = &p.params;
        let broadcast = p.id == BROADCAST;
        let mut reply = |this: &mut Servos, number: u8, data: &[u8]| {
            if !broadcast || p.instruction == instruction::PING {
                this.answer(i, p.instruction, number, data, now, replies);
            }
        };
        match p.instruction {
            instruction::PING => {
                let servo = &self.servos[i];
                let model = servo.table.get(address::MODEL_NUMBER) as u16;
                let firmware = servo.table.get(address::FIRMWARE_VERSION) as u8;
                let [lo, hi] = model.to_le_bytes();
                reply(self, error::NONE, &[lo, hi, firmware]);
            }
            instruction::READ => {
                if params.len() != 4 {
                    return reply(self, error::DATA_LENGTH, &[]);
                }
                let at = u16::from_le_bytes([params[0], params[1]]);
                let len = u16::from_le_bytes([params[2], params[3]]);
                match self.servos[i].table.read(at, len) {
                    Some(data) => reply(self, error::NONE, &data),
                    None => reply(self, error::ACCESS, &[]),
                }
            }
            instruction::WRITE => {
                if params.len() < 3 {
                    return reply(self, error::DATA_LENGTH, &[]);
                }
                let at = u16::from_le_bytes([params[0], params[1]]);
                let number = self.servos[i].write(at, &params[2..], changes, now);
                reply(self, number, &[]);
            }
            instruction::REG_WRITE => {
                if params.len() < 3 {
                    return reply(self, error::DATA_LENGTH, &[]);
                }
                let at = u16::from_le_bytes([params[0], params[1]]);
                let servo = &mut self.servos[i];
                match servo.table.check_write(at, &params[2..]) {
                    Ok(_) => {
                        servo.registered = Some((at, params[2..].to_vec()));
                        servo.table.set(address::REGISTERED_INSTRUCTION, 1);
                        reply(self, error::NONE, &[]);
                    }
                    Err(e) => reply(self, e, &[]),
                }
            }
            instruction::ACTION => {
                let servo = &mut self.servos[i];
                match servo.registered.take() {
                    Some((at, data)) => {
                        servo.table.set(address::REGISTERED_INSTRUCTION, 0);
                        let number = servo.write(at, &data, changes, now);
                        reply(self, number, &[]);
                    }
                    None => reply(self, error::INSTRUCTION, &[]),
                }
            }
            instruction::REBOOT => {
                // The status goes out before the servo restarts.
                reply(self, error::NONE, &[]);
                self.servos[i].reboot(changes);
            }
            instruction::FACTORY_RESET => {
                let servo = &mut self.servos[i];
                if servo.torque_on() {
                    return reply(self, error::ACCESS, &[]);
                }
                let (keep_id, keep_baud) = match params.first() {
                    Some(0x01) => (true, false),
                    Some(0x02) => (true, true),
                    // Protocol 2.0, Factory Reset: with the broadcast id and option 0xFF (reset
                    // all) it is NOT carried out, from X-series firmware 42 on (ours is 48):
                    // every servo would become id 1. 0x01 and 0x02 are carried out.
                    Some(0xFF) | None if broadcast => return,
                    Some(0xFF) | None => (false, false),
                    Some(_) => return reply(self, error::DATA_RANGE, &[]),
                };
                reply(self, error::NONE, &[]);
                let servo = &mut self.servos[i];
                let present = servo.table.get(address::PRESENT_POSITION);
                servo.table.factory_reset(keep_id, keep_baud);
                servo.table.set(address::PRESENT_POSITION, present);
                servo.table.set(address::GOAL_POSITION, present);
                changes.modes = true;
                changes.gains = true;
            }
            instruction::CLEAR => {
                // Clears the multi-turn count: nothing to clear in position mode (one turn).
                if params.first() == Some(&0x01)
                    && params.get(1..5) == Some(&[0x44, 0x58, 0x4C, 0x22][..])
                {
                    reply(self, error::NONE, &[]);
                } else {
                    reply(self, error::DATA_RANGE, &[]);
                }
            }
            _ => reply(self, error::INSTRUCTION, &[]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Decoder, encode};
    use servoscore_dynamixel::Model;

    fn joint(id: u8, model: Model) -> JointConfig {
        JointConfig {
            name: format!("j{id}"),
            id,
            model,
            center_tick: 2048,
            direction: 1,
            rest_tick: None,
            min_position: -1.0,
            max_position: 1.0,
            max_velocity: 5.0,
            max_effort: 4.0,
            torque_constant: None,
        }
    }

    fn bus() -> Servos {
        Servos {
            servos: vec![
                Servo::new(joint(1, Model::Xm430W350), 2048),
                Servo::new(joint(2, Model::Xm540W270), 1000),
            ],
        }
    }

    fn send(bus: &mut Servos, packet: &[u8]) -> (Vec<Packet>, Changes) {
        let mut d = Decoder::new();
        d.push(packet);
        let decoded = d.next_packet().expect("a packet");
        let (replies, changes) = bus.handle(&decoded, Instant::now());
        let mut out = Decoder::new();
        for r in &replies {
            out.push(&r.bytes);
        }
        let mut packets = Vec::new();
        while let Some(Decoded::Packet(p)) = out.next_packet() {
            packets.push(p);
        }
        (packets, changes)
    }

    #[test]
    fn the_manual_s_golden_packets_get_their_answers() {
        let mut b = bus();
        // Ping id 1 → model 1020, firmware 48.
        let (r, _) = send(
            &mut b,
            &[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E],
        );
        assert_eq!(r.len(), 1);
        assert_eq!((r[0].id, r[0].error()), (1, Some(0)));
        assert_eq!(r[0].status_params(), &[0xFC, 0x03, 48]);
        // Write 512 to Goal Position of id 1 (a RAM item: accepted with the torque off).
        let golden = [
            0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x09, 0x00, 0x03, 0x74, 0x00, 0x00, 0x02, 0x00, 0x00,
            0xCA, 0x89,
        ];
        let (r, changes) = send(&mut b, &golden);
        assert_eq!(r[0].error(), Some(0));
        assert!(changes.goals);
        assert_eq!(b.servos[0].table.get(address::GOAL_POSITION), 512);
        // Sync Read of Present Position of ids 1 and 2: two answers, in order.
        let golden = [
            0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x09, 0x00, 0x82, 0x84, 0x00, 0x04, 0x00, 0x01, 0x02,
            0xCE, 0xFA,
        ];
        let (r, _) = send(&mut b, &golden);
        assert_eq!(r.iter().map(|p| p.id).collect::<Vec<_>>(), vec![1, 2]);
        assert_eq!(r[0].status_params(), &2048i32.to_le_bytes());
        assert_eq!(r[1].status_params(), &1000i32.to_le_bytes());
    }

    #[test]
    fn broadcast_ping_answers_in_id_order_and_a_bad_crc_is_answered() {
        let mut b = bus();
        b.servos.reverse();
        let (r, _) = send(&mut b, &encode(BROADCAST, instruction::PING, &[]));
        assert_eq!(r.iter().map(|p| p.id).collect::<Vec<_>>(), vec![1, 2]);
        let mut bad = encode(2, instruction::PING, &[]);
        *bad.last_mut().unwrap() ^= 1;
        let (r, _) = send(&mut b, &bad);
        assert_eq!((r[0].id, r[0].error()), (2, Some(error::CRC)));
        let (r, _) = send(&mut b, &encode(2, 0x42, &[]));
        assert_eq!(r[0].error(), Some(error::INSTRUCTION));
    }

    #[test]
    fn eeprom_is_protected_while_the_torque_is_on() {
        let mut b = bus();
        let (r, _) = send(&mut b, &encode(1, instruction::WRITE, &[9, 0, 0]));
        assert_eq!(r[0].error(), Some(0));
        assert_eq!(b.servos[0].table.get(address::RETURN_DELAY_TIME), 0);
        send(&mut b, &encode(1, instruction::WRITE, &[64, 0, 1]));
        let (r, _) = send(&mut b, &encode(1, instruction::WRITE, &[11, 0, 0]));
        assert_eq!(r[0].error(), Some(error::ACCESS));
        assert_eq!(b.servos[0].table.get(address::OPERATING_MODE), 3);
    }

    #[test]
    fn reg_write_waits_for_action_and_sync_and_bulk_write_reach_each_servo() {
        let mut b = bus();
        let (r, _) = send(
            &mut b,
            &encode(1, instruction::REG_WRITE, &[84, 0, 0x10, 0x00]),
        );
        assert_eq!(r[0].error(), Some(0));
        assert_eq!(b.servos[0].table.get(address::POSITION_P_GAIN), 800);
        assert_eq!(b.servos[0].table.get(address::REGISTERED_INSTRUCTION), 1);
        let (r, changes) = send(&mut b, &encode(BROADCAST, instruction::ACTION, &[]));
        assert!(r.is_empty(), "a broadcast gets no answer");
        assert!(changes.gains);
        assert_eq!(b.servos[0].table.get(address::POSITION_P_GAIN), 16);
        let (r, _) = send(&mut b, &encode(1, instruction::ACTION, &[]));
        assert_eq!(r[0].error(), Some(error::INSTRUCTION));
        let mut sync = vec![116, 0, 4, 0];
        sync.extend([1, 0x96, 0, 0, 0, 2, 0xAA, 0, 0, 0]);
        let (r, changes) = send(&mut b, &encode(BROADCAST, instruction::SYNC_WRITE, &sync));
        assert!(r.is_empty());
        assert!(changes.goals);
        assert_eq!(b.servos[0].table.get(address::GOAL_POSITION), 150);
        assert_eq!(b.servos[1].table.get(address::GOAL_POSITION), 170);
        let bulk = [1, 65, 0, 1, 0, 1, 2, 84, 0, 2, 0, 0x64, 0];
        send(&mut b, &encode(BROADCAST, instruction::BULK_WRITE, &bulk));
        assert_eq!(b.servos[0].table.get(65), 1);
        assert_eq!(b.servos[1].table.get(address::POSITION_P_GAIN), 100);
        // Bulk Read: Present Input Voltage of 1, Present Temperature of 2.
        let (r, _) = send(
            &mut b,
            &encode(
                BROADCAST,
                instruction::BULK_READ,
                &[1, 0x90, 0, 2, 0, 2, 0x92, 0, 1, 0],
            ),
        );
        assert_eq!(r[0].status_params(), &120u16.to_le_bytes());
        assert_eq!(r[1].status_params(), &[30]);
    }

    #[test]
    fn a_broadcast_reset_all_is_not_carried_out_and_the_others_are() {
        let mut b = bus();
        send(&mut b, &encode(1, instruction::WRITE, &[9, 0, 0]));
        let (r, _) = send(
            &mut b,
            &encode(BROADCAST, instruction::FACTORY_RESET, &[0xFF]),
        );
        assert!(r.is_empty());
        assert_eq!((b.servos[0].id(), b.servos[1].id()), (1, 2));
        assert_eq!(b.servos[0].table.get(address::RETURN_DELAY_TIME), 0);
        send(
            &mut b,
            &encode(BROADCAST, instruction::FACTORY_RESET, &[0x01]),
        );
        assert_eq!((b.servos[0].id(), b.servos[1].id()), (1, 2));
        assert_eq!(b.servos[0].table.get(address::RETURN_DELAY_TIME), 250);
        let (r, _) = send(&mut b, &encode(2, instruction::FACTORY_RESET, &[0xFF]));
        assert_eq!(
            (r[0].id, r[0].error()),
            (2, Some(0)),
            "answered before the reset"
        );
        assert_eq!(b.servos[1].id(), 1);
    }

    #[test]
    fn a_shutdown_error_turns_the_torque_off_until_a_reboot() {
        let mut b = bus();
        send(&mut b, &encode(1, instruction::WRITE, &[64, 0, 1]));
        b.servos[0].add_fault(
            FaultSpec::parse("1 overload").unwrap(),
            Some(Instant::now()),
        );
        assert!(b.servos[0].update_faults(Instant::now()));
        assert!(!b.servos[0].torque_on());
        let (r, _) = send(&mut b, &encode(1, instruction::WRITE, &[64, 0, 1]));
        assert_eq!(r[0].error(), Some(error::RESULT_FAIL | error::ALERT));
        let (r, _) = send(&mut b, &encode(1, instruction::READ, &[70, 0, 1, 0]));
        assert_eq!(r[0].status_params(), &[hardware_error::OVERLOAD]);
        let (r, _) = send(&mut b, &encode(1, instruction::REBOOT, &[]));
        assert_eq!(
            r[0].error(),
            Some(error::ALERT),
            "the answer goes out before the reboot"
        );
        let (r, _) = send(&mut b, &encode(1, instruction::WRITE, &[64, 0, 1]));
        assert_eq!(r[0].error(), Some(0));
        // Input voltage is not in the factory Shutdown mask: alert, torque stays on.
        b.servos[0].add_fault(FaultSpec::parse("1 voltage").unwrap(), Some(Instant::now()));
        assert!(!b.servos[0].update_faults(Instant::now()));
        assert!(b.servos[0].torque_on());
        assert_eq!(b.servos[0].table.get(address::PRESENT_INPUT_VOLTAGE), 170);
    }

    #[test]
    fn silent_crc_and_slow_faults_and_status_return_level() {
        let mut b = bus();
        let now = Instant::now();
        b.servos[0].add_fault(
            FaultSpec::parse("1 crc count=2 every=2").unwrap(),
            Some(now),
        );
        b.servos[1].add_fault(FaultSpec::parse("2 slow delay_ms=20").unwrap(), Some(now));
        let ping = encode(1, instruction::PING, &[]);
        let bad: Vec<bool> = (0..6)
            .map(|_| {
                let (replies, _) = b.handle(
                    &Decoded::Packet(Packet {
                        id: 1,
                        instruction: instruction::PING,
                        params: vec![],
                    }),
                    now,
                );
                let mut d = Decoder::new();
                d.push(&replies[0].bytes);
                matches!(d.next_packet(), Some(Decoded::BadCrc { .. }))
            })
            .collect();
        assert_eq!(bad, vec![true, false, true, false, false, false]);
        let (replies, _) = b.handle(
            &Decoded::Packet(Packet {
                id: 2,
                instruction: instruction::PING,
                params: vec![],
            }),
            now,
        );
        assert_eq!(
            replies[0].delay,
            Duration::from_micros(500) + Duration::from_millis(20)
        );
        b.servos[0].clear_faults();
        b.servos[0].add_fault(FaultSpec::parse("1 silent").unwrap(), Some(now));
        assert!(send(&mut b, &ping).0.is_empty());
        assert!(FaultSpec::parse("1 slow").is_err());
        assert!(
            FaultSpec::parse("x crc")
                .unwrap_err()
                .contains("a fault is")
        );
        // Status Return Level 1: reads answer, writes do not; 0: only pings.
        send(&mut b, &encode(2, instruction::WRITE, &[68, 0, 1]));
        assert!(
            send(&mut b, &encode(2, instruction::WRITE, &[65, 0, 1]))
                .0
                .is_empty()
        );
        assert_eq!(
            send(&mut b, &encode(2, instruction::READ, &[65, 0, 1, 0]))
                .0
                .len(),
            1
        );
        send(&mut b, &encode(2, instruction::WRITE, &[68, 0, 0]));
        assert!(
            send(&mut b, &encode(2, instruction::READ, &[65, 0, 1, 0]))
                .0
                .is_empty()
        );
        assert_eq!(send(&mut b, &encode(2, instruction::PING, &[])).0.len(), 1);
    }
}
