
fn vtable() -> &'static abi::InstrumentVTable {
    // SAFETY: an instrument's vtable is a static `InstrumentVTable`.
    unsafe { &*(descriptor().vtable as *const abi::InstrumentVTable) }
}

#[test]
fn mary_s_notes_map_to_rising_positions_through_the_c_table() {
    let vt = vtable();
    let instance = create(vt.create, "").unwrap();
    assert_eq!(describe(vt.describe, instance)["name"], {{crate}}::NAME);
    let mut last = f64::NEG_INFINITY;
    // C4 D4 E4 G4: the notes of scores/mary.score.
    for midi in [60.0, 62.0, 64.0, 67.0] {
        let note = abi::NoteRequestC {
            hz: servoscore_plugin_sdk::pitch::midi_to_hz(midi, 440.0),
            midi,
            velocity: 80,
            articulation: 0,
        };
        let (mut out, mut err) = (abi::PressTargetC::default(), String::new());
        // SAFETY: a live instance and valid pointers.
        let status = unsafe { (vt.press_target)(instance, &note, &mut out, sink(&mut err)) };
        assert_eq!(status, STATUS_OK, "MIDI {midi}: {err}");
        assert!(out.position_mm > last && out.depth_mm > 0.0, "MIDI {midi}: {out:?}");
        last = out.position_mm;
    }
    // SAFETY: created above and not used again.
    unsafe { (vt.destroy)(instance) };
}
