//! The calibration file format: a TOML file of (frequency, press position) points from which a
//! [`PitchMap`] is built.
//!
//! ```toml
//! # servoscore calibration file
//! instrument = "otamatone"
//! nominal = true           # true: derived from a model, not measured on this instrument
//! source = "how it was made, in words"
//! a4_hz = 440.0            # optional, default 440
//!
//! [model]                  # optional: the parameters of the model a nominal file came from
//! length_mm = 150.0
//!
//! [[point]]
//! hz = 146.83
//! position_mm = 0.0
//!
//! [[point]]
//! hz = 293.66
//! position_mm = 85.7
//! ```
//!
//! A measured file (written by `servoscore calibrate`, the scale search) also says how it was
//! measured, and each point what was measured there:
//!
//! ```toml
//! [measurement]
//! rig = "sim"
//! date = "2026-12-14T09:30:00Z"
//! room = "DC +0.0012 removed; no mains hum (measured on 1.0 s)"   # what listening took out
//! unreached = ["D6 (1174.66 Hz): above the highest pitch the stem gives"]
//! [measurement.search]      # the search's settings (tolerance, PID gains, …): name = number
//! tolerance_cents = 3.0
//! [measurement.detector]    # the pitch detector's settings: name = number
//! window = 705
//!
//! [[point]]
//! hz = 261.63              # the target pitch
//! position_mm = 77.93      # where it is: the map fitted through the measured points
//! measured_hz = 261.71     # what the search measured (median over the listening window)
//! commanded_mm = 77.9      # at this commanded press position
//! spread_cents = 0.4       # the measured pitch's standard deviation
//! residual_cents = -0.6    # the error measured again, pressing at position_mm as a score does
//! search_s = 1.9           # how long the search took
//! steps = 3                # how many corrections it made
//! joints_rad = [0.1, …]    # the joint angles measured while it sounded
//! ```
//!
//! * `instrument` names the instrument the file is for; a plugin may refuse a file for another.
//! * `nominal` is `true` for a calibration computed from a model, `false` for one measured on the
//!   instrument (by hand, or by `servoscore calibrate`, the scale search).
//! * `source` says how the file was made, for people and for `servoscore` to report.
//! * `a4_hz` is the tuning reference the points were named against (only used to write note
//!   names next to the points); 440 if absent.
//! * `[model]` holds numbers describing the model of a nominal calibration; servoscore keeps them
//!   but does not interpret them.
//! * each `[[point]]` is one press position (`position_mm`, in the instrument's own coordinates)
//!   and the frequency it sounds (`hz`). At least two are needed, in any order; the positions must
//!   be strictly monotone in pitch. Integers are accepted where numbers are expected. The other
//!   point keys are optional records of a measurement ([`PointRecord`]); servoscore keeps them
//!   but plays from `hz` and `position_mm` alone.
//! * `[measurement]` is optional: how a measured calibration was made ([`Measurement`]).
//!
//! Unknown keys are errors, so that a misspelt key is not silently ignored. Every error carries
//! the byte range in the text it is about ([`CalibrationError::span`]) where there is one.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::ops::Range;

use serde::Deserialize;
use toml::Spanned;

use crate::pitch::{DEFAULT_A4_HZ, hz_to_midi, note_name};
use crate::pitch_map::{CalibrationPoint, PitchMap, PitchMapError};

/// A loaded calibration: where it came from and the pitch map it defines.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// The instrument it is for, e.g. `"otamatone"`.
    pub instrument: String,
    /// True when derived from a model rather than measured on the instrument.
    pub nominal: bool,
    /// How it was made, in words.
    pub source: String,
    /// The tuning reference the points were named against (default 440).
    pub a4_hz: f64,
    /// The parameters of the model a nominal calibration came from (may be empty).
    pub model: BTreeMap<String, f64>,
    /// The points, as a pitch map.
    pub map: PitchMap,
    /// How the points were measured, if the file says.
    pub measurement: Option<Measurement>,
    /// What was measured at each point, in the order of [`PitchMap::points`] (sorted by pitch):
    /// `None` for a point without a record.
    pub records: Vec<Option<PointRecord>>,
}

/// How a measured calibration was made: the `[measurement]` table.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Measurement {
    /// The rig it was measured on (its name).
    pub rig: String,
    /// When, as an RFC 3339 UTC time.
    pub date: String,
    /// What the listening took out of the room's sound, measured before the first press: its
    /// DC offset and mains hum (absent in files from before the search heard the room).
    #[serde(default)]
    pub room: Option<String>,
    /// The search's settings: tolerance, gains, timings.
    #[serde(default)]
    pub search: BTreeMap<String, f64>,
    /// The pitch detector's settings.
    #[serde(default)]
    pub detector: BTreeMap<String, f64>,
    /// The pitches that could not be measured, each with its reason.
    #[serde(default)]
    pub unreached: Vec<String>,
}

/// What was measured at one calibration point (all optional in the file).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointRecord {
    /// The pitch the search measured, Hz (within its tolerance of the point's `hz`).
    pub measured_hz: Option<f64>,
    /// The commanded press position where it measured it, mm.
    pub commanded_mm: Option<f64>,
    /// The standard deviation of the measured pitch while it was held, cents.
    pub spread_cents: Option<f64>,
    /// The pitch error measured again at the point's `position_mm`, cents.
    pub residual_cents: Option<f64>,
    /// How long the search for this point took, s.
    pub search_s: Option<f64>,
    /// How many corrections the search made.
    pub steps: Option<u32>,
    /// The joint angles measured while the point sounded, rad.
    pub joints_rad: Vec<f64>,
}

impl PointRecord {
    fn is_empty(&self) -> bool {
        *self == PointRecord::default()
    }
}

/// Why a calibration file could not be used. Each message says what to change.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// Not valid TOML, a missing or unknown key, or a value of the wrong type.
    #[error(
        "{message} (a calibration file has `instrument`, `nominal`, `source`, an optional \
         `a4_hz` and `[model]` table, and `[[point]]` entries each with `hz` and `position_mm`)"
    )]
    Toml {
        /// The TOML reader's message, e.g. "missing field `source`".
        message: String,
        span: Option<Range<usize>>,
    },
    /// `instrument = ""`.
    #[error(
        "`instrument` is empty; write the instrument the calibration is for, e.g. \"otamatone\""
    )]
    EmptyInstrument { span: Range<usize> },
    /// The file is for a different instrument than the one loading it.
    #[error(
        "this calibration is for instrument \"{found}\", not \"{expected}\"; use a calibration \
         file made for the {expected}"
    )]
    WrongInstrument {
        expected: String,
        found: String,
        span: Range<usize>,
    },
    /// A point record value (`measured_hz`, `spread_cents`, …) or `[measurement]` setting that is
    /// NaN or infinite.
    #[error("{key} = {value} is not a finite number; write a finite number or remove it")]
    BadRecordValue {
        key: String,
        value: f64,
        span: Range<usize>,
    },
    /// `a4_hz` that is not a positive finite frequency.
    #[error(
        "a4_hz = {a4_hz} is not a usable tuning reference; write a frequency in Hz such as 440"
    )]
    BadA4 { a4_hz: f64, span: Range<usize> },
    /// A `[model]` value that is NaN or infinite.
    #[error("[model] {key} = {value} is not a finite number; write a finite number or remove it")]
    BadModelValue {
        key: String,
        value: f64,
        span: Range<usize>,
    },
    /// The points do not make a pitch map (too few, bad values, duplicates, not monotone).
    #[error("{error}")]
    Points {
        error: PitchMapError,
        /// The offending `[[point]]` field, when one can be named.
        span: Option<Range<usize>>,
    },
}

impl CalibrationError {
    /// The byte range of the calibration text this error is about, if there is one.
    pub fn span(&self) -> Option<Range<usize>> {
        match self {
            CalibrationError::Toml { span, .. } | CalibrationError::Points { span, .. } => {
                span.clone()
            }
            CalibrationError::EmptyInstrument { span }
            | CalibrationError::WrongInstrument { span, .. }
            | CalibrationError::BadA4 { span, .. }
            | CalibrationError::BadModelValue { span, .. }
            | CalibrationError::BadRecordValue { span, .. } => Some(span.clone()),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    instrument: Spanned<String>,
    nominal: bool,
    source: String,
    #[serde(default)]
    a4_hz: Option<Spanned<f64>>,
    #[serde(default)]
    model: BTreeMap<String, Spanned<f64>>,
    #[serde(default)]
    point: Vec<RawPoint>,
    #[serde(default)]
    measurement: Option<Spanned<Measurement>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPoint {
    hz: Spanned<f64>,
    position_mm: Spanned<f64>,
    measured_hz: Option<Spanned<f64>>,
    commanded_mm: Option<Spanned<f64>>,
    spread_cents: Option<Spanned<f64>>,
    residual_cents: Option<Spanned<f64>>,
    search_s: Option<Spanned<f64>>,
    steps: Option<u32>,
    #[serde(default)]
    joints_rad: Vec<Spanned<f64>>,
}

impl RawPoint {
    fn record(&self) -> Result<PointRecord, CalibrationError> {
        let finite = |key: &str, value: &Option<Spanned<f64>>| match value {
            None => Ok(None),
            Some(v) if v.get_ref().is_finite() => Ok(Some(*v.get_ref())),
            Some(v) => Err(CalibrationError::BadRecordValue {
                key: key.to_string(),
                value: *v.get_ref(),
                span: v.span(),
            }),
        };
        let mut joints_rad = Vec::with_capacity(self.joints_rad.len());
        for q in &self.joints_rad {
            joints_rad.push(finite("joints_rad", &Some(q.clone()))?.unwrap_or_default());
        }
        Ok(PointRecord {
            measured_hz: finite("measured_hz", &self.measured_hz)?,
            commanded_mm: finite("commanded_mm", &self.commanded_mm)?,
            spread_cents: finite("spread_cents", &self.spread_cents)?,
            residual_cents: finite("residual_cents", &self.residual_cents)?,
            search_s: finite("search_s", &self.search_s)?,
            steps: self.steps,
            joints_rad,
        })
    }
}

impl Calibration {
    /// A calibration with the default tuning reference (A4 = 440 Hz) and no model parameters.
    pub fn new(
        instrument: impl Into<String>,
        nominal: bool,
        source: impl Into<String>,
        map: PitchMap,
    ) -> Calibration {
        Calibration {
            instrument: instrument.into(),
            nominal,
            source: source.into(),
            a4_hz: DEFAULT_A4_HZ,
            model: BTreeMap::new(),
            records: vec![None; map.points().len()],
            map,
            measurement: None,
        }
    }

    /// Reads a calibration file's text.
    pub fn from_toml_str(text: &str) -> Result<Calibration, CalibrationError> {
        Self::parse(text, None)
    }

    /// Reads a calibration file's text and requires it to be for `instrument`
    /// ([`CalibrationError::WrongInstrument`] otherwise, pointing at the `instrument` value).
    pub fn from_toml_str_for(
        text: &str,
        instrument: &str,
    ) -> Result<Calibration, CalibrationError> {
        Self::parse(text, Some(instrument))
    }

    fn parse(text: &str, expected: Option<&str>) -> Result<Calibration, CalibrationError> {
        let raw: RawCalibration =
            toml::from_str(text).map_err(|e: toml::de::Error| CalibrationError::Toml {
                message: e.message().trim_end().to_string(),
                span: e.span(),
            })?;

        let instrument_span = raw.instrument.span();
        let instrument = raw.instrument.into_inner();
        if instrument.trim().is_empty() {
            return Err(CalibrationError::EmptyInstrument {
                span: instrument_span,
            });
        }
        if let Some(expected) = expected
            && instrument != expected
        {
            return Err(CalibrationError::WrongInstrument {
                expected: expected.to_string(),
                found: instrument,
                span: instrument_span,
            });
        }

        let a4_hz = match raw.a4_hz {
            None => DEFAULT_A4_HZ,
            Some(a4) => {
                let value = *a4.get_ref();
                if !(value.is_finite() && value > 0.0) {
                    return Err(CalibrationError::BadA4 {
                        a4_hz: value,
                        span: a4.span(),
                    });
                }
                value
            }
        };

        let mut model = BTreeMap::new();
        for (key, value) in raw.model {
            let v = *value.get_ref();
            if !v.is_finite() {
                return Err(CalibrationError::BadModelValue {
                    key,
                    value: v,
                    span: value.span(),
                });
            }
            model.insert(key, v);
        }

        let points: Vec<CalibrationPoint> = raw
            .point
            .iter()
            .map(|p| CalibrationPoint {
                hz: *p.hz.get_ref(),
                position_mm: *p.position_mm.get_ref(),
            })
            .collect();
        let map = PitchMap::new(points).map_err(|error| {
            let hz_span = |i: usize| raw.point.get(i).map(|p| p.hz.span());
            let pos_span = |i: usize| raw.point.get(i).map(|p| p.position_mm.span());
            let span = match &error {
                PitchMapError::TooFewPoints { count } => count.checked_sub(1).and_then(hz_span),
                PitchMapError::BadFrequency { index, .. } => hz_span(*index),
                PitchMapError::BadPosition { index, .. } => pos_span(*index),
                PitchMapError::DuplicateFrequency { second_index, .. }
                | PitchMapError::TooClose { second_index, .. } => hz_span(*second_index),
                PitchMapError::NotMonotone { index, .. } => pos_span(*index),
            };
            CalibrationError::Points { error, span }
        })?;

        // Records, in the map's (sorted) order: frequencies are unique, so each finds its point.
        let mut records = vec![None; map.points().len()];
        for p in &raw.point {
            let record = p.record()?;
            if !record.is_empty()
                && let Some(i) = map.points().iter().position(|m| m.hz == *p.hz.get_ref())
            {
                records[i] = Some(record);
            }
        }
        let measurement = match raw.measurement {
            None => None,
            Some(m) => {
                let span = m.span();
                let m = m.into_inner();
                if let Some((key, value)) = m
                    .search
                    .iter()
                    .chain(&m.detector)
                    .find(|(_, v)| !v.is_finite())
                {
                    return Err(CalibrationError::BadRecordValue {
                        key: format!("[measurement] {key}"),
                        value: *value,
                        span,
                    });
                }
                Some(m)
            }
        };

        Ok(Calibration {
            instrument,
            nominal: raw.nominal,
            source: raw.source,
            a4_hz,
            model,
            map,
            measurement,
            records,
        })
    }

    /// The calibration as the text of a calibration file, which [`from_toml_str`] reads back to
    /// the same calibration (numbers are written so that they round-trip exactly). A nominal
    /// calibration starts with a comment block saying that it is not a measurement.
    ///
    /// [`from_toml_str`]: Calibration::from_toml_str
    pub fn to_toml_string(&self) -> String {
        let mut out = String::new();
        out.push_str("# servoscore calibration file\n");
        if self.nominal {
            out.push_str(
                "#\n\
                 # NOMINAL CALIBRATION: derived from a model, NOT measured on a real instrument.\n\
                 # Every instrument differs, so the notes it gives will be out of tune on yours.\n\
                 # Replace it with measurements of your own instrument: `servoscore calibrate`\n\
                 # (the scale search) measures them and writes the file for you.\n",
            );
        } else {
            out.push_str(
                "# Measured calibration: each [[point]] is a pitch (hz) and where to press for it \
                 (position_mm);\n# the other keys of a point record what was measured there.\n",
            );
        }
        out.push('\n');
        let _ = writeln!(out, "instrument = {}", toml_string(&self.instrument));
        let _ = writeln!(out, "nominal = {}", self.nominal);
        let _ = writeln!(out, "source = {}", toml_string(&self.source));
        let _ = writeln!(out, "a4_hz = {}", toml_float(self.a4_hz));
        if !self.model.is_empty() {
            out.push_str("\n[model]\n");
            for (key, value) in &self.model {
                let _ = writeln!(out, "{} = {}", toml_key(key), toml_float(*value));
            }
        }
        if let Some(m) = &self.measurement {
            out.push_str("\n[measurement]\n");
            let _ = writeln!(out, "rig = {}", toml_string(&m.rig));
            let _ = writeln!(out, "date = {}", toml_string(&m.date));
            if let Some(room) = &m.room {
                let _ = writeln!(out, "room = {}", toml_string(room));
            }
            let unreached: Vec<String> = m.unreached.iter().map(|u| toml_string(u)).collect();
            if unreached.is_empty() {
                out.push_str("unreached = []\n");
            } else {
                let _ = writeln!(out, "unreached = [\n    {},\n]", unreached.join(",\n    "));
            }
            for (name, table) in [("search", &m.search), ("detector", &m.detector)] {
                let _ = writeln!(out, "\n[measurement.{name}]");
                for (key, value) in table {
                    let _ = writeln!(out, "{} = {}", toml_key(key), toml_float(*value));
                }
            }
        }
        let a4 = if self.a4_hz.is_finite() && self.a4_hz > 0.0 {
            self.a4_hz
        } else {
            DEFAULT_A4_HZ
        };
        for (i, p) in self.map.points().iter().enumerate() {
            let _ = write!(
                out,
                "\n[[point]]\nhz = {}  # {}\nposition_mm = {}\n",
                toml_float(p.hz),
                note_name(hz_to_midi(p.hz, a4)),
                toml_float(p.position_mm)
            );
            let Some(Some(record)) = self.records.get(i) else {
                continue;
            };
            for (key, value) in [
                ("measured_hz", record.measured_hz),
                ("commanded_mm", record.commanded_mm),
                ("spread_cents", record.spread_cents),
                ("residual_cents", record.residual_cents),
                ("search_s", record.search_s),
            ] {
                if let Some(v) = value {
                    let _ = writeln!(out, "{key} = {}", toml_float(v));
                }
            }
            if let Some(steps) = record.steps {
                let _ = writeln!(out, "steps = {steps}");
            }
            if !record.joints_rad.is_empty() {
                let q: Vec<String> = record.joints_rad.iter().map(|&q| toml_float(q)).collect();
                let _ = writeln!(out, "joints_rad = [{}]", q.join(", "));
            }
        }
        out
    }
}

/// A TOML float that reads back to exactly `v` (Rust's shortest round-trip form, which always has
/// a `.` or an exponent and so stays a float).
fn toml_float(v: f64) -> String {
    if v.is_nan() {
        "nan".to_string()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.to_string()
    } else {
        format!("{v:?}")
    }
}

/// A quoted, escaped TOML string.
fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// A TOML key: bare where allowed, quoted otherwise.
fn toml_key(key: &str) -> String {
    let bare = !key.is_empty()
        && key
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if bare {
        key.to_string()
    } else {
        toml_string(key)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"# servoscore calibration file
instrument = "otamatone"
nominal = false
source = "measured by hand"
a4_hz = 442

[[point]]
hz = 146.83
position_mm = 0.0

[[point]]
hz = 293.66
position_mm = 85

[[point]]
hz = 587.33
position_mm = 128.5
"#;

    fn err(text: &str) -> CalibrationError {
        Calibration::from_toml_str(text).unwrap_err()
    }

    fn spanned<'a>(text: &'a str, e: &CalibrationError) -> &'a str {
        &text[e.span().expect("error has a span")]
    }

    /// `GOOD` with its points replaced.
    fn with_points(points: &[(&str, &str)]) -> String {
        let mut s = String::from("instrument = \"otamatone\"\nnominal = false\nsource = \"x\"\n");
        for (hz, pos) in points {
            s.push_str(&format!("\n[[point]]\nhz = {hz}\nposition_mm = {pos}\n"));
        }
        s
    }

    #[test]
    fn reads_a_good_file() {
        let c = Calibration::from_toml_str(GOOD).unwrap();
        assert_eq!(c.instrument, "otamatone");
        assert!(!c.nominal);
        assert_eq!(c.source, "measured by hand");
        assert_eq!(c.a4_hz, 442.0);
        assert!(c.model.is_empty());
        assert_eq!(c.map.points().len(), 3);
        assert_eq!(c.map.position_mm(293.66), Some(85.0));
    }

    #[test]
    fn a_measured_file_keeps_its_measurement_and_point_records() {
        let mut c = Calibration::from_toml_str(GOOD).unwrap();
        c.measurement = Some(Measurement {
            rig: "sim".into(),
            date: "2026-12-14T09:30:00Z".into(),
            room: Some("DC +0.0012 removed; mains hum at 50.02 Hz subtracted".into()),
            search: BTreeMap::from([("tolerance_cents".to_string(), 3.0)]),
            detector: BTreeMap::from([("window".to_string(), 705.0)]),
            unreached: vec!["D6 (1174.66 Hz): above the stem's highest pitch".into()],
        });
        c.records[1] = Some(PointRecord {
            measured_hz: Some(293.6648),
            commanded_mm: Some(84.9),
            spread_cents: Some(0.41),
            residual_cents: Some(-0.6),
            search_s: Some(1.9),
            steps: Some(3),
            joints_rad: vec![0.1, -0.25, 1.0 / 3.0],
        });
        let text = c.to_toml_string();
        assert!(text.contains("[measurement]\nrig = \"sim\""), "{text}");
        assert!(
            text.contains("steps = 3\njoints_rad = [0.1, -0.25, 0.3333333333333333]"),
            "{text}"
        );
        let back = Calibration::from_toml_str(&text).unwrap();
        assert_eq!(back.measurement, c.measurement);
        assert_eq!(back.records, c.records);
        assert_eq!(back.map, c.map);
        // A record value that is not a number is an error at its place.
        let bad = text.replace("spread_cents = 0.41", "spread_cents = nan");
        let e = err(&bad);
        assert!(e.to_string().contains("spread_cents = NaN"), "{e}");
        assert_eq!(spanned(&bad, &e), "nan");
        // A misspelt key in the table is refused.
        let e = err(&text.replace("rig = \"sim\"", "rgi = \"sim\""));
        assert!(e.to_string().contains("unknown field `rgi`"), "{e}");
    }

    #[test]
    fn a4_defaults_to_440_and_model_is_kept() {
        let text = "instrument = \"otamatone\"\nnominal = true\nsource = \"model\"\n\
                    [model]\nlength_mm = 150\nf_head_hz = 1174.66\n\
                    [[point]]\nhz = 100\nposition_mm = 1\n[[point]]\nhz = 200\nposition_mm = 2\n";
        let c = Calibration::from_toml_str(text).unwrap();
        assert_eq!(c.a4_hz, 440.0);
        assert_eq!(c.model.get("length_mm"), Some(&150.0));
        assert_eq!(c.model.get("f_head_hz"), Some(&1174.66));
    }

    #[test]
    fn round_trips_through_text() {
        let mut c = Calibration::from_toml_str(GOOD).unwrap();
        c.nominal = true;
        c.source = "a \"quoted\" source\nover two lines".to_string();
        c.model.insert("r0_over_rho_mm".into(), 150.0 / 7.0);
        c.model.insert("odd key".into(), -1.5e-20);
        let text = c.to_toml_string();
        assert!(text.starts_with("# servoscore calibration file\n#\n# NOMINAL CALIBRATION"));
        assert!(text.contains("hz = 293.66  # D4"), "{text}");
        let back = Calibration::from_toml_str(&text).unwrap();
        assert_eq!(back.instrument, c.instrument);
        assert_eq!(back.nominal, c.nominal);
        assert_eq!(back.source, c.source);
        assert_eq!(back.a4_hz, c.a4_hz);
        assert_eq!(back.model, c.model);
        assert_eq!(back.map, c.map);

        let measured = Calibration::from_toml_str(GOOD).unwrap().to_toml_string();
        assert!(!measured.contains("NOMINAL"));
        assert_eq!(
            Calibration::from_toml_str(&measured).unwrap().map,
            Calibration::from_toml_str(GOOD).unwrap().map
        );
    }

    #[test]
    fn new_uses_defaults() {
        let map = Calibration::from_toml_str(GOOD).unwrap().map;
        let c = Calibration::new("otamatone", true, "test", map);
        assert_eq!(c.a4_hz, 440.0);
        assert!(c.model.is_empty());
    }

    #[test]
    fn syntax_error_has_span() {
        let text = "instrument = \"otamatone\nnominal = true\n";
        let e = err(text);
        assert!(matches!(e, CalibrationError::Toml { .. }), "{e:?}");
        assert!(e.span().is_some());
    }

    #[test]
    fn missing_key() {
        let text = "instrument = \"otamatone\"\nnominal = true\n";
        let e = err(text);
        assert!(e.to_string().contains("missing field `source`"), "{e}");
    }

    #[test]
    fn unknown_keys_are_rejected() {
        let text = GOOD.replace("a4_hz = 442", "a4hz = 442");
        let e = err(&text);
        assert!(e.to_string().contains("unknown field `a4hz`"), "{e}");
        assert_eq!(spanned(&text, &e), "a4hz");

        let text = GOOD.replace("position_mm = 85\n", "position_mm = 85\nforce = 2\n");
        let e = err(&text);
        assert!(e.to_string().contains("unknown field `force`"), "{e}");
        assert_eq!(spanned(&text, &e), "force");
    }

    #[test]
    fn wrong_type() {
        let text = GOOD.replace("hz = 293.66", "hz = \"D4\"");
        let e = err(&text);
        assert!(matches!(e, CalibrationError::Toml { .. }));
        assert_eq!(spanned(&text, &e), "\"D4\"");
        let text = GOOD.replace(
            "[[point]]\nhz = 146.83",
            "[model]\nname = \"x\"\n[[point]]\nhz = 146.83",
        );
        assert!(matches!(err(&text), CalibrationError::Toml { .. }));
    }

    #[test]
    fn empty_and_wrong_instrument() {
        let text = GOOD.replace("\"otamatone\"", "\"  \"");
        let e = err(&text);
        assert!(matches!(e, CalibrationError::EmptyInstrument { .. }));
        assert_eq!(spanned(&text, &e), "\"  \"");

        let text = GOOD.replace("\"otamatone\"", "\"theremin\"");
        assert!(Calibration::from_toml_str(&text).is_ok());
        let e = Calibration::from_toml_str_for(&text, "otamatone").unwrap_err();
        assert_eq!(
            e.to_string(),
            "this calibration is for instrument \"theremin\", not \"otamatone\"; use a \
             calibration file made for the otamatone"
        );
        assert_eq!(spanned(&text, &e), "\"theremin\"");
        assert!(Calibration::from_toml_str_for(GOOD, "otamatone").is_ok());
    }

    #[test]
    fn bad_a4() {
        for bad in ["0", "-440", "nan", "inf"] {
            let text = GOOD.replace("a4_hz = 442", &format!("a4_hz = {bad}"));
            let e = err(&text);
            assert!(matches!(e, CalibrationError::BadA4 { .. }), "{bad}: {e:?}");
            assert_eq!(spanned(&text, &e), bad);
        }
    }

    #[test]
    fn bad_model_value() {
        let text = GOOD.replace(
            "[[point]]\nhz = 146.83",
            "[model]\nlength_mm = nan\n[[point]]\nhz = 146.83",
        );
        let e = err(&text);
        assert!(matches!(e, CalibrationError::BadModelValue { .. }), "{e:?}");
        assert_eq!(spanned(&text, &e), "nan");
    }

    #[test]
    fn too_few_points() {
        let e = err(&with_points(&[]));
        assert!(matches!(
            e,
            CalibrationError::Points {
                error: PitchMapError::TooFewPoints { count: 0 },
                span: None
            }
        ));
        let text = with_points(&[("100", "1")]);
        let e = err(&text);
        assert!(e.to_string().contains("at least 2"), "{e}");
        assert_eq!(spanned(&text, &e), "100");
    }

    #[test]
    fn bad_frequency_and_position() {
        let text = with_points(&[("100", "1"), ("-5", "2")]);
        let e = err(&text);
        assert!(
            e.to_string().starts_with("calibration point 2 has hz = -5"),
            "{e}"
        );
        assert_eq!(spanned(&text, &e), "-5");

        let text = with_points(&[("100", "1"), ("nan", "2")]);
        assert_eq!(spanned(&text, &err(&text)), "nan");

        let text = with_points(&[("100", "inf"), ("200", "2")]);
        let e = err(&text);
        assert!(matches!(
            e,
            CalibrationError::Points {
                error: PitchMapError::BadPosition { index: 0, .. },
                ..
            }
        ));
        assert_eq!(spanned(&text, &e), "inf");
    }

    #[test]
    fn duplicate_frequency() {
        let text = with_points(&[("100", "1"), ("200.0", "2"), ("200", "3")]);
        let e = err(&text);
        assert!(
            e.to_string()
                .starts_with("calibration points 2 and 3 both have hz = 200;"),
            "{e}"
        );
        // Points at the second of the two.
        let span = e.span().unwrap();
        assert_eq!(&text[span.clone()], "200");
        assert!(span.start > text.find("200.0").unwrap());
    }

    #[test]
    fn not_monotone_points_at_the_offending_entry() {
        let text = with_points(&[("100", "90"), ("150", "75"), ("200", "80"), ("300", "60")]);
        let e = err(&text);
        assert_eq!(
            e.to_string(),
            "calibration point 3 (hz = 200) is not monotone: position 80 mm after 75 mm (at 150 \
             Hz); the positions must all increase or all decrease with pitch, and the other \
             points decrease"
        );
        let span = e.span().unwrap();
        assert_eq!(&text[span.clone()], "80");
        let third = text.match_indices("[[point]]").nth(2).unwrap().0;
        let fourth = text.match_indices("[[point]]").nth(3).unwrap().0;
        assert!(span.start > third && span.end < fourth);
    }
}
