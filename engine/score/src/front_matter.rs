//! The TOML front matter between `+++` lines: title, composer, tempo, meter, key, tuning and the
//! defaults that the music starts from. Its string values use the same notation as the music
//! (`tempo = "4=100"`), parsed by the same grammar rules.

use serde::Deserialize;
use toml::Spanned;

use crate::diagnostic::{Diagnostic, Span};
use crate::syntax::ast::{
    FrontMatterText, KeyMark, Meter, Mode, NoteValue, SlideCurve, SlideSpec, SlideTime, TempoMark,
    VibratoSpec,
};
use crate::syntax::{self, ValueParser};
use servoscore_grammar::Rule;

/// What the front matter says, with the language defaults filled in.
#[derive(Debug, Clone)]
pub struct Header {
    pub title: Option<String>,
    pub composer: Option<String>,
    pub tempo: TempoMark,
    pub meter: Meter,
    pub key: KeyMark,
    pub a4_hz: f64,
    pub octave: i32,
    pub length: NoteValue,
    pub gate: f64,
    pub velocity: u8,
    pub slide: SlideSpec,
    pub vibrato: Option<VibratoSpec>,
    /// The note value trills, mordents and turns are played in.
    pub ornament: NoteValue,
}

impl Default for Header {
    fn default() -> Header {
        Header {
            title: None,
            composer: None,
            tempo: TempoMark {
                beat: NoteValue {
                    denominator: 4,
                    dots: 0,
                },
                per_minute: 120.0,
            },
            meter: Meter { beats: 4, unit: 4 },
            key: KeyMark {
                letter: 0,
                accidental: 0,
                mode: Mode::Major,
            },
            a4_hz: servoscore_plugin_sdk::pitch::DEFAULT_A4_HZ,
            octave: 4,
            length: NoteValue {
                denominator: 4,
                dots: 0,
            },
            gate: DEFAULT_GATE,
            velocity: crate::theory::DEFAULT_VELOCITY,
            slide: SlideSpec {
                time: Some(SlideTime::Fraction { num: 1, den: 16 }),
                start: None,
                curve: Some(SlideCurve::Linear),
            },
            vibrato: None,
            ornament: NoteValue {
                denominator: 32,
                dots: 0,
            },
        }
    }
}

/// The fraction of a note's time it is pressed when nothing else is said.
pub const DEFAULT_GATE: f64 = 0.9;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    title: Option<String>,
    composer: Option<String>,
    tempo: Option<Spanned<String>>,
    meter: Option<Spanned<String>>,
    key: Option<Spanned<String>>,
    a4: Option<Spanned<f64>>,
    defaults: Option<RawDefaults>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDefaults {
    octave: Option<Spanned<i64>>,
    duration: Option<Spanned<String>>,
    gate: Option<Spanned<String>>,
    velocity: Option<Spanned<i64>>,
    dynamic: Option<Spanned<String>>,
    slide: Option<RawSlide>,
    vibrato: Option<RawVibrato>,
    ornament: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSlide {
    time: Option<Spanned<String>>,
    curve: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVibrato {
    depth: Spanned<String>,
    rate: Spanned<String>,
    delay: Option<Spanned<String>>,
}

/// Reads the front matter (if any); problems become diagnostics and the default is kept.
pub fn read(front: Option<&FrontMatterText>, diags: &mut Vec<Diagnostic>) -> Header {
    let mut header = Header::default();
    let Some(front) = front else {
        return header;
    };
    let raw: Raw = match toml::from_str(&front.text) {
        Ok(raw) => raw,
        Err(err) => {
            let span = err.span().map_or(front.offset..front.offset, |s| {
                front.offset + s.start..front.offset + s.end
            });
            let message = err.message().trim().to_string();
            let mut d = Diagnostic::error(span, format!("front matter: {message}"));
            if let Some(close) = misspelt_field(&message) {
                d = d.with_help(format!("did you mean `{close}`?"));
            }
            if message.contains("unknown field") {
                d = d.with_help(
                    "the front matter knows title, composer, tempo, meter, key, a4 and [defaults] (octave, duration, gate, velocity, dynamic, slide, vibrato, ornament)",
                );
            }
            diags.push(d);
            return header;
        }
    };
    let at = |s: &std::ops::Range<usize>| -> Span { front.offset + s.start..front.offset + s.end };
    let mut values = ValueParser { diags };
    header.title = raw.title;
    header.composer = raw.composer;
    if let Some(tempo) = raw.tempo {
        let span = at(&tempo.span());
        match values.tempo(tempo.get_ref(), span.clone()) {
            Some(t) => header.tempo = t,
            // The value's own check already said what is wrong.
            None if values.diags.last().is_some_and(|x| x.span == span) => {}
            None => bad_value(
                values.diags,
                span,
                "tempo",
                tempo.get_ref(),
                "\"4=100\" or \"4.=60\"",
            ),
        }
    }
    if let Some(meter) = raw.meter {
        let span = at(&meter.span());
        match values.meter(meter.get_ref(), span.clone()) {
            Some(m) => header.meter = m,
            // The value's own check already said what is wrong.
            None if values.diags.last().is_some_and(|x| x.span == span) => {}
            None => bad_value(
                values.diags,
                span,
                "meter",
                meter.get_ref(),
                "\"3/4\" or \"6/8\"",
            ),
        }
    }
    if let Some(key) = raw.key {
        let span = at(&key.span());
        match parse_key(key.get_ref()) {
            Some(k) => header.key = k,
            None => bad_value(
                values.diags,
                span,
                "key",
                key.get_ref(),
                "\"g major\", \"e minor\" or \"d dorian\"",
            ),
        }
    }
    if let Some(a4) = raw.a4 {
        let hz = *a4.get_ref();
        if (300.0..=600.0).contains(&hz) {
            header.a4_hz = hz;
        } else {
            values.diags.push(Diagnostic::error(
                at(&a4.span()),
                format!("a4 = {hz} is not a usable tuning: give the frequency of A4 in Hz, 300–600 (usually 440)"),
            ));
        }
    }
    if let Some(defaults) = raw.defaults {
        read_defaults(defaults, &mut header, &mut values, &at);
    }
    header
}

/// The known field closest to the unknown one in toml's "unknown field `tmpo`, expected one
/// of `title`, `composer`, …", if it is a likely typo.
fn misspelt_field(message: &str) -> Option<&str> {
    let rest = message.strip_prefix("unknown field `")?;
    let (unknown, rest) = rest.split_once('`')?;
    let known = rest.split('`').skip(1).step_by(2);
    crate::eval::closest(unknown, known)
}

/// A note value like `"8."`; `None` with an error naming `field` and the `examples`.
fn note_value(
    value: &Spanned<String>,
    field: &str,
    examples: &str,
    values: &mut ValueParser<'_>,
    at: &dyn Fn(&std::ops::Range<usize>) -> Span,
) -> Option<NoteValue> {
    let v = syntax::parse_value(Rule::length_value, value.get_ref())
        .ok()
        .and_then(|pair| pair.into_inner().next())
        .map(syntax::note_value);
    if v.is_none() {
        bad_value(
            values.diags,
            at(&value.span()),
            field,
            value.get_ref(),
            examples,
        );
    }
    v
}

fn read_defaults(
    d: RawDefaults,
    header: &mut Header,
    values: &mut ValueParser<'_>,
    at: &dyn Fn(&std::ops::Range<usize>) -> Span,
) {
    if let Some(octave) = d.octave {
        match *octave.get_ref() {
            o @ 0..=9 => header.octave = o as i32,
            o => values.diags.push(Diagnostic::error(
                at(&octave.span()),
                format!("defaults.octave = {o}: the octave must be 0–9 (4 is middle C's)"),
            )),
        }
    }
    if let Some(duration) = d.duration
        && let Some(v) = note_value(
            &duration,
            "defaults.duration",
            "\"4\" or \"8.\"",
            values,
            at,
        )
    {
        header.length = v;
    }
    if let Some(ornament) = d.ornament
        && let Some(v) = note_value(
            &ornament,
            "defaults.ornament",
            "\"32\" or \"16\"",
            values,
            at,
        )
    {
        header.ornament = v;
    }
    if let Some(gate) = d.gate {
        let span = at(&gate.span());
        match values.percent(gate.get_ref(), span.clone(), "the gate") {
            Some(g) => header.gate = g,
            None if values.diags.last().is_some_and(|x| x.span == span) => {}
            None => bad_value(
                values.diags,
                span,
                "defaults.gate",
                gate.get_ref(),
                "\"90%\"",
            ),
        }
    }
    if let Some(velocity) = d.velocity {
        match *velocity.get_ref() {
            v @ 1..=127 => header.velocity = v as u8,
            v => values.diags.push(Diagnostic::error(
                at(&velocity.span()),
                format!("defaults.velocity = {v}: a velocity must be 1–127"),
            )),
        }
    }
    if let Some(dynamic) = d.dynamic {
        let text = dynamic.get_ref().trim().trim_start_matches('\\');
        let level = match text {
            "ppp" => Some(crate::syntax::ast::Dynamic::Ppp),
            "pp" => Some(crate::syntax::ast::Dynamic::Pp),
            "p" => Some(crate::syntax::ast::Dynamic::P),
            "mp" => Some(crate::syntax::ast::Dynamic::Mp),
            "mf" => Some(crate::syntax::ast::Dynamic::Mf),
            "f" => Some(crate::syntax::ast::Dynamic::F),
            "ff" => Some(crate::syntax::ast::Dynamic::Ff),
            "fff" => Some(crate::syntax::ast::Dynamic::Fff),
            _ => None,
        };
        match level {
            Some(level) => header.velocity = crate::theory::dynamic_velocity(level),
            None => bad_value(
                values.diags,
                at(&dynamic.span()),
                "defaults.dynamic",
                dynamic.get_ref(),
                "\"mf\" (ppp pp p mp mf f ff fff)",
            ),
        }
    }
    if let Some(slide) = d.slide {
        if let Some(time) = slide.time {
            let span = at(&time.span());
            match values.slide_time(time.get_ref(), span.clone()) {
                Some(t) => header.slide.time = Some(t),
                None if values.diags.last().is_some_and(|x| x.span == span) => {}
                None => bad_value(
                    values.diags,
                    span,
                    "defaults.slide.time",
                    time.get_ref(),
                    "\"1/16\" or \"80ms\"",
                ),
            }
        }
        if let Some(curve) = slide.curve {
            match curve.get_ref().as_str() {
                c @ ("linear" | "exp") => header.slide.curve = Some(syntax::curve_of(c)),
                other => bad_value(
                    values.diags,
                    at(&curve.span()),
                    "defaults.slide.curve",
                    other,
                    "\"linear\" or \"exp\"",
                ),
            }
        }
    }
    if let Some(v) = d.vibrato {
        let depth = parse_unit(v.depth.get_ref(), "c").filter(|d| (0.0..=1200.0).contains(d));
        let rate = parse_unit(v.rate.get_ref(), "Hz")
            .or_else(|| parse_unit(v.rate.get_ref(), "hz"))
            .filter(|r| (0.1..=30.0).contains(r));
        let delay = match &v.delay {
            Some(delay) => parse_unit(delay.get_ref(), "ms")
                .map(|ms| ms / 1000.0)
                .or_else(|| parse_unit(delay.get_ref(), "s"))
                .filter(|d| (0.0..=60.0).contains(d)),
            None => Some(0.0),
        };
        if depth.is_none() {
            bad_value(
                values.diags,
                at(&v.depth.span()),
                "defaults.vibrato.depth",
                v.depth.get_ref(),
                "\"30c\" (0c–1200c)",
            );
        }
        if rate.is_none() {
            bad_value(
                values.diags,
                at(&v.rate.span()),
                "defaults.vibrato.rate",
                v.rate.get_ref(),
                "\"5.5Hz\" (0.1Hz–30Hz)",
            );
        }
        if let (None, Some(delay)) = (delay, &v.delay) {
            bad_value(
                values.diags,
                at(&delay.span()),
                "defaults.vibrato.delay",
                delay.get_ref(),
                "\"150ms\" (0–60s)",
            );
        }
        if let (Some(depth), Some(rate), Some(delay)) = (depth, rate, delay) {
            header.vibrato = (depth > 0.0).then_some(VibratoSpec {
                depth_cents: depth,
                rate_hz: rate,
                delay_s: delay,
            });
        }
    }
}

/// `"30c"` with unit `c` → 30.
fn parse_unit(text: &str, unit: &str) -> Option<f64> {
    text.trim()
        .strip_suffix(unit)?
        .trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
}

/// `"g major"`, `"f# minor"`, `"d dorian"`.
pub fn parse_key(text: &str) -> Option<KeyMark> {
    let pair = syntax::parse_value(Rule::key_value, text).ok()?;
    let mut tonic = None;
    let mut mode = None;
    for p in pair.into_inner() {
        match p.as_rule() {
            Rule::key_tonic => tonic = Some(syntax::key_tonic(p)),
            Rule::mode_name => mode = Some(syntax::mode_of(p.as_str())),
            _ => {}
        }
    }
    let (letter, accidental) = tonic?;
    Some(KeyMark {
        letter,
        accidental,
        mode: mode?,
    })
}

fn bad_value(diags: &mut Vec<Diagnostic>, span: Span, key: &str, found: &str, example: &str) {
    diags.push(Diagnostic::error(
        span,
        format!("front matter {key} = \"{found}\" is not valid: expected something like {example}"),
    ));
}
