//! One X-series servo's control table: the items (address, size, EEPROM or RAM, access,
//! factory value, range) of the XM540-W270 / XM540-W150 / XM430-W350 e-Manual pages, and the
//! rules a write must follow: whole items only, read-only items refused, EEPROM items only with
//! the torque off, values inside the item's range (Data Range Error), and values inside the
//! limits another item sets — Goal Position within the position limits, Goal Current / Velocity
//! / PWM within ±Current / Velocity / PWM Limit (Data Limit Error).
//!
//! Indirect addressing works as the e-Manual's "Indirect Address, Indirect Data" describes:
//! Indirect Data n (224–251, 634–661) is the byte at Indirect Address n (168–222, 578–632,
//! 64–661; factory value: Indirect Data n's own address, a byte of plain storage), with that
//! item's size, range and access. The XM540's External Port Mode 1–3 (56–58) and Data 1–3
//! (152–157) are there on the XM540 only.

use servoscore_dynamixel::Model;

use crate::protocol::error;

/// The table's size, bytes (up to Indirect Data 56, 661).
pub const TABLE_LEN: usize = 662;

/// Where an item lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Area {
    Eeprom,
    Ram,
}

/// Whether the host may write an item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    Read,
    ReadWrite,
}

/// One control-table item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Item {
    pub address: u16,
    pub size: u8,
    pub name: &'static str,
    pub area: Area,
    pub access: Access,
    /// Whether the value is signed (two's complement of `size` bytes).
    pub signed: bool,
    /// The factory value, or `None` for a model-dependent one (see [`factory_value`]).
    pub default: Option<i64>,
    pub min: i64,
    pub max: i64,
    /// Only the XM540s have it (the external ports).
    pub x540_only: bool,
}

impl Item {
    /// Whether `model` has this item.
    pub fn on(&self, model: Model) -> bool {
        !self.x540_only || matches!(model, Model::Xm540W270 | Model::Xm540W150)
    }
}

/// Addresses the emulator itself reads or drives.
pub mod address {
    pub const MODEL_NUMBER: u16 = 0;
    pub const FIRMWARE_VERSION: u16 = 6;
    pub const ID: u16 = 7;
    pub const BAUD_RATE: u16 = 8;
    pub const RETURN_DELAY_TIME: u16 = 9;
    pub const OPERATING_MODE: u16 = 11;
    pub const TEMPERATURE_LIMIT: u16 = 31;
    pub const MAX_VOLTAGE_LIMIT: u16 = 32;
    pub const PWM_LIMIT: u16 = 36;
    pub const CURRENT_LIMIT: u16 = 38;
    pub const VELOCITY_LIMIT: u16 = 44;
    pub const MAX_POSITION_LIMIT: u16 = 48;
    pub const MIN_POSITION_LIMIT: u16 = 52;
    /// External Port Mode 1–3 (56–58; XM540 only).
    pub const EXTERNAL_PORT_MODE_1: u16 = 56;
    pub const SHUTDOWN: u16 = 63;
    pub const TORQUE_ENABLE: u16 = 64;
    pub const STATUS_RETURN_LEVEL: u16 = 68;
    pub const REGISTERED_INSTRUCTION: u16 = 69;
    pub const HARDWARE_ERROR_STATUS: u16 = 70;
    pub const VELOCITY_I_GAIN: u16 = 76;
    pub const POSITION_D_GAIN: u16 = 80;
    pub const POSITION_I_GAIN: u16 = 82;
    pub const POSITION_P_GAIN: u16 = 84;
    pub const FEEDFORWARD_2ND_GAIN: u16 = 88;
    pub const FEEDFORWARD_1ST_GAIN: u16 = 90;
    pub const GOAL_PWM: u16 = 100;
    pub const GOAL_CURRENT: u16 = 102;
    pub const GOAL_VELOCITY: u16 = 104;
    pub const GOAL_POSITION: u16 = 116;
    pub const REALTIME_TICK: u16 = 120;
    pub const MOVING: u16 = 122;
    pub const MOVING_STATUS: u16 = 123;
    pub const PRESENT_PWM: u16 = 124;
    pub const PRESENT_CURRENT: u16 = 126;
    pub const PRESENT_VELOCITY: u16 = 128;
    pub const PRESENT_POSITION: u16 = 132;
    pub const VELOCITY_TRAJECTORY: u16 = 136;
    pub const POSITION_TRAJECTORY: u16 = 140;
    pub const PRESENT_INPUT_VOLTAGE: u16 = 144;
    pub const PRESENT_TEMPERATURE: u16 = 146;
    /// External Port Data 1–3 (152, 154, 156; 2 bytes each; XM540 only).
    pub const EXTERNAL_PORT_DATA_1: u16 = 152;
    /// Indirect Address 1–28 (168–222, 2 bytes each) and Indirect Data 1–28 (224–251).
    pub const INDIRECT_ADDRESS_1: u16 = 168;
    pub const INDIRECT_DATA_1: u16 = 224;
    /// Indirect Address 29–56 (578–632) and Indirect Data 29–56 (634–661).
    pub const INDIRECT_ADDRESS_29: u16 = 578;
    pub const INDIRECT_DATA_29: u16 = 634;
}

/// The number of external ports (XM540) and of indirect addresses.
pub const EXTERNAL_PORTS: u16 = 3;
pub const INDIRECT_COUNT: u16 = 56;

// One argument per column of the manual's table, so that each row below reads like it.
#[allow(clippy::too_many_arguments)]
const fn item(
    address: u16,
    size: u8,
    name: &'static str,
    area: Area,
    access: Access,
    default: Option<i64>,
    min: i64,
    max: i64,
) -> Item {
    Item {
        address,
        size,
        name,
        area,
        access,
        signed: min < 0,
        default,
        min,
        max,
        x540_only: false,
    }
}

/// An XM540-only item.
const fn x540(item: Item) -> Item {
    Item {
        x540_only: true,
        ..item
    }
}

use Access::{Read as R, ReadWrite as RW};
use Area::{Eeprom as E, Ram as M};

/// The items, in address order: one row each, as the manual's table (the indirect items are
/// [`INDIRECT_ITEMS`]).
///
/// Goal PWM, Current and Velocity take any value of their size here: their range is ±PWM /
/// Current / Velocity Limit (36, 38, 44), another item, so that a value beyond it is a Data
/// Limit Error on every model (see [`ControlTable::check_write`]).
#[rustfmt::skip]
pub const ITEMS: &[Item] = &[
    item(0, 2, "Model Number", E, R, None, 0, 65535),
    item(2, 4, "Model Information", E, R, Some(0), 0, 0),
    // Protocol 2.0 (Factory Reset, Clear) and the X-series items from v42 on are emulated.
    item(6, 1, "Firmware Version", E, R, Some(48), 0, 255),
    item(7, 1, "ID", E, RW, Some(1), 0, 252),
    item(8, 1, "Baud Rate", E, RW, Some(1), 0, 7),
    item(9, 1, "Return Delay Time", E, RW, Some(250), 0, 254),
    item(10, 1, "Drive Mode", E, RW, Some(0), 0, 15),
    item(11, 1, "Operating Mode", E, RW, Some(3), 0, 16),
    item(12, 1, "Secondary ID", E, RW, Some(255), 0, 255),
    item(13, 1, "Protocol Type", E, RW, Some(2), 1, 2),
    item(20, 4, "Homing Offset", E, RW, Some(0), -1_044_479, 1_044_479),
    item(24, 4, "Moving Threshold", E, RW, Some(10), 0, 1023),
    item(31, 1, "Temperature Limit", E, RW, Some(80), 0, 100),
    item(32, 2, "Max Voltage Limit", E, RW, Some(160), 95, 160),
    item(34, 2, "Min Voltage Limit", E, RW, Some(95), 95, 160),
    item(36, 2, "PWM Limit", E, RW, Some(885), 0, 885),
    item(38, 2, "Current Limit", E, RW, None, 0, 2047),
    item(44, 4, "Velocity Limit", E, RW, None, 0, 1023),
    item(48, 4, "Max Position Limit", E, RW, Some(4095), 0, 4095),
    item(52, 4, "Min Position Limit", E, RW, Some(0), 0, 4095),
    // 0 analogue input, 1 digital output (push-pull), 2 digital input (pull-up), 3 digital
    // input (pull-down, the factory mode).
    x540(item(56, 1, "External Port Mode 1", E, RW, Some(3), 0, 3)),
    x540(item(57, 1, "External Port Mode 2", E, RW, Some(3), 0, 3)),
    x540(item(58, 1, "External Port Mode 3", E, RW, Some(3), 0, 3)),
    item(60, 1, "Startup Configuration", E, RW, Some(0), 0, 3),
    item(63, 1, "Shutdown", E, RW, Some(0x34), 0, 255),
    item(64, 1, "Torque Enable", M, RW, Some(0), 0, 1),
    item(65, 1, "LED", M, RW, Some(0), 0, 1),
    item(68, 1, "Status Return Level", M, RW, Some(2), 0, 2),
    item(69, 1, "Registered Instruction", M, R, Some(0), 0, 1),
    item(70, 1, "Hardware Error Status", M, R, Some(0), 0, 255),
    item(76, 2, "Velocity I Gain", M, RW, Some(1920), 0, 16383),
    item(78, 2, "Velocity P Gain", M, RW, Some(100), 0, 16383),
    item(80, 2, "Position D Gain", M, RW, Some(0), 0, 16383),
    item(82, 2, "Position I Gain", M, RW, Some(0), 0, 16383),
    item(84, 2, "Position P Gain", M, RW, Some(800), 0, 16383),
    item(88, 2, "Feedforward 2nd Gain", M, RW, Some(0), 0, 16383),
    item(90, 2, "Feedforward 1st Gain", M, RW, Some(0), 0, 16383),
    item(98, 1, "Bus Watchdog", M, RW, Some(0), 0, 127),
    item(100, 2, "Goal PWM", M, RW, Some(885), -32768, 32767),
    item(102, 2, "Goal Current", M, RW, Some(0), -32768, 32767),
    item(104, 4, "Goal Velocity", M, RW, Some(0), i32::MIN as i64, i32::MAX as i64),
    item(108, 4, "Profile Acceleration", M, RW, Some(0), 0, 32767),
    item(112, 4, "Profile Velocity", M, RW, Some(0), 0, 32767),
    item(116, 4, "Goal Position", M, RW, Some(2048), -1_048_575, 1_048_575),
    item(120, 2, "Realtime Tick", M, R, Some(0), 0, 32767),
    item(122, 1, "Moving", M, R, Some(0), 0, 1),
    item(123, 1, "Moving Status", M, R, Some(0), 0, 255),
    item(124, 2, "Present PWM", M, R, Some(0), -32768, 32767),
    item(126, 2, "Present Current", M, R, Some(0), -32768, 32767),
    item(128, 4, "Present Velocity", M, R, Some(0), i32::MIN as i64, i32::MAX as i64),
    item(132, 4, "Present Position", M, R, Some(0), i32::MIN as i64, i32::MAX as i64),
    item(136, 4, "Velocity Trajectory", M, R, Some(0), i32::MIN as i64, i32::MAX as i64),
    item(140, 4, "Position Trajectory", M, R, Some(0), i32::MIN as i64, i32::MAX as i64),
    item(144, 2, "Present Input Voltage", M, R, Some(120), 0, 65535),
    item(146, 1, "Present Temperature", M, R, Some(30), 0, 255),
    item(147, 1, "Backup Ready", M, R, Some(0), 0, 1),
    // What the pin reads (an input: 0–1, or 0–4095 analogue) or is set to (an output: 0–1);
    // the write rules are the port mode's (see [`ControlTable::check_write`]).
    x540(item(152, 2, "External Port Data 1", M, RW, Some(0), 0, 4095)),
    x540(item(154, 2, "External Port Data 2", M, RW, Some(0), 0, 4095)),
    x540(item(156, 2, "External Port Data 3", M, RW, Some(0), 0, 4095)),
];

/// Indirect Address n (2 bytes, 64–661; factory: Indirect Data n's own address) and Indirect
/// Data n (1 byte), n = 1–56, as listed in the RAM area of the e-Manual's table.
pub static INDIRECT_ITEMS: [Item; 2 * INDIRECT_COUNT as usize] = indirect_items();

const fn indirect_items() -> [Item; 2 * INDIRECT_COUNT as usize] {
    let mut items = [item(0, 1, "", M, RW, None, 0, 0); 2 * INDIRECT_COUNT as usize];
    let mut n = 0;
    while n < INDIRECT_COUNT {
        let (at, data) = indirect_pair(n);
        items[2 * n as usize] = item(at, 2, "Indirect Address", M, RW, Some(data as i64), 64, 661);
        items[2 * n as usize + 1] = item(data, 1, "Indirect Data", M, RW, Some(0), 0, 255);
        n += 1;
    }
    items
}

/// The addresses of Indirect Address n+1 and Indirect Data n+1 (n = 0–55).
const fn indirect_pair(n: u16) -> (u16, u16) {
    if n < 28 {
        (
            address::INDIRECT_ADDRESS_1 + 2 * n,
            address::INDIRECT_DATA_1 + n,
        )
    } else {
        (
            address::INDIRECT_ADDRESS_29 + 2 * (n - 28),
            address::INDIRECT_DATA_29 + (n - 28),
        )
    }
}

/// n (0–55) when `address` is Indirect Data n+1.
fn indirect_data_index(address: usize) -> Option<u16> {
    let (d1, d29) = (
        usize::from(address::INDIRECT_DATA_1),
        usize::from(address::INDIRECT_DATA_29),
    );
    if (d1..d1 + 28).contains(&address) {
        Some((address - d1) as u16)
    } else if (d29..d29 + 28).contains(&address) {
        Some((address - d29) as u16 + 28)
    } else {
        None
    }
}

/// n (0–55) when `address` is the first byte of Indirect Address n+1.
fn indirect_address_index(address: u16) -> Option<u16> {
    let (a1, a29) = (address::INDIRECT_ADDRESS_1, address::INDIRECT_ADDRESS_29);
    if (a1..a1 + 56).contains(&address) && (address - a1).is_multiple_of(2) {
        Some((address - a1) / 2)
    } else if (a29..a29 + 56).contains(&address) && (address - a29).is_multiple_of(2) {
        Some((address - a29) / 2 + 28)
    } else {
        None
    }
}

/// The item starting at `address`, on any model.
pub fn item_at(address: u16) -> Option<&'static Item> {
    if let Some(n) = indirect_address_index(address) {
        return Some(&INDIRECT_ITEMS[2 * usize::from(n)]);
    }
    if let Some(n) = indirect_data_index(usize::from(address)) {
        return Some(&INDIRECT_ITEMS[2 * usize::from(n) + 1]);
    }
    ITEMS
        .binary_search_by_key(&address, |i| i.address)
        .ok()
        .map(|k| &ITEMS[k])
}

/// Every item, the direct ones first.
pub fn all_items() -> impl Iterator<Item = &'static Item> {
    ITEMS.iter().chain(INDIRECT_ITEMS.iter())
}

/// The factory value of `item` on `model`.
pub fn factory_value(item: &Item, model: Model) -> i64 {
    match item.address {
        address::MODEL_NUMBER => i64::from(model.number()),
        address::CURRENT_LIMIT => i64::from(model.current_limit()),
        address::VELOCITY_LIMIT => i64::from(model.velocity_limit()),
        address::GOAL_CURRENT => 0,
        _ => item.default.unwrap_or(0),
    }
}

/// The operating modes an X servo accepts (current, velocity, position, extended position,
/// current-based position, PWM).
pub const OPERATING_MODES: [i64; 6] = [0, 1, 3, 4, 5, 16];

/// External Port Mode 1: digital output (push-pull), the one mode whose data the host writes.
pub const PORT_DIGITAL_OUTPUT: i64 = 1;
/// External Port Mode 2: digital input with the pull-up (an unconnected pin reads 1).
pub const PORT_PULL_UP: i64 = 2;

/// Port n (0–2) when `address` is External Port Data n+1.
fn external_port_of_data(address: u16) -> Option<u16> {
    let first = address::EXTERNAL_PORT_DATA_1;
    (first..first + 2 * EXTERNAL_PORTS)
        .contains(&address)
        .then(|| (address - first) / 2)
        .filter(|_| (address - first).is_multiple_of(2))
}

/// A control table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ControlTable {
    pub model: Model,
    bytes: [u8; TABLE_LEN],
}

impl ControlTable {
    /// The table of a factory-fresh `model` servo with id `id`.
    pub fn new(model: Model, id: u8) -> ControlTable {
        let mut table = ControlTable {
            model,
            bytes: [0; TABLE_LEN],
        };
        for item in all_items().filter(|i| i.on(model)) {
            table.set(item.address, factory_value(item, model));
        }
        table.set(address::ID, i64::from(id));
        table.read_ports();
        table
    }

    /// The item starting at `address` on this table's model.
    pub fn item(&self, address: u16) -> Option<&'static Item> {
        item_at(address).filter(|i| i.on(self.model))
    }

    /// Back to the factory values of the RAM area (a Reboot keeps the EEPROM).
    pub fn reset_ram(&mut self) {
        let model = self.model;
        for item in all_items().filter(|i| i.area == Area::Ram && i.on(model)) {
            self.set(item.address, factory_value(item, model));
        }
        self.read_ports();
    }

    /// Back to the factory values; `keep_id`, `keep_baud` as Factory Reset's 0x01 / 0x02.
    pub fn factory_reset(&mut self, keep_id: bool, keep_baud: bool) {
        let (id, baud) = (self.get(address::ID), self.get(address::BAUD_RATE));
        *self = ControlTable::new(self.model, id as u8);
        if !keep_id {
            self.set(address::ID, 1);
        }
        if keep_baud {
            self.set(address::BAUD_RATE, baud);
        }
    }

    /// The value of the item at `address` (which must be one).
    pub fn get(&self, address: u16) -> i64 {
        let Some(item) = self.item(address) else {
            return 0;
        };
        let a = usize::from(address);
        let mut raw = [0u8; 8];
        raw[..usize::from(item.size)].copy_from_slice(&self.bytes[a..a + usize::from(item.size)]);
        let value = u64::from_le_bytes(raw);
        if item.signed {
            let shift = 64 - 8 * u32::from(item.size);
            ((value << shift) as i64) >> shift
        } else {
            value as i64
        }
    }

    /// Sets the item at `address` without any check (the servo's own updates).
    pub fn set(&mut self, address: u16, value: i64) {
        let Some(item) = self.item(address) else {
            return;
        };
        let a = usize::from(address);
        let size = usize::from(item.size);
        self.bytes[a..a + size].copy_from_slice(&value.to_le_bytes()[..size]);
    }

    /// Sets an item the host wrote (after [`ControlTable::check_write`]), with what follows
    /// from it: a new External Port Mode sets what its pin reads (an output starts at 0).
    pub fn store(&mut self, address: u16, value: i64) {
        self.set(address, value);
        let first = address::EXTERNAL_PORT_MODE_1;
        if (first..first + EXTERNAL_PORTS).contains(&address) && self.item(address).is_some() {
            self.read_port(address - first);
        }
    }

    /// What each external port's pin reads, nothing being connected to it: a pull-up input 1,
    /// a pull-down or analogue input 0 (0 V); an output keeps what it was set to.
    fn read_ports(&mut self) {
        for port in 0..EXTERNAL_PORTS {
            let mode = self.get(address::EXTERNAL_PORT_MODE_1 + port);
            if mode != PORT_DIGITAL_OUTPUT {
                self.read_port(port);
            }
        }
    }

    fn read_port(&mut self, port: u16) {
        let mode = self.get(address::EXTERNAL_PORT_MODE_1 + port);
        let level = i64::from(mode == PORT_PULL_UP);
        self.set(address::EXTERNAL_PORT_DATA_1 + 2 * port, level);
    }

    /// Where the byte at `address` is: its own place, or for Indirect Data n the byte its
    /// Indirect Address names (one step: Indirect Data named by another is its plain byte).
    fn byte_address(&self, address: usize) -> usize {
        match indirect_data_index(address) {
            Some(n) => usize::try_from(self.get(indirect_pair(n).0)).unwrap_or(address),
            None => address,
        }
    }

    /// `length` bytes from `address`, as a Read answers them (Indirect Data as the bytes they
    /// name; addresses between items and items the model lacks read 0); `None` beyond the
    /// table.
    pub fn read(&self, address: u16, length: u16) -> Option<Vec<u8>> {
        let (a, n) = (usize::from(address), usize::from(length));
        let mut data = self.bytes.get(a..a + n)?.to_vec();
        if a + n > usize::from(address::INDIRECT_DATA_1) {
            for (k, byte) in data.iter_mut().enumerate() {
                let at = self.byte_address(a + k);
                if at != a + k {
                    *byte = self.bytes.get(at).copied().unwrap_or(0);
                }
            }
        }
        Some(data)
    }

    /// Checks a host write of `data` at `address`: the items it covers, with their new
    /// values, or the status error number.
    ///
    /// Error numbers (Protocol 2.0's status error table): a value outside the item's own
    /// minimum/maximum is a Data Range Error (0x04); a value outside the limits another item
    /// sets — Goal Position beyond Min/Max Position Limit (52, 48) in position mode, Goal
    /// Current beyond ±Current Limit (38), Goal Velocity beyond ±Velocity Limit (44), Goal PWM
    /// beyond ±PWM Limit (36), the e-Manual's ranges for those items — is "outside of the
    /// Limit value", a Data Limit Error (0x06), the same on every model and for every value.
    pub fn check_write(&self, address: u16, data: &[u8]) -> Result<Vec<(u16, i64)>, u8> {
        let start = usize::from(address);
        // Where each byte of `data` goes, and whether through Indirect Data.
        let target = |offset: usize| {
            let a = start + offset;
            let at = self.byte_address(a);
            (at, at != a || indirect_data_index(a).is_some())
        };
        let mut writes = Vec::new();
        let mut offset = 0usize;
        let torque_on = self.get(address::TORQUE_ENABLE) != 0;
        while offset < data.len() {
            let (a, indirect) = target(offset);
            let Some(item) = u16::try_from(a).ok().and_then(|a| self.item(a)) else {
                if indirect {
                    // Indirect Data naming a byte inside an item (not its first) or between
                    // items.
                    return Err(if self.inside_item(a) {
                        error::DATA_LENGTH
                    } else {
                        error::ACCESS
                    });
                }
                // Reserved bytes between items inside a longer write are skipped, as the
                // firmware does; a write starting on one is refused.
                if offset == 0 || a >= TABLE_LEN {
                    return Err(error::ACCESS);
                }
                offset += 1;
                continue;
            };
            let size = usize::from(item.size);
            if offset + size > data.len() {
                return Err(error::DATA_LENGTH);
            }
            // An item reached through Indirect Data must be named whole, byte after byte.
            if indirect && (1..size).any(|k| target(offset + k).0 != a + k) {
                return Err(error::DATA_LENGTH);
            }
            if item.access == Access::Read {
                return Err(error::ACCESS);
            }
            if item.area == Area::Eeprom && torque_on {
                return Err(error::ACCESS);
            }
            let mut raw = [0u8; 8];
            raw[..size].copy_from_slice(&data[offset..offset + size]);
            let unsigned = u64::from_le_bytes(raw);
            let value = if item.signed {
                let shift = 64 - 8 * (size as u32);
                ((unsigned << shift) as i64) >> shift
            } else {
                unsigned as i64
            };
            if value < item.min || value > item.max {
                return Err(error::DATA_RANGE);
            }
            if item.address == address::OPERATING_MODE && !OPERATING_MODES.contains(&value) {
                return Err(error::DATA_RANGE);
            }
            if item.address == address::CURRENT_LIMIT
                && value > i64::from(self.model.current_limit())
            {
                return Err(error::DATA_RANGE);
            }
            writes.push((item.address, value));
            offset += size;
        }
        // Limits from the table, with this write's own new values where it sets them.
        let value_of = |address: u16| {
            writes
                .iter()
                .rev()
                .find(|(a, _)| *a == address)
                .map_or_else(|| self.get(address), |(_, v)| *v)
        };
        for &(address, value) in &writes {
            if let Some(port) = external_port_of_data(address) {
                // The e-Manual's External Port Data table: an input's data is read (Access
                // Read), an output's written (0: 0 V, 1: 3.3 V).
                if value_of(address::EXTERNAL_PORT_MODE_1 + port) != PORT_DIGITAL_OUTPUT {
                    return Err(error::ACCESS);
                }
                if !(0..=1).contains(&value) {
                    return Err(error::DATA_RANGE);
                }
            }
            let symmetric = |limit: u16| {
                let l = value_of(limit);
                Some((-l, l))
            };
            let limit = match address {
                address::GOAL_POSITION if matches!(value_of(address::OPERATING_MODE), 3) => Some((
                    value_of(address::MIN_POSITION_LIMIT),
                    value_of(address::MAX_POSITION_LIMIT),
                )),
                address::GOAL_CURRENT => symmetric(address::CURRENT_LIMIT),
                address::GOAL_PWM => symmetric(address::PWM_LIMIT),
                address::GOAL_VELOCITY => symmetric(address::VELOCITY_LIMIT),
                _ => None,
            };
            if let Some((lo, hi)) = limit
                && !(lo..=hi).contains(&value)
            {
                return Err(error::DATA_LIMIT);
            }
        }
        Ok(writes)
    }

    /// Whether `address` is a byte of an item of this model other than its first.
    fn inside_item(&self, address: usize) -> bool {
        (1..4).any(|back| {
            address
                .checked_sub(back)
                .and_then(|a| u16::try_from(a).ok())
                .and_then(|a| self.item(a))
                .is_some_and(|i| usize::from(i.size) > back)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_do_not_overlap_and_fit_the_table() {
        assert!(
            ITEMS.windows(2).all(|w| w[0].address < w[1].address),
            "in address order"
        );
        let mut items: Vec<&Item> = all_items().collect();
        items.sort_by_key(|i| i.address);
        for w in items.windows(2) {
            assert!(
                w[0].address + u16::from(w[0].size) <= w[1].address,
                "{} overlaps {}",
                w[0].name,
                w[1].name
            );
        }
        let last = items.last().unwrap();
        assert_eq!(
            usize::from(last.address) + usize::from(last.size),
            TABLE_LEN
        );
        for item in &items {
            assert_eq!(item_at(item.address), Some(*item), "{}", item.name);
        }
        assert_eq!(item_at(169), None, "the second byte of Indirect Address 1");
        assert_eq!(item_at(252), None);
    }

    /// The e-Manual's indirect items: Indirect Address 1–28 at 168–222 (factory 224–251),
    /// 29–56 at 578–632 (634–661); Indirect Data 1–28 at 224–251, 29–56 at 634–661.
    #[test]
    fn indirect_items_are_where_the_e_manual_puts_them() {
        let t = ControlTable::new(Model::Xm430W350, 1);
        assert_eq!(
            (t.get(168), t.get(170), t.get(222), t.get(578), t.get(632)),
            (224, 225, 251, 634, 661)
        );
        assert_eq!(t.item(224).map(|i| i.size), Some(1));
        assert_eq!(t.item(661).map(|i| i.name), Some("Indirect Data"));
        assert_eq!(t.item(578).map(|i| (i.min, i.max)), Some((64, 661)));
        assert_eq!(t.read(224, 28), Some(vec![0; 28]));
        assert_eq!(t.read(661, 1), Some(vec![0]));
        assert_eq!(t.read(661, 2), None, "beyond the table");
    }

    /// Indirect Data n is the byte Indirect Address n names, with that item's rules.
    #[test]
    fn indirect_data_reads_and_writes_the_named_bytes() {
        let mut t = ControlTable::new(Model::Xm540W270, 1);
        for (a, v) in t
            .check_write(168, &[116, 0, 117, 0, 118, 0, 119, 0])
            .unwrap()
        {
            t.store(a, v);
        }
        assert_eq!(
            t.check_write(224, &1000i32.to_le_bytes()),
            Ok(vec![(116, 1000)])
        );
        assert_eq!(t.check_write(224, &[1, 2]), Err(error::DATA_LENGTH));
        assert_eq!(
            t.check_write(225, &[1]),
            Err(error::DATA_LENGTH),
            "mid-item"
        );
        t.set(address::GOAL_POSITION, 0x0102_0304);
        assert_eq!(t.read(224, 4), Some(vec![4, 3, 2, 1]));
        // Named out of order: not a whole item.
        for (a, v) in t.check_write(168, &[117, 0, 116, 0]).unwrap() {
            t.store(a, v);
        }
        assert_eq!(t.check_write(224, &[0; 4]), Err(error::DATA_LENGTH));
        // A byte between items.
        t.store(168, 66);
        assert_eq!(t.check_write(224, &[0]), Err(error::ACCESS));
        assert_eq!(t.read(224, 1), Some(vec![0]));
        // Its own address: plain storage.
        t.store(168, 224);
        assert_eq!(t.check_write(224, &[7]), Ok(vec![(224, 7)]));
        t.store(224, 7);
        assert_eq!(t.read(224, 1), Some(vec![7]));
        // EEPROM and beyond the table cannot be named.
        assert_eq!(t.check_write(168, &[11, 0]), Err(error::DATA_RANGE));
        assert_eq!(
            t.check_write(168, &662u16.to_le_bytes()),
            Err(error::DATA_RANGE)
        );
    }

    #[test]
    fn external_ports_are_the_xm540_s() {
        let mut t = ControlTable::new(Model::Xm540W150, 1);
        assert_eq!(t.read(56, 3), Some(vec![3, 3, 3]));
        assert_eq!(t.check_write(152, &[1, 0]), Err(error::ACCESS), "an input");
        t.store(56, PORT_PULL_UP);
        assert_eq!(t.get(152), 1);
        t.store(56, PORT_DIGITAL_OUTPUT);
        assert_eq!(t.get(152), 0, "an output starts low");
        assert_eq!(t.check_write(152, &[1, 0]), Ok(vec![(152, 1)]));
        assert_eq!(t.check_write(152, &[2, 0]), Err(error::DATA_RANGE));
        assert_eq!(t.check_write(57, &[1]), Ok(vec![(57, 1)]));
        assert_eq!(t.check_write(56, &[4]), Err(error::DATA_RANGE));
        assert_eq!(
            t.check_write(59, &[3]),
            Err(error::ACCESS),
            "no fourth port"
        );
        let t = ControlTable::new(Model::Xm430W350, 1);
        assert_eq!(t.item(56), None);
        assert_eq!(t.read(56, 3), Some(vec![0, 0, 0]));
        assert_eq!(t.check_write(56, &[3]), Err(error::ACCESS));
        assert_eq!(t.check_write(152, &[0, 0]), Err(error::ACCESS));
    }

    #[test]
    fn factory_values_follow_the_model() {
        let t = ControlTable::new(Model::Xm430W350, 12);
        assert_eq!(t.get(address::MODEL_NUMBER), 1020);
        assert_eq!(t.get(address::ID), 12);
        assert_eq!(t.get(address::CURRENT_LIMIT), 1193);
        assert_eq!(t.get(address::RETURN_DELAY_TIME), 250);
        assert_eq!(t.get(address::POSITION_P_GAIN), 800);
        assert_eq!(t.get(address::VELOCITY_I_GAIN), 1920);
        assert_eq!(t.get(address::SHUTDOWN), 0x34);
        assert_eq!(t.read(0, 2), Some(vec![0xFC, 0x03]));
        assert_eq!(t.get(address::VELOCITY_LIMIT), 200);
        let t = ControlTable::new(Model::Xm540W270, 10);
        assert_eq!(t.get(address::MODEL_NUMBER), 1120);
        assert_eq!(t.get(address::CURRENT_LIMIT), 2047);
        assert_eq!(t.get(address::VELOCITY_LIMIT), 128);
        let t = ControlTable::new(Model::Xm540W150, 13);
        assert_eq!(t.get(0), 1130);
        assert_eq!(t.get(address::VELOCITY_LIMIT), 230);
    }

    #[test]
    fn writes_follow_the_rules() {
        let mut t = ControlTable::new(Model::Xm430W350, 1);
        // A whole item, and a run of items with a reserved gap (P/I/D are contiguous).
        assert_eq!(t.check_write(84, &[0x20, 0x03]), Ok(vec![(84, 800)]));
        assert_eq!(
            t.check_write(80, &[1, 0, 2, 0, 3, 0]),
            Ok(vec![(80, 1), (82, 2), (84, 3)])
        );
        // Half an item, a read-only item, a value out of range, a mode that does not exist.
        assert_eq!(t.check_write(84, &[0x20]), Err(error::DATA_LENGTH));
        assert_eq!(t.check_write(132, &[0; 4]), Err(error::ACCESS));
        assert_eq!(
            t.check_write(84, &16384u16.to_le_bytes()),
            Err(error::DATA_RANGE)
        );
        assert_eq!(t.check_write(11, &[2]), Err(error::DATA_RANGE));
        assert_eq!(t.check_write(85, &[0]), Err(error::ACCESS));
        // Goal Position inside the position limits only.
        t.set(address::MAX_POSITION_LIMIT, 3000);
        assert_eq!(
            t.check_write(116, &3001i32.to_le_bytes()),
            Err(error::DATA_LIMIT)
        );
        assert!(t.check_write(116, &3000i32.to_le_bytes()).is_ok());
        // EEPROM is write-protected while the torque is on.
        assert!(t.check_write(9, &[0]).is_ok());
        t.set(address::TORQUE_ENABLE, 1);
        assert_eq!(t.check_write(9, &[0]), Err(error::ACCESS));
        assert!(t.check_write(84, &[0x20, 0x03]).is_ok());
        // Goal Current within the Current Limit, signed.
        assert_eq!(
            t.check_write(102, &(-1194i16).to_le_bytes()),
            Err(error::DATA_LIMIT)
        );
        assert_eq!(
            t.check_write(102, &(-1193i16).to_le_bytes()),
            Ok(vec![(102, -1193)])
        );
        t.set(address::PRESENT_POSITION, -5);
        assert_eq!(t.get(address::PRESENT_POSITION), -5);
        // Beyond ±Current Limit is a Data Limit Error on the XM540 as well, whatever the value.
        let t = ControlTable::new(Model::Xm540W270, 1);
        for value in [2048i16, -2048, i16::MAX] {
            assert_eq!(
                t.check_write(102, &value.to_le_bytes()),
                Err(error::DATA_LIMIT),
                "{value}"
            );
        }
        assert_eq!(
            t.check_write(104, &129i32.to_le_bytes()),
            Err(error::DATA_LIMIT)
        );
        assert_eq!(
            t.check_write(100, &(-886i16).to_le_bytes()),
            Err(error::DATA_LIMIT)
        );
    }
}
