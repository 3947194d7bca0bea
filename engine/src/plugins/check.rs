//! `servoscore plugins check`: what a plugin says it is, and a short conformance pass for its
//! kind, each failure named. The pass drives the plugin through the same traits the engine
//! uses (for a library, through its C ABI), so what it finds is what a run would meet:
//!
//! * an **instrument** is created from the configuration (and with each declared key's default),
//!   maps every semitone of its range — and its two ends — to a finite press, monotonically
//!   along the instrument, gives finite, non-negative timing, and accepts every command it
//!   declares with arguments inside the declared ranges;
//! * a **tuner** returns finite, non-negative gains for every joint of the study's models (the
//!   built-in rig's arm with the published A, B, C: what `play` gives a tuner before
//!   identification);
//! * a **hardware** plugin describes joints with finite limits, opens, reports a state per joint
//!   inside them, accepts position goals where each joint already is (so that a real arm does
//!   not move) for a few cycles, and closes.
//!
//! A failed check does not stop the others: an instance that panicked is poisoned, so each
//! check starts from a fresh one.

use servoscore_plugin_sdk::abi::GOAL_POSITION;
use servoscore_plugin_sdk::pitch::{hz_to_midi, midi_to_hz, note_name};
use servoscore_plugin_sdk::{
    ArgValue, Articulation, CommandArg, CommandSpec, ConfigKey, InstrumentCommand, JointGoal,
    JointState, NoteRequest, ParamKind,
};

use super::{PluginError, PluginKind, PluginMeta, PluginSource};

/// One check and how it went.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckResult {
    /// What was checked, in words.
    pub name: String,
    /// `None` when it passed; else what went wrong.
    pub failure: Option<String>,
}

/// What a plugin is, and how its checks went.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    pub meta: PluginMeta,
    /// The configuration keys it declares; `None` when it declares none.
    pub config_keys: Option<Vec<ConfigKey>>,
    pub checks: Vec<CheckResult>,
}

impl CheckReport {
    /// Whether every check passed.
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.failure.is_none())
    }

    /// The failed checks.
    pub fn failures(&self) -> impl Iterator<Item = &CheckResult> {
        self.checks.iter().filter(|c| c.failure.is_some())
    }
}

/// The checks of the plugin at `source` of `kind` with its configuration (TOML text). `Err`
/// when it cannot even be loaded (the library is not a usable plugin).
pub fn check(
    meta: PluginMeta,
    source: &PluginSource,
    config_toml: &str,
) -> Result<CheckReport, PluginError> {
    let config_keys = super::config_schema(meta.kind, source)?;
    let mut checks = Vec::new();
    let mut record = |name: String, outcome: Result<(), String>| {
        checks.push(CheckResult {
            name,
            failure: outcome.err(),
        })
    };
    let kind = meta.kind;
    let config = prepared_config(kind, config_toml);
    let created = create(kind, source, &config);
    let created_ok = created.is_ok();
    record(
        "starts with the configuration".into(),
        created.map_err(|e| e.to_string()),
    );
    for key in config_keys.iter().flatten() {
        if let Some(outcome) = default_accepted(kind, source, &config, key) {
            record(
                format!("accepts its declared key `{}` at its default", key.name),
                outcome,
            );
        }
    }
    if created_ok {
        match kind {
            PluginKind::Instrument => instrument_checks(source, &config, &mut record),
            PluginKind::Tuner => tuner_checks(source, &config, &mut record),
            PluginKind::Hardware => hardware_checks(source, &config, &mut record),
        }
    }
    Ok(CheckReport {
        meta,
        config_keys,
        checks,
    })
}

/// The configuration as the engine would pass it: a hardware plugin also gets the rig's robot
/// (here the built-in rig's) under `robot`, unless the configuration sets it.
fn prepared_config(kind: PluginKind, config_toml: &str) -> String {
    if kind != PluginKind::Hardware {
        return config_toml.to_string();
    }
    let mut table: toml::Table = toml::from_str(config_toml).unwrap_or_default();
    if !table.contains_key(servoscore_plugin_sdk::ROBOT_CONFIG_KEY)
        && let Ok(robot) = toml::Value::try_from(&crate::rig::Rig::builtin().robot)
    {
        table.insert(servoscore_plugin_sdk::ROBOT_CONFIG_KEY.into(), robot);
    }
    toml::to_string(&table).unwrap_or_default()
}

fn create(kind: PluginKind, source: &PluginSource, config: &str) -> Result<(), PluginError> {
    match kind {
        PluginKind::Instrument => super::instrument(source, config).map(drop),
        PluginKind::Tuner => super::tuner(source, config).map(drop),
        PluginKind::Hardware => super::hardware(source, config).map(drop),
    }
}

/// Creating the plugin with `key` set to its declared default, unless the configuration sets
/// the key already or it declares no default (`None`: nothing to check).
fn default_accepted(
    kind: PluginKind,
    source: &PluginSource,
    config: &str,
    key: &ConfigKey,
) -> Option<Result<(), String>> {
    let default = key.default.as_deref()?;
    let mut table: toml::Table = toml::from_str(config).unwrap_or_default();
    if table.contains_key(&key.name) {
        return None;
    }
    let value = match toml::from_str::<toml::Table>(&format!("v = {default}")) {
        Ok(mut t) => t.remove("v").expect("the key just parsed"),
        Err(e) => {
            return Some(Err(format!(
                "its declared default {default:?} is not a TOML value: {}",
                e.message().trim()
            )));
        }
    };
    table.insert(key.name.clone(), value);
    Some(
        create(kind, source, &toml::to_string(&table).unwrap_or_default())
            .map_err(|e| format!("{} = {default} is refused: {e}", key.name)),
    )
}

type Record<'a> = dyn FnMut(String, Result<(), String>) + 'a;

fn finite_non_negative(what: &str, value: f64) -> Result<(), String> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(format!("{what} is {value}, not a finite number ≥ 0"))
    }
}

// ---------------------------------------------------------------- instrument

/// The pitches of the whole range: both ends and every semitone between, in rising order.
fn range_notes(min_hz: f64, max_hz: f64) -> Vec<NoteRequest> {
    let (low, high) = (hz_to_midi(min_hz, 440.0), hz_to_midi(max_hz, 440.0));
    let mut midis = vec![low];
    let mut m = (low + 1e-6).ceil();
    while m < high - 1e-6 {
        if m > low + 1e-6 {
            midis.push(m);
        }
        m += 1.0;
    }
    if high > low + 1e-6 {
        midis.push(high);
    }
    midis
        .into_iter()
        .map(|midi| NoteRequest {
            hz: midi_to_hz(midi, 440.0),
            midi,
            velocity: 80,
            articulation: Articulation::NORMAL,
        })
        .collect()
}

fn note(n: &NoteRequest) -> String {
    format!("{} ({:.2} Hz)", note_name(n.midi.round()), n.hz)
}

fn instrument_checks(source: &PluginSource, config: &str, record: &mut Record<'_>) {
    let fresh = || super::instrument(source, config).map_err(|e| e.to_string());
    let Ok(instrument) = fresh() else { return };
    let info = instrument.describe();
    let range_ok = info.min_hz.is_finite()
        && info.max_hz.is_finite()
        && info.min_hz > 0.0
        && info.min_hz <= info.max_hz;
    record(
        "describes a playable range".into(),
        if range_ok {
            Ok(())
        } else {
            Err(format!(
                "its range is {}–{} Hz: it must be finite, above 0 and rising",
                info.min_hz, info.max_hz
            ))
        },
    );
    if range_ok {
        let notes = range_notes(info.min_hz, info.max_hz);
        record(
            format!(
                "maps its whole range monotonically ({} pitches, {}–{})",
                notes.len(),
                note(&notes[0]),
                note(&notes[notes.len() - 1])
            ),
            monotonic(&*instrument, &notes),
        );
    }
    drop(instrument);
    // A fresh instance: a panic in the range check poisoned that one, whose timing would then
    // read as zeros.
    let timing = match fresh() {
        Ok(instrument) => Ok(instrument.timing()),
        Err(e) => Err(e),
    };
    record(
        "gives finite, non-negative timing".into(),
        timing.and_then(|timing| {
            finite_non_negative("approach_s", timing.approach_s)
                .and(finite_non_negative("min_lift_s", timing.min_lift_s))
                .and(finite_non_negative("legato_glide_s", timing.legato_glide_s))
        }),
    );
    for spec in &info.commands {
        let command = example_command(spec);
        let args: Vec<String> = command
            .args
            .iter()
            .map(|a| format!("{}={}", a.key, a.value))
            .collect();
        let outcome = fresh().and_then(|mut instrument| {
            instrument
                .apply_command(&command)
                .map_err(|e| format!("it refused it: {e}"))
        });
        record(
            format!("answers its command \\{}({})", spec.name, args.join(", ")),
            outcome,
        );
    }
}

fn monotonic(
    instrument: &dyn servoscore_plugin_sdk::Instrument,
    notes: &[NoteRequest],
) -> Result<(), String> {
    let mut previous: Option<(&NoteRequest, f64)> = None;
    let mut direction = 0.0;
    for n in notes {
        let target = instrument
            .press_target(n)
            .map_err(|e| format!("{}: {e}", note(n)))?;
        if !target.position_mm.is_finite() {
            return Err(format!(
                "{}: position_mm is {}, not finite",
                note(n),
                target.position_mm
            ));
        }
        finite_non_negative("depth_mm", target.depth_mm)
            .map_err(|e| format!("{}: {e}", note(n)))?;
        if let Some((p, at)) = previous {
            let step = target.position_mm - at;
            if step == 0.0 || (direction != 0.0 && step.signum() != direction) {
                return Err(format!(
                    "not monotonic: {} is at {} mm after {} at {at} mm{}",
                    note(n),
                    target.position_mm,
                    note(p),
                    if step == 0.0 {
                        " (two pitches at one place)".to_string()
                    } else {
                        format!(
                            " (the lower notes go {})",
                            if direction > 0.0 { "up" } else { "down" }
                        )
                    }
                ));
            }
            direction = step.signum();
        }
        previous = Some((n, target.position_mm));
    }
    Ok(())
}

/// A call of `spec` with every parameter inside its declared range: the middle of it (or an
/// end, where the other is infinite), a number's base unit as the score compiler gives it.
fn example_command(spec: &CommandSpec) -> InstrumentCommand {
    let args = spec
        .params
        .iter()
        .map(|p| {
            let value = match (p.min.is_finite(), p.max.is_finite()) {
                // Rounded so that the check's name reads well (0.1025 s, not 0.10250000000000001),
                // and kept inside the range whatever the rounding did.
                (true, true) => ((p.min + p.max) / 2.0 * 1e6).round() / 1e6,
                (true, false) => p.min,
                (false, true) => p.max,
                (false, false) => 0.0,
            }
            .clamp(p.min.min(p.max), p.max.max(p.min));
            let unit = match p.kind {
                ParamKind::Millimetres => "mm",
                ParamKind::Seconds => "s",
                ParamKind::Percent => "%",
                ParamKind::Number | ParamKind::Word => "",
            };
            let value = match (p.kind, p.words.first()) {
                (ParamKind::Word, Some(word)) => ArgValue::Word(word.clone()),
                _ => ArgValue::Number {
                    value,
                    unit: unit.to_string(),
                },
            };
            CommandArg {
                key: p.name.clone(),
                value,
            }
        })
        .collect();
    InstrumentCommand {
        name: spec.name.clone(),
        args,
    }
}

// ---------------------------------------------------------------- tuner

fn tuner_checks(source: &PluginSource, config: &str, record: &mut Record<'_>) {
    let Ok(tuner) = super::tuner(source, config) else {
        return;
    };
    let model = crate::rig::setup::published_joint_models(&crate::rig::Rig::builtin().arm.model);
    let names: Vec<&str> = model.joints.iter().map(|j| j.joint.as_str()).collect();
    let outcome = tuner
        .compute_gains(&model)
        .map_err(|e| format!("compute_gains failed: {e}"))
        .and_then(|gains| {
            for joint in &names {
                let g = gains
                    .joints
                    .iter()
                    .find(|g| g.joint == *joint)
                    .ok_or_else(|| format!("no gains for joint {joint}"))?;
                for (field, value) in [
                    ("kp", g.kp),
                    ("ki", g.ki),
                    ("kd", g.kd),
                    ("feedforward_velocity", g.feedforward_velocity),
                    ("feedforward_acceleration", g.feedforward_acceleration),
                    ("lag_s", g.lag_s),
                ] {
                    finite_non_negative(&format!("{joint}: {field}"), value)?;
                }
            }
            if let Some(g) = gains
                .joints
                .iter()
                .find(|g| !names.contains(&g.joint.as_str()))
            {
                return Err(format!(
                    "gains for {}, a joint the model does not have",
                    g.joint
                ));
            }
            Ok(())
        });
    record(
        format!(
            "gives finite, non-negative gains for the study's models ({} joints)",
            names.len()
        ),
        outcome,
    );
}

// ---------------------------------------------------------------- hardware

/// How many cycles of holding goals the hardware check runs.
const HOLD_CYCLES: usize = 10;

fn hardware_checks(source: &PluginSource, config: &str, record: &mut Record<'_>) {
    let Ok(mut hardware) = super::hardware(source, config) else {
        return;
    };
    let info = hardware.describe();
    let limits = if info.joints.is_empty() {
        Err("it describes no joints".to_string())
    } else {
        info.joints
            .iter()
            .try_for_each(|j| {
                let ok = j.min_position.is_finite()
                    && j.max_position.is_finite()
                    && j.min_position < j.max_position
                    && j.max_velocity.is_finite()
                    && j.max_velocity > 0.0
                    && j.max_effort.is_finite()
                    && j.max_effort >= 0.0
                    && j.resolution_rad.is_finite()
                    && j.resolution_rad >= 0.0
                    && j.effort_resolution.is_finite()
                    && j.effort_resolution >= 0.0;
                if ok {
                    Ok(())
                } else {
                    Err(format!(
                        "joint {}: position {}–{} rad, velocity {} rad/s, effort {} N·m, resolution {} rad, effort resolution {} N·m: limits must be finite, the range rising, the velocity above 0, the resolutions not negative",
                        j.name, j.min_position, j.max_position, j.max_velocity, j.max_effort, j.resolution_rad, j.effort_resolution
                    ))
                }
            })
            .and_then(|()| {
                if info.max_rate_hz.is_finite() && info.max_rate_hz > 0.0 {
                    Ok(())
                } else {
                    Err(format!("max_rate_hz is {}", info.max_rate_hz))
                }
            })
    };
    let limits_ok = limits.is_ok();
    record(
        format!("reports {} joints with limits", info.joints.len()),
        limits,
    );
    if !limits_ok {
        return;
    }
    let opened = hardware.open().map_err(|e| format!("open failed: {e}"));
    let is_open = opened.is_ok();
    record("opens".into(), opened);
    if !is_open {
        return;
    }
    let n = info.joints.len();
    let mut states = vec![JointState::default(); n];
    let read = |hardware: &mut dyn servoscore_plugin_sdk::Hardware,
                states: &mut [JointState]|
     -> Result<(), String> {
        let count = hardware
            .read_states(states)
            .map_err(|e| format!("read_states failed: {e}"))?;
        if count != n {
            return Err(format!("read_states gave {count} states for {n} joints"));
        }
        for (j, s) in info.joints.iter().zip(states.iter()) {
            if !s.position.is_finite() {
                return Err(format!("joint {}: position {}", j.name, s.position));
            }
            let fault = s.flags
                & (servoscore_plugin_sdk::abi::STATE_FAULT
                    | servoscore_plugin_sdk::abi::STATE_OVERLOAD
                    | servoscore_plugin_sdk::abi::STATE_OVERHEAT
                    | servoscore_plugin_sdk::abi::STATE_VOLTAGE);
            if fault != 0 {
                return Err(format!("joint {}: fault flags {fault:#x}", j.name));
            }
        }
        Ok(())
    };
    let first = read(&mut *hardware, &mut states).and_then(|()| {
        // A measured position outside the joint's own limits (beyond a step of slack) means
        // the limits or the reading are wrong.
        for (j, s) in info.joints.iter().zip(&states) {
            let slack = 0.01_f64.max(j.resolution_rad);
            if s.position < j.min_position - slack || s.position > j.max_position + slack {
                return Err(format!(
                    "joint {} is at {} rad, outside its limits {}–{} rad",
                    j.name, s.position, j.min_position, j.max_position
                ));
            }
        }
        Ok(())
    });
    let first_ok = first.is_ok();
    record("reports a state per joint, inside its limits".into(), first);
    if first_ok {
        // Hold where each joint is: goals inside the limits that move nothing, so the check is
        // safe on a real arm too.
        let goals: Vec<JointGoal> = info
            .joints
            .iter()
            .zip(&states)
            .map(|(j, s)| JointGoal {
                position: s.position.clamp(j.min_position, j.max_position),
                mode: GOAL_POSITION,
                ..JointGoal::default()
            })
            .collect();
        let mut held = Ok(());
        for cycle in 0..HOLD_CYCLES {
            held = hardware
                .write_goals(&goals)
                .map_err(|e| format!("write_goals failed: {e}"))
                .and_then(|()| read(&mut *hardware, &mut states))
                .and_then(|()| {
                    if info.has_audio {
                        let mut audio = vec![0.0f32; 4096];
                        hardware
                            .read_audio(&mut audio)
                            .map(drop)
                            .map_err(|e| format!("has_audio, but read_audio failed: {e}"))
                    } else {
                        Ok(())
                    }
                })
                .map_err(|e| format!("cycle {}: {e}", cycle + 1));
            if held.is_err() {
                break;
            }
        }
        record(
            format!("accepts position goals inside its limits ({HOLD_CYCLES} cycles)"),
            held,
        );
    }
    record(
        "closes".into(),
        hardware.close().map_err(|e| format!("close failed: {e}")),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_range_is_both_ends_and_every_semitone_between() {
        let notes = range_notes(midi_to_hz(60.3, 440.0), midi_to_hz(63.0, 440.0));
        let midis: Vec<f64> = notes.iter().map(|n| (n.midi * 1e6).round() / 1e6).collect();
        assert_eq!(midis, vec![60.3, 61.0, 62.0, 63.0]);
        let one = range_notes(440.0, 440.0);
        assert_eq!(one.len(), 1);
    }

    fn builtin_meta(name: &str) -> PluginMeta {
        super::super::builtin_plugins()
            .into_iter()
            .find(|m| m.name == name)
            .unwrap()
    }

    #[test]
    fn the_built_in_plugins_pass() {
        for name in ["otamatone", "default", "pmm", "sim"] {
            let report =
                check(builtin_meta(name), &PluginSource::Builtin(name.into()), "").unwrap();
            let failures: Vec<_> = report.failures().collect();
            assert!(failures.is_empty(), "{name}: {failures:?}");
            // Starting, and at least one check of the kind.
            assert!(report.checks.len() >= 2, "{name}: {:?}", report.checks);
        }
    }

    #[test]
    fn a_bad_configuration_is_the_first_failure() {
        let report = check(
            builtin_meta("sim"),
            &PluginSource::Builtin("sim".into()),
            "colour = 3",
        )
        .unwrap();
        assert!(!report.passed());
        let failure = report.failures().next().unwrap();
        assert_eq!(failure.name, "starts with the configuration");
        assert!(
            failure.failure.as_ref().unwrap().contains("colour"),
            "{failure:?}"
        );
    }
}
