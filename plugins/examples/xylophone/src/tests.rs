use super::*;

use std::ffi::c_void;

use servoscore_plugin_sdk::CommandArg;
use servoscore_plugin_sdk::abi::*;
use servoscore_plugin_sdk::guest::{SDK_VERSION, parse_config};

fn note_hz(hz: f64) -> NoteRequest {
    NoteRequest {
        hz,
        midi: hz_to_midi(hz, A4_HZ),
        velocity: 127,
        articulation: Articulation::NORMAL,
    }
}

fn note(midi: f64) -> NoteRequest {
    note_hz(midi_to_hz(midi, A4_HZ))
}

fn mallet(value: ArgValue) -> InstrumentCommand {
    InstrumentCommand {
        name: "mallet".to_string(),
        args: vec![CommandArg {
            key: "hardness".to_string(),
            value,
        }],
    }
}

fn number(value: f64) -> ArgValue {
    ArgValue::Number {
        value,
        unit: String::new(),
    }
}

fn configured(text: &str) -> Result<Xylophone, PluginError> {
    Xylophone::new(parse_config::<XylophoneConfig>(text)?)
}

// ---------------------------------------------------------------- mapping

#[test]
fn defaults_describe_two_octaves_from_c5() {
    let x = Xylophone::default();
    assert_eq!(
        (x.lowest_midi(), x.bars(), x.bar_pitch_mm()),
        (72, 25, 24.0)
    );
    assert_eq!(x.hardness(), 0.5);
    let info = x.describe();
    assert_eq!(info.name, "xylophone");
    assert!((info.min_hz - 523.251).abs() < 0.001, "{}", info.min_hz);
    assert!((info.max_hz - 2093.005).abs() < 0.001, "{}", info.max_hz);
    assert_eq!(info.articulations, ["staccato", "accent"]);
    assert!(
        info.description.contains("25 chromatic bars C5–C7"),
        "{}",
        info.description
    );
    assert!(info.calibration_nominal);
    assert_eq!(info.commands.len(), 1);
    let spec = &info.commands[0];
    assert_eq!(spec.name, "mallet");
    let p = &spec.params[0];
    assert_eq!(
        (p.name.as_str(), p.kind, p.min, p.max),
        ("hardness", ParamKind::Number, 0.0, 1.0)
    );
}

#[test]
fn each_bar_is_one_spacing_further() {
    let x = Xylophone::default();
    for i in 0..25u32 {
        let t = x.press_target(&note(72.0 + f64::from(i))).unwrap();
        assert_eq!(t.position_mm, 24.0 * f64::from(i), "bar {i}");
        assert_eq!(x.pitch_at(t.position_mm), x.bar_hz(i));
    }
    assert_eq!(x.press_target(&note(96.0)).unwrap().position_mm, 576.0);
    assert_eq!(x.bar_hz(25), None);

    let x = configured("lowest = \"g4\"\nbars = 3\nbar_pitch_mm = 30.5").unwrap();
    assert_eq!(x.press_target(&note(67.0)).unwrap().position_mm, 0.0);
    assert_eq!(x.press_target(&note(69.0)).unwrap().position_mm, 61.0);
    assert_eq!(x.pitch_at(61.0), Some(440.0));
}

#[test]
fn pitch_at_is_none_between_bars_and_past_the_ends() {
    let x = Xylophone::default();
    let c5 = x.bar_hz(0).unwrap();
    let c_sharp5 = x.bar_hz(1).unwrap();
    // A bar is 0.8 × 24 = 19.2 mm wide: ±9.6 mm around its centre.
    assert_eq!(x.pitch_at(0.0), Some(c5));
    assert_eq!(x.pitch_at(9.6), Some(c5));
    assert_eq!(x.pitch_at(-9.6), Some(c5));
    assert_eq!(x.pitch_at(9.7), None);
    assert_eq!(x.pitch_at(12.0), None);
    assert_eq!(x.pitch_at(14.3), None);
    assert_eq!(x.pitch_at(14.4), Some(c_sharp5));
    assert_eq!(x.pitch_at(-9.7), None);
    assert_eq!(x.pitch_at(-24.0), None);
    assert_eq!(x.pitch_at(576.0 + 9.6), x.bar_hz(24));
    assert_eq!(x.pitch_at(600.0), None);
    assert_eq!(x.pitch_at(f64::NAN), None);
    assert_eq!(x.pitch_at(f64::INFINITY), None);
}

#[test]
fn pitches_snap_to_the_nearest_bar() {
    let x = Xylophone::default();
    let e5 = x.press_target(&note(76.0)).unwrap();
    for cents in [-49.9, -49.0, -15.0, 0.0, 15.0, 49.0, 49.9] {
        let t = x.press_target(&note(76.0 + cents / 100.0)).unwrap();
        assert_eq!(t.position_mm, e5.position_mm, "E5{cents:+}c");
    }
    // 51 cents above E5 is 49 cents below F5.
    assert_eq!(
        x.press_target(&note(76.51)).unwrap().position_mm,
        5.0 * 24.0
    );
    assert_eq!(
        x.press_target(&note(75.49)).unwrap().position_mm,
        3.0 * 24.0
    );
    assert_eq!(x.nearest_bar(440.0 * 2.0), Some(9)); // A5
    // The bars are tuned to A4 = 440 Hz: 442 Hz tuning is 7.9 cents sharp, still on the bar.
    assert_eq!(x.nearest_bar(442.0 * 2.0), Some(9));
}

#[test]
fn out_of_range_is_more_than_50_cents_from_every_bar() {
    let x = Xylophone::default();
    let (min_hz, max_hz) = (x.bar_hz(0).unwrap(), x.bar_hz(24).unwrap());
    // Half a semitone outside either end is still the end bar.
    assert_eq!(x.press_target(&note(71.5)).unwrap().position_mm, 0.0);
    assert_eq!(x.press_target(&note(96.5)).unwrap().position_mm, 576.0);
    for midi in [71.49, 71.0, 60.0, 96.51, 97.0, 120.0] {
        let request = note(midi);
        match x.press_target(&request) {
            Err(InstrumentError::OutOfRange {
                hz,
                min_hz: lo,
                max_hz: hi,
            }) => {
                assert_eq!(hz, request.hz);
                assert_eq!((lo, hi), (min_hz, max_hz));
            }
            other => panic!("MIDI {midi}: {other:?}"),
        }
    }
    for hz in [f64::NAN, 0.0, -440.0, f64::INFINITY] {
        assert!(
            matches!(
                x.press_target(&note_hz(hz)),
                Err(InstrumentError::OutOfRange { .. })
            ),
            "{hz}"
        );
    }
    let e = x.press_target(&note(71.0)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "493.88 Hz is outside the playable range 523.25–2093.00 Hz"
    );
}

#[test]
fn a_single_bar_plays_only_its_own_pitch() {
    let x = configured("lowest = 69\nbars = 1").unwrap();
    assert_eq!(x.press_target(&note(69.3)).unwrap().position_mm, 0.0);
    assert!(x.press_target(&note(70.0)).is_err());
    let info = x.describe();
    assert_eq!((info.min_hz, info.max_hz), (440.0, 440.0));
}

#[test]
fn mary_fits_an_octave_up() {
    // scores/mary.score spans C4–G4; `--transpose auto` moves it up an octave onto C5–G5.
    let x = Xylophone::default();
    let info = x.describe();
    for midi in [60.0, 62.0, 64.0, 67.0] {
        assert!(x.press_target(&note(midi)).is_err());
        let hz = midi_to_hz(midi + 12.0, A4_HZ);
        assert!(hz >= info.min_hz && hz <= info.max_hz);
        let bar = (midi - 60.0) * 24.0;
        assert_eq!(x.press_target(&note(midi + 12.0)).unwrap().position_mm, bar);
    }
}

// ---------------------------------------------------------------- depth, commands, timing

#[test]
fn depth_follows_velocity_accent_and_mallet() {
    let mut x = Xylophone::default();
    let loud = note(72.0);
    let soft = NoteRequest {
        velocity: 0,
        ..loud
    };
    let mid = NoteRequest {
        velocity: 64,
        ..loud
    };
    assert!((x.press_target(&loud).unwrap().depth_mm - 4.0).abs() < 1e-12);
    assert!((x.press_target(&soft).unwrap().depth_mm - 2.0).abs() < 1e-12);
    let expected = 4.0 * (0.5 + 0.5 * 64.0 / 127.0);
    assert!((x.press_target(&mid).unwrap().depth_mm - expected).abs() < 1e-12);
    let accented = NoteRequest {
        articulation: Articulation::STACCATO.with(Articulation::ACCENT),
        ..loud
    };
    assert!((x.press_target(&accented).unwrap().depth_mm - 5.0).abs() < 1e-12);
    let staccato = NoteRequest {
        articulation: Articulation::STACCATO,
        ..loud
    };
    assert!((x.press_target(&staccato).unwrap().depth_mm - 4.0).abs() < 1e-12);

    x.apply_command(&mallet(number(1.0))).unwrap();
    assert_eq!(x.hardness(), 1.0);
    assert!((x.press_target(&loud).unwrap().depth_mm - 3.0).abs() < 1e-12);
    x.apply_command(&mallet(number(0.0))).unwrap();
    assert!((x.press_target(&loud).unwrap().depth_mm - 5.0).abs() < 1e-12);
    // The mallet changes the depth, never the position.
    assert_eq!(x.press_target(&loud).unwrap().position_mm, 0.0);

    let deep = configured("strike_depth_mm = 8").unwrap();
    assert!((deep.press_target(&loud).unwrap().depth_mm - 8.0).abs() < 1e-12);
}

#[test]
fn bad_commands_are_refused_and_change_nothing() {
    let mut x = Xylophone::default();
    let e = x
        .apply_command(&InstrumentCommand {
            name: "glide".to_string(),
            args: vec![],
        })
        .unwrap_err();
    assert_eq!(
        e,
        InstrumentError::UnknownCommand {
            name: "glide".to_string()
        }
    );
    let cases = [
        (mallet(number(1.5)), "hardness = 1.5 is outside 0–1"),
        (mallet(number(-0.1)), "hardness = -0.1 is outside 0–1"),
        (mallet(number(f64::NAN)), "hardness = NaN is outside 0–1"),
        (
            mallet(ArgValue::Number {
                value: 0.5,
                unit: "%".to_string(),
            }),
            "hardness must be a number 0–1, not 50%",
        ),
        (
            mallet(ArgValue::Word("hard".to_string())),
            "hardness must be a number 0–1, not hard",
        ),
        (
            InstrumentCommand {
                name: "mallet".to_string(),
                args: vec![],
            },
            "needs hardness=… (a number 0–1)",
        ),
        (
            InstrumentCommand {
                name: "mallet".to_string(),
                args: vec![CommandArg {
                    key: "weight".to_string(),
                    value: number(1.0),
                }],
            },
            "unknown parameter `weight`; \\mallet takes only hardness=…",
        ),
    ];
    for (command, message) in cases {
        match x.apply_command(&command).unwrap_err() {
            InstrumentError::BadArgument {
                command: name,
                message: m,
            } => {
                assert_eq!(name, "mallet");
                assert_eq!(m, message);
            }
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(x.hardness(), DEFAULT_HARDNESS);
}

#[test]
fn timing_has_no_glide() {
    let mut x = Xylophone::default();
    let expected = Timing {
        approach_s: 0.03,
        min_lift_s: 0.02,
        legato_glide_s: 0.0,
    };
    assert_eq!(x.timing(), expected);
    x.apply_command(&mallet(number(0.9))).unwrap();
    assert_eq!(x.timing(), expected);
}

// ---------------------------------------------------------------- configuration

#[test]
fn configuration_defaults_and_note_names() {
    assert_eq!(configured("").unwrap(), Xylophone::default());
    let x = configured("lowest = \"f#4\"\nbars = 13\nbar_pitch_mm = 20\nstrike_depth_mm = 2.5\n")
        .unwrap();
    assert_eq!(
        (x.lowest_midi(), x.bars(), x.bar_pitch_mm()),
        (66, 13, 20.0)
    );
    for (text, midi) in [
        ("\"c5\"", 72),
        ("\"C5\"", 72),
        ("72", 72),
        ("\"bb3\"", 58),
        ("\"e♭4\"", 63),
        ("\"b#3\"", 60),
        ("\"c-1\"", 0),
        ("0", 0),
        ("\"g9\"", 127),
    ] {
        let config = parse_config::<XylophoneConfig>(&format!("lowest = {text}")).unwrap();
        assert_eq!(config.lowest, midi, "{text}");
    }
}

#[test]
fn note_numbers() {
    assert_eq!(note_number("c4"), Ok(60));
    assert_eq!(note_number(" A4 "), Ok(69));
    assert_eq!(note_number("cb4"), Ok(59));
    assert_eq!(note_number("f##4"), Ok(67));
    assert_eq!(note_number("a♯0"), Ok(22));
    for bad in ["", "h4", "c", "c+4", "4c", "c 4", "cx4"] {
        assert!(
            note_number(bad).unwrap_err().starts_with("a note name is"),
            "{bad:?}"
        );
    }
    assert_eq!(note_number("c10").unwrap_err(), "octave 10 is outside -1–9");
    assert_eq!(note_number("g#9").unwrap_err(), "MIDI 128 is outside 0–127");
    assert_eq!(note_number("cb-1").unwrap_err(), "MIDI -1 is outside 0–127");
}

#[test]
fn configuration_errors_name_the_key() {
    for (text, message) in [
        (
            "colour = \"red\"",
            "configuration: unknown field `colour`, expected one of `lowest`, `bars`, \
             `bar_pitch_mm`, `strike_depth_mm`",
        ),
        (
            "bars = \"many\"",
            "configuration: bars: invalid type: string \"many\", expected u32",
        ),
        (
            "bars = -3",
            "configuration: bars: invalid value: integer `-3`, expected u32",
        ),
        (
            "bar_pitch_mm = \"24mm\"",
            "configuration: bar_pitch_mm: invalid type: string \"24mm\", expected f64",
        ),
        (
            "strike_depth_mm = true",
            "configuration: strike_depth_mm: invalid type: boolean `true`, expected f64",
        ),
        (
            "lowest = \"h5\"",
            "configuration: lowest: \"h5\": a note name is a letter a–g, optional # or b, and \
             an octave, like \"c5\" or \"f#4\"",
        ),
        (
            "lowest = 200",
            "configuration: lowest: MIDI 200 is outside 0–127",
        ),
        (
            "lowest = \"c10\"",
            "configuration: lowest: \"c10\": octave 10 is outside -1–9",
        ),
        (
            "lowest = 72.5",
            "configuration: lowest: 72.5 is not a whole MIDI number 0–127 (or write a note \
             name like \"c5\")",
        ),
        (
            "lowest = true",
            "configuration: lowest: invalid type: boolean `true`, expected a note name like \
             \"c5\" or a MIDI number 0–127",
        ),
        (
            "bars = 0",
            "configuration: bars = 0: a xylophone needs at least one bar",
        ),
        (
            "lowest = \"c7\"\nbars = 40",
            "configuration: bars = 40: from lowest = C7 the highest bar would be MIDI 135, \
             above MIDI 127 (G9)",
        ),
        (
            "bar_pitch_mm = 0",
            "configuration: bar_pitch_mm = 0: must be a positive spacing in mm",
        ),
        (
            "bar_pitch_mm = -24.0",
            "configuration: bar_pitch_mm = -24: must be a positive spacing in mm",
        ),
        (
            "bar_pitch_mm = nan",
            "configuration: bar_pitch_mm = NaN: must be a positive spacing in mm",
        ),
        (
            "strike_depth_mm = 0",
            "configuration: strike_depth_mm = 0: must be more than 0 and at most 20 mm",
        ),
        (
            "strike_depth_mm = 25",
            "configuration: strike_depth_mm = 25: must be more than 0 and at most 20 mm",
        ),
    ] {
        assert_eq!(configured(text).unwrap_err().0, message, "{text}");
    }
}

#[test]
fn the_rig_file_configures_this_plugin() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../rigs/xylophone.toml");
    let text = std::fs::read_to_string(path).expect("rigs/xylophone.toml");
    let rig: toml::Table = toml::from_str(&text).expect("the rig file is TOML");
    let instrument = rig["instrument"].as_table().expect("an [instrument] table");
    // By name: the library is found in the plugin search path (beside the binary after a
    // plain `cargo build` or `cargo build --release`).
    assert_eq!(instrument["plugin"].as_str(), Some(NAME));
    assert!(
        instrument.get("path").is_none(),
        "path and plugin exclude each other"
    );
    // The engine passes the [instrument.config] table as TOML text, as here.
    let config = toml::to_string(
        instrument["config"]
            .as_table()
            .expect("[instrument.config]"),
    )
    .unwrap();
    let x = configured(&config).unwrap();
    // An octave below the default, so that Mary (C4–G4) plays without --transpose.
    assert_eq!(
        x,
        configured("lowest = 60").unwrap(),
        "the rig is the defaults but for lowest = c4"
    );
    for midi in [60.0, 67.0] {
        assert!(x.press_target(&note(midi)).is_ok(), "MIDI {midi}");
    }
}

#[test]
fn is_send() {
    fn send<T: Send>(_: &T) {}
    send(&Xylophone::default());
    let boxed: Box<dyn Instrument> = Box::new(Xylophone::default());
    assert_eq!(boxed.describe().name, "xylophone");
}

// ---------------------------------------------------------------- through the C ABI

unsafe extern "C" fn append(ctx: *mut c_void, text: FfiStr) {
    // SAFETY: the tests pass a `String` as the context and a valid string.
    unsafe { (*(ctx as *mut String)).push_str(text.as_str().unwrap()) }
}

fn sink(buffer: &mut String) -> StrSink {
    StrSink {
        ctx: buffer as *mut String as *mut c_void,
        write: append,
    }
}

/// The descriptor and vtable this library exports, as the engine finds them.
fn exported() -> (&'static PluginDescriptor, &'static InstrumentVTable) {
    let descriptor = servoscore_plugin_entry();
    assert!(!descriptor.is_null());
    // SAFETY: the entry point returns a pointer to a static descriptor.
    let descriptor = unsafe { &*descriptor };
    assert_eq!(descriptor.kind, KIND_INSTRUMENT);
    // SAFETY: an instrument descriptor's vtable is a static `InstrumentVTable`.
    let vtable = unsafe { &*(descriptor.vtable as *const InstrumentVTable) };
    (descriptor, vtable)
}

/// An instance behind the ABI, destroyed on drop.
struct Instance(
    &'static InstrumentVTable,
    servoscore_plugin_sdk::abi::Instance,
);

impl Instance {
    fn create(config: &str) -> Result<Instance, (Status, String)> {
        let (_, vt) = exported();
        let mut err = String::new();
        let mut instance: servoscore_plugin_sdk::abi::Instance = std::ptr::null_mut();
        // SAFETY: a valid config string, out pointer and sink.
        let status = unsafe { (vt.create)(FfiStr::new(config), &mut instance, sink(&mut err)) };
        if status == STATUS_OK {
            assert!(!instance.is_null());
            Ok(Instance(vt, instance))
        } else {
            Err((status, err))
        }
    }

    fn describe(&self) -> String {
        let (mut out, mut err) = (String::new(), String::new());
        // SAFETY: a live instance and valid sinks.
        let status = unsafe { (self.0.describe)(self.1, sink(&mut out), sink(&mut err)) };
        assert_eq!(status, STATUS_OK, "{err}");
        out
    }

    fn press_target(&self, note: &NoteRequest) -> Result<PressTargetC, (Status, String)> {
        let request = NoteRequestC {
            hz: note.hz,
            midi: note.midi,
            velocity: u32::from(note.velocity),
            articulation: note.articulation.0,
        };
        let (mut out, mut err) = (PressTargetC::default(), String::new());
        // SAFETY: a live instance and valid pointers.
        let status = unsafe { (self.0.press_target)(self.1, &request, &mut out, sink(&mut err)) };
        if status == STATUS_OK {
            Ok(out)
        } else {
            Err((status, err))
        }
    }

    fn pitch_at(&self, position_mm: f64) -> Option<f64> {
        let (mut hz, mut found, mut err) = (f64::NAN, 7u32, String::new());
        // SAFETY: a live instance and valid pointers.
        let status =
            unsafe { (self.0.pitch_at)(self.1, position_mm, &mut hz, &mut found, sink(&mut err)) };
        assert_eq!(status, STATUS_OK, "{err}");
        assert!(found <= 1);
        (found == 1).then_some(hz)
    }

    fn timing(&self) -> TimingC {
        let (mut out, mut err) = (TimingC::default(), String::new());
        // SAFETY: a live instance and valid pointers.
        let status = unsafe { (self.0.timing)(self.1, &mut out, sink(&mut err)) };
        assert_eq!(status, STATUS_OK, "{err}");
        out
    }

    fn apply_command(&self, command: &InstrumentCommand) -> Result<(), (Status, String)> {
        let json = serde_json::to_string(command).unwrap();
        let mut err = String::new();
        // SAFETY: a live instance, a valid string and sink.
        let status = unsafe { (self.0.apply_command)(self.1, FfiStr::new(&json), sink(&mut err)) };
        if status == STATUS_OK {
            Ok(())
        } else {
            Err((status, err))
        }
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        // SAFETY: the instance came from this vtable's `create` and is not used again.
        unsafe { (self.0.destroy)(self.1) }
    }
}

#[test]
fn the_exported_descriptor() {
    let (d, vt) = exported();
    assert_eq!(d.abi_version, ABI_VERSION);
    assert_eq!(d.struct_size as usize, size_of::<PluginDescriptor>());
    assert_eq!(d.panic_unwind, 1, "built with panic = \"unwind\"");
    assert_eq!(vt.struct_size as usize, size_of::<InstrumentVTable>());
    // SAFETY: the descriptor's strings are 'static.
    unsafe {
        assert_eq!(d.name.as_str().unwrap(), "xylophone");
        assert_eq!(
            d.plugin_version.as_str().unwrap(),
            env!("CARGO_PKG_VERSION")
        );
        assert_eq!(d.sdk_version.as_str().unwrap(), SDK_VERSION);
    }
    // The entry point always returns the same static descriptor.
    assert!(std::ptr::eq(servoscore_plugin_entry(), d));
}

/// Compares one press target from the vtable with the trait's.
fn same_press(
    through_abi: Result<PressTargetC, (Status, String)>,
    direct: Result<PressTarget, InstrumentError>,
    what: &str,
) {
    match (through_abi, direct) {
        (Ok(a), Ok(d)) => {
            assert_eq!(
                (a.position_mm, a.depth_mm),
                (d.position_mm, d.depth_mm),
                "{what}"
            );
        }
        (Err((status, message)), Err(e)) => {
            let expected = match e {
                InstrumentError::OutOfRange { .. } => STATUS_OUT_OF_RANGE,
                _ => STATUS_ERROR,
            };
            assert_eq!(status, expected, "{what}");
            assert_eq!(message, e.to_string(), "{what}");
        }
        (a, d) => panic!("{what}: through the ABI {a:?}, directly {d:?}"),
    }
}

#[test]
fn the_vtable_gives_the_same_answers_as_the_trait() {
    let config = "lowest = \"a4\"\nbars = 30\nbar_pitch_mm = 22.5\nstrike_depth_mm = 3";
    let mut direct = configured(config).unwrap();
    let abi = Instance::create(config).unwrap();

    assert_eq!(
        abi.describe(),
        serde_json::to_string(&direct.describe()).unwrap()
    );
    let info: InstrumentInfo = serde_json::from_str(&abi.describe()).unwrap();
    assert_eq!(info.name, "xylophone");

    let t = abi.timing();
    let d = direct.timing();
    assert_eq!(
        (t.approach_s, t.min_lift_s, t.legato_glide_s),
        (d.approach_s, d.min_lift_s, d.legato_glide_s)
    );

    let sweep = |abi: &Instance, direct: &Xylophone, label: &str| {
        for tenth in 600..=1050 {
            let midi = f64::from(tenth) / 10.0;
            for velocity in [0, 1, 64, 127] {
                for articulation in [
                    Articulation::NORMAL,
                    Articulation::ACCENT,
                    Articulation::STACCATO.with(Articulation::ACCENT),
                    Articulation::LEGATO,
                ] {
                    let request = NoteRequest {
                        velocity,
                        articulation,
                        ..note(midi)
                    };
                    same_press(
                        abi.press_target(&request),
                        direct.press_target(&request),
                        &format!("{label}: MIDI {midi}, velocity {velocity}, {articulation}"),
                    );
                }
            }
        }
        for quarter_mm in -40..=(4 * 700) {
            let x = f64::from(quarter_mm) / 4.0;
            assert_eq!(abi.pitch_at(x), direct.pitch_at(x), "{label}: {x} mm");
        }
    };
    sweep(&abi, &direct, "default mallet");

    // Commands reach the instance and change its answers the same way.
    let command = mallet(number(0.9));
    abi.apply_command(&command).unwrap();
    direct.apply_command(&command).unwrap();
    sweep(&abi, &direct, "hardness 0.9");
    assert_ne!(
        abi.press_target(&note(69.0)).unwrap().depth_mm,
        configured(config)
            .unwrap()
            .press_target(&note(69.0))
            .unwrap()
            .depth_mm
    );

    for command in [
        mallet(number(2.0)),
        InstrumentCommand {
            name: "depth".to_string(),
            args: vec![],
        },
    ] {
        let (status, message) = abi.apply_command(&command).unwrap_err();
        assert_eq!(status, STATUS_ERROR);
        assert_eq!(
            message,
            direct.apply_command(&command).unwrap_err().to_string()
        );
    }
    // A refused command changed nothing on either side.
    sweep(&abi, &direct, "after refused commands");
}

#[test]
fn configuration_through_the_vtable() {
    let abi = Instance::create("").unwrap();
    assert_eq!(
        abi.describe(),
        serde_json::to_string(&Xylophone::default().describe()).unwrap()
    );
    for text in [
        "colour = \"red\"",
        "bars = 0",
        "lowest = \"h5\"",
        "bar_pitch_mm = \"24mm\"",
    ] {
        let Err((status, message)) = Instance::create(text) else {
            panic!("{text} was accepted");
        };
        assert_eq!(status, STATUS_ERROR, "{text}");
        assert_eq!(message, configured(text).unwrap_err().0, "{text}");
    }
    let Err((_, message)) = Instance::create("colour = \"red\"") else {
        unreachable!()
    };
    assert!(message.contains("unknown field `colour`"), "{message}");
}
