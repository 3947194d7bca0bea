//! Stage 4: compiled scores as JSON (for tools) and as tables (for people).

use std::fmt::Write as _;
use std::io::{self, Write as _};

use crate::Compiled;
use crate::eval::{Approach, SlideShape, Vibrato};
use crate::keyframes::{Keyframe, KeyframeVibrato, SlidePath};
use crate::syntax::ast::SlideCurve;

/// The compiled score as pretty-printed JSON: `notes` and `keyframes` plus a header.
pub fn to_json(compiled: &Compiled) -> String {
    let mut out = Vec::new();
    write_json(compiled, &mut out).expect("writing to memory does not fail");
    String::from_utf8(out).expect("the JSON writer writes UTF-8")
}

/// [`to_json`] written to `out` as it is made, 64 KiB at a time (a million-note score is never
/// held as JSON text in memory).
///
/// The JSON is written by hand, in the layout of `serde_json`'s pretty printer (two spaces an
/// indent, `"key": value`, shortest round-trip numbers, `null` for a missing title or a
/// non-finite number): half of `compile --format json`'s time on 10,000 notes went to the
/// generic serializer's per-key escaping and its many small writes. This function is the one
/// definition of the compiled score's JSON shape; docs/score-language.md §22 describes it.
pub fn write_json(compiled: &Compiled, out: &mut dyn io::Write) -> io::Result<()> {
    let p = &compiled.timeline;
    let info = &compiled.instrument;
    let mut w = JsonWriter::new(out);
    w.begin_object();
    w.key("title");
    w.opt_string(p.title.as_deref());
    w.key("composer");
    w.opt_string(p.composer.as_deref());
    w.key("duration_s");
    w.number(p.duration_s);
    w.key("a4_hz");
    w.number(p.a4_hz);
    w.key("transposed_by");
    w.integer(compiled.transposed_by);
    w.key("instrument");
    w.begin_object();
    w.key("name");
    w.string(&info.name);
    w.key("min_hz");
    w.number(info.min_hz);
    w.key("max_hz");
    w.number(info.max_hz);
    w.key("calibration");
    w.string(&info.calibration_source);
    w.key("calibration_nominal");
    w.boolean(info.calibration_nominal);
    w.end_object();
    w.key("notes");
    w.begin_array();
    for n in &p.notes {
        w.element();
        w.begin_object();
        w.key("index");
        w.integer(n.index);
        w.key("name");
        w.string(&n.name());
        w.key("midi");
        w.number(n.midi);
        w.key("hz");
        w.number(n.hz);
        w.key("start_s");
        w.number(n.start_s);
        w.key("duration_s");
        w.number(n.duration_s);
        w.key("velocity");
        w.integer(n.velocity);
        w.key("articulation");
        w.string(&n.articulation.to_string());
        w.key("gate");
        w.number(n.gate);
        w.key("approach");
        w.string(match n.approach {
            Approach::Detached => "detached",
            Approach::Legato => "legato",
            Approach::Slide(_) => "slide",
        });
        if let Approach::Slide(slide) = &n.approach {
            w.key("slide");
            slide_shape(&mut w, slide);
        }
        if let Some(v) = &n.vibrato {
            w.key("vibrato");
            vibrato(&mut w, v);
        }
        w.key("line");
        w.integer(n.line);
        w.key("col");
        w.integer(n.col);
        w.end_object();
        w.flush_if_full()?;
    }
    w.end_array();
    w.key("keyframes");
    w.begin_array();
    for k in &compiled.keyframes {
        w.element();
        keyframe(&mut w, k);
        w.flush_if_full()?;
    }
    w.end_array();
    w.end_object();
    w.buf.push(b'\n');
    w.finish()
}

fn keyframe(w: &mut JsonWriter, k: &Keyframe) {
    w.begin_object();
    w.key("time_s");
    w.number(k.time_s);
    w.key("action");
    w.string(k.action.as_str());
    w.key("position_mm");
    w.number(k.position_mm);
    w.key("note");
    w.integer(k.note);
    w.key("hz");
    w.number(k.hz);
    w.key("depth_mm");
    w.number(k.depth_mm);
    if let Some(s) = &k.slide {
        w.key("slide");
        slide_path(w, s);
    }
    if let Some(v) = &k.vibrato {
        w.key("vibrato");
        keyframe_vibrato(w, v);
    }
    w.end_object();
}

fn slide_path(w: &mut JsonWriter, s: &SlidePath) {
    w.begin_object();
    w.key("start_s");
    w.number(s.start_s);
    w.key("duration_s");
    w.number(s.duration_s);
    w.key("from_mm");
    w.number(s.from_mm);
    w.key("from_hz");
    w.number(s.from_hz);
    w.key("curve");
    w.string(curve_name(s.curve));
    w.end_object();
}

fn keyframe_vibrato(w: &mut JsonWriter, v: &KeyframeVibrato) {
    w.begin_object();
    w.key("depth_cents");
    w.number(v.depth_cents);
    w.key("rate_hz");
    w.number(v.rate_hz);
    w.key("delay_s");
    w.number(v.delay_s);
    w.key("amplitude_mm");
    w.number(v.amplitude_mm);
    w.end_object();
}

fn slide_shape(w: &mut JsonWriter, s: &SlideShape) {
    w.begin_object();
    w.key("start_s");
    w.number(s.start_s);
    w.key("duration_s");
    w.number(s.duration_s);
    w.key("curve");
    w.string(curve_name(s.curve));
    w.end_object();
}

fn vibrato(w: &mut JsonWriter, v: &Vibrato) {
    w.begin_object();
    w.key("depth_cents");
    w.number(v.depth_cents);
    w.key("rate_hz");
    w.number(v.rate_hz);
    w.key("delay_s");
    w.number(v.delay_s);
    w.end_object();
}

fn curve_name(curve: SlideCurve) -> &'static str {
    match curve {
        SlideCurve::Linear => "linear",
        SlideCurve::Exp => "exp",
    }
}

/// A pretty-printing JSON writer into a byte buffer that is handed to the output when it
/// holds 64 KiB. Keys are this module's own identifiers (written without escaping); values
/// that come from the user (titles, names) are escaped.
struct JsonWriter<'o> {
    out: &'o mut dyn io::Write,
    buf: Vec<u8>,
    /// One entry per open object or array: whether it has a member yet.
    open: Vec<bool>,
    numbers: NumberCache,
}

/// The text of numbers written lately, by their bits. A melody's notes repeat a few pitches,
/// lengths, gates and press positions thousands of times, and formatting a float is the
/// writer's costliest step: a hit copies the text instead.
struct NumberCache {
    slots: Box<[NumberText; NumberCache::SLOTS]>,
}

#[derive(Clone, Copy)]
struct NumberText {
    /// `f64::to_bits` of the value; NaN's bits (never cached) mark an empty slot.
    bits: u64,
    len: u8,
    text: [u8; 32],
}

impl NumberCache {
    const SLOTS: usize = 64;

    fn new() -> NumberCache {
        let empty = NumberText {
            bits: f64::NAN.to_bits(),
            len: 0,
            text: [0; 32],
        };
        NumberCache {
            slots: Box::new([empty; NumberCache::SLOTS]),
        }
    }

    /// Writes finite `value` as serde_json does (the shortest text that reads back the same).
    fn write(&mut self, value: f64, buf: &mut Vec<u8>) {
        let bits = value.to_bits();
        // Fibonacci hashing: the top six bits of the product pick the slot.
        let slot = &mut self.slots[(bits.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 58) as usize];
        if slot.bits != bits {
            let mut digits = zmij::Buffer::new();
            let text = digits.format_finite(value).as_bytes();
            if text.len() > slot.text.len() {
                buf.extend_from_slice(text);
                return;
            }
            slot.text[..text.len()].copy_from_slice(text);
            slot.len = text.len() as u8;
            slot.bits = bits;
        }
        buf.extend_from_slice(&slot.text[..slot.len as usize]);
    }
}

/// Enough for one note or keyframe past the 64 KiB mark without growing the buffer.
const FLUSH_AT: usize = 1 << 16;

impl<'o> JsonWriter<'o> {
    fn new(out: &'o mut dyn io::Write) -> JsonWriter<'o> {
        JsonWriter {
            out,
            buf: Vec::with_capacity(FLUSH_AT + 4096),
            open: Vec::new(),
            numbers: NumberCache::new(),
        }
    }

    /// A new line indented to the current depth.
    fn newline(&mut self) {
        // The line break and the indent of any depth up to 31 in one copy.
        const BREAK: &[u8; 63] =
            b"\n                                                              ";
        let mut indent = 2 * self.open.len();
        let first = indent.min(BREAK.len() - 1);
        self.buf.extend_from_slice(&BREAK[..1 + first]);
        indent -= first;
        while indent > 0 {
            let n = indent.min(BREAK.len() - 1);
            self.buf.extend_from_slice(&BREAK[1..1 + n]);
            indent -= n;
        }
    }

    /// Before a member of the innermost object or array: the comma and the new line.
    fn member(&mut self) {
        let top = self
            .open
            .last_mut()
            .expect("a member is inside an object or an array");
        if std::mem::replace(top, true) {
            self.buf.push(b',');
        }
        self.newline();
    }

    fn begin_object(&mut self) {
        self.buf.push(b'{');
        self.open.push(false);
    }

    fn end_object(&mut self) {
        self.close(b'}');
    }

    fn begin_array(&mut self) {
        self.buf.push(b'[');
        self.open.push(false);
    }

    fn end_array(&mut self) {
        self.close(b']');
    }

    /// An empty object or array closes on its own line's end (`[]`), a full one on a new line.
    fn close(&mut self, bracket: u8) {
        if self.open.pop().expect("close matches an open") {
            self.newline();
        }
        self.buf.push(bracket);
    }

    fn element(&mut self) {
        self.member();
    }

    fn key(&mut self, key: &str) {
        debug_assert!(key.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_'));
        self.member();
        self.buf.push(b'"');
        self.buf.extend_from_slice(key.as_bytes());
        self.buf.extend_from_slice(b"\": ");
    }

    fn number(&mut self, value: f64) {
        if value.is_finite() {
            self.numbers.write(value, &mut self.buf);
        } else {
            self.buf.extend_from_slice(b"null");
        }
    }

    fn integer(&mut self, value: impl itoa::Integer) {
        let mut digits = itoa::Buffer::new();
        self.buf.extend_from_slice(digits.format(value).as_bytes());
    }

    fn boolean(&mut self, value: bool) {
        self.buf
            .extend_from_slice(if value { b"true" } else { b"false" });
    }

    fn string(&mut self, value: &str) {
        let plain = value.bytes().all(|b| b >= 0x20 && b != b'"' && b != b'\\');
        if plain {
            self.buf.push(b'"');
            self.buf.extend_from_slice(value.as_bytes());
            self.buf.push(b'"');
        } else {
            serde_json::to_writer(&mut self.buf, value).expect("a string serialises into memory");
        }
    }

    fn opt_string(&mut self, value: Option<&str>) {
        match value {
            Some(s) => self.string(s),
            None => self.buf.extend_from_slice(b"null"),
        }
    }

    fn flush_if_full(&mut self) -> io::Result<()> {
        if self.buf.len() >= FLUSH_AT {
            self.out.write_all(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }

    fn finish(mut self) -> io::Result<()> {
        self.out.write_all(&self.buf)?;
        self.buf.clear();
        self.out.flush()
    }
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

#[cfg(test)]
mod tests {
    //! The hand-written JSON against `serde_json`'s pretty printer on the same data: the
    //! writer this one replaced, kept here as the oracle (the score types derive `Serialize`
    //! in tests only).
    use serde::Serialize;

    use super::*;
    use crate::eval::Note;
    use crate::{CompileOptions, SourceFile, Transpose};

    #[derive(Serialize)]
    struct OracleScore<'a> {
        title: Option<&'a str>,
        composer: Option<&'a str>,
        duration_s: f64,
        a4_hz: f64,
        transposed_by: i32,
        instrument: OracleInstrument<'a>,
        notes: Vec<OracleNote>,
        keyframes: &'a [Keyframe],
    }

    #[derive(Serialize)]
    struct OracleInstrument<'a> {
        name: &'a str,
        min_hz: f64,
        max_hz: f64,
        calibration: &'a str,
        calibration_nominal: bool,
    }

    #[derive(Serialize)]
    struct OracleNote {
        index: usize,
        name: String,
        midi: f64,
        hz: f64,
        start_s: f64,
        duration_s: f64,
        velocity: u8,
        articulation: String,
        gate: f64,
        approach: &'static str,
        #[serde(skip_serializing_if = "Option::is_none")]
        slide: Option<SlideShape>,
        #[serde(skip_serializing_if = "Option::is_none")]
        vibrato: Option<Vibrato>,
        line: usize,
        col: usize,
    }

    fn oracle_note(n: &Note) -> OracleNote {
        OracleNote {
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
        }
    }

    fn oracle(c: &Compiled) -> String {
        let p = &c.timeline;
        let info = &c.instrument;
        let score = OracleScore {
            title: p.title.as_deref(),
            composer: p.composer.as_deref(),
            duration_s: p.duration_s,
            a4_hz: p.a4_hz,
            transposed_by: c.transposed_by,
            instrument: OracleInstrument {
                name: &info.name,
                min_hz: info.min_hz,
                max_hz: info.max_hz,
                calibration: &info.calibration_source,
                calibration_nominal: info.calibration_nominal,
            },
            notes: p.notes.iter().map(oracle_note).collect(),
            keyframes: &c.keyframes,
        };
        serde_json::to_string_pretty(&score).unwrap() + "\n"
    }

    fn compiled(text: &str) -> Compiled {
        let source = SourceFile::new("t.score", text);
        let options = CompileOptions {
            transpose: Transpose::None,
            strict: false,
        };
        let mut otamatone = servoscore_otamatone::Otamatone::default();
        let outcome = crate::compile(&source, &mut otamatone, options);
        let mut compiled = outcome.compiled.expect("the test score compiles");
        // Names from a plugin are the user's text too: escaped like the title.
        compiled.instrument.name.push_str(" \"ribbon\"");
        compiled.instrument.calibration_source.push_str("\\a\tb");
        compiled
    }

    #[test]
    fn every_field_is_written_as_serde_json_writes_it() {
        let scores = [
            // Title and composer to escape; a slide, vibrato in both forms, legato, rests.
            "+++\ntitle = \"Tab\\there \\\"q\\\" \\\\ é \\u0001\"\ncomposer = \"Ünï\"\n+++\n\
             o4 c4 ( d e ) ~> g8 a | \\vib 30c 5.5Hz 150ms c'2 d | \\vib off r4 e-. f-> g--\n\
             \\vib(depth=25c, rate=5Hz, delay=300ms) ( g2 ~>[80ms, curve=exp] b8 g8 ) c1",
            // No front matter: no title, no composer (null).
            "c4 d e f",
            // Nothing played: empty arrays.
            "r1",
        ];
        for text in scores {
            let c = compiled(text);
            assert_eq!(to_json(&c), oracle(&c), "for the score\n{text}");
        }
        let c = compiled(scores[0]);
        assert!(c.keyframes.iter().any(|k| k.slide.is_some()));
        assert!(c.keyframes.iter().any(|k| k.vibrato.is_some()));
        assert!(c.timeline.notes.iter().any(|n| n.vibrato.is_some()));
    }

    #[test]
    fn a_number_that_is_not_finite_is_null() {
        let mut c = compiled("c4 d");
        c.keyframes[0].position_mm = f64::NAN;
        c.keyframes[1].hz = f64::INFINITY;
        let json = to_json(&c);
        assert_eq!(json, oracle(&c));
        assert!(json.contains("\"position_mm\": null"));
    }

    #[test]
    fn a_number_written_again_is_written_as_the_first_time() {
        // 64 slots, 3,000 values seen many times in a scrambled order: every slot is taken
        // by many values in turn, so hits, misses and replacements all happen.
        let values: Vec<f64> = (0..3000)
            .map(|i| match i % 5 {
                0 => i as f64,
                1 => (i as f64).sqrt() * 1e-7,
                2 => -(i as f64) / 7.0,
                3 => 1e300 / (i as f64 + 1.0),
                _ => 440.0 * 2f64.powf((i % 97) as f64 / 12.0),
            })
            .collect();
        let mut out = Vec::new();
        let mut w = JsonWriter::new(&mut out);
        let mut expected = String::new();
        let mut k = 7usize;
        for _ in 0..30_000 {
            k = (k * 1_103_515_245 + 12_345) % 2_147_483_648;
            let v = values[k % values.len()];
            w.number(v);
            w.buf.push(b' ');
            expected.push_str(&serde_json::to_string(&v).unwrap());
            expected.push(' ');
        }
        w.finish().unwrap();
        assert_eq!(String::from_utf8(out).unwrap(), expected);
    }
}
