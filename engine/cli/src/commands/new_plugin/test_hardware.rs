
fn vtable() -> &'static abi::HardwareVTable {
    // SAFETY: a hardware plugin's vtable is a static `HardwareVTable`.
    unsafe { &*(descriptor().vtable as *const abi::HardwareVTable) }
}

#[test]
fn a_goal_comes_back_as_the_state_through_the_c_table() {
    let vt = vtable();
    let instance = create(vt.create, "joints = [\"a\", \"b\"]").unwrap();
    let info = describe(vt.describe, instance);
    assert_eq!(info["joints"].as_array().unwrap().len(), 2);
    let mut err = String::new();
    // SAFETY: a live instance, valid buffers and sinks throughout.
    unsafe {
        assert_eq!((vt.open)(instance, sink(&mut err)), STATUS_OK, "{err}");
        let goals = [
            abi::JointGoal { position: 0.25, ..Default::default() },
            abi::JointGoal { position: -0.5, ..Default::default() },
        ];
        let status = (vt.write_goals)(instance, goals.as_ptr(), goals.len(), sink(&mut err));
        assert_eq!(status, STATUS_OK, "{err}");
        let mut states = [abi::JointState::default(); 2];
        let mut count = 0;
        let status = (vt.read_states)(instance, states.as_mut_ptr(), 2, &mut count, sink(&mut err));
        assert_eq!(status, STATUS_OK, "{err}");
        assert_eq!(count, 2);
        assert_eq!((states[0].position, states[1].position), (0.25, -0.5));
        assert_eq!((vt.close)(instance, sink(&mut err)), STATUS_OK, "{err}");
        (vt.destroy)(instance);
    }
}
