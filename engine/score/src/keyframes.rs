//! Stage 3: timed notes → press/release [`Keyframe`]s in instrument space, through an
//! [`Instrument`] (for the otamatone: its calibrated pitch map).
//!
//! A keyframe says where the finger must *be* at a time:
//! * `move`: lifted, hovering over `position_mm`, ready to press;
//! * `press`: pressed at `position_mm` — this is the note's onset;
//! * `slide`: still pressed, arriving at `position_mm` (it left the previous position at
//!   `slide.start_s`); slurs and slides never lift;
//! * `release`: lifted off `position_mm`.
//!
//! Invariants: keyframe times strictly increase; every note has exactly one `press` or `slide`;
//! a repeated note is released and pressed again; the finger is lifted between two detached
//! notes for at least the instrument's `min_lift_s` whenever the notes are long enough to allow
//! it (the trajectory stage rejects passages that are too fast). The first `move` may have a
//! negative time: the finger gets into place before the first beat.

use servoscore_plugin_sdk::pitch::note_name;
use servoscore_plugin_sdk::{
    ArgValue as SdkArg, CommandArg, Instrument, InstrumentCommand, InstrumentError, InstrumentInfo,
    NoteRequest, ParamKind, PressTarget,
};

use crate::diagnostic::Diagnostic;
use crate::eval::{Approach, Note, TimedCommand, Timeline};
use crate::syntax::ast::{self, SlideCurve};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(test, derive(serde::Serialize))]
#[cfg_attr(test, serde(rename_all = "lowercase"))]
pub enum Action {
    Move,
    Press,
    Slide,
    Release,
}

impl Action {
    pub fn as_str(self) -> &'static str {
        match self {
            Action::Move => "move",
            Action::Press => "press",
            Action::Slide => "slide",
            Action::Release => "release",
        }
    }
}

/// How a `slide` keyframe gets to its position.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(test, derive(serde::Serialize))]
pub struct SlidePath {
    /// When the finger starts moving from `from_mm`.
    pub start_s: f64,
    pub duration_s: f64,
    pub from_mm: f64,
    pub from_hz: f64,
    /// The shape in pitch; positions follow through the pitch map.
    pub curve: SlideCurve,
}

/// Vibrato to add on top of a held position.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(test, derive(serde::Serialize))]
pub struct KeyframeVibrato {
    pub depth_cents: f64,
    pub rate_hz: f64,
    /// From the keyframe's time.
    pub delay_s: f64,
    /// Half the peak-to-peak excursion along the stem that gives ±`depth_cents`.
    pub amplitude_mm: f64,
}

/// One keyframe of the finger.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(test, derive(serde::Serialize))]
pub struct Keyframe {
    pub time_s: f64,
    pub action: Action,
    pub position_mm: f64,
    /// Index of the note this keyframe belongs to.
    pub note: usize,
    /// The note's pitch as written (after tuning and transposition); an instrument with
    /// discrete keys may sound its nearest key (`Instrument::pitch_at`).
    pub hz: f64,
    /// Press depth (0 for `move` and `release`).
    pub depth_mm: f64,
    /// Boxed, as `vibrato`: most keyframes have neither, and a million-note score has three
    /// million keyframes (64 bytes each instead of 128).
    #[cfg_attr(test, serde(skip_serializing_if = "Option::is_none"))]
    pub slide: Option<Box<SlidePath>>,
    #[cfg_attr(test, serde(skip_serializing_if = "Option::is_none"))]
    pub vibrato: Option<Box<KeyframeVibrato>>,
}

/// Builds the keyframes of `timeline` on `instrument`. Problems (a pitch outside the
/// instrument's range, an unknown instrument command) become diagnostics; the keyframes of the
/// notes that could be placed are still returned.
pub fn build(
    timeline: &Timeline,
    instrument: &mut dyn Instrument,
    diags: &mut Vec<Diagnostic>,
) -> Vec<Keyframe> {
    let adjusted = strike_what_cannot_be_joined(&timeline.notes, &instrument.describe(), diags);
    let notes = adjusted.as_deref().unwrap_or(&timeline.notes);
    let mut frames: Vec<Keyframe> = Vec::with_capacity(notes.len() * 3);
    let mut commands = timeline.commands.iter().peekable();
    let mut targets: Vec<Option<PressTarget>> = Vec::with_capacity(notes.len());
    let mut timings = Vec::with_capacity(notes.len());

    // Pass 1: where each note is pressed, applying instrument commands in order.
    for (i, note) in notes.iter().enumerate() {
        while let Some(cmd) = commands.next_if(|c| c.before_note <= note.index) {
            apply_command(instrument, cmd, diags);
        }
        timings.push(instrument.timing());
        let request = NoteRequest {
            hz: note.hz,
            midi: note.midi,
            velocity: note.velocity,
            articulation: note.articulation,
        };
        match instrument.press_target(&request) {
            Ok(target) => targets.push(Some(target)),
            Err(err) => {
                // The notes of one ornament share their written note's place: it is reported
                // once, for the first of them the instrument refuses.
                let same_place_refused = i > 0
                    && targets.last().is_some_and(Option::is_none)
                    && notes[i - 1].span == note.span;
                if !same_place_refused {
                    diags.push(note_error(note, &err, &instrument.describe()));
                }
                targets.push(None);
            }
        }
    }
    for cmd in commands {
        apply_command(instrument, cmd, diags);
    }

    // Pass 2: times.
    for (i, note) in notes.iter().enumerate() {
        let Some(target) = targets[i] else { continue };
        let timing = timings[i];
        let onset = note.start_s;
        let previous_time = frames.last().map(|f| f.time_s);
        let vibrato = note.vibrato.and_then(|v| {
            vibrato_amplitude(instrument, note, v.depth_cents, diags).map(|amplitude_mm| {
                Box::new(KeyframeVibrato {
                    depth_cents: v.depth_cents,
                    rate_hz: v.rate_hz,
                    delay_s: v.delay_s,
                    amplitude_mm,
                })
            })
        });
        let connected_from_previous =
            i > 0 && targets[i - 1].is_some() && note.approach != Approach::Detached;
        if connected_from_previous {
            let prev = &notes[i - 1];
            let last = frames.last().expect("the previous note has keyframes");
            let (mut start, mut arrive) = match note.approach {
                Approach::Slide(shape) => (shape.start_s, shape.start_s + shape.duration_s),
                _ => (onset - timing.legato_glide_s, onset),
            };
            // Keep the slide after the previous keyframe and before this note is let go.
            let release = release_time(note, notes.get(i + 1), timing);
            let floor = last.time_s;
            if start <= floor {
                start = floor + 0.25 * (onset.max(floor + 1e-3) - floor);
            }
            if arrive <= start {
                arrive = start + 1e-3;
            }
            let ceiling = release.unwrap_or(onset + note.duration_s);
            if arrive >= ceiling {
                let wanted = arrive - start;
                arrive = start + 0.5 * (ceiling - start);
                if let Approach::Slide(_) = note.approach {
                    diags.push(
                        Diagnostic::warning(
                            note.span.clone(),
                            format!(
                                "the slide into this note would last {:.0} ms, past the moment the note is let go; it is shortened to {:.0} ms",
                                wanted * 1000.0,
                                (arrive - start) * 1000.0
                            ),
                        )
                        .with_help("give the slide a shorter time or an earlier start, e.g. ~>[80ms] or ~>[1/16, start=50%]"),
                    );
                }
            }
            let curve = match note.approach {
                Approach::Slide(shape) => shape.curve,
                _ => SlideCurve::Linear,
            };
            frames.push(Keyframe {
                time_s: arrive,
                action: Action::Slide,
                position_mm: target.position_mm,
                note: i,
                hz: note.hz,
                depth_mm: target.depth_mm,
                slide: Some(Box::new(SlidePath {
                    start_s: start,
                    duration_s: arrive - start,
                    from_mm: last.position_mm,
                    from_hz: prev.hz,
                    curve,
                })),
                vibrato,
            });
        } else {
            // Hover over the note, then press at its onset.
            let lead = match previous_time {
                Some(t) => timing.approach_s.min(0.5 * (onset - t)),
                None => timing.approach_s,
            };
            frames.push(Keyframe {
                time_s: onset - lead,
                action: Action::Move,
                position_mm: target.position_mm,
                note: i,
                hz: note.hz,
                depth_mm: 0.0,
                slide: None,
                vibrato: None,
            });
            frames.push(Keyframe {
                time_s: onset,
                action: Action::Press,
                position_mm: target.position_mm,
                note: i,
                hz: note.hz,
                depth_mm: target.depth_mm,
                slide: None,
                vibrato,
            });
        }
        let next = notes
            .get(i + 1)
            .filter(|_| targets.get(i + 1).is_some_and(Option::is_some));
        if let Some(release) = release_time(note, next, timing) {
            frames.push(Keyframe {
                time_s: release,
                action: Action::Release,
                position_mm: target.position_mm,
                note: i,
                hz: note.hz,
                depth_mm: 0.0,
                slide: None,
                vibrato: None,
            });
        }
    }
    frames
}

/// An instrument that does not list `legato` (or `slide`) among its articulations cannot join
/// notes that way (a xylophone cannot slur): such notes are struck separately instead, with one
/// warning per kind. `None` when nothing needs to change.
fn strike_what_cannot_be_joined(
    notes: &[Note],
    info: &InstrumentInfo,
    diags: &mut Vec<Diagnostic>,
) -> Option<Vec<Note>> {
    let can = |name: &str| info.articulations.iter().any(|a| a == name);
    let (slurs, slides) = (can("legato"), can("slide"));
    let refused = |n: &Note| match n.approach {
        Approach::Legato => !slurs,
        Approach::Slide(_) => !slides,
        Approach::Detached => false,
    };
    if !notes.iter().any(refused) {
        return None;
    }
    let mut warned = (false, false);
    let mut adjusted = notes.to_vec();
    for note in adjusted.iter_mut().filter(|n| refused(n)) {
        let (what, seen) = match note.approach {
            Approach::Legato => ("slurs", &mut warned.0),
            _ => ("slides", &mut warned.1),
        };
        if !*seen {
            *seen = true;
            diags.push(
                Diagnostic::warning(
                    note.span.clone(),
                    format!(
                        "the {} cannot play {what}: these notes are struck separately",
                        info.name
                    ),
                )
                .with_help(format!(
                    "the {} plays: {}",
                    info.name,
                    info.articulations.join(", ")
                )),
            );
        }
        note.approach = Approach::Detached;
    }
    Some(adjusted)
}

/// When the finger lifts off `note`, or `None` when the next note is joined to it.
fn release_time(
    note: &Note,
    next: Option<&Note>,
    timing: servoscore_plugin_sdk::Timing,
) -> Option<f64> {
    let onset = note.start_s;
    let natural = onset + note.gate * note.duration_s;
    match next {
        Some(next) if next.approach != Approach::Detached => None,
        Some(next) => {
            let latest = next.start_s - timing.min_lift_s;
            let release = natural.min(latest);
            Some(if release > onset {
                release
            } else {
                onset + 0.5 * (next.start_s - onset)
            })
        }
        None => Some(natural),
    }
}

/// Half the stem distance between the pitch ± `depth_cents`.
fn vibrato_amplitude(
    instrument: &dyn Instrument,
    note: &Note,
    depth_cents: f64,
    diags: &mut Vec<Diagnostic>,
) -> Option<f64> {
    let at = |cents: f64| {
        let factor = (cents / 1200.0).exp2();
        instrument.press_target(&NoteRequest {
            hz: note.hz * factor,
            midi: note.midi + cents / 100.0,
            velocity: note.velocity,
            articulation: note.articulation,
        })
    };
    match (at(depth_cents), at(-depth_cents)) {
        (Ok(up), Ok(down)) => Some(0.5 * (up.position_mm - down.position_mm).abs()),
        (Err(err), _) | (_, Err(err)) => {
            let info = instrument.describe();
            let mut d = note_error(note, &err, &info);
            d.message = format!(
                "the vibrato of ±{depth_cents}c on {} reaches outside the playable range",
                note.name()
            );
            d.help = vec!["make the vibrato shallower on this note (e.g. \\vib(10c, 5Hz)), or move the melody away from the end of the range".into()];
            diags.push(d);
            None
        }
    }
}

fn range_text(info: &InstrumentInfo, a4_hz: f64) -> String {
    let name = |hz: f64| note_name(servoscore_plugin_sdk::pitch::hz_to_midi(hz, a4_hz));
    format!(
        "{} ({:.2} Hz) to {} ({:.2} Hz)",
        name(info.min_hz),
        info.min_hz,
        name(info.max_hz),
        info.max_hz
    )
}

/// The diagnostic for a note the instrument refused.
fn note_error(note: &Note, err: &InstrumentError, info: &InstrumentInfo) -> Diagnostic {
    match err {
        InstrumentError::OutOfRange { min_hz, max_hz, .. } => {
            let info = InstrumentInfo {
                min_hz: *min_hz,
                max_hz: *max_hz,
                ..info.clone()
            };
            let a4 = note.hz / ((note.midi - 69.0) / 12.0).exp2();
            Diagnostic::error(
                note.span.clone(),
                format!(
                    "note {} ({}, {:.2} Hz, line {}) is outside the {}'s playable range {}",
                    note.index + 1,
                    note.name(),
                    note.hz,
                    note.line,
                    info.name,
                    range_text(&info, a4)
                ),
            )
            .with_help("use --transpose auto to move the melody by octaves into range, or \\transpose -12 { … } in the score")
        }
        other => Diagnostic::error(
            note.span.clone(),
            format!(
                "the {} cannot play note {}: {other}",
                info.name,
                note.index + 1
            ),
        ),
    }
}

/// Checks an instrument command against what the instrument offers, then applies it.
fn apply_command(instrument: &mut dyn Instrument, cmd: &TimedCommand, diags: &mut Vec<Diagnostic>) {
    let info = instrument.describe();
    let offered = || {
        if info.commands.is_empty() {
            format!("the {} takes no instrument commands", info.name)
        } else {
            let list: Vec<String> = info
                .commands
                .iter()
                .map(|c| {
                    let params: Vec<String> =
                        c.params.iter().map(|p| format!("{}=…", p.name)).collect();
                    format!("\\{}({})", c.name, params.join(", "))
                })
                .collect();
            format!("the {} offers {}", info.name, list.join(", "))
        }
    };
    let Some(spec) = info.commands.iter().find(|c| c.name == cmd.call.name) else {
        let mut d = Diagnostic::error(
            cmd.span.clone(),
            format!(
                "unknown instrument command \\{} for the {}",
                cmd.call.name, info.name
            ),
        )
        .with_help(offered());
        if let Some(close) = crate::eval::closest(
            &cmd.call.name,
            info.commands.iter().map(|c| c.name.as_str()),
        ) {
            d = d.with_help(format!("did you mean \\{close}?"));
        }
        diags.push(d);
        return;
    };
    if cmd.call.args.is_empty() && !spec.params.is_empty() {
        let wanted: Vec<String> = spec
            .params
            .iter()
            .map(|p| format!("{}=… ({})", p.name, p.kind.example()))
            .collect();
        diags.push(
            Diagnostic::error(
                cmd.span.clone(),
                format!("\\{} needs {}", spec.name, wanted.join(", ")),
            )
            .with_help(spec.help.clone()),
        );
        return;
    }
    let mut args = Vec::new();
    let mut ok = true;
    for (i, arg) in cmd.call.args.iter().enumerate() {
        let param = match &arg.key {
            Some(key) => spec.params.iter().find(|p| &p.name == key),
            None => spec.params.get(i),
        };
        let Some(param) = param else {
            let names: Vec<&str> = spec.params.iter().map(|p| p.name.as_str()).collect();
            let what = arg
                .key
                .as_deref()
                .map_or_else(|| format!("argument {}", i + 1), |k| format!("'{k}'"));
            diags.push(
                Diagnostic::error(
                    arg.span.clone(),
                    format!("\\{} has no parameter {what}", spec.name),
                )
                .with_help(format!("\\{} takes {}", spec.name, names.join(", "))),
            );
            ok = false;
            continue;
        };
        match convert_arg(&arg.value, param.kind) {
            Some(SdkArg::Number { value, unit }) => {
                if !(param.min..=param.max).contains(&value) {
                    let shown = SdkArg::Number {
                        value,
                        unit: unit.clone(),
                    };
                    diags.push(
                        Diagnostic::error(
                            arg.span.clone(),
                            format!("{}={shown} is out of range for \\{}", param.name, spec.name),
                        )
                        .with_help(format!(
                            "{}: {} (from {} to {})",
                            param.name,
                            param.help,
                            show(param.kind, param.min),
                            show(param.kind, param.max)
                        )),
                    );
                    ok = false;
                } else {
                    args.push(CommandArg {
                        key: param.name.clone(),
                        value: SdkArg::Number { value, unit },
                    });
                }
            }
            Some(SdkArg::Word(w)) if param.words.contains(&w) => args.push(CommandArg {
                key: param.name.clone(),
                value: SdkArg::Word(w),
            }),
            Some(other) => {
                diags.push(Diagnostic::error(
                    arg.span.clone(),
                    format!(
                        "{}={other} is not one of {}",
                        param.name,
                        param.words.join(", ")
                    ),
                ));
                ok = false;
            }
            None => {
                diags.push(Diagnostic::error(
                    arg.span.clone(),
                    format!(
                        "\\{} {} must be {}",
                        spec.name,
                        param.name,
                        param.kind.example()
                    ),
                ));
                ok = false;
            }
        }
    }
    if !ok {
        return;
    }
    let command = InstrumentCommand {
        name: spec.name.clone(),
        args,
    };
    if let Err(err) = instrument.apply_command(&command) {
        let reason = match err {
            InstrumentError::BadArgument { message, .. } => message,
            other => other.to_string(),
        };
        diags.push(Diagnostic::error(
            cmd.span.clone(),
            format!("the {} refused \\{}: {reason}", info.name, spec.name),
        ));
    }
}

fn show(kind: ParamKind, value: f64) -> String {
    match kind {
        ParamKind::Seconds => format!("{}ms", (value * 1000.0 * 1000.0).round() / 1000.0),
        ParamKind::Percent => format!("{}%", value * 100.0),
        ParamKind::Millimetres => format!("{value}mm"),
        _ => value.to_string(),
    }
}

/// A score argument in the parameter's base unit, or `None` if it has the wrong kind.
fn convert_arg(value: &ast::ArgValue, kind: ParamKind) -> Option<SdkArg> {
    let number = |value: f64, unit: &str| {
        Some(SdkArg::Number {
            value,
            unit: unit.to_string(),
        })
    };
    match (value, kind) {
        (ast::ArgValue::Quantity { value, unit }, ParamKind::Millimetres)
            if unit == "mm" || unit.is_empty() =>
        {
            number(*value, "mm")
        }
        (ast::ArgValue::Quantity { value, unit }, ParamKind::Seconds) if unit == "ms" => {
            number(value / 1000.0, "ms")
        }
        (ast::ArgValue::Quantity { value, unit }, ParamKind::Seconds) if unit == "s" => {
            number(*value, "s")
        }
        (ast::ArgValue::Quantity { value, unit }, ParamKind::Percent) if unit == "%" => {
            number(value / 100.0, "%")
        }
        (ast::ArgValue::Quantity { value, unit }, ParamKind::Number) if unit.is_empty() => {
            number(*value, "")
        }
        (ast::ArgValue::Word(w), ParamKind::Word) => Some(SdkArg::Word(w.clone())),
        _ => None,
    }
}

/// Why a melody cannot be moved into an instrument's range by whole octaves.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeMiss {
    pub lowest_midi: f64,
    pub highest_midi: f64,
    pub lowest_note: usize,
    pub highest_note: usize,
}

/// The octave shift (a multiple of 12 semitones, smallest first, upward on a tie) that puts
/// every note of `notes` inside `[min_hz, max_hz]`; `Ok(0)` for an empty melody.
pub fn octave_shift_into_range(notes: &[Note], min_hz: f64, max_hz: f64) -> Result<i32, RangeMiss> {
    let Some(low) = notes.iter().min_by(|a, b| a.hz.total_cmp(&b.hz)) else {
        return Ok(0);
    };
    let high = notes
        .iter()
        .max_by(|a, b| a.hz.total_cmp(&b.hz))
        .expect("non-empty");
    let fits = |octaves: i32| {
        let f = (octaves as f64).exp2();
        low.hz * f >= min_hz * (1.0 - 1e-9) && high.hz * f <= max_hz * (1.0 + 1e-9)
    };
    for k in 0..=10 {
        for octaves in [k, -k] {
            if fits(octaves) {
                return Ok(12 * octaves);
            }
        }
    }
    Err(RangeMiss {
        lowest_midi: low.midi,
        highest_midi: high.midi,
        lowest_note: low.index,
        highest_note: high.index,
    })
}
