//! ABC (standard 2.1) tunes as a [`Melody`]: the header (X T C M L Q K, with modes and
//! explicit accidentals), notes with octave marks and accidentals that hold to the end of the
//! bar (in every octave, as abc2midi plays them; `%%propagate-accidentals` and abc2midi's
//! `%%MIDI nobarlines` narrow that),
//! lengths and broken rhythm, tuplets `(3abc` and `(p:q:r`, ties, slurs, chords (the top
//! note), grace notes, rests `z x Z X`, bar lines, repeats and endings, inline fields,
//! decorations (`.` `H` `L` `T` `M` `P` `~` `!…!` `+…+`, the ornaments and navigation marks
//! among them), comments and `%%` directives, voices (one is chosen) and several tunes per
//! file.
//!
//! Everything that cannot be kept is counted in the melody's `dropped`; a character that is no
//! ABC is skipped with a warning naming its line and column. docs/import.md says what was
//! measured against abc2midi.

use std::collections::HashMap;

use super::{
    Bar, Dropped, Grace, ImportError, Item, Key, Marks, Melody, Mode, Nav, Ornament, Pitch, Tempo,
};
use crate::theory::Frac;

/// `%%propagate-accidentals`: which notes after an accidental in its bar it applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Propagate {
    /// Only the note it is written on.
    Not,
    /// The same letter in the same octave.
    Octave,
    /// The same letter in every octave (the default).
    Pitch,
}

impl Propagate {
    fn word(self) -> &'static str {
        match self {
            Propagate::Not => "not",
            Propagate::Octave => "octave",
            Propagate::Pitch => "pitch",
        }
    }
}

/// Which tune and voice to read.
#[derive(Debug, Clone, Default)]
pub struct AbcOptions {
    /// `X:` number or a part of the title (case ignored); the first tune without.
    pub tune: Option<String>,
    /// `V:` id, or its position (1 = the first voice); the first voice with notes without.
    pub voice: Option<String>,
    /// The file's name, for the header comment.
    pub file_name: String,
    /// Which note of a chord `[CEG]` is kept.
    pub priority: super::Priority,
}

/// One tune of a file, for `--list`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TuneEntry {
    pub number: String,
    pub title: String,
    /// The line of its `X:` (1-based).
    pub line: usize,
}

/// The tunes of an ABC file, in order. A file without `X:` lines is one tune.
pub fn tunes(text: &str) -> Vec<TuneEntry> {
    let mut out: Vec<TuneEntry> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if let Some(rest) = field(line, 'X') {
            out.push(TuneEntry {
                number: rest.trim().to_string(),
                title: String::new(),
                line: i + 1,
            });
        } else if let Some(rest) = field(line, 'T')
            && let Some(t) = out.last_mut().filter(|t| t.title.is_empty())
        {
            t.title = rest.trim().to_string();
        }
    }
    if out.is_empty() {
        let title = text
            .lines()
            .find_map(|l| field(l, 'T'))
            .unwrap_or("")
            .trim()
            .to_string();
        out.push(TuneEntry {
            number: String::new(),
            title,
            line: 1,
        });
    }
    out
}

/// `line`'s value when it is the field `name:` (`X:3` → `3`).
fn field(line: &str, name: char) -> Option<&str> {
    let mut chars = line.chars();
    (chars.next() == Some(name) && chars.next() == Some(':')).then(|| &line[2..])
}

/// Reads the chosen tune of `text`.
pub fn read(text: &str, options: &AbcOptions) -> Result<Melody, ImportError> {
    let text = text.trim_start_matches('\u{feff}');
    let list = tunes(text);
    let entry = match &options.tune {
        None => &list[0],
        Some(want) => {
            let lower = want.to_lowercase();
            list.iter()
                .find(|t| t.number == *want)
                .or_else(|| list.iter().find(|t| t.title.to_lowercase().contains(&lower)))
                .ok_or_else(|| {
                    ImportError::Choice(format!(
                        "no tune X:{want} (or with '{want}' in its title) in {}; `servoscore import {} --list` lists its {} tune(s)",
                        options.file_name,
                        options.file_name,
                        list.len()
                    ))
                })?
        }
    };
    let lines: Vec<&str> = text.lines().collect();
    let start = entry.line - 1;
    // The tune runs to the next X: line or the first blank line after its header.
    let mut reader = Reader::new(options, entry);
    let mut in_header = true;
    for (i, raw) in lines.iter().enumerate().skip(start) {
        if i > start && field(raw, 'X').is_some() {
            break;
        }
        if raw.trim().is_empty() {
            if i > start && (!in_header || reader.seen_key) {
                break;
            }
            continue;
        }
        reader.line(i + 1, raw, &mut in_header);
        if reader.melody.items.len() > super::MAX_ITEMS {
            return Err(ImportError::Abc {
                line: i + 1,
                column: 1,
                message: format!(
                    "more than {} notes and marks: too long to import",
                    super::MAX_ITEMS
                ),
            });
        }
    }
    reader.finish()
}

struct Reader {
    melody: Melody,
    /// Which note of a chord is kept.
    priority: super::Priority,
    dropped: Dropped,
    seen_key: bool,
    unit: Frac,
    unit_set: bool,
    meter: Option<(u32, u32)>,
    /// The signature's alteration of each letter (with K:'s explicit accidentals).
    signature: [i8; 7],
    /// Accidentals written in this bar, by (letter, octave); the octave is 0 for all when they
    /// hold in every octave (`propagate`).
    bar_accidentals: HashMap<(u8, i32), i8>,
    /// Which later notes of the bar an accidental applies to.
    propagate: Propagate,
    /// A `~` (roll) waits for its note.
    pending_roll: bool,
    /// Grace notes whose note has not come yet (a decoration stood between them).
    pending_grace: Vec<Grace>,
    /// The factor the next note's length takes from a broken rhythm before it.
    broken_next: Option<Frac>,
    /// Notes left in the open tuplet.
    tuplet_left: u32,
    /// The voice read, once known, and the voice the text is in now.
    chosen_voice: Option<String>,
    /// A header field is being read: what it gives (a tempo, a key, a metre) is the tune's,
    /// whichever voice a `V:` in the header named last.
    header_field: bool,
    voice: Option<String>,
    voices_seen: Vec<String>,
    want_voice: Option<String>,
    /// The last note written was tied, with this pitch (an accidental carries over a tie).
    tied_from: Option<Pitch>,
    /// Decorations waiting for their note.
    pending_marks: Marks,
    /// `!coda!` seen once: the next one is where the coda starts.
    coda_seen: bool,
    last_note: Option<usize>,
}

impl Reader {
    fn new(options: &AbcOptions, entry: &TuneEntry) -> Reader {
        let source = if entry.number.is_empty() {
            options.file_name.clone()
        } else {
            format!("tune X:{} of {}", entry.number, options.file_name)
        };
        Reader {
            melody: Melody {
                source,
                ..Melody::default()
            },
            dropped: Dropped::default(),
            seen_key: false,
            unit: Frac { num: 1, den: 8 },
            unit_set: false,
            meter: None,
            signature: [0; 7],
            bar_accidentals: HashMap::new(),
            propagate: Propagate::Pitch,
            pending_roll: false,
            pending_grace: Vec::new(),
            broken_next: None,
            tuplet_left: 0,
            chosen_voice: None,
            header_field: false,
            voice: None,
            voices_seen: Vec::new(),
            want_voice: options.voice.clone(),
            priority: options.priority,
            tied_from: None,
            pending_marks: Marks::default(),
            coda_seen: false,
            last_note: None,
        }
    }

    fn warn(&mut self, line: usize, column: usize, message: impl std::fmt::Display) {
        if self.melody.warnings.len() < 200 {
            self.melody
                .warnings
                .push(format!("line {line}, column {column}: {message}"));
        }
    }

    /// Whether the text now belongs to the voice read.
    fn reading(&self) -> bool {
        match (&self.chosen_voice, &self.voice) {
            (Some(c), Some(v)) => c == v,
            (Some(_), None) => self.voices_seen.is_empty(),
            (None, _) => true,
        }
    }

    fn push(&mut self, item: Item) {
        if self.header_field || self.reading() {
            self.melody.items.push(item);
        }
    }

    fn line(&mut self, number: usize, raw: &str, in_header: &mut bool) {
        let line = raw.trim_end_matches(['\r', '\n']);
        if let Some(value) = line.strip_prefix("%%propagate-accidentals") {
            match value.trim() {
                "not" => self.propagate = Propagate::Not,
                "octave" => self.propagate = Propagate::Octave,
                "pitch" => self.propagate = Propagate::Pitch,
                other => self.melody.warnings.push(format!(
                    "line {number}: %%propagate-accidentals {other}: expected not, octave or pitch; kept {}",
                    self.propagate.word()
                )),
            }
            return;
        }
        // abc2midi's `%%MIDI nobarlines` (early music without bar lines): an accidental is for
        // the note it is written on only, until `%%MIDI barlines`.
        if let Some(value) = line.strip_prefix("%%MIDI") {
            match value.split_whitespace().next() {
                Some("nobarlines") => self.propagate = Propagate::Not,
                Some("barlines") => self.propagate = Propagate::Pitch,
                _ => {}
            }
            return;
        }
        if line.starts_with('%') {
            return;
        }
        let is_field = line.len() >= 2
            && line.as_bytes()[1] == b':'
            && line.as_bytes()[0].is_ascii_alphabetic()
            && !(line.starts_with('|') || line.starts_with(':'));
        if is_field {
            let name = line.as_bytes()[0] as char;
            let value = strip_comment(&line[2..]);
            self.header_field = *in_header;
            self.field(number, name, value, *in_header);
            self.header_field = false;
            if name == 'K' {
                *in_header = false;
            }
            return;
        }
        if *in_header {
            // Music before K: (the standard wants K: last in the header): read it as music.
            *in_header = false;
        }
        self.music(number, line);
    }

    fn field(&mut self, line: usize, name: char, value: &str, header: bool) {
        let value = value.trim();
        match name {
            'T' if header && self.melody.title.is_none() => {
                self.melody.title = Some(value.to_string())
            }
            'C' if header && self.melody.composer.is_none() => {
                self.melody.composer = Some(value.to_string())
            }
            'M' => self.meter_field(line, value),
            'L' => match parse_fraction(value) {
                Some(f) if f.num > 0 => {
                    self.unit = f;
                    self.unit_set = true;
                }
                _ => self.warn(
                    line,
                    3,
                    format!("L:{value} is no length like 1/8; kept 1/8"),
                ),
            },
            'Q' => self.tempo_field(line, value),
            'K' => self.key_field(line, value),
            'V' => self.voice_field(value, header),
            'P' if header => self
                .dropped
                .add("the P: play order (the parts are read once, in written order)"),
            'X' | 'T' | 'C' | 'P' | 'w' | 'W' | 'N' | 'Z' | 'S' | 'O' | 'A' | 'B' | 'D' | 'F'
            | 'G' | 'H' | 'R' | 'I' | 'U' | 'm' | 'r' | 's' => {}
            _ => {}
        }
    }

    fn meter_field(&mut self, line: usize, value: &str) {
        let meter = match value {
            "C" => Some((4, 4)),
            "C|" => Some((2, 2)),
            v if v.eq_ignore_ascii_case("none") || v.is_empty() => None,
            v => {
                let v = v.split_whitespace().next().unwrap_or("");
                let (top, bottom) = v.split_once('/').unwrap_or((v, ""));
                let top: Option<u32> = top
                    .trim_matches(['(', ')'])
                    .split('+')
                    .map(|t| t.trim().parse::<u32>().ok())
                    .sum();
                match (top, bottom.trim().parse::<u32>().ok()) {
                    (Some(t), Some(b)) if t > 0 && b > 0 => Some((t, b)),
                    _ => {
                        self.warn(line, 3, format!("M:{value} is no metre like 6/8; ignored"));
                        return;
                    }
                }
            }
        };
        if !self.unit_set && !self.seen_key {
            self.unit = match meter {
                Some((t, b)) if (t as f64) / (b as f64) < 0.75 => Frac { num: 1, den: 16 },
                _ => Frac { num: 1, den: 8 },
            };
        }
        self.meter = meter;
        if let Some((beats, unit)) = meter {
            self.push(Item::Time { beats, unit });
        }
    }

    fn tempo_field(&mut self, line: usize, value: &str) {
        // Text in quotes is a tempo's name ("Allegro"): dropped.
        let mut plain = String::new();
        let mut in_quote = false;
        for c in value.chars() {
            if c == '"' {
                in_quote = !in_quote;
            } else if !in_quote {
                plain.push(c);
            }
        }
        let plain = plain.trim();
        let (beat, number) = match plain.split_once('=') {
            Some((left, right)) => {
                let left = left.trim();
                let beat = if left.eq_ignore_ascii_case("c") || left.eq_ignore_ascii_case("l") {
                    Some(self.unit)
                } else {
                    left.split_whitespace()
                        .map(parse_fraction)
                        .try_fold(Frac::ZERO, |acc, f| acc.checked_add(f?))
                };
                (beat, right.trim())
            }
            None => (Some(self.unit), plain),
        };
        let per_minute: Option<f64> = number
            .split_whitespace()
            .next()
            .and_then(|n| n.parse().ok());
        match (beat, per_minute) {
            (Some(beat), Some(per_minute)) if beat.num > 0 && per_minute > 0.0 => {
                self.push(Item::Tempo(Tempo { beat, per_minute }))
            }
            _ if plain.is_empty() => {}
            _ => self.warn(
                line,
                3,
                format!("Q:{value} is no tempo like 1/4=120; ignored"),
            ),
        }
    }

    fn key_field(&mut self, line: usize, value: &str) {
        self.seen_key = true;
        // Explicit accidentals may be written onto the key (`K:Dmix=c`, `K:D^g`): apart.
        let mut split: Vec<&str> = Vec::new();
        for (n, word) in value.split_whitespace().enumerate() {
            let cut = (n == 0 && word.starts_with(|c: char| ('A'..='G').contains(&c)))
                .then(|| word.find(['^', '_', '=']))
                .flatten()
                .filter(|&at| at > 0);
            match cut {
                Some(at) => {
                    split.push(&word[..at]);
                    let mut rest = &word[at..];
                    while !rest.is_empty() {
                        let next = rest[1..].find(['^', '_', '=']).map_or(rest.len(), |i| {
                            // `^^f`, `__b`: a double accidental stays whole.
                            let i = i + 1;
                            if rest[..i].chars().all(|c| "^_".contains(c)) {
                                rest[i..]
                                    .find(|c: char| c.is_ascii_alphabetic())
                                    .map_or(rest.len(), |j| i + j + 1)
                            } else {
                                i
                            }
                        });
                        split.push(&rest[..next]);
                        rest = &rest[next..];
                    }
                }
                None => split.push(word),
            }
        }
        // A second K: before the first note (a header written twice) replaces the first.
        if matches!(self.melody.items.last(), Some(Item::Key(_))) {
            self.melody.items.pop();
        }
        let mut words = split.into_iter().peekable();
        let mut key = Key::C_MAJOR;
        let mut signature;
        let first = words.peek().copied().unwrap_or("");
        let tonic = first.chars().next().filter(|c| ('A'..='G').contains(c));
        if first.eq_ignore_ascii_case("none") || first.is_empty() || first.contains('=') {
            if first.eq_ignore_ascii_case("none") {
                words.next();
            }
            signature = [0; 7];
        } else if first == "HP" || first == "Hp" {
            // Highland pipes: HP has no signature printed, Hp F# C# and G natural.
            words.next();
            key = Key {
                fifths: if first == "Hp" { 2 } else { 0 },
                mode: Mode::Mixolydian,
            };
            signature = key.alters();
        } else if let Some(t) = tonic {
            words.next();
            let rest = &first[1..];
            let (alter, mode_text) = match rest.chars().next() {
                Some('#') => (1, &rest[1..]),
                Some('b') => (-1, &rest[1..]),
                _ => (0, rest),
            };
            let mut mode = Mode::from_name(mode_text);
            if mode_text.is_empty()
                && let Some(next) = words.peek()
                && let Some(m) =
                    Mode::from_name(next).filter(|_| next.chars().all(|c| c.is_ascii_alphabetic()))
            {
                mode = Some(m);
                words.next();
            }
            let mode = mode.unwrap_or_else(|| {
                self.warn(
                    line,
                    3,
                    format!("K:{value}: '{mode_text}' is no mode; read as major"),
                );
                Mode::Major
            });
            let position = match t {
                'F' => -1,
                'C' => 0,
                'G' => 1,
                'D' => 2,
                'A' => 3,
                'E' => 4,
                _ => 5,
            } + 7 * alter;
            let fifths = position - mode.fifths_offset();
            if !(-7..=7).contains(&fifths) {
                self.warn(
                    line,
                    3,
                    format!("K:{value} needs more than 7 sharps or flats; read as C"),
                );
            } else {
                key = Key { fifths, mode };
            }
            signature = key.alters();
        } else {
            self.warn(
                line,
                3,
                format!("K:{value} is no key like G, Dm or A dor; read as C"),
            );
            signature = [0; 7];
        }
        for word in words {
            if word.eq_ignore_ascii_case("exp") {
                signature = [0; 7];
                continue;
            }
            let (alter, letter) = match word.as_bytes() {
                [b'^', b'^', l] => (2, *l),
                [b'^', l] => (1, *l),
                [b'_', b'_', l] => (-2, *l),
                [b'_', l] => (-1, *l),
                [b'=', l] => (0, *l),
                _ => {
                    if !word.contains('=') || !word.starts_with("clef") {
                        self.dropped.add(&format!("K: option '{word}'"));
                    }
                    continue;
                }
            };
            if let Some(step) = letter_step(letter.to_ascii_lowercase()) {
                signature[step as usize] = alter;
            }
        }
        self.signature = signature;
        self.push(Item::Key(key));
    }

    /// Whether the voice `id` is the one `--voice` asked for: by its id, or by its place among
    /// the voices seen so far (counting from 1).
    fn is_wanted(&self, id: &str) -> bool {
        let Some(want) = &self.want_voice else {
            return false;
        };
        let by_position = want
            .parse::<usize>()
            .ok()
            .and_then(|n| self.voices_seen.get(n.wrapping_sub(1)));
        want == id || by_position.is_some_and(|v| v == id)
    }

    fn voice_field(&mut self, value: &str, header: bool) {
        let id = value.split_whitespace().next().unwrap_or("").to_string();
        if !self.voices_seen.contains(&id) {
            self.voices_seen.push(id.clone());
        }
        if self.chosen_voice.is_none() {
            match &self.want_voice {
                Some(_) if self.is_wanted(&id) => self.chosen_voice = Some(id.clone()),
                Some(_) => {}
                None if header
                    || self
                        .melody
                        .items
                        .iter()
                        .all(|i| !matches!(i, Item::Note { .. })) =>
                {
                    self.chosen_voice = Some(id.clone())
                }
                None => {}
            }
            if self.chosen_voice.is_none() && self.want_voice.is_some() {
                // Not this one: until the wanted voice shows, read nothing.
                self.chosen_voice = Some(String::from("\u{0}pending"));
            }
        } else if self.chosen_voice.as_deref() == Some("\u{0}pending") && self.is_wanted(&id) {
            self.chosen_voice = Some(id.clone());
        }
        if self.voice.as_deref() != Some(id.as_str())
            && !self.voices_seen.is_empty()
            && self.chosen_voice.as_deref() != Some(id.as_str())
        {
            self.dropped.add("bars of another voice (V:)");
        }
        self.voice = Some(id);
    }

    fn music(&mut self, line: usize, text: &str) {
        let chars: Vec<char> = text.chars().collect();
        let mut i = 0;
        while i < chars.len() {
            let c = chars[i];
            let column = i + 1;
            match c {
                '%' => break,
                ' ' | '\t' | '`' | 'y' | '$' | '*' => i += 1,
                '\\' => i += 1,
                '"' => {
                    // Chord symbols and annotations.
                    let end = chars[i + 1..].iter().position(|&c| c == '"');
                    match end {
                        Some(e) => {
                            let quoted: String = chars[i + 1..i + 1 + e].iter().collect();
                            let annotation = quoted.starts_with(['^', '_', '<', '>', '@']);
                            let words = if annotation {
                                &quoted[1..]
                            } else {
                                &quoted[..]
                            };
                            // "D.C." written as text is text to the standard (and abc2midi
                            // does not jump): said in the header, since a musician reading it
                            // would jump (`!D.C.!` is the playable form).
                            if nav_annotation(words).is_some() {
                                self.dropped_here(
                                    "jumps written as text (\"D.C.\", \"Fine\"): not played; !D.C.! and !fine! are",
                                );
                            } else if !annotation && !quoted.is_empty() {
                                self.dropped_here("chord symbols");
                            }
                            i += e + 2;
                        }
                        None => {
                            self.warn(
                                line,
                                column,
                                "this \" is never closed; the rest of the line is skipped",
                            );
                            break;
                        }
                    }
                }
                '!' | '+' => {
                    let end = chars[i + 1..].iter().position(|&d| d == c);
                    match end {
                        Some(e) => {
                            let name: String = chars[i + 1..i + 1 + e].iter().collect();
                            self.decoration(&name);
                            i += e + 2;
                        }
                        None => i += 1,
                    }
                }
                '.' => {
                    self.pending_marks.staccato = true;
                    i += 1;
                }
                'H' => {
                    self.pending_marks.fermata = true;
                    i += 1;
                }
                'L' => {
                    self.pending_marks.accent = true;
                    i += 1;
                }
                'S' => {
                    self.push(Item::Nav(Nav::Segno));
                    i += 1;
                }
                // The one-letter forms of long decorations (ABC 2.1 §4.14).
                'O' | '~' | 'T' | 'M' | 'P' => {
                    self.decoration(match c {
                        'O' => "coda",
                        '~' => "roll",
                        'T' => "trill",
                        'M' => "lowermordent",
                        _ => "uppermordent",
                    });
                    i += 1;
                }
                'R' | 'u' | 'v' | 'J' => {
                    self.dropped_here("bowings and other symbols (u v R J)");
                    i += 1;
                }
                '[' if chars.get(i + 2) == Some(&':')
                    && chars.get(i + 1).is_some_and(|c| c.is_ascii_alphabetic()) =>
                {
                    let end = chars[i..].iter().position(|&c| c == ']');
                    match end {
                        Some(e) => {
                            let name = chars[i + 1];
                            let value: String = chars[i + 3..i + e].iter().collect();
                            self.field(line, name, &value, false);
                            i += e + 1;
                        }
                        None => {
                            self.warn(line, column, "this inline field is never closed with ]; the rest of the line is skipped");
                            break;
                        }
                    }
                }
                '[' if chars.get(i + 1).is_some_and(|c| c.is_ascii_digit()) => {
                    i += 1;
                    let ending = self.ending_number(&chars, &mut i);
                    self.bar(
                        Bar {
                            ending,
                            ..Bar::default()
                        },
                        false,
                    );
                }
                '|' | ':' | '[' if c != '[' || chars.get(i + 1) == Some(&'|') => {
                    let bar = self.bar_token(line, &chars, &mut i);
                    self.bar(bar, true);
                }
                '[' => self.chord(line, &chars, &mut i),
                '{' => self.grace_group(line, &chars, &mut i),
                '(' => {
                    if chars.get(i + 1).is_some_and(|c| c.is_ascii_digit()) {
                        self.tuplet(&chars, &mut i);
                    } else {
                        self.push(Item::SlurStart);
                        i += 1;
                    }
                }
                ')' => {
                    self.push(Item::SlurEnd);
                    i += 1;
                }
                '-' => {
                    self.tie_last();
                    i += 1;
                }
                '>' | '<' => {
                    let mut n = 0;
                    while chars.get(i) == Some(&c) {
                        n += 1;
                        i += 1;
                    }
                    self.broken(c, n.min(3));
                }
                '^' | '_' | '=' | 'A'..='G' | 'a'..='g' | 'z' | 'x' | 'Z' | 'X' => {
                    let start = i;
                    match self.note_at(&chars, &mut i) {
                        Some(note) => self.emit_note(note, Vec::new()),
                        None => {
                            self.warn(line, start + 1, format!("'{}' is no note; skipped", c));
                            i = start + 1;
                        }
                    }
                }
                _ => {
                    self.warn(line, column, format!("'{c}' is not ABC music; skipped"));
                    i += 1;
                }
            }
        }
    }

    fn dropped_here(&mut self, what: &str) {
        if self.reading() {
            self.dropped.add(what);
        }
    }

    fn decoration(&mut self, name: &str) {
        let nav = |n| Some(Item::Nav(n));
        let item = match name {
            "fermata" | "H" => {
                self.pending_marks.fermata = true;
                None
            }
            "accent" | ">" | "emphasis" | "L" => {
                self.pending_marks.accent = true;
                None
            }
            "staccato" | "." => {
                self.pending_marks.staccato = true;
                None
            }
            "wedge" => {
                self.pending_marks.staccatissimo = true;
                None
            }
            "tenuto" => {
                self.pending_marks.tenuto = true;
                None
            }
            "trill" => {
                self.pending_marks.ornament = Some(Ornament::Trill);
                None
            }
            "lowermordent" | "mordent" => {
                self.pending_marks.ornament = Some(Ornament::Mordent);
                None
            }
            "uppermordent" | "pralltriller" => {
                self.pending_marks.ornament = Some(Ornament::Prall);
                None
            }
            "turn" => {
                self.pending_marks.ornament = Some(Ornament::Turn);
                None
            }
            "roll" => {
                self.pending_roll = true;
                None
            }
            "segno" | "S" => nav(Nav::Segno),
            "coda" | "O" => {
                let n = if self.coda_seen {
                    Nav::Coda
                } else {
                    Nav::ToCoda
                };
                self.coda_seen = true;
                nav(n)
            }
            "dacoda" => {
                self.coda_seen = true;
                nav(Nav::ToCoda)
            }
            "fine" => nav(Nav::Fine),
            "D.C." | "dacapo" => nav(Nav::Dc),
            "D.S." | "dalsegno" => nav(Nav::Ds),
            "D.C.alfine" => nav(Nav::DcAlFine),
            "D.C.alcoda" => nav(Nav::DcAlCoda),
            "D.S.alfine" => nav(Nav::DsAlFine),
            "D.S.alcoda" => nav(Nav::DsAlCoda),
            "breath" => Some(Item::Breathe),
            "crescendo(" | "<(" => Some(Item::Hairpin('<')),
            "diminuendo(" | ">(" => Some(Item::Hairpin('>')),
            "crescendo)" | "diminuendo)" | "<)" | ">)" => Some(Item::Hairpin('!')),
            "ppp" | "pp" | "p" | "mp" | "mf" | "f" | "ff" | "fff" => {
                const WORDS: [&str; 8] = ["ppp", "pp", "p", "mp", "mf", "f", "ff", "fff"];
                WORDS.iter().find(|w| **w == name).map(|w| Item::Dynamic(w))
            }
            _ => {
                self.dropped_here(&format!("!{name}!"));
                None
            }
        };
        if let Some(item) = item {
            self.push(item);
        }
    }

    fn ending_number(&mut self, chars: &[char], i: &mut usize) -> Option<u32> {
        let start = *i;
        while *i < chars.len()
            && (chars[*i].is_ascii_digit() || chars[*i] == ',' || chars[*i] == '-')
        {
            *i += 1;
        }
        let text: String = chars[start..*i].iter().collect();
        let text = text.trim_end_matches([',', '-']);
        match text.parse::<u32>() {
            Ok(n) => Some(n),
            Err(_) => {
                self.dropped_here(&format!(
                    "ending lists like [{text} (read as the first number)"
                ));
                text.split([',', '-']).next().and_then(|n| n.parse().ok())
            }
        }
    }

    fn bar_token(&mut self, line: usize, chars: &[char], i: &mut usize) -> Bar {
        let start = *i;
        let mut run = String::new();
        while *i < chars.len() {
            let c = chars[*i];
            let take = match c {
                '|' | ':' => true,
                ']' => run.ends_with('|'),
                '[' => chars.get(*i + 1) == Some(&'|') && run.is_empty(),
                _ => false,
            };
            if !take {
                break;
            }
            run.push(c);
            *i += 1;
            // `]` closes a bar symbol: `|]:|` and `[|]:|` are two (the section's end, then
            // the repeat), merged in `bar`.
            if c == ']' {
                break;
            }
        }
        if run == ":" {
            self.warn(line, start + 1, "':' alone is no bar line; skipped");
            return Bar::default();
        }
        let mut bar = Bar {
            repeat_end: run.starts_with(':'),
            repeat_start: run.ends_with(':') && run.contains('|') || run == "::",
            double: run == "||" || run == "[|",
            final_bar: run == "|]",
            ending: None,
        };
        if run == "::" || run == ":|:" || run == ":||:" {
            bar.repeat_end = true;
            bar.repeat_start = true;
        }
        // An ending right after the bar: `|1`, `:|2`, `|[1`, `| [2`.
        let mut j = *i;
        if chars.get(j) == Some(&'[') && chars.get(j + 1).is_some_and(|c| c.is_ascii_digit()) {
            j += 1;
        }
        if chars.get(j).is_some_and(|c| c.is_ascii_digit()) && !bar.repeat_start {
            *i = j;
            bar.ending = self.ending_number(chars, i);
        }
        bar
    }

    fn bar(&mut self, bar: Bar, _is_line: bool) {
        self.bar_accidentals.clear();
        if !std::mem::take(&mut self.pending_grace).is_empty() {
            self.dropped_here("grace notes not followed by a note");
        }
        // `H|]`, `H::`: a fermata on the bar line, which abc2midi does not play either; left
        // for the next note it would lengthen a note it was never written on.
        if std::mem::take(&mut self.pending_marks.fermata) {
            self.dropped_here("fermatas on bar lines");
        }
        if self.tuplet_left > 0 {
            // A tuplet never crosses a bar line here: it ends short.
            self.tuplet_left = 0;
            self.push(Item::TupletEnd);
        }
        // Two bar symbols with no music between (`|]:|`, `[|] |:`) are one bar line with both
        // meanings; an ending keeps its own.
        if self.reading()
            && bar.ending.is_none()
            && let Some(Item::Bar(last)) = self.melody.items.last_mut()
            && last.ending.is_none()
        {
            last.repeat_end |= bar.repeat_end;
            last.repeat_start |= bar.repeat_start;
            last.double |= bar.double;
            last.final_bar |= bar.final_bar;
            return;
        }
        self.push(Item::Bar(bar));
    }

    fn tuplet(&mut self, chars: &[char], i: &mut usize) {
        *i += 1;
        let number = |i: &mut usize| -> Option<u32> {
            let start = *i;
            while *i < chars.len() && chars[*i].is_ascii_digit() {
                *i += 1;
            }
            chars[start..*i].iter().collect::<String>().parse().ok()
        };
        let p = number(i).unwrap_or(3).clamp(1, 64);
        let mut q = None;
        let mut r = None;
        if chars.get(*i) == Some(&':') {
            *i += 1;
            q = number(i);
            if chars.get(*i) == Some(&':') {
                *i += 1;
                r = number(i);
            }
        }
        let compound = self.meter.is_some_and(|(t, _)| t % 3 == 0 && t > 3);
        let q = q.unwrap_or(match p {
            2 | 4 | 8 => 3,
            3 | 6 => 2,
            _ if compound => 3,
            _ => 2,
        });
        let r = r.unwrap_or(p).clamp(1, 64);
        if self.tuplet_left > 0 {
            self.push(Item::TupletEnd);
        }
        self.push(Item::TupletStart {
            actual: p,
            normal: q.clamp(1, 64),
        });
        self.tuplet_left = r;
    }

    fn tie_last(&mut self) {
        if !self.reading() {
            return;
        }
        if let Some(index) = self.last_note
            && let Some(Item::Note { pitch, tie, .. }) = self.melody.items.get_mut(index)
        {
            *tie = true;
            self.tied_from = *pitch;
        }
    }

    fn broken(&mut self, sign: char, dots: u32) {
        // `>`: the first note dotted, the second shortened by as much; `>>` double, `>>>` triple.
        let (long, short) = match dots {
            1 => (Frac { num: 3, den: 2 }, Frac { num: 1, den: 2 }),
            2 => (Frac { num: 7, den: 4 }, Frac { num: 1, den: 4 }),
            _ => (Frac { num: 15, den: 8 }, Frac { num: 1, den: 8 }),
        };
        let (first, second) = if sign == '>' {
            (long, short)
        } else {
            (short, long)
        };
        if self.reading()
            && let Some(index) = self.last_note
            && let Some(Item::Note { length, .. }) = self.melody.items.get_mut(index)
        {
            *length = length.checked_mul(first).unwrap_or(*length);
        }
        self.broken_next = Some(second);
    }

    /// A note or rest at `i` (accidental, letter, octave marks, length).
    fn note_at(&mut self, chars: &[char], i: &mut usize) -> Option<ParsedNote> {
        let mut accidental: Option<i8> = None;
        loop {
            match chars.get(*i) {
                Some('^') => accidental = Some(accidental.unwrap_or(0).max(0) + 1),
                Some('_') => accidental = Some(accidental.unwrap_or(0).min(0) - 1),
                Some('=') => accidental = Some(0),
                _ => break,
            }
            *i += 1;
        }
        let c = *chars.get(*i)?;
        *i += 1;
        let (step, mut octave, rest) = match c {
            'A'..='G' => (letter_step(c.to_ascii_lowercase() as u8)?, 4, None),
            'a'..='g' => (letter_step(c as u8)?, 5, None),
            'z' | 'x' => (0, 0, Some(false)),
            'Z' | 'X' => (0, 0, Some(true)),
            _ => return None,
        };
        if rest.is_some() && accidental.is_some() {
            return None;
        }
        while let Some(&m) = chars.get(*i) {
            match m {
                '\'' => octave += 1,
                ',' => octave -= 1,
                _ => break,
            }
            *i += 1;
        }
        let multiplier = length_at(chars, i)?;
        Some(ParsedNote {
            step,
            octave,
            accidental,
            rest,
            multiplier,
        })
    }

    /// Where the bar's accidental for a letter in an octave is kept: per octave, or one for
    /// every octave (`None`: accidentals hold for their own note only).
    fn accidental_key(&self, step: u8, octave: i32) -> Option<(u8, i32)> {
        match self.propagate {
            Propagate::Not => None,
            Propagate::Octave => Some((step, octave)),
            Propagate::Pitch => Some((step, 0)),
        }
    }

    /// The pitch of a parsed note under ABC's rule: an accidental holds to the end of the bar
    /// (and over a tie) for its letter in every octave, as abc2midi plays it and as
    /// `%%propagate-accidentals pitch` says; `octave` or `not` narrow it.
    fn pitch_of(&mut self, n: &ParsedNote) -> Pitch {
        let key = self.accidental_key(n.step, n.octave);
        let alter = match n.accidental {
            Some(a) => {
                if let Some(key) = key {
                    self.bar_accidentals.insert(key, a);
                }
                a
            }
            None => match self.tied_from {
                Some(p) if p.step == n.step && p.octave == n.octave => p.alter,
                _ => key
                    .and_then(|key| self.bar_accidentals.get(&key).copied())
                    .unwrap_or(self.signature[n.step as usize]),
            },
        };
        Pitch {
            step: n.step,
            alter,
            octave: n.octave,
        }
    }

    fn emit_note(&mut self, n: ParsedNote, grace: Vec<Grace>) {
        let reading = self.reading();
        if reading && self.chosen_voice.is_none() {
            self.chosen_voice = self.voice.clone();
        }
        if n.rest == Some(true) {
            // Z4: four whole bars of rest.
            let bar = self.meter.map_or(Frac::ONE, |(t, b)| Frac {
                num: t as i64,
                den: b as i64,
            });
            let bars = n.multiplier.num.max(1) / n.multiplier.den.max(1);
            let bars = bars.clamp(1, 10_000);
            for k in 0..bars {
                if k > 0 {
                    self.push(Item::Bar(Bar::default()));
                }
                self.push(Item::Note {
                    pitch: None,
                    length: Frac::new(bar.num as i128, bar.den as i128).unwrap_or(Frac::ONE),
                    tie: false,
                    marks: Marks::default(),
                    grace: Vec::new(),
                    appoggiatura: false,
                });
            }
            self.pending_marks = Marks::default();
            self.pending_roll = false;
            self.broken_next = None;
            return;
        }
        let mut length = self.unit.checked_mul(n.multiplier);
        if let Some(b) = self.broken_next.take() {
            length = length.and_then(|l| l.checked_mul(b));
        }
        let pitch = if n.rest.is_some() {
            None
        } else {
            Some(self.pitch_of(&n))
        };
        self.tied_from = None;
        let marks = std::mem::take(&mut self.pending_marks);
        let mut grace = grace;
        let waiting = std::mem::take(&mut self.pending_grace);
        if grace.is_empty() && pitch.is_some() {
            grace = waiting;
        } else if !waiting.is_empty() {
            self.dropped_here("grace notes not followed by a note");
        }
        // `~`, the Irish roll: as abc2midi plays it, a cut (the note above, a grace note of a
        // quarter of L) before the note. An explicit grace group takes its place.
        if std::mem::take(&mut self.pending_roll)
            && grace.is_empty()
            && let Some(p) = pitch
        {
            let index = p.octave * 7 + i32::from(p.step) + 1;
            let step = index.rem_euclid(7) as u8;
            let octave = index.div_euclid(7);
            let alter = self
                .accidental_key(step, octave)
                .and_then(|key| self.bar_accidentals.get(&key).copied())
                .unwrap_or(self.signature[step as usize]);
            grace.push(Grace {
                pitch: Pitch {
                    step,
                    alter,
                    octave,
                },
                length: self
                    .unit
                    .checked_mul(Frac { num: 1, den: 4 })
                    .unwrap_or(Frac { num: 1, den: 32 }),
            });
        }
        let Some(length) = length.filter(|l| l.num > 0) else {
            self.dropped_here("notes of a length too fine to count");
            return;
        };
        if reading {
            self.last_note = Some(self.melody.items.len());
        }
        self.push(Item::Note {
            pitch,
            length,
            tie: false,
            marks,
            grace,
            appoggiatura: false,
        });
        if self.tuplet_left > 0 {
            self.tuplet_left -= 1;
            if self.tuplet_left == 0 {
                self.push(Item::TupletEnd);
            }
        }
    }

    fn chord(&mut self, line: usize, chars: &[char], i: &mut usize) {
        let start = *i;
        *i += 1;
        let mut notes: Vec<(Pitch, Frac)> = Vec::new();
        loop {
            match chars.get(*i) {
                None => {
                    self.warn(
                        line,
                        start + 1,
                        "this chord [ is never closed with ]; skipped",
                    );
                    return;
                }
                Some(']') => {
                    *i += 1;
                    break;
                }
                Some(' ') | Some('-') => *i += 1,
                Some('"') => match chars[*i + 1..].iter().position(|&c| c == '"') {
                    Some(e) => *i += e + 2,
                    None => *i += 1,
                },
                Some('!') => match chars[*i + 1..].iter().position(|&c| c == '!') {
                    Some(e) => {
                        let name: String = chars[*i + 1..*i + 1 + e].iter().collect();
                        self.decoration(&name);
                        *i += e + 2;
                    }
                    None => *i += 1,
                },
                Some('.') => {
                    self.pending_marks.staccato = true;
                    *i += 1;
                }
                Some(_) => {
                    let at = *i;
                    match self.note_at(chars, i) {
                        Some(n) if n.rest.is_none() => {
                            let p = self.pitch_of(&n);
                            notes.push((p, n.multiplier));
                        }
                        _ => {
                            self.warn(
                                line,
                                at + 1,
                                format!("'{}' is no note of a chord; skipped", chars[at]),
                            );
                            *i = at + 1;
                        }
                    }
                }
            }
        }
        let Some(after) = length_at(chars, i) else {
            return;
        };
        let Some(&(_, first_length)) = notes.first() else {
            return;
        };
        let priority = self.priority;
        let top = notes.iter().map(|(p, _)| *p).reduce(|kept, candidate| {
            if super::chord_prefers(priority, kept, candidate) {
                candidate
            } else {
                kept
            }
        });
        if notes.len() > 1 && self.reading() {
            for _ in 1..notes.len() {
                self.dropped.add(super::chord_dropped(priority));
            }
        }
        let Some(top) = top else { return };
        let multiplier = first_length.checked_mul(after).unwrap_or(first_length);
        // The chord's pitch is decided: give it as an already-spelt note.
        let parsed = ParsedNote {
            step: top.step,
            octave: top.octave,
            accidental: Some(top.alter),
            rest: None,
            multiplier,
        };
        let key = self.accidental_key(top.step, top.octave);
        let saved = key.and_then(|key| self.bar_accidentals.get(&key).copied());
        self.emit_note(parsed, Vec::new());
        // The explicit spelling above must not become a bar accidental the chord did not write.
        if let Some(key) = key {
            match saved {
                Some(a) => self.bar_accidentals.insert(key, a),
                None => self.bar_accidentals.remove(&key),
            };
        }
    }

    fn grace_group(&mut self, line: usize, chars: &[char], i: &mut usize) {
        let start = *i;
        *i += 1;
        let mut grace = Vec::new();
        loop {
            match chars.get(*i) {
                None => {
                    self.warn(
                        line,
                        start + 1,
                        "this grace group { is never closed with }; skipped",
                    );
                    return;
                }
                Some('}') => {
                    *i += 1;
                    break;
                }
                // `{/g}`: every ABC grace note is played as an acciaccatura (taken from the
                // note after it, as abc2midi plays `{g}`), so the slash changes nothing.
                Some('/') => *i += 1,
                Some(' ') => *i += 1,
                Some(_) => {
                    let at = *i;
                    match self.note_at(chars, i) {
                        Some(n) if n.rest.is_none() => {
                            let p = self.pitch_of(&n);
                            // The standard gives grace notes no time; abc2midi, the reference
                            // player, gives each a quarter of its written length (L:1/8 → a
                            // 32nd), taken from the note after it: so does the score.
                            let length = self
                                .unit
                                .checked_mul(n.multiplier)
                                .and_then(|l| l.checked_mul(Frac { num: 1, den: 4 }))
                                .unwrap_or(Frac { num: 1, den: 32 });
                            grace.push(Grace { pitch: p, length });
                        }
                        _ => {
                            self.warn(
                                line,
                                at + 1,
                                format!("'{}' is no grace note; skipped", chars[at]),
                            );
                            *i = at + 1;
                        }
                    }
                }
            }
        }
        // The grace notes go with the next note: parse it here if it follows at once.
        let mut j = *i;
        while chars.get(j) == Some(&' ') {
            j += 1;
        }
        let starts_note = chars
            .get(j)
            .is_some_and(|c| "^_=ABCDEFGabcdefg".contains(*c));
        if starts_note {
            *i = j;
            let at = *i;
            if let Some(n) = self.note_at(chars, i) {
                self.emit_note(n, grace);
                return;
            }
            *i = at;
        }
        // A decoration or bowing may stand between them and their note (`{c}vB`): they wait
        // for it; a bar line or a rest first drops them.
        self.pending_grace = grace;
    }

    fn finish(mut self) -> Result<Melody, ImportError> {
        if !std::mem::take(&mut self.pending_grace).is_empty() {
            self.dropped.add("grace notes not followed by a note");
        }
        if self.tuplet_left > 0 {
            self.push(Item::TupletEnd);
        }
        if !self
            .melody
            .items
            .iter()
            .any(|i| matches!(i, Item::Note { pitch: Some(_), .. }))
        {
            let what = match &self.want_voice {
                Some(v) if !self.voices_seen.iter().any(|s| s == v) => format!(
                    "no voice V:{v} in {} (voices: {})",
                    self.melody.source,
                    if self.voices_seen.is_empty() {
                        "none".to_string()
                    } else {
                        self.voices_seen.join(", ")
                    }
                ),
                _ => format!("{} plays no notes", self.melody.source),
            };
            return Err(ImportError::Choice(what));
        }
        let mut dropped = std::mem::take(&mut self.dropped).lines();
        self.melody.dropped.append(&mut dropped);
        if self.voices_seen.len() > 1 {
            let chosen = self.chosen_voice.clone().unwrap_or_default();
            self.melody.source = format!(
                "{}, voice V:{chosen} of {}",
                self.melody.source,
                self.voices_seen.join(", ")
            );
        }
        Ok(self.melody)
    }
}

struct ParsedNote {
    step: u8,
    octave: i32,
    accidental: Option<i8>,
    /// `Some(false)` a rest, `Some(true)` a multi-bar rest.
    rest: Option<bool>,
    multiplier: Frac,
}

/// The navigation an annotation's words would name: `D.C.`, `Da Capo`, `D.S.`, `Dal Segno`, their
/// "al Fine" and "al Coda" forms, and `Fine` (case, spaces and the last dot do not matter).
fn nav_annotation(words: &str) -> Option<Nav> {
    let plain: String = words
        .to_lowercase()
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    let plain = plain.trim_end_matches('.');
    let (jump, rest) = if let Some(rest) = plain
        .strip_prefix("d.c")
        .or_else(|| plain.strip_prefix("da capo"))
    {
        (Some(true), rest)
    } else if let Some(rest) = plain
        .strip_prefix("d.s")
        .or_else(|| plain.strip_prefix("dal segno"))
    {
        (Some(false), rest)
    } else {
        (None, plain)
    };
    let rest = rest.trim_start_matches('.').trim();
    match (jump, rest) {
        (None, "fine") => Some(Nav::Fine),
        (Some(true), "") => Some(Nav::Dc),
        (Some(false), "") => Some(Nav::Ds),
        (Some(true), "al fine") => Some(Nav::DcAlFine),
        (Some(true), "al coda") => Some(Nav::DcAlCoda),
        (Some(false), "al fine") => Some(Nav::DsAlFine),
        (Some(false), "al coda") => Some(Nav::DsAlCoda),
        _ => None,
    }
}

fn letter_step(c: u8) -> Option<u8> {
    Some(match c as char {
        'c' => 0,
        'd' => 1,
        'e' => 2,
        'f' => 3,
        'g' => 4,
        'a' => 5,
        'b' => 6,
        _ => return None,
    })
}

/// A length after a note: `2`, `3/2`, `/`, `//`, `/4` (a multiple of the unit length).
fn length_at(chars: &[char], i: &mut usize) -> Option<Frac> {
    let digits = |i: &mut usize| -> Option<i64> {
        let start = *i;
        while *i < chars.len() && chars[*i].is_ascii_digit() && *i - start < 6 {
            *i += 1;
        }
        if *i == start {
            None
        } else {
            chars[start..*i].iter().collect::<String>().parse().ok()
        }
    };
    let num = digits(i).unwrap_or(1);
    let mut den: i64 = 1;
    while chars.get(*i) == Some(&'/') {
        *i += 1;
        match digits(i) {
            Some(d) if d > 0 => den = den.checked_mul(d)?,
            Some(_) => return None,
            None => den = den.checked_mul(2)?,
        }
    }
    Frac::new(num as i128, den as i128).filter(|f| f.num > 0)
}

/// `1/8`, `3/4`, `1` as a fraction.
fn parse_fraction(text: &str) -> Option<Frac> {
    let text = text.trim();
    match text.split_once('/') {
        Some((n, d)) => Frac::new(n.trim().parse().ok()?, d.trim().parse().ok()?),
        None => Frac::new(text.parse().ok()?, 1),
    }
    .filter(|f| f.num > 0)
}

/// A field's value without its `%` comment.
fn strip_comment(value: &str) -> &str {
    match value.find('%') {
        Some(i) if i == 0 || value.as_bytes()[i - 1] != b'\\' => &value[..i],
        _ => value,
    }
}
