//! One X-series servo's control table: the items (address, size, EEPROM or RAM, access,
//! factory value, range) of the XM540-W270 / XM540-W150 / XM430-W350 e-Manual pages, and the
//! rules a write must follow: whole items only, read-only items refused, EEPROM items only with
//! the torque off, values inside the item's range, and Goal Position inside the position limits
//! (Data Limit Error). Indirect addressing (168–661) is not emulated: those addresses read 0
//! and refuse writes.

use servoscore_dynamixel::Model;

use crate::protocol::error;

/// The table's size, bytes (up to Present Temperature and Backup Ready, 147).
pub const TABLE_LEN: usize = 148;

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
    pub const CURRENT_LIMIT: u16 = 38;
    pub const VELOCITY_LIMIT: u16 = 44;
    pub const MAX_POSITION_LIMIT: u16 = 48;
    pub const MIN_POSITION_LIMIT: u16 = 52;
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
}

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
    }
}

use Access::{Read as R, ReadWrite as RW};
use Area::{Eeprom as E, Ram as M};

/// The items, in address order: one row each, as the manual's table.
#[rustfmt::skip]
pub const ITEMS: &[Item] = &[
    item(0, 2, "Model Number", E, R, None, 0, 65535),
    item(2, 4, "Model Information", E, R, Some(0), 0, 0),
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
    item(100, 2, "Goal PWM", M, RW, Some(885), -885, 885),
    item(102, 2, "Goal Current", M, RW, Some(0), -2047, 2047),
    item(104, 4, "Goal Velocity", M, RW, Some(0), -1023, 1023),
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
];

/// The item starting at `address`.
pub fn item_at(address: u16) -> Option<&'static Item> {
    ITEMS.iter().find(|i| i.address == address)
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
        for item in ITEMS {
            table.set(item.address, factory_value(item, model));
        }
        table.set(address::ID, i64::from(id));
        table
    }

    /// Back to the factory values of the RAM area (a Reboot keeps the EEPROM).
    pub fn reset_ram(&mut self) {
        for item in ITEMS.iter().filter(|i| i.area == Area::Ram) {
            self.set(item.address, factory_value(item, self.model));
        }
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
        let Some(item) = item_at(address) else {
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
        let Some(item) = item_at(address) else {
            return;
        };
        let a = usize::from(address);
        let size = usize::from(item.size);
        self.bytes[a..a + size].copy_from_slice(&value.to_le_bytes()[..size]);
    }

    /// `length` bytes from `address`, as a Read answers them; `None` beyond the table.
    pub fn read(&self, address: u16, length: u16) -> Option<&[u8]> {
        let (a, n) = (usize::from(address), usize::from(length));
        self.bytes.get(a..a + n)
    }

    /// Checks a host write of `data` at `address`: the items it covers, with their new
    /// values, or the status error number.
    pub fn check_write(&self, address: u16, data: &[u8]) -> Result<Vec<(u16, i64)>, u8> {
        let mut writes = Vec::new();
        let mut offset = 0usize;
        let torque_on = self.get(address::TORQUE_ENABLE) != 0;
        while offset < data.len() {
            let a = address as usize + offset;
            let Some(item) = u16::try_from(a).ok().and_then(item_at) else {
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
            let limit = match address {
                address::GOAL_POSITION if matches!(value_of(address::OPERATING_MODE), 3) => Some((
                    value_of(address::MIN_POSITION_LIMIT),
                    value_of(address::MAX_POSITION_LIMIT),
                )),
                address::GOAL_CURRENT => {
                    let l = value_of(address::CURRENT_LIMIT);
                    Some((-l, l))
                }
                address::GOAL_PWM => {
                    let l = self.get(36);
                    Some((-l, l))
                }
                address::GOAL_VELOCITY => {
                    let l = value_of(address::VELOCITY_LIMIT);
                    Some((-l, l))
                }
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_do_not_overlap_and_fit_the_table() {
        for w in ITEMS.windows(2) {
            assert!(
                w[0].address + u16::from(w[0].size) <= w[1].address,
                "{} overlaps {}",
                w[0].name,
                w[1].name
            );
        }
        let last = ITEMS.last().unwrap();
        assert_eq!(
            usize::from(last.address) + usize::from(last.size),
            TABLE_LEN
        );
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
        assert_eq!(t.read(0, 2), Some(&[0xFC, 0x03][..]));
        let t = ControlTable::new(Model::Xm540W270, 10);
        assert_eq!(t.get(address::MODEL_NUMBER), 1120);
        assert_eq!(t.get(address::CURRENT_LIMIT), 2047);
        assert_eq!(ControlTable::new(Model::Xm540W150, 13).get(0), 1130);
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
    }
}
