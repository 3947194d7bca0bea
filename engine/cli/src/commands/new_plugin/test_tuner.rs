
fn vtable() -> &'static abi::TunerVTable {
    // SAFETY: a tuner's vtable is a static `TunerVTable`.
    unsafe { &*(descriptor().vtable as *const abi::TunerVTable) }
}

#[test]
fn gains_through_the_c_table_are_finite_and_not_negative() {
    let vt = vtable();
    let instance = create(vt.create, "").unwrap();
    assert_eq!(describe(vt.describe, instance)["name"], {{crate}}::NAME);
    // A joint like the study's: M(s) = 40 / (s² + 4 s).
    let model = r#"{"joints":[{"joint":"j1","a":40.0,"b":4.0,"c":0.0}]}"#;
    let (mut out, mut err) = (String::new(), String::new());
    // SAFETY: a live instance, a valid string and sinks.
    let status =
        unsafe { (vt.compute_gains)(instance, FfiStr::new(model), sink(&mut out), sink(&mut err)) };
    assert_eq!(status, STATUS_OK, "{err}");
    let gains: servoscore_plugin_sdk::Gains = serde_json::from_str(&out).unwrap();
    assert_eq!(gains.joints.len(), 1);
    let g = &gains.joints[0];
    for value in [g.kp, g.ki, g.kd] {
        assert!(value.is_finite() && value >= 0.0, "{g:?}");
    }
    assert!(g.kp > 0.0, "{g:?}");
    // SAFETY: created above and not used again.
    unsafe { (vt.destroy)(instance) };
}
