//! MusicXML (3.1 and 4.0; partwise and timewise; also compressed, `.mxl`) read into a
//! [`Melody`]: one part, one voice of it (and one staff, for a keyboard part), in written
//! order, with its bar lines, repeats and endings, key, metre and tempo changes, ties, tuplets,
//! grace notes, slurs, articulations, ornaments, fermatas, dynamics, wedges and navigation
//! marks.
//!
//! How the music is found:
//!
//! * **Time** is counted in each measure in whole notes, from `<duration>` over the
//!   `<divisions>` in force (which may change from measure to measure); `<backup>` and
//!   `<forward>` move the count, `<chord/>` notes start with the note before. Where the chosen
//!   voice is silent (another voice's time, a `<forward>`), it gets a rest.
//! * **Chords** keep their top note (the instrument plays one); the others are counted in the
//!   header.
//! * **Tuplets**: a note's `<time-modification>` (`actual-notes` in the time of
//!   `normal-notes`) opens a tuplet and keeps it open while the next notes carry the same
//!   ratio; written lengths are the sounding ones times the ratio.
//! * **Transposing instruments**: `<transpose>` (`chromatic`, `diatonic`, `octave-change`)
//!   gives the sounding pitch of the written one (a B♭ clarinet's written D sounds C), and the
//!   key signature moves with it.
//! * **Bar lines**: a measure's right `<barline>` and the next measure's left one make one bar
//!   line: `<repeat direction="backward"/>` ends a repeat, `forward` starts one, `<ending
//!   type="start" number="1">` starts an ending (`"1, 2"`: the first number), light-heavy is the
//!   final bar.
//! * **Navigation**: `<sound>`'s `segno`, `coda`, `tocoda`, `fine`, `dacapo`, `dalsegno`, and
//!   the `<segno/>` and `<coda/>` signs; a D.C. or D.S. in a piece with a Fine becomes
//!   `\dc-al-fine` (`\ds-al-fine`), with a To Coda `\dc-al-coda` (`\ds-al-coda`).
//!
//! Errors and warnings name the measure (its `number`) and the part.

use std::collections::HashSet;
use std::io::Read as _;

use roxmltree::{Document, Node};

use super::{
    Bar, Dropped, Grace, ImportError, Item, Key, MAX_ITEMS, Marks, Melody, Mode, Nav, Ornament,
    Pitch, Tempo,
};
use crate::theory::Frac;

/// Which part, voice and staff to read, and the file's name for messages.
#[derive(Debug, Clone, Default)]
pub struct MusicXmlOptions {
    /// The part: its id (`P1`), its name (case ignored), or its place counting from 1; default
    /// the first part a melody instrument plays, else the first.
    pub part: Option<String>,
    /// The voice (`<voice>`); default the first voice with notes on the chosen staff.
    pub voice: Option<String>,
    /// The staff (`<staff>`, a keyboard part's 1 or 2); default every staff of the voice.
    pub staff: Option<u32>,
    pub file_name: String,
    /// Which note of a chord is kept.
    pub priority: super::Priority,
}

/// One part of a score, as `import --list` shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct PartEntry {
    pub id: String,
    pub name: String,
    /// Notes in it (every voice and staff, chords counted once).
    pub notes: usize,
}

/// The most bytes an `.mxl` member is inflated to (a score is a few megabytes).
const MAX_UNPACKED: u64 = 256 << 20;

/// The text of a MusicXML file's bytes: UTF-8 (its BOM dropped), or UTF-16 with a BOM, as
/// some exporters (Finale among them) write it.
pub fn text_of(bytes: &[u8]) -> Result<String, ImportError> {
    let utf16 = |rest: &[u8], little: bool| -> String {
        let units: Vec<u16> = rest
            .chunks_exact(2)
            .map(|c| {
                if little {
                    u16::from_le_bytes([c[0], c[1]])
                } else {
                    u16::from_be_bytes([c[0], c[1]])
                }
            })
            .collect();
        String::from_utf16_lossy(&units)
    };
    match bytes {
        [0xFF, 0xFE, rest @ ..] => Ok(utf16(rest, true)),
        [0xFE, 0xFF, rest @ ..] => Ok(utf16(rest, false)),
        _ => std::str::from_utf8(bytes)
            .map(|t| t.trim_start_matches('\u{feff}').to_string())
            .map_err(|e| {
                ImportError::MusicXml(format!(
                    "not UTF-8 (invalid byte at offset {}) nor UTF-16 with a byte-order mark; save it as UTF-8 MusicXML",
                    e.valid_up_to()
                ))
            }),
    }
}

/// The MusicXML text inside a compressed `.mxl` file: the root file its
/// `META-INF/container.xml` names, or else the first `.musicxml`/`.xml` member.
pub fn unpack_mxl(bytes: &[u8]) -> Result<String, ImportError> {
    let bad = |e: &dyn std::fmt::Display| {
        ImportError::MusicXml(format!("not a readable .mxl (zip) archive: {e}"))
    };
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| bad(&e))?;
    let mut read_member = |name: &str| -> Result<String, ImportError> {
        let member = archive.by_name(name).map_err(|e| bad(&e))?;
        let mut bytes = Vec::new();
        member
            .take(MAX_UNPACKED)
            .read_to_end(&mut bytes)
            .map_err(|e| ImportError::MusicXml(format!("{name} in the archive: {e}")))?;
        text_of(&bytes).map_err(|e| ImportError::MusicXml(format!("{name} in the archive: {e}")))
    };
    let root = match read_member("META-INF/container.xml") {
        Ok(container) => {
            let doc = Document::parse(&container).map_err(|e| {
                ImportError::MusicXml(format!("META-INF/container.xml in the archive: {e}"))
            })?;
            doc.descendants()
                .find(|n| n.has_tag_name("rootfile"))
                .and_then(|n| n.attribute("full-path"))
                .map(str::to_string)
        }
        Err(_) => None,
    };
    let root = match root {
        Some(root) => root,
        None => {
            let archive = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| bad(&e))?;
            archive
                .file_names()
                .filter(|n| !n.starts_with("META-INF/"))
                .find(|n| n.ends_with(".musicxml") || n.ends_with(".xml"))
                .map(str::to_string)
                .ok_or_else(|| {
                    ImportError::MusicXml(
                        "the archive has no META-INF/container.xml and no .musicxml or .xml file"
                            .into(),
                    )
                })?
        }
    };
    read_member(&root)
}

/// Parses `text`, allowing the DTD declaration every exported file carries.
fn parse(text: &str) -> Result<Document<'_>, ImportError> {
    let options = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..roxmltree::ParsingOptions::default()
    };
    let doc = Document::parse_with_options(text, options).map_err(|e| {
        let pos = e.pos();
        let message = e.to_string();
        let message = message
            .strip_suffix(&format!(" at {}:{}", pos.row, pos.col))
            .unwrap_or(&message);
        ImportError::MusicXml(format!(
            "line {}, column {}: not well-formed XML: {message}",
            pos.row, pos.col
        ))
    })?;
    let root = doc.root_element();
    if !root.has_tag_name("score-partwise") && !root.has_tag_name("score-timewise") {
        return Err(ImportError::MusicXml(format!(
            "the root element is <{}>, not <score-partwise> or <score-timewise>",
            root.tag_name().name()
        )));
    }
    Ok(doc)
}

/// The text of `node`'s first child element named `name`, trimmed.
fn child_text<'a>(node: Node<'a, '_>, name: &str) -> Option<&'a str> {
    node.children()
        .find(|n| n.has_tag_name(name))
        .and_then(|n| n.text())
        .map(str::trim)
}

fn child<'a, 'i>(node: Node<'a, 'i>, name: &str) -> Option<Node<'a, 'i>> {
    node.children().find(|n| n.has_tag_name(name))
}

/// The parts listed in the score's `<part-list>`: id and name.
fn part_list(doc: &Document<'_>) -> Vec<(String, String)> {
    let root = doc.root_element();
    child(root, "part-list")
        .map(|list| {
            list.children()
                .filter(|n| n.has_tag_name("score-part"))
                .filter_map(|p| {
                    let id = p.attribute("id")?.to_string();
                    let mut name = child_text(p, "part-name").unwrap_or("").to_string();
                    if let Some(instrument) = child(p, "score-instrument")
                        .and_then(|i| child_text(i, "instrument-name"))
                        .filter(|i| !i.is_empty() && !name.contains(i))
                    {
                        if name.is_empty() {
                            name = instrument.to_string();
                        } else {
                            name = format!("{name} ({instrument})");
                        }
                    }
                    Some((id, name))
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The measures of part `id`: each `<measure>` (its number and attributes) and the element
/// that holds its music (the measure itself in a partwise score, the part inside it in a
/// timewise one).
fn measures_of<'a, 'i>(doc: &'a Document<'i>, id: &str) -> Vec<(Node<'a, 'i>, Node<'a, 'i>)> {
    let root = doc.root_element();
    if root.has_tag_name("score-partwise") {
        root.children()
            .filter(|n| n.has_tag_name("part") && n.attribute("id") == Some(id))
            .flat_map(|p| p.children().filter(|m| m.has_tag_name("measure")))
            .map(|m| (m, m))
            .collect()
    } else {
        root.children()
            .filter(|n| n.has_tag_name("measure"))
            .filter_map(|m| {
                m.children()
                    .find(|p| p.has_tag_name("part") && p.attribute("id") == Some(id))
                    .map(|p| (m, p))
            })
            .collect()
    }
}

/// The parts of a MusicXML score (for `import --list`).
pub fn parts(text: &str) -> Result<Vec<PartEntry>, ImportError> {
    let doc = parse(text)?;
    Ok(part_list(&doc)
        .into_iter()
        .map(|(id, name)| {
            let notes = measures_of(&doc, &id)
                .iter()
                .flat_map(|(_, music)| music.children())
                .filter(|n| {
                    n.has_tag_name("note")
                        && child(*n, "rest").is_none()
                        && child(*n, "chord").is_none()
                })
                .count();
            PartEntry { id, name, notes }
        })
        .collect())
}

/// Words in a part's name that say a melody instrument plays it.
const MELODY_WORDS: [&str; 18] = [
    "melody",
    "voice",
    "vocal",
    "soprano",
    "singer",
    "flute",
    "piccolo",
    "recorder",
    "whistle",
    "violin",
    "fiddle",
    "oboe",
    "clarinet",
    "sax",
    "trumpet",
    "cornet",
    "lead",
    "otamatone",
];

/// The part `options` asks for, or the default: its id, name and place.
fn choose_part(
    list: &[(String, String)],
    options: &MusicXmlOptions,
) -> Result<(String, String, usize), ImportError> {
    let listing = || {
        list.iter()
            .enumerate()
            .map(|(i, (id, name))| format!("{} = {id} ({name})", i + 1))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if list.is_empty() {
        return Err(ImportError::MusicXml(
            "the score has no parts (no <score-part> in its <part-list>)".into(),
        ));
    }
    let place = match &options.part {
        Some(want) => {
            let by_place = want
                .parse::<usize>()
                .ok()
                .filter(|&n| n >= 1 && n <= list.len())
                .map(|n| n - 1);
            by_place
                .or_else(|| list.iter().position(|(id, _)| id == want))
                .or_else(|| {
                    list.iter()
                        .position(|(_, name)| name.eq_ignore_ascii_case(want))
                })
                .or_else(|| {
                    let want = want.to_lowercase();
                    list.iter()
                        .position(|(_, name)| name.to_lowercase().contains(&want))
                })
                .ok_or_else(|| {
                    ImportError::Choice(format!(
                        "no part {want:?} in {}: its parts are {}",
                        options.file_name,
                        listing()
                    ))
                })?
        }
        None => list
            .iter()
            .position(|(_, name)| {
                let name = name.to_lowercase();
                MELODY_WORDS.iter().any(|w| name.contains(w))
            })
            .unwrap_or(0),
    };
    let (id, name) = list[place].clone();
    Ok((id, name, place))
}

/// The voice and staff of a `<note>` (1 where not written).
fn voice_staff(note: Node<'_, '_>) -> (String, u32) {
    (
        child_text(note, "voice").unwrap_or("1").to_string(),
        child_text(note, "staff")
            .and_then(|s| s.parse().ok())
            .unwrap_or(1),
    )
}

/// A note value's name (`<type>`) in whole notes.
fn type_length(name: &str) -> Option<Frac> {
    let den = match name {
        "maxima" => return Frac::new(8, 1),
        "long" => return Frac::new(4, 1),
        "breve" => return Frac::new(2, 1),
        "whole" => 1,
        "half" => 2,
        "quarter" => 4,
        "eighth" => 8,
        "16th" => 16,
        "32nd" => 32,
        "64th" => 64,
        "128th" => 128,
        "256th" => 256,
        "512th" => 512,
        "1024th" => 1024,
        _ => return None,
    };
    Frac::new(1, den)
}

/// `length` with `dots` dots: the language's own rule (a dotted whole note's length, as a
/// factor), so that a breve or a long, which no score note value names, is dotted alike.
fn dotted(length: Frac, dots: usize) -> Option<Frac> {
    let factor = crate::theory::note_value_length(crate::syntax::ast::NoteValue {
        denominator: 1,
        dots: dots.min(4) as u32,
    });
    length.checked_mul(factor)
}

/// Whether a note's `<notations>` hold a `<tag type="kind">`.
fn marked(notations: &[Node<'_, '_>], tag: &str, kind: &str) -> bool {
    notations.iter().any(|n| {
        n.children()
            .any(|t| t.has_tag_name(tag) && t.attribute("type") == Some(kind))
    })
}

/// `a − b`.
fn minus(a: Frac, b: Frac) -> Option<Frac> {
    a.checked_add(Frac::new(-i128::from(b.num), i128::from(b.den))?)
}

/// The reader's state while it walks the chosen part.
struct Reader<'o> {
    options: &'o MusicXmlOptions,
    part: String,
    voice: String,
    items: Vec<Item>,
    dropped: Dropped,
    warnings: Vec<String>,
    /// `<divisions>`: duration units per quarter note.
    divisions: i64,
    /// `<transpose>`: (chromatic, diatonic) steps from written to sounding.
    transpose: (i32, i32),
    /// Position in the measure (all voices), and where the chosen voice has got to, whole
    /// notes.
    cursor: Frac,
    voice_at: Frac,
    /// The furthest any voice reached in the measure.
    measure_end: Frac,
    /// The measure's number, for messages.
    measure: String,
    grace: Vec<Grace>,
    grace_slash: bool,
    /// The tuplet the notes are in, and whether its start is written yet.
    tuplet: Option<(u32, u32)>,
    tuplet_open: bool,
    slur_open: bool,
    hairpin_open: bool,
    /// The last ending met since the last repeat start (an ending 2 needs an ending 1).
    last_ending: Option<u32>,
    /// The index in `items` of the chosen voice's last note (a chord's top note goes there).
    last_note: Option<usize>,
    /// Navigation marks met, so that a D.C. knows whether there is a Fine or a To Coda.
    navs: HashSet<Nav>,
    /// The previous measure's right bar line, written with the next measure's left one.
    bar_pending: Option<Bar>,
    /// The tempo in force (120 quarters a minute until one is given, as the language's
    /// default), which a metric modulation relates its new beat to.
    tempo: Tempo,
}

impl Reader<'_> {
    fn warn(&mut self, what: String) {
        if self.warnings.len() < 100 {
            self.warnings.push(format!(
                "measure {} of part {}: {what}",
                self.measure, self.part
            ));
        }
    }

    fn push(&mut self, item: Item) -> Result<(), ImportError> {
        if self.items.len() >= MAX_ITEMS {
            return Err(ImportError::MusicXml(format!(
                "measure {} of part {}: more than {MAX_ITEMS} notes and marks; import a part of the score",
                self.measure, self.part
            )));
        }
        self.items.push(item);
        Ok(())
    }

    /// `duration` units as whole notes.
    fn whole(&self, duration: i64) -> Option<Frac> {
        Frac::new(i128::from(duration), i128::from(self.divisions) * 4)
    }

    fn close_tuplet(&mut self) -> Result<(), ImportError> {
        if self.tuplet.take().is_some() && std::mem::take(&mut self.tuplet_open) {
            self.push(Item::TupletEnd)?;
        }
        Ok(())
    }

    /// A rest for the chosen voice's silence up to `to` (another voice's time, a forward).
    fn fill_to(&mut self, to: Frac) -> Result<(), ImportError> {
        if let Some(gap) = minus(to, self.voice_at).filter(|g| g.num > 0) {
            self.close_tuplet()?;
            self.push(Item::Note {
                pitch: None,
                length: gap,
                tie: false,
                marks: Marks::default(),
                grace: Vec::new(),
                appoggiatura: false,
            })?;
            self.last_note = None;
            self.voice_at = to;
        }
        Ok(())
    }

    fn attributes(&mut self, node: Node<'_, '_>) -> Result<(), ImportError> {
        if let Some(d) = child_text(node, "divisions") {
            match d.parse::<f64>() {
                Ok(d) if d >= 1.0 && d.fract() == 0.0 && d < 1e9 => self.divisions = d as i64,
                _ => self.warn(format!(
                    "<divisions>{d}</divisions> is not a whole number of at least 1; kept {}",
                    self.divisions
                )),
            }
        }
        if let Some(t) = child(node, "transpose") {
            let number = |name: &str| {
                child_text(t, name)
                    .and_then(|v| v.parse::<i32>().ok())
                    .unwrap_or(0)
            };
            let octaves = number("octave-change");
            self.transpose = (
                number("chromatic") + 12 * octaves,
                number("diatonic") + 7 * octaves,
            );
        }
        for key in node.children().filter(|n| n.has_tag_name("key")) {
            if key
                .attribute("number")
                .is_some_and(|n| n != "1" && self.options.staff.is_none_or(|s| n != s.to_string()))
            {
                continue;
            }
            match child_text(key, "fifths").and_then(|f| f.parse::<i32>().ok()) {
                Some(fifths) if (-7..=7).contains(&fifths) => {
                    let mode = child_text(key, "mode").unwrap_or("major");
                    let mode = Mode::from_name(mode).unwrap_or_else(|| {
                        self.dropped
                            .add(&format!("key mode {mode:?} (read as major)"));
                        Mode::Major
                    });
                    // A transposing part's written signature, moved to what it sounds.
                    let shift = (self.transpose.0 * 7).rem_euclid(12);
                    let shift = if shift > 6 { shift - 12 } else { shift };
                    let mut fifths = fifths + shift;
                    if fifths > 7 {
                        fifths -= 12;
                    } else if fifths < -7 {
                        fifths += 12;
                    }
                    self.push(Item::Key(Key { fifths, mode }))?;
                }
                _ => self
                    .dropped
                    .add("key signature(s) that are not a number of fifths"),
            }
            break;
        }
        if let Some(time) = child(node, "time") {
            let beats: Option<u32> = child_text(time, "beats").and_then(|b| {
                b.split('+')
                    .map(|x| x.trim().parse::<u32>().ok())
                    .sum::<Option<u32>>()
            });
            let unit = child_text(time, "beat-type").and_then(|u| u.parse::<u32>().ok());
            match (beats, unit) {
                (Some(beats), Some(unit)) if beats > 0 && unit > 0 => {
                    self.push(Item::Time { beats, unit })?
                }
                _ if child(time, "senza-misura").is_some() => self.dropped.add("senza-misura time"),
                _ => self.warn("a <time> without beats and beat-type; ignored".into()),
            }
        }
        Ok(())
    }

    fn direction(&mut self, node: Node<'_, '_>) -> Result<(), ImportError> {
        let staff_ok = child_text(node, "staff")
            .and_then(|s| s.parse::<u32>().ok())
            .is_none_or(|s| self.options.staff.is_none_or(|want| want == s));
        let mut tempo_given = false;
        let mut navs: Vec<Nav> = Vec::new();
        for kind in node
            .children()
            .filter(|n| n.has_tag_name("direction-type"))
            .flat_map(|d| d.children().filter(Node::is_element))
        {
            match kind.tag_name().name() {
                "dynamics" if staff_ok => {
                    for d in kind.children().filter(Node::is_element) {
                        const WORDS: [&str; 8] = ["ppp", "pp", "p", "mp", "mf", "f", "ff", "fff"];
                        match WORDS.iter().find(|w| **w == d.tag_name().name()) {
                            Some(w) => self.push(Item::Dynamic(w))?,
                            None => self
                                .dropped
                                .add(&format!("dynamic <{}/>", d.tag_name().name())),
                        }
                    }
                }
                "wedge" if staff_ok => match kind.attribute("type") {
                    Some("crescendo") => {
                        self.push(Item::Hairpin('<'))?;
                        self.hairpin_open = true;
                    }
                    Some("diminuendo") => {
                        self.push(Item::Hairpin('>'))?;
                        self.hairpin_open = true;
                    }
                    // A stop of a wedge this part's staff did not start is not this voice's.
                    Some("stop") if std::mem::take(&mut self.hairpin_open) => {
                        self.push(Item::Hairpin('!'))?
                    }
                    _ => {}
                },
                "metronome" => {
                    if let Some(tempo) = self.metronome(kind) {
                        self.set_tempo(tempo)?;
                        tempo_given = true;
                    }
                }
                "segno" => navs.push(Nav::Segno),
                "coda" => navs.push(Nav::Coda),
                "words" => {
                    let words = kind.text().unwrap_or("").trim().to_lowercase();
                    let compact: String = words.chars().filter(|c| !c.is_whitespace()).collect();
                    let nav = match compact.as_str() {
                        "fine" => Some(Nav::Fine),
                        "tocoda" | "alcoda" => Some(Nav::ToCoda),
                        "d.c." | "dacapo" => Some(Nav::Dc),
                        "d.s." | "dalsegno" => Some(Nav::Ds),
                        "d.c.alfine" | "dacapoalfine" => Some(Nav::DcAlFine),
                        "d.c.alcoda" | "dacapoalcoda" => Some(Nav::DcAlCoda),
                        "d.s.alfine" | "dalsegnoalfine" => Some(Nav::DsAlFine),
                        "d.s.alcoda" | "dalsegnoalcoda" => Some(Nav::DsAlCoda),
                        _ => None,
                    };
                    navs.extend(nav);
                }
                _ => {}
            }
        }
        if let Some(sound) = child(node, "sound") {
            self.sound(sound, tempo_given, &mut navs)?;
        }
        self.navigation(navs)
    }

    /// A `<metronome>`'s tempo: a beat unit (with its dots) and a number a minute, or a metric
    /// modulation, two beat units and no number (`quarter = dotted quarter`: the second unit
    /// now lasts what the first lasted in the tempo in force, as music21 reads it too).
    fn metronome(&mut self, kind: Node<'_, '_>) -> Option<Tempo> {
        let mut units: Vec<(Option<Frac>, usize)> = Vec::new();
        for n in kind.children().filter(Node::is_element) {
            match n.tag_name().name() {
                "beat-unit" => units.push((n.text().map(str::trim).and_then(type_length), 0)),
                "beat-unit-dot" => {
                    if let Some(last) = units.last_mut() {
                        last.1 += 1;
                    }
                }
                _ => {}
            }
        }
        let units: Option<Vec<Frac>> = units
            .into_iter()
            .map(|(unit, dots)| unit.and_then(|u| dotted(u, dots)))
            .collect();
        let per_minute = child_text(kind, "per-minute").and_then(|p| {
            p.trim_start_matches(['c', 'a', '.', ' '])
                .parse::<f64>()
                .ok()
        });
        match (units.as_deref(), per_minute) {
            (Some(&[beat]), Some(per_minute)) if per_minute > 0.0 => {
                Some(Tempo { beat, per_minute })
            }
            (Some(&[from, to]), None) => {
                // Whole notes a minute now, over the first unit: how many of the first unit
                // (and so of the second) a minute.
                let whole = self.tempo.per_minute * self.tempo.beat.to_f64();
                let per_minute = whole / from.to_f64();
                (per_minute.is_finite() && per_minute > 0.0).then_some(Tempo {
                    beat: to,
                    per_minute,
                })
            }
            _ => {
                self.dropped.add("metronome mark without a tempo");
                None
            }
        }
    }

    /// A tempo from here on, and the tempo in force (a metric modulation is relative to it).
    fn set_tempo(&mut self, tempo: Tempo) -> Result<(), ImportError> {
        self.tempo = tempo;
        self.push(Item::Tempo(tempo))
    }

    /// A `<sound>`: its tempo (unless the direction's metronome gave one) and navigation.
    fn sound(
        &mut self,
        sound: Node<'_, '_>,
        tempo_given: bool,
        navs: &mut Vec<Nav>,
    ) -> Result<(), ImportError> {
        if !tempo_given
            && let Some(per_minute) = sound.attribute("tempo").and_then(|t| t.parse::<f64>().ok())
            && per_minute > 0.0
            && let Some(beat) = Frac::new(1, 4)
        {
            self.set_tempo(Tempo { beat, per_minute })?;
        }
        for (attribute, nav) in [
            ("segno", Nav::Segno),
            ("coda", Nav::Coda),
            ("tocoda", Nav::ToCoda),
            ("fine", Nav::Fine),
            ("dalsegno", Nav::Ds),
            ("dacapo", Nav::Dc),
        ] {
            let given = sound.attribute(attribute);
            if given.is_some_and(|v| attribute != "dacapo" || v == "yes") {
                navs.push(nav);
            }
        }
        Ok(())
    }

    /// The navigation marks of one direction, each once.
    fn navigation(&mut self, navs: Vec<Nav>) -> Result<(), ImportError> {
        let mut seen = HashSet::new();
        for nav in navs {
            // A spelled-out jump and its <sound> are one mark; keep the more precise.
            let same_jump = |a: Nav, b: Nav| a.is_jump() && b.is_jump();
            if seen.iter().any(|&s| s == nav || same_jump(s, nav)) {
                continue;
            }
            seen.insert(nav);
            self.navs.insert(nav);
            self.push(Item::Nav(nav))?;
        }
        Ok(())
    }

    fn note(&mut self, node: Node<'_, '_>) -> Result<(), ImportError> {
        let (voice, staff) = voice_staff(node);
        let chosen = voice == self.voice && self.options.staff.is_none_or(|s| s == staff);
        let is_chord = child(node, "chord").is_some();
        let grace = child(node, "grace");
        let duration = child_text(node, "duration").and_then(|d| d.parse::<f64>().ok());
        let sounding = match (grace, duration) {
            (Some(_), _) => Frac::ZERO,
            (None, Some(d)) if d >= 0.0 && d.fract() == 0.0 && d < 1e12 => {
                self.whole(d as i64).unwrap_or(Frac::ZERO)
            }
            (None, Some(d)) => {
                // A fractional duration (a few exporters round tuplets so): as near as a
                // 1/1000 of the divisions gets.
                self.whole((d * 1000.0).round() as i64)
                    .and_then(|w| w.checked_mul(Frac::new(1, 1000)?))
                    .unwrap_or(Frac::ZERO)
            }
            (None, None) => {
                self.warn("a note without a <duration>; read as having none".into());
                Frac::ZERO
            }
        };
        let start = if is_chord {
            // A chord note starts with the note before it, which has moved the count on.
            minus(self.cursor, sounding).unwrap_or(self.cursor)
        } else {
            self.cursor
        };
        if !is_chord {
            self.cursor = self.cursor.checked_add(sounding).unwrap_or(self.cursor);
            if self.cursor.to_f64() > self.measure_end.to_f64() {
                self.measure_end = self.cursor;
            }
        }
        if !chosen {
            return Ok(());
        }
        if child(node, "cue").is_some() {
            self.dropped.add("cue note(s)");
            return Ok(());
        }
        let pitch = match child(node, "pitch") {
            Some(p) => {
                let step = child_text(p, "step").and_then(|s| "CDEFGAB".find(s));
                let octave = child_text(p, "octave").and_then(|o| o.parse::<i32>().ok());
                let alter = child_text(p, "alter")
                    .and_then(|a| a.parse::<f64>().ok())
                    .unwrap_or(0.0);
                match (step, octave) {
                    (Some(step), Some(octave)) if (0..=9).contains(&octave) => {
                        if alter.fract() != 0.0 {
                            self.dropped
                                .add("microtonal alteration(s) (rounded to a semitone)");
                        }
                        let written = Pitch {
                            step: step as u8,
                            alter: alter.round().clamp(-2.0, 2.0) as i8,
                            octave,
                        };
                        Some(written.transposed(self.transpose.0, self.transpose.1))
                    }
                    _ => {
                        self.warn(
                            "a <pitch> without a step C–B and an octave 0–9; read as a rest".into(),
                        );
                        None
                    }
                }
            }
            None if child(node, "unpitched").is_some() => {
                self.dropped.add("unpitched (percussion) note(s)");
                None
            }
            None => None,
        };
        if let Some(g) = grace {
            let length = child_text(node, "type")
                .and_then(type_length)
                .unwrap_or(Frac::new(1, 8).unwrap_or(Frac::ONE));
            match pitch {
                Some(pitch) if !is_chord => {
                    self.grace.push(Grace { pitch, length });
                    self.grace_slash |= g.attribute("slash") == Some("yes");
                }
                Some(_) => self.dropped.add("grace chord note(s) below the top note"),
                None => {}
            }
            return Ok(());
        }
        let notations: Vec<Node<'_, '_>> = node
            .children()
            .filter(|n| n.has_tag_name("notations"))
            .collect();
        let marks = self.marks(&notations);
        let tie = node
            .children()
            .any(|n| n.has_tag_name("tie") && n.attribute("type") == Some("start"))
            || marked(&notations, "tied", "start");
        if is_chord {
            // Keep the chord's note `priority` says (the top one by default).
            if let (Some(at), Some(p)) = (self.last_note, pitch)
                && let Some(Item::Note {
                    pitch: Some(kept),
                    tie: kept_tie,
                    marks: kept_marks,
                    ..
                }) = self.items.get_mut(at)
            {
                if super::chord_prefers(self.options.priority, *kept, p) {
                    *kept = p;
                    *kept_tie = tie;
                }
                kept_marks.fermata |= marks.fermata;
                self.dropped
                    .add(super::chord_dropped(self.options.priority));
            }
            return Ok(());
        }
        if start.to_f64() < self.voice_at.to_f64() - 1e-12 {
            self.warn(format!(
                "a note of voice {} starts before the one before it ends; dropped",
                self.voice
            ));
            return Ok(());
        }
        self.fill_to(start)?;
        // The tuplet this note is in.
        let ratio = child(node, "time-modification").and_then(|t| {
            let actual = child_text(t, "actual-notes")?.parse::<u32>().ok()?;
            let normal = child_text(t, "normal-notes")?.parse::<u32>().ok()?;
            (actual > 0 && normal > 0 && actual != normal).then_some((actual, normal))
        });
        if self.tuplet != ratio {
            self.close_tuplet()?;
            self.tuplet = ratio;
            self.tuplet_open = false;
        }
        let from_duration = match ratio {
            Some((actual, normal)) => Frac::new(i128::from(actual), i128::from(normal))
                .and_then(|r| sounding.checked_mul(r))
                .unwrap_or(sounding),
            None => sounding,
        };
        // The written value (`<type>`, dots) where it agrees with the duration: exporters round
        // a triplet's durations to whole divisions (171, 170, 171 of 1024 a quarter), which no
        // note value writes.
        let written = child_text(node, "type")
            .and_then(type_length)
            .and_then(|t| dotted(t, node.children().filter(|n| n.has_tag_name("dot")).count()));
        let length = match written {
            Some(w) if (w.to_f64() - from_duration.to_f64()).abs() <= 0.05 * w.to_f64() => w,
            _ => from_duration,
        };
        let (slur_start, slur_stop) = (
            marked(&notations, "slur", "start"),
            marked(&notations, "slur", "stop"),
        );
        if slur_start && !self.slur_open && pitch.is_some() {
            self.push(Item::SlurStart)?;
            self.slur_open = true;
        }
        let grace = std::mem::take(&mut self.grace);
        let appoggiatura = !std::mem::take(&mut self.grace_slash) && !grace.is_empty();
        if length.num > 0 {
            // The tuplet's start goes in with its first note (none: an empty tuplet).
            if let (Some((actual, normal)), false) = (self.tuplet, self.tuplet_open) {
                self.push(Item::TupletStart { actual, normal })?;
                self.tuplet_open = true;
            }
            self.last_note = Some(self.items.len());
            self.push(Item::Note {
                pitch,
                length,
                tie: tie && pitch.is_some(),
                marks,
                grace,
                appoggiatura,
            })?;
            self.voice_at = self.cursor;
        } else if !grace.is_empty() {
            self.dropped.add("grace note(s) before a note of no length");
        }
        let breath = notations.iter().any(|n| {
            n.children()
                .filter(|a| a.has_tag_name("articulations"))
                .any(|a| a.children().any(|b| b.has_tag_name("breath-mark")))
        });
        if breath {
            self.push(Item::Breathe)?;
        }
        if slur_stop && self.slur_open && !slur_start {
            self.push(Item::SlurEnd)?;
            self.slur_open = false;
        }
        if marked(&notations, "tuplet", "stop") {
            self.close_tuplet()?;
        }
        Ok(())
    }

    /// A note's articulations, fermata and ornaments.
    fn marks(&mut self, notations: &[Node<'_, '_>]) -> Marks {
        let mut marks = Marks::default();
        for n in notations
            .iter()
            .flat_map(|n| n.children().filter(Node::is_element))
        {
            match n.tag_name().name() {
                "fermata" => marks.fermata = true,
                "articulations" => {
                    for a in n.children().filter(Node::is_element) {
                        match a.tag_name().name() {
                            "staccato" | "spiccato" => marks.staccato = true,
                            "staccatissimo" => marks.staccatissimo = true,
                            "tenuto" => marks.tenuto = true,
                            "accent" | "strong-accent" => marks.accent = true,
                            "detached-legato" => {
                                marks.staccato = true;
                                marks.tenuto = true;
                            }
                            "breath-mark" | "caesura" => {}
                            other => self.dropped.add(&format!("articulation <{other}/>")),
                        }
                    }
                }
                "ornaments" => {
                    for o in n.children().filter(Node::is_element) {
                        let ornament = match o.tag_name().name() {
                            "trill-mark" => Some(Ornament::Trill),
                            "inverted-mordent" => Some(Ornament::Prall),
                            "mordent" => Some(Ornament::Mordent),
                            "turn" | "delayed-turn" | "inverted-turn" => Some(Ornament::Turn),
                            "wavy-line" | "accidental-mark" => None,
                            other => {
                                self.dropped.add(&format!("ornament <{other}/>"));
                                None
                            }
                        };
                        if ornament.is_some() {
                            marks.ornament = ornament;
                        }
                    }
                }
                _ => {}
            }
        }
        marks
    }

    /// A `<barline>`: what it contributes to the bar line at the measure's start (`left`) or
    /// end.
    fn barline(node: Node<'_, '_>, bar: &mut Bar) {
        match child_text(node, "bar-style") {
            Some("light-heavy") => bar.final_bar = true,
            Some("light-light" | "heavy-light" | "heavy-heavy") => bar.double = true,
            _ => {}
        }
        if let Some(r) = child(node, "repeat") {
            match r.attribute("direction") {
                Some("forward") => bar.repeat_start = true,
                Some("backward") => bar.repeat_end = true,
                _ => {}
            }
        }
        if let Some(e) = child(node, "ending") {
            match e.attribute("type") {
                Some("start") => {
                    bar.ending = e
                        .attribute("number")
                        .and_then(|n| n.split([',', ' ']).find(|s| !s.is_empty()))
                        .and_then(|n| n.trim().parse().ok())
                        .or(Some(1));
                }
                // The ending's end: a double bar unless it repeats.
                Some("stop" | "discontinue") => bar.double = true,
                _ => {}
            }
        }
    }

    fn measure(&mut self, measure: Node<'_, '_>, music: Node<'_, '_>) -> Result<(), ImportError> {
        self.measure = measure.attribute("number").unwrap_or("?").to_string();
        self.cursor = Frac::ZERO;
        self.voice_at = Frac::ZERO;
        self.measure_end = Frac::ZERO;
        // The bar line before it: the last measure's right one and this one's left one.
        let mut before = self.bar_pending.take();
        for b in music
            .children()
            .filter(|n| n.has_tag_name("barline") && n.attribute("location") == Some("left"))
        {
            Self::barline(b, before.get_or_insert_with(Bar::default));
        }
        if let Some(mut bar) = before {
            if bar.repeat_start {
                self.last_ending = None;
            }
            if let Some(n) = bar.ending {
                if n > 1 && self.last_ending != Some(n - 1) {
                    self.dropped
                        .add("ending mark(s) without the ending before them (played as written)");
                    bar.ending = None;
                } else {
                    self.last_ending = Some(n);
                }
            }
            self.close_tuplet()?;
            if bar.repeat_end || bar.repeat_start || bar.ending.is_some() {
                self.close_slur()?;
            }
            self.push(Item::Bar(bar))?;
            self.last_note = None;
        }
        let mut after = Bar::default();
        for node in music.children().filter(Node::is_element) {
            match node.tag_name().name() {
                "attributes" => self.attributes(node)?,
                "note" => self.note(node)?,
                "backup" | "forward" => {
                    let d = child_text(node, "duration")
                        .and_then(|d| d.parse::<f64>().ok())
                        .filter(|d| d.is_finite() && *d >= 0.0)
                        .unwrap_or(0.0);
                    let d = self.whole(d.round() as i64).unwrap_or(Frac::ZERO);
                    let moved = if node.has_tag_name("backup") {
                        minus(self.cursor, d)
                    } else {
                        self.cursor.checked_add(d)
                    };
                    self.cursor = moved.unwrap_or(self.cursor);
                    if self.cursor.num < 0 {
                        self.warn(
                            "a <backup> to before the measure's start; read as its start".into(),
                        );
                        self.cursor = Frac::ZERO;
                    }
                    if self.cursor.to_f64() > self.measure_end.to_f64() {
                        self.measure_end = self.cursor;
                    }
                }
                "direction" => self.direction(node)?,
                "sound" => {
                    let mut navs = Vec::new();
                    self.sound(node, false, &mut navs)?;
                    self.navigation(navs)?;
                }
                "barline" if node.attribute("location") != Some("left") => {
                    if node.attribute("location") == Some("middle") {
                        continue;
                    }
                    Self::barline(node, &mut after);
                }
                _ => {}
            }
        }
        // The voice's silence to the measure's end.
        let end = self.measure_end;
        self.fill_to(end)?;
        self.bar_pending = Some(after);
        Ok(())
    }

    fn close_slur(&mut self) -> Result<(), ImportError> {
        if std::mem::take(&mut self.slur_open) {
            self.push(Item::SlurEnd)?;
        }
        Ok(())
    }
}

/// The chosen part and voice of the MusicXML score `text`.
pub fn read(text: &str, options: &MusicXmlOptions) -> Result<Melody, ImportError> {
    let doc = parse(text)?;
    let list = part_list(&doc);
    let (id, name, place) = choose_part(&list, options)?;
    let measures = measures_of(&doc, &id);
    if measures.is_empty() {
        return Err(ImportError::MusicXml(format!(
            "part {id} ({name}) has no measures"
        )));
    }
    // A part on several staves (a keyboard's) is read one staff at a time: by default the
    // chosen voice's, or else the top one (a keyboard's right hand).
    let pitched: Vec<(String, u32)> = measures
        .iter()
        .flat_map(|(_, m)| m.children())
        .filter(|n| n.has_tag_name("note") && child(*n, "rest").is_none())
        .map(voice_staff)
        .collect();
    let mut staves: Vec<u32> = pitched.iter().map(|(_, s)| *s).collect();
    staves.sort_unstable();
    staves.dedup();
    let staff = options.staff.or_else(|| {
        (staves.len() > 1).then(|| match &options.voice {
            Some(v) => pitched
                .iter()
                .find(|(pv, _)| pv == v)
                .map_or(staves[0], |(_, s)| *s),
            None => staves[0],
        })
    });
    // The voices with notes on a staff (on any: `None`), in the order they first play.
    let voices_on = |staff: Option<u32>| -> Vec<String> {
        let mut voices: Vec<String> = Vec::new();
        for (v, s) in &pitched {
            if staff.is_none_or(|want| want == *s) && !voices.contains(v) {
                voices.push(v.clone());
            }
        }
        voices
    };
    let on_staff = |staff: Option<u32>| staff.map_or(String::new(), |s| format!(" on staff {s}"));
    // A voice asked for that the part does not have is refused, naming those it has (on the
    // staff asked for, or on any).
    if let Some(v) = &options.voice {
        let voices = voices_on(options.staff);
        if !voices.contains(v) {
            return Err(ImportError::Choice(format!(
                "part {id} ({name}) of {} has no voice {v:?}{}; its voices are {}",
                options.file_name,
                on_staff(options.staff),
                voices.join(", ")
            )));
        }
    }
    let options = &MusicXmlOptions {
        staff,
        ..options.clone()
    };
    let voices = voices_on(options.staff);
    let voice = match &options.voice {
        Some(v) => v.clone(),
        None => voices.first().cloned().ok_or_else(|| {
            ImportError::Choice(format!(
                "part {id} ({name}) of {} has no notes{}",
                options.file_name,
                on_staff(options.staff)
            ))
        })?,
    };
    let mut reader = Reader {
        options,
        part: id.clone(),
        voice: voice.clone(),
        items: Vec::new(),
        dropped: Dropped::default(),
        warnings: Vec::new(),
        divisions: 1,
        transpose: (0, 0),
        cursor: Frac::ZERO,
        voice_at: Frac::ZERO,
        measure_end: Frac::ZERO,
        measure: String::new(),
        grace: Vec::new(),
        grace_slash: false,
        tuplet: None,
        tuplet_open: false,
        slur_open: false,
        hairpin_open: false,
        last_ending: None,
        last_note: None,
        navs: HashSet::new(),
        bar_pending: None,
        tempo: Tempo {
            beat: Frac::new(1, 4).expect("1/4"),
            per_minute: 120.0,
        },
    };
    for (measure, music) in &measures {
        reader.measure(*measure, *music)?;
    }
    reader.close_tuplet()?;
    reader.close_slur()?;
    let mut last = reader.bar_pending.take().unwrap_or_default();
    if !last.repeat_end {
        last.final_bar = true;
    }
    reader.push(Item::Bar(last))?;
    if !reader.grace.is_empty() {
        reader
            .dropped
            .add("grace note(s) at the end with no note after them");
    }
    // A D.C. or D.S. goes to the Fine, or to the coda, where the piece has one.
    let (fine, to_coda) = (
        reader.navs.contains(&Nav::Fine),
        reader.navs.contains(&Nav::ToCoda),
    );
    for item in &mut reader.items {
        if let Item::Nav(nav) = item {
            *nav = match (*nav, fine, to_coda) {
                (Nav::Dc, true, _) => Nav::DcAlFine,
                (Nav::Dc, false, true) => Nav::DcAlCoda,
                (Nav::Ds, true, _) => Nav::DsAlFine,
                (Nav::Ds, false, true) => Nav::DsAlCoda,
                (other, _, _) => other,
            };
        }
    }
    let others: Vec<&String> = voices.iter().filter(|v| **v != voice).collect();
    let mut dropped = reader.dropped.lines();
    if !others.is_empty() {
        dropped.push(format!(
            "voice(s) {} of the part (read one with --voice)",
            others
                .iter()
                .map(|v| v.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let other_staves: Vec<String> = staves
        .iter()
        .filter(|&&s| Some(s) != staff)
        .map(u32::to_string)
        .collect();
    if staff.is_some() && !other_staves.is_empty() {
        dropped.push(format!(
            "staff {} of the part (read one with --staff)",
            other_staves.join(", ")
        ));
    }
    if list.len() > 1 {
        dropped.push(format!(
            "{} other part(s) (read one with --part)",
            list.len() - 1
        ));
    }
    let root = doc.root_element();
    let title = child(root, "work")
        .and_then(|w| child_text(w, "work-title"))
        .or_else(|| child_text(root, "movement-title"))
        .filter(|t| !t.is_empty())
        .map(str::to_string);
    let composer = child(root, "identification")
        .and_then(|i| {
            i.children().find(|c| {
                c.has_tag_name("creator") && c.attribute("type").is_none_or(|t| t == "composer")
            })
        })
        .and_then(|c| c.text())
        .map(str::trim)
        .filter(|c| !c.is_empty())
        .map(str::to_string);
    Ok(Melody {
        title,
        composer,
        source: format!(
            "part {} of {} ({id}{}), voice {voice}{}",
            place + 1,
            options.file_name,
            if name.is_empty() {
                String::new()
            } else {
                format!(": {name}")
            },
            options
                .staff
                .map_or(String::new(), |s| format!(", staff {s}"))
        ),
        items: reader.items,
        dropped,
        warnings: reader.warnings,
    })
}
