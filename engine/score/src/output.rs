//! Stage 4: compiled scores as JSON (for tools) and as tables (for people).

use std::fmt::Write as _;
use std::io::{self, Write as _};

use serde::{Serialize, Serializer};

use crate::Compiled;
use crate::eval::{Approach, SlideShape, Vibrato};
use crate::keyframes::Keyframe;

#[derive(Serialize)]
struct JsonScore<'a> {
    title: Option<&'a str>,
    composer: Option<&'a str>,
    duration_s: f64,
    a4_hz: f64,
    transposed_by: i32,
    instrument: JsonInstrument<'a>,
    notes: JsonNotes<'a>,
    keyframes: &'a [Keyframe],
}

/// The notes, serialised one at a time as they are written (a million-note score is never
/// held as JSON values or text in memory).
struct JsonNotes<'a>(&'a [crate::eval::Note]);

impl Serialize for JsonNotes<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_seq(self.0.iter().map(|n| JsonNote {
            index: n.index,
            name: n.name(),
            midi: n.midi,
            hz: n.hz,
            start_s: n.start_s,
            duration_s: n.duration_s,
            velocity: n.velocity,
            articulation: n.articulation.to_string(),
            gate: n.gate,
            approach: match n.approach {
                Approach::Detached => "detached",
                Approach::Legato => "legato",
                Approach::Slide(_) => "slide",
            },
            slide: match n.approach {
                Approach::Slide(s) => Some(s),
                _ => None,
            },
            vibrato: n.vibrato,
            line: n.line,
            col: n.col,
        }))
    }
}

#[derive(Serialize)]
struct JsonInstrument<'a> {
    name: &'a str,
    min_hz: f64,
    max_hz: f64,
    calibration: &'a str,
    calibration_nominal: bool,
}

#[derive(Serialize)]
struct JsonNote {
    index: usize,
    name: String,
    midi: f64,
    hz: f64,
    start_s: f64,
    duration_s: f64,
    velocity: u8,
    articulation: String,
    gate: f64,
    /// `detached`, `legato` or `slide`.
    approach: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    slide: Option<SlideShape>,
    #[serde(skip_serializing_if = "Option::is_none")]
    vibrato: Option<Vibrato>,
    line: usize,
    col: usize,
}

/// The compiled score as pretty-printed JSON: `notes` and `keyframes` plus a header.
pub fn to_json(compiled: &Compiled) -> String {
    let mut out = Vec::new();
    write_json(compiled, &mut out).expect("writing to memory does not fail");
    String::from_utf8(out).expect("serde_json writes UTF-8")
}

/// [`to_json`] written to `out` as it is made, 64 KiB at a time.
pub fn write_json(compiled: &Compiled, out: &mut dyn io::Write) -> io::Result<()> {
    let p = &compiled.timeline;
    let info = &compiled.instrument;
    let json = JsonScore {
        title: p.title.as_deref(),
        composer: p.composer.as_deref(),
        duration_s: p.duration_s,
        a4_hz: p.a4_hz,
        transposed_by: compiled.transposed_by,
        instrument: JsonInstrument {
            name: &info.name,
            min_hz: info.min_hz,
            max_hz: info.max_hz,
            calibration: &info.calibration_source,
            calibration_nominal: info.calibration_nominal,
        },
        notes: JsonNotes(&p.notes),
        keyframes: &compiled.keyframes,
    };
    // serde_json writes a few bytes at a time (indentation, punctuation): into a buffer of a
    // concrete type, where each is a copy, rather than a call through `dyn Write` each.
    let mut buffered = io::BufWriter::with_capacity(1 << 16, out);
    serde_json::to_writer_pretty(&mut buffered, &json).map_err(io::Error::from)?;
    buffered.write_all(b"\n")?;
    buffered.flush()
}

/// A readable listing: a header, the notes, then the keyframes.
pub fn to_table(compiled: &Compiled) -> String {
    let mut out = Vec::new();
    write_table(compiled, &mut out).expect("writing to memory does not fail");
    String::from_utf8(out).expect("the table is UTF-8")
}

/// [`to_table`] written to `out` as it is made, 64 KiB at a time.
pub fn write_table(compiled: &Compiled, out: &mut dyn io::Write) -> io::Result<()> {
    // `write!` writes each piece of a line on its own: into a buffer of a concrete type.
    let out = &mut io::BufWriter::with_capacity(1 << 16, out);
    let p = &compiled.timeline;
    let info = &compiled.instrument;
    let title = p.title.as_deref().unwrap_or("(untitled)");
    write!(out, "{title}")?;
    if let Some(composer) = &p.composer {
        write!(out, " — {composer}")?;
    }
    writeln!(
        out,
        "\n{} notes, {} keyframes, {:.2} s on the {} ({}{})",
        p.notes.len(),
        compiled.keyframes.len(),
        p.duration_s,
        info.name,
        info.calibration_source,
        if info.calibration_nominal {
            ", nominal: not measured on this instrument"
        } else {
            ""
        }
    )?;
    if compiled.transposed_by != 0 {
        writeln!(out, "transposed by {:+} semitones", compiled.transposed_by)?;
    }
    writeln!(out, "\nnotes")?;
    writeln!(
        out,
        "{:>5}  {:<8} {:>7} {:>9} {:>9} {:>9} {:>4}  {:<14} {:>6}",
        "#", "note", "midi", "Hz", "start s", "length s", "vel", "articulation", "line"
    )?;
    for n in &p.notes {
        writeln!(
            out,
            "{:>5}  {:<8} {:>7.2} {:>9.2} {:>9.3} {:>9.3} {:>4}  {:<14} {:>6}",
            n.index,
            n.name(),
            n.midi,
            n.hz,
            n.start_s,
            n.duration_s,
            n.velocity,
            n.articulation.to_string(),
            format!("{}:{}", n.line, n.col)
        )?;
    }
    writeln!(out, "\nkeyframes")?;
    writeln!(
        out,
        "{:>9}  {:<8} {:>12} {:>5}  {:>9}  detail",
        "time s", "action", "position mm", "note", "Hz"
    )?;
    for k in &compiled.keyframes {
        let mut detail = String::new();
        if let Some(s) = &k.slide {
            let _ = write!(
                detail,
                "from {:.2} mm over {:.0} ms ({:?})",
                s.from_mm,
                s.duration_s * 1000.0,
                s.curve
            );
        }
        if let Some(v) = &k.vibrato {
            if !detail.is_empty() {
                detail.push_str("; ");
            }
            let _ = write!(
                detail,
                "vibrato ±{}c {}Hz (±{:.2} mm)",
                v.depth_cents, v.rate_hz, v.amplitude_mm
            );
        }
        writeln!(
            out,
            "{:>9.3}  {:<8} {:>12.2} {:>5}  {:>9.2}  {}",
            k.time_s,
            k.action.as_str(),
            k.position_mm,
            k.note,
            k.hz,
            detail
        )?;
    }
    out.flush()
}
