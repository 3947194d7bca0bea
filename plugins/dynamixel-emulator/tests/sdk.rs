//! The emulator as a Protocol 2.0 program sees it, over its real pseudo-terminal with the
//! `dynamixel2` crate (the official SDK's calls, one by one): the findings of issue 15 ("The
//! emulator, against the official SDK") — broadcast Factory Reset, the factory values of each
//! model, the XM540's external ports, indirect addressing, and the error a Goal Current beyond
//! the Current Limit gets.

use std::path::{Path, PathBuf};

use dynamixel2::instructions::FactoryResetKind;
use dynamixel2::{Bus, ReadError, TransferError};
use servoscore_dynamixel_emulator::{Emulator, options_for_rig};

fn rigs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../rigs")
}

/// An emulator of the Sciurus17 rig (ids 10, 11 XM540-W270; 13 XM540-W150; 12, 14–16
/// XM430-W350), its bus file in `dir`. In lock-step: these tests drive the control table, not
/// time, and an emulator with no physics thread of its own answers promptly on a busy machine.
fn emulator(dir: &Path) -> Emulator {
    let rig = std::fs::read_to_string(rigs().join("sciurus17-dynamixel.toml")).unwrap();
    let table: toml::Table = toml::from_str(&rig).unwrap();
    let config = toml::to_string(&table["hardware"]["config"]).unwrap();
    let sim = std::fs::read_to_string(rigs().join("sim.toml")).unwrap();
    let mut options = options_for_rig(&config, &rigs(), &sim, dir.join("bus.toml")).unwrap();
    options.lock_step = true;
    Emulator::start(options).unwrap()
}

type SdkBus = Bus<Vec<u8>, Vec<u8>>;

fn open(emulator: &Emulator) -> SdkBus {
    Bus::open(emulator.port(), 3_000_000).unwrap()
}

/// The error number of a status packet that refused the instruction.
fn refused<T: std::fmt::Debug>(result: Result<T, TransferError>) -> u8 {
    match result {
        Err(TransferError::ReadError(ReadError::MotorError(e))) => e.error_number(),
        other => panic!("expected a status with an error number, got {other:?}"),
    }
}

const DATA_RANGE: u8 = 4;
const DATA_LENGTH: u8 = 5;
const DATA_LIMIT: u8 = 6;
const ACCESS: u8 = 7;

fn ids(bus: &mut SdkBus) -> Vec<u8> {
    bus.scan()
        .unwrap()
        .into_iter()
        .map(|r| r.unwrap().motor_id)
        .collect()
}

/// Protocol 2.0, Factory Reset: "In case of when Packet ID is a Broadcast ID 0xFE and Option is
/// Reset All 0xFF, Factory Reset Instruction(0x06) will NOT be activated. This feature is
/// applied from … X-series FW42 or above." Options 0x01 and 0x02 are carried out by every
/// servo, each keeping its id.
#[test]
fn a_broadcast_factory_reset_of_everything_is_not_carried_out() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulator(dir.path());
    let mut bus = open(&emulator);
    let firmware = bus.ping(10).unwrap().data.firmware;
    assert!(
        firmware >= 42,
        "firmware {firmware}: the rule is from v42 on"
    );
    let all = vec![10, 11, 12, 13, 14, 15, 16];
    assert_eq!(ids(&mut bus), all);
    for &id in &all {
        bus.write_u8(id, 9, 0).unwrap(); // Return Delay Time 0
    }
    bus.broadcast_factory_reset(FactoryResetKind::ResetAll)
        .unwrap();
    assert_eq!(ids(&mut bus), all, "no servo became id 1");
    for &id in &all {
        assert_eq!(
            bus.read_u8(id, 9).unwrap().data,
            0,
            "servo {id} was not reset"
        );
    }
    // Reset all except the id: every servo back to the factory values, its id kept.
    bus.broadcast_factory_reset(FactoryResetKind::KeepId)
        .unwrap();
    assert_eq!(ids(&mut bus), all);
    for &id in &all {
        assert_eq!(bus.read_u8(id, 9).unwrap().data, 250, "servo {id}");
    }
    // … and except the id and the baud rate.
    for &id in &all {
        bus.write_u8(id, 9, 0).unwrap();
        bus.write_u8(id, 8, 3).unwrap(); // stored; the pty has no wire rate
    }
    bus.broadcast_factory_reset(FactoryResetKind::KeepIdAndBaudRate)
        .unwrap();
    assert_eq!(ids(&mut bus), all);
    for &id in &all {
        assert_eq!(bus.read_u8(id, 9).unwrap().data, 250, "servo {id}");
        assert_eq!(
            bus.read_u8(id, 8).unwrap().data,
            3,
            "servo {id} kept its baud rate"
        );
    }
    // Addressed to one servo, Reset All is carried out: it becomes id 1.
    bus.factory_reset(16, FactoryResetKind::ResetAll).unwrap();
    assert_eq!(ids(&mut bus), vec![1, 10, 11, 12, 13, 14, 15]);
    assert_eq!(
        bus.read_u8(1, 8).unwrap().data,
        1,
        "baud rate back to 57600"
    );
}

/// The factory values of every model read back over the bus, as the current e-Manual pages'
/// control tables give them (ROBOTIS-GIT/emanual docs/en/dxl/x/xm540-w270.md, xm540-w150.md,
/// xm430-w350.md, the tables with Default Value / Range / Unit columns).
#[test]
fn every_model_s_factory_values_read_back_as_the_e_manual_gives_them() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulator(dir.path());
    let mut bus = open(&emulator);
    // id, model number, Current Limit (38), Velocity Limit (44).
    for (id, model, current_limit, velocity_limit) in [
        (10, 1120, 2047, 128), // XM540-W270
        (13, 1130, 2047, 230), // XM540-W150
        (12, 1020, 1193, 200), // XM430-W350
    ] {
        let u8_at = |bus: &mut SdkBus, a| bus.read_u8(id, a).unwrap().data;
        let u16_at = |bus: &mut SdkBus, a| bus.read_u16(id, a).unwrap().data;
        let u32_at = |bus: &mut SdkBus, a| bus.read_u32(id, a).unwrap().data;
        assert_eq!(u16_at(&mut bus, 0), model);
        assert_eq!(
            u16_at(&mut bus, 38),
            current_limit,
            "servo {id}: Current Limit"
        );
        assert_eq!(
            u32_at(&mut bus, 44),
            velocity_limit,
            "servo {id}: Velocity Limit"
        );
        let eeprom_u8 = [
            (7, id, "ID"),
            (8, 1, "Baud Rate"),
            (9, 250, "Return Delay Time"),
            (10, 0, "Drive Mode"),
            (11, 3, "Operating Mode"),
            (12, 255, "Secondary ID"),
            (13, 2, "Protocol Type"),
            (31, 80, "Temperature Limit"),
            (63, 52, "Shutdown"),
        ];
        for (a, value, name) in eeprom_u8 {
            assert_eq!(u8_at(&mut bus, a), value, "servo {id}: {name} ({a})");
        }
        for (a, value, name) in [
            (32, 160, "Max Voltage Limit"),
            (34, 95, "Min Voltage Limit"),
            (36, 885, "PWM Limit"),
            (76, 1920, "Velocity I Gain"),
            (78, 100, "Velocity P Gain"),
            (80, 0, "Position D Gain"),
            (82, 0, "Position I Gain"),
            (84, 800, "Position P Gain"),
            (88, 0, "Feedforward 2nd Gain"),
            (90, 0, "Feedforward 1st Gain"),
        ] {
            assert_eq!(u16_at(&mut bus, a), value, "servo {id}: {name} ({a})");
        }
        for (a, value, name) in [
            (20, 0, "Homing Offset"),
            (24, 10, "Moving Threshold"),
            (48, 4095, "Max Position Limit"),
            (52, 0, "Min Position Limit"),
            (108, 0, "Profile Acceleration"),
            (112, 0, "Profile Velocity"),
        ] {
            assert_eq!(u32_at(&mut bus, a), value, "servo {id}: {name} ({a})");
        }
        for (a, value, name) in [
            (64, 0, "Torque Enable"),
            (65, 0, "LED"),
            (68, 2, "Status Return Level"),
            (69, 0, "Registered Instruction"),
            (70, 0, "Hardware Error Status"),
            (98, 0, "Bus Watchdog"),
        ] {
            assert_eq!(u8_at(&mut bus, a), value, "servo {id}: {name} ({a})");
        }
    }
}

/// XM540: External Port Mode 1–3 (56–58, EEPROM, 0 AI / 1 DO_PP / 2 DI_PU / 3 DI_PD, factory
/// 3) and External Port Data 1–3 (152, 154, 156): an input reads its pin (unconnected: 0 pulled
/// down, 1 pulled up, 0 V analogue), an output takes 0 or 1. The XM430 has no external port.
#[test]
fn the_xm540_s_external_ports_work_and_the_xm430_has_none() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulator(dir.path());
    let mut bus = open(&emulator);
    for id in [10, 11, 13] {
        let modes = bus.read(id, 56, 3).unwrap().data;
        assert_eq!(modes, vec![3, 3, 3], "servo {id}: DI_PD by default");
        for a in [152, 154, 156] {
            assert_eq!(
                bus.read_u16(id, a).unwrap().data,
                0,
                "servo {id}: pulled down"
            );
        }
    }
    let id = 10;
    // An input port's data is read only.
    assert_eq!(refused(bus.write_u16(id, 152, 1)), ACCESS);
    // Pull-up: the floating pin reads 1.
    bus.write_u8(id, 56, 2).unwrap();
    assert_eq!(bus.read_u16(id, 152).unwrap().data, 1);
    // Digital output: 0 or 1, read back.
    bus.write_u8(id, 57, 1).unwrap();
    assert_eq!(bus.read_u16(id, 154).unwrap().data, 0);
    bus.write_u16(id, 154, 1).unwrap();
    assert_eq!(bus.read_u16(id, 154).unwrap().data, 1);
    assert_eq!(refused(bus.write_u16(id, 154, 2)), DATA_RANGE);
    assert_eq!(refused(bus.write(id, 154, &[1])), DATA_LENGTH);
    // Analogue input: 12 bits of an unconnected pin, 0.
    bus.write_u8(id, 58, 0).unwrap();
    assert_eq!(bus.read_u16(id, 156).unwrap().data, 0);
    assert_eq!(refused(bus.write_u8(id, 58, 4)), DATA_RANGE);
    assert_eq!(bus.read(id, 56, 3).unwrap().data, vec![2, 1, 0]);
    // The modes are EEPROM: written only with the torque off.
    bus.write_u8(id, 64, 1).unwrap();
    assert_eq!(refused(bus.write_u8(id, 56, 3)), ACCESS);
    // The output still takes writes with the torque on (RAM).
    bus.write_u16(id, 154, 0).unwrap();
    bus.write_u8(id, 64, 0).unwrap();
    // No fourth port on the X540.
    assert_eq!(refused(bus.write_u8(id, 59, 3)), ACCESS);
    // XM430-W350: no external port items.
    for a in [56, 57, 58] {
        assert_eq!(refused(bus.write_u8(12, a, 3)), ACCESS, "XM430 address {a}");
    }
    assert_eq!(refused(bus.write_u16(12, 152, 0)), ACCESS);
}

/// Indirect Address 1–56 (168–222, 578–632; factory 224–251, 634–661: each its own Indirect
/// Data) and Indirect Data 1–56 (224–251, 634–661): a data byte is the byte at its indirect
/// address, with that item's size, range and access. RT's Sciurus17 driver maps its 12-byte
/// read this way (rt-net/sciurus17_ros `dxlport_control.cpp` `setup_indirect`): Indirect
/// Address 1 left at 224 (a byte of plain storage, where it writes the servo's id), then
/// Present Current, Velocity and Position (126–135) and Present Temperature (146).
#[test]
fn indirect_addresses_map_their_data_onto_the_items() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulator(dir.path());
    let mut bus = open(&emulator);
    let id = 12;
    for (a, value) in [(168, 224), (170, 225), (222, 251), (578, 634), (632, 661)] {
        assert_eq!(
            bus.read_u16(id, a).unwrap().data,
            value,
            "Indirect Address at {a}"
        );
    }
    assert_eq!(bus.read(id, 224, 28).unwrap().data, vec![0; 28]);
    assert_eq!(bus.read(id, 634, 28).unwrap().data, vec![0; 28]);
    // RT's layout, written one Indirect Address at a time as RT's driver does.
    let ids = [10u8, 11, 12, 13, 14, 15, 16];
    let setup = [
        224u16, 126, 127, 128, 129, 130, 131, 132, 133, 134, 135, 146,
    ];
    for &id in &ids {
        bus.write_u8(id, 224, id).unwrap();
        for (k, &target) in setup.iter().enumerate() {
            bus.write_u16(id, 168 + 2 * k as u16, target).unwrap();
        }
    }
    // RT's read: the id, then what the servo measures now.
    let indirect = bus.sync_read(&ids, 224, 12).unwrap();
    let temperatures = bus.sync_read(&ids, 146, 1).unwrap();
    for (k, r) in indirect.iter().enumerate() {
        assert_eq!((r.motor_id, r.data[0]), (ids[k], ids[k]), "the stored id");
        assert_eq!(r.data[11], temperatures[k].data[0]);
    }
    // The same bytes as the items themselves, in one read of 126–235 (one instant).
    for r in bus.sync_read(&ids, 126, 110).unwrap() {
        let (direct, indirect) = (&r.data[..], &r.data[224 - 126..]);
        assert_eq!(indirect[1..11], direct[..10], "servo {}", r.motor_id);
        assert_eq!(indirect[11], direct[146 - 126], "servo {}", r.motor_id);
    }
    // Writes go to the mapped item: LED (65) through Indirect Data 13 (236).
    bus.write_u16(id, 168 + 2 * 12, 65).unwrap();
    bus.write_u8(id, 236, 1).unwrap();
    assert_eq!(bus.read_u8(id, 65).unwrap().data, 1);
    assert_eq!(bus.read_u8(id, 236).unwrap().data, 1);
    // Goal Position (116–119, 4 bytes) through Indirect Data 29–32 (634–637), as one item.
    for k in 0..4 {
        bus.write_u16(id, 578 + 2 * k, 116 + k).unwrap();
    }
    bus.write_u32(id, 634, 1500).unwrap();
    assert_eq!(bus.read_u32(id, 116).unwrap().data, 1500);
    assert_eq!(bus.read_u32(id, 634).unwrap().data, 1500);
    // Half of it is half an item; beyond the position limits is refused as it is directly.
    assert_eq!(refused(bus.write_u16(id, 634, 1000)), DATA_LENGTH);
    bus.write_u32(id, 48, 3000).unwrap();
    assert_eq!(refused(bus.write_u32(id, 634, 3001)), DATA_LIMIT);
    // A read-only item stays read only (Present Position through Indirect Data 8–11).
    assert_eq!(refused(bus.write(id, 231, &[0, 0, 0, 0])), ACCESS);
    // EEPROM cannot be mapped: Indirect Address takes 64–661.
    assert_eq!(refused(bus.write_u16(id, 168, 11)), DATA_RANGE);
    assert_eq!(refused(bus.write_u16(id, 168, 662)), DATA_RANGE);
    assert_eq!(bus.read_u16(id, 168).unwrap().data, 224);
    // A Factory Reset brings the factory mapping back.
    bus.factory_reset(id, FactoryResetKind::KeepIdAndBaudRate)
        .unwrap();
    assert_eq!(bus.read_u16(id, 168 + 2 * 12).unwrap().data, 236);
    assert_eq!(bus.read_u16(id, 578).unwrap().data, 634);
}

/// Goal Current (102) takes −Current Limit(38) … Current Limit(38): beyond it is outside "the
/// Limit value", Data Limit Error (0x06), not outside the item's own minimum/maximum (Data
/// Range Error, 0x04) — Protocol 2.0's error table. The same on every model, whatever the
/// value.
#[test]
fn goal_current_beyond_the_current_limit_is_a_data_limit_error_on_every_model() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulator(dir.path());
    let mut bus = open(&emulator);
    for (id, limit) in [(10u8, 2047i16), (13, 2047), (12, 1193)] {
        bus.write_u16(id, 102, limit as u16).unwrap();
        bus.write_u16(id, 102, (-limit) as u16).unwrap();
        for value in [limit + 1, -limit - 1, 2048, 5000, i16::MAX, i16::MIN] {
            assert_eq!(
                refused(bus.write_u16(id, 102, value as u16)),
                DATA_LIMIT,
                "servo {id}: Goal Current {value}"
            );
        }
        // A lower Current Limit lowers the bound.
        bus.write_u16(id, 38, 500).unwrap();
        assert_eq!(refused(bus.write_u16(id, 102, 501)), DATA_LIMIT);
        // Goal Velocity and Goal PWM, bounded by Velocity Limit and PWM Limit, alike.
        assert_eq!(refused(bus.write_u32(id, 104, 1024)), DATA_LIMIT);
        assert_eq!(refused(bus.write_u16(id, 100, 886)), DATA_LIMIT);
        // The Current Limit itself beyond the model's largest: its own range.
        assert_eq!(refused(bus.write_u16(id, 38, limit as u16 + 1)), DATA_RANGE);
    }
}
