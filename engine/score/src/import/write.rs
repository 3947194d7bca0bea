//! A [`Melody`] as score text a person can read: front matter, a header comment with where it
//! came from and what was dropped, then the music with a bar line per bar and a line break
//! after every fourth bar.
//!
//! Every note is spelt against the key signature in force: an accidental is written where the
//! note's alteration is not the signature's (our language's accidentals last one note, not to
//! the end of the bar as printed music's do, so a note the source alters by an earlier
//! accidental in its bar gets one of its own). Lengths and octaves are written where they
//! change, and again after every repeat sign, ending and navigation mark, so that each pass
//! through a repeat plays alike.

use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;

use super::{Bar, Item, Key, Marks, Melody, Nav, Pitch};
use crate::midi::{note_values, toml_string};
use crate::theory::Frac;

/// The score text of `melody`.
pub fn write(melody: &Melody) -> String {
    let mut w = Writer::new(melody);
    w.music();
    w.finish()
}

struct Writer<'a> {
    melody: &'a Melody,
    body: String,
    key: Key,
    octave: Option<i32>,
    length: Option<String>,
    slur_open: bool,
    tuplets: usize,
    bars_on_line: usize,
    /// Whether the last thing written on the line was a note (a `\breathe` needs one).
    after_note: bool,
    /// Whether a note has been written since the last bar line.
    bar_started: bool,
    /// A `\partial` pickup bar is being written: after its bar line the length and octave are
    /// written again, since a repeat that skips the pickup comes back there.
    in_pickup: bool,
    /// A jump (D.C., D.S.) met in the middle of a bar: written after its bar line, where the
    /// language reads it (the printed mark stands at the bar line too).
    pending_jump: Option<Nav>,
    /// Index of each note whose tie is kept (the next note has its pitch, with no repeat sign
    /// between them).
    ties: HashSet<usize>,
    /// Navigation marks kept (at most one of each; a jump only with what it needs).
    nav_kept: HashMap<usize, Nav>,
    /// Where each pickup's `\partial` goes (the piece's first note, or the bar line that starts
    /// a section), and the length it says.
    pickups: HashMap<usize, String>,
    dropped: Vec<String>,
}

impl<'a> Writer<'a> {
    fn new(melody: &'a Melody) -> Writer<'a> {
        let mut dropped = Vec::new();
        let nav_kept = kept_navigation(&melody.items, &mut dropped);
        let ties = kept_ties(&melody.items, &nav_kept, &mut dropped);
        let pickups = pickups(&melody.items);
        Writer {
            melody,
            body: String::new(),
            key: Key::C_MAJOR,
            octave: None,
            length: None,
            slur_open: false,
            tuplets: 0,
            bars_on_line: 0,
            after_note: false,
            bar_started: false,
            in_pickup: false,
            pending_jump: None,
            ties,
            nav_kept,
            pickups,
            dropped,
        }
    }

    fn token(&mut self, text: &str) {
        if !self.body.is_empty() && !self.body.ends_with('\n') {
            self.body.push(' ');
        }
        self.body.push_str(text);
    }

    /// Writes again the length and octave at the next note (after a repeat sign, so that
    /// every pass starts alike).
    fn forget_sticky(&mut self) {
        self.octave = None;
        self.length = None;
    }

    fn music(&mut self) {
        let items = &self.melody.items;
        // Leading key, metre and tempo go into the front matter's place at the top.
        for (index, item) in items.iter().enumerate() {
            if !matches!(item, Item::Bar(_))
                && let Some(partial) = self.pickups.get(&index).cloned()
            {
                self.token(&format!("\\partial {partial}"));
                self.in_pickup = true;
            }
            match item {
                Item::Note {
                    pitch,
                    length,
                    marks,
                    grace,
                    appoggiatura,
                    ..
                } => {
                    let tie = self.ties.contains(&index);
                    let tied_into = index > 0 && self.tied_into(index);
                    if !grace.is_empty() {
                        if pitch.is_none() || tied_into {
                            self.dropped.push(format!(
                                "{} grace note(s) before a rest or a tied note",
                                grace.len()
                            ));
                        } else {
                            // The main note's octave first: an `o` between the grace notes and
                            // their note would be read before the grace notes' marks.
                            if let Some(p) = pitch {
                                self.octave_for(p.octave);
                            }
                            self.grace(grace, *appoggiatura);
                        }
                    }
                    self.note(*pitch, *length, *marks, tie);
                    self.after_note = pitch.is_some();
                    self.bar_started = true;
                }
                Item::TupletStart { actual, normal } => {
                    let (a, n) = ((*actual).clamp(1, 64), (*normal).clamp(1, 64));
                    self.token(&format!("\\tuplet {a}/{n} {{"));
                    self.tuplets += 1;
                    self.after_note = false;
                }
                Item::TupletEnd => {
                    if self.tuplets > 0 {
                        self.tuplets -= 1;
                        self.token("}");
                    }
                }
                Item::SlurStart => {
                    if !self.slur_open && self.tuplets == 0 {
                        self.token("(");
                        self.slur_open = true;
                    }
                }
                Item::SlurEnd => {
                    if self.slur_open && self.tuplets == 0 {
                        self.token(")");
                        self.slur_open = false;
                    }
                }
                Item::Bar(bar) => {
                    self.bar(*bar, index + 1 == items.len());
                    if std::mem::take(&mut self.in_pickup) {
                        self.forget_sticky();
                    }
                    if let Some(nav) = self.pending_jump.take() {
                        self.close_slur();
                        self.token(nav.command());
                        self.forget_sticky();
                    }
                    if let Some(partial) = self.pickups.get(&index).cloned() {
                        self.token(&format!("\\partial {partial}"));
                        self.in_pickup = true;
                    }
                }
                Item::Time { beats, unit } => {
                    if (1..=64).contains(beats) && unit.is_power_of_two() && *unit <= 64 {
                        self.token(&format!("\\time {beats}/{unit}"));
                    }
                }
                Item::Key(key) => {
                    self.key = *key;
                    self.token(&key.command());
                }
                Item::Tempo(tempo) => {
                    if let Some(text) = tempo_text(tempo.beat, tempo.per_minute) {
                        self.token(&format!("\\tempo {text}"));
                    }
                }
                Item::Dynamic(d) => self.token(&format!("\\{d}")),
                Item::Hairpin(h) => self.token(&format!("\\{h}")),
                Item::Breathe => {
                    if self.after_note {
                        self.token("\\breathe");
                    }
                }
                Item::Nav(_) => {
                    if let Some(nav) = self.nav_kept.get(&index).copied() {
                        if nav.is_jump() && self.bar_started {
                            self.pending_jump = Some(nav);
                        } else {
                            self.close_slur();
                            self.token(nav.command());
                            self.forget_sticky();
                        }
                    }
                }
            }
        }
        self.close_groups();
        if let Some(nav) = self.pending_jump.take() {
            self.token(nav.command());
        }
    }

    /// Whether the note at `index` is the end of a kept tie.
    fn tied_into(&self, index: usize) -> bool {
        let items = &self.melody.items;
        (0..index)
            .rev()
            .find(|&i| matches!(items[i], Item::Note { .. }))
            .is_some_and(|i| self.ties.contains(&i))
    }

    fn close_slur(&mut self) {
        if self.slur_open {
            self.token(")");
            self.slur_open = false;
        }
    }

    fn close_groups(&mut self) {
        while self.tuplets > 0 {
            self.tuplets -= 1;
            self.token("}");
        }
        self.close_slur();
    }

    fn bar(&mut self, bar: Bar, last: bool) {
        let structural = bar.repeat_end || bar.repeat_start || bar.ending.is_some();
        if structural {
            self.close_groups();
        } else if self.tuplets > 0 {
            // A bar line inside a tuplet group is not written: the group is one item.
            return;
        }
        let sign = match (bar.repeat_end, bar.repeat_start, bar.ending) {
            (true, _, Some(n)) => format!(":|{n}"),
            (true, true, None) => ":|:".to_string(),
            (true, false, None) => ":|".to_string(),
            (false, true, Some(n)) => format!("|: |{n}"),
            (false, false, Some(n)) => format!("|{n}"),
            (false, true, None) => "|:".to_string(),
            (false, false, None) if bar.final_bar => "|]".to_string(),
            (false, false, None) if bar.double => "||".to_string(),
            (false, false, None) => "|".to_string(),
        };
        self.token(&sign);
        if structural {
            self.forget_sticky();
        }
        self.after_note = false;
        self.bar_started = false;
        self.bars_on_line += 1;
        if self.bars_on_line >= 4 && !last {
            self.body.push('\n');
            self.bars_on_line = 0;
        }
    }

    fn octave_for(&mut self, octave: i32) {
        let octave = octave.clamp(0, 9);
        if self.octave != Some(octave) {
            self.token(&format!("o{octave}"));
            self.octave = Some(octave);
        }
    }

    fn name(&self, p: Pitch) -> String {
        let letter = "cdefgab".as_bytes()[p.step as usize % 7] as char;
        let accidental = if p.alter == self.key.alters()[p.step as usize % 7] {
            ""
        } else {
            match p.alter {
                a if a >= 2 => "##",
                1 => "#",
                0 => "n",
                -1 => "b",
                _ => "bb",
            }
        };
        format!("{letter}{accidental}")
    }

    /// A pitch's name with octave marks relative to the current octave (grace notes: an `o`
    /// cannot stand inside their group).
    fn relative_name(&self, p: Pitch) -> String {
        let mut name = self.name(p);
        let from = self.octave.unwrap_or(4);
        let marks = p.octave.clamp(0, 9) - from;
        for _ in 0..marks.max(0) {
            name.push('\'');
        }
        for _ in 0..(-marks).max(0) {
            name.push(',');
        }
        name
    }

    fn grace(&mut self, grace: &[super::Grace], appoggiatura: bool) {
        if self.octave.is_none() {
            self.octave_for(grace[0].pitch.octave);
        }
        let notes: Vec<String> = grace
            .iter()
            .map(|g| {
                let length = note_values(g.length.num.max(1) as u64, g.length.den.max(1) as u64)
                    .filter(|v| v.len() == 1)
                    .map_or_else(|| "16".to_string(), |v| v[0].clone());
                format!("{}{length}", self.relative_name(g.pitch))
            })
            .collect();
        let command = if appoggiatura {
            "\\appoggiatura"
        } else {
            "\\acciaccatura"
        };
        if notes.len() == 1 {
            self.token(&format!("{command} {}", notes[0]));
        } else {
            self.token(&format!("{command} {{ {} }}", notes.join(" ")));
        }
    }

    fn note(&mut self, pitch: Option<Pitch>, length: Frac, marks: Marks, tie: bool) {
        let Some(pieces) = length_pieces(length) else {
            self.dropped.push(format!(
                "a note or rest of a length no tuplet writes ({}/{})",
                length.num, length.den
            ));
            return;
        };
        let name = match pitch {
            Some(p) => {
                self.octave_for(p.octave);
                self.name(p)
            }
            None => "r".to_string(),
        };
        let count = pieces.len();
        for (i, piece) in pieces.into_iter().enumerate() {
            let mut text = String::new();
            if let Some((actual, normal)) = piece.tuplet {
                let _ = write!(text, "\\tuplet {actual}/{normal} {{ ");
            }
            text.push_str(&name);
            if self.length.as_deref() != Some(piece.value.as_str()) || piece.tuplet.is_some() {
                text.push_str(&piece.value);
                self.length = Some(piece.value.clone());
            }
            if i == 0 && pitch.is_some() {
                for (on, mark) in [
                    (marks.staccato, "-."),
                    (marks.staccatissimo, "-!"),
                    (marks.tenuto, "--"),
                    (marks.accent, "->"),
                ] {
                    if on {
                        text.push_str(mark);
                    }
                }
            }
            if i == 0
                && pitch.is_some()
                && let Some(ornament) = marks.ornament
            {
                text.push_str(ornament.command());
            }
            if i + 1 == count && marks.fermata {
                text.push_str("\\fermata");
            }
            if piece.tuplet.is_some() {
                text.push_str(" }");
                // The tuplet's written value does not stick outside it.
                self.length = None;
            }
            if pitch.is_some() && (i + 1 < count || tie) {
                text.push('~');
            }
            self.token(&text);
        }
    }

    fn finish(self) -> String {
        let m = self.melody;
        let mut out = String::from("+++\n");
        if let Some(t) = &m.title {
            let _ = writeln!(out, "title = {}", toml_string(t));
        }
        if let Some(c) = &m.composer {
            let _ = writeln!(out, "composer = {}", toml_string(c));
        }
        out.push_str("+++\n");
        let _ = writeln!(out, "% Imported from {}.", one_line(&m.source));
        let dropped: Vec<&String> = m.dropped.iter().chain(&self.dropped).collect();
        if dropped.is_empty() {
            out.push_str("% Nothing was dropped.\n");
        } else {
            out.push_str("% Dropped:\n");
            for d in dropped {
                let _ = writeln!(out, "%   {}", one_line(d));
            }
        }
        out.push_str(&self.body);
        if !out.ends_with('\n') {
            out.push('\n');
        }
        out
    }
}

fn one_line(text: &str) -> String {
    text.chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect()
}

/// One written piece of a length: a note value, inside a tuplet of its own where the length
/// is not a sum of note values.
struct Piece {
    value: String,
    tuplet: Option<(u32, u32)>,
}

/// `length` as tied note values; a length whose denominator is not a power of two as one
/// tuplet of a note value (`1/12` → `\tuplet 3/2 { c8 }`).
/// The pickup bars of `items`: the first bar of the piece, or the first bar after a section's
/// sign (`|:` `:|` `||` `|]`, not an ending's) that a full bar (or nothing) comes before, when it
/// is shorter than the metre in force. Each maps where its `\partial` goes (the piece's first
/// item of music, or the section's sign) to the value it says: the bar is then checked as the
/// pickup it is (docs/score-language.md §10).
///
/// With `\partial`, a repeat back to the piece's (or a section's) start plays the pickup once;
/// without it, again. Which one the music means shows in the bar before that repeat: a full bar
/// means once, a bar short by the pickup means that the pickup completes it (`d | … | fdd d2 :|`
/// in 6/8), so no `\partial` is written then. After `|:` the pickup is inside the repeat and
/// plays on every pass either way. A pickup that no single note value writes (5/16), or with a
/// slur open across its bar line (which a pass without the pickup would close unopened), gets
/// none: the bar check then judges it as it would without.
fn pickups(items: &[Item]) -> HashMap<usize, String> {
    struct Candidate {
        at: usize,
        value: String,
        /// Whether its section starts with `|:` (the repeat comes back to the pickup itself).
        after_repeat_start: bool,
        /// The index of its bar line.
        bar: usize,
    }
    let mut candidates: Vec<Candidate> = Vec::new();
    // Every bar line: its index, the sign, and whether the part before it is short.
    let mut bars: Vec<(usize, Bar, bool)> = Vec::new();
    let mut meter: Option<Frac> = None;
    let mut factors: Vec<Frac> = Vec::new();
    let zero = Frac::new(0, 1).expect("0/1");
    let mut fill = zero;
    let mut first_note: Option<usize> = None; // the bar's first item of music
    // Whether the bar now being filled may be a pickup, and whether what came before it was
    // whole (so it cannot be the second part of a bar a sign divides).
    let mut candidate = true;
    let mut before_whole = true;
    // The bar line that starts the section now being filled (none: the piece's start).
    let mut section_sign: Option<(usize, Bar)> = None;
    let mut slur_open = false;
    for (index, item) in items.iter().enumerate() {
        // The first thing of the bar that belongs to its music (a slur or tuplet may open
        // before its first note): the piece's `\partial` goes before it.
        if !matches!(
            item,
            Item::Bar(_) | Item::Time { .. } | Item::Key(_) | Item::Tempo(_)
        ) {
            first_note.get_or_insert(index);
        }
        match item {
            Item::Time { beats, unit } if first_note.is_none() => {
                meter = Frac::new(i128::from(*beats), i128::from(*unit));
            }
            Item::TupletStart { actual, normal } => {
                factors.push(
                    Frac::new(i128::from(*normal), i128::from(*actual).max(1))
                        .unwrap_or(Frac::new(1, 1).expect("1/1")),
                );
            }
            Item::TupletEnd => {
                factors.pop();
            }
            Item::SlurStart => slur_open = true,
            Item::SlurEnd => slur_open = false,
            Item::Note { length, .. } => {
                let sounding = factors.iter().try_fold(*length, |l, f| l.checked_mul(*f));
                fill = sounding.and_then(|l| fill.checked_add(l)).unwrap_or(fill);
            }
            Item::Bar(bar) => {
                let empty = fill.num == 0;
                let short = !empty && meter.is_some_and(|m| fill.to_f64() < m.to_f64());
                bars.push((index, *bar, short));
                if let (true, true, Some(note)) =
                    (candidate && before_whole && !slur_open, short, first_note)
                    && let Some(values) = note_values(fill.num as u64, fill.den as u64)
                    && values.len() == 1
                {
                    candidates.push(Candidate {
                        at: section_sign.map_or(note, |(sign, _)| sign),
                        value: values[0].clone(),
                        after_repeat_start: section_sign.is_some_and(|(_, b)| b.repeat_start),
                        bar: index,
                    });
                }
                let structural = bar.repeat_end
                    || bar.repeat_start
                    || bar.double
                    || bar.final_bar
                    || bar.ending.is_some();
                if !empty || structural {
                    before_whole = empty || meter.is_some_and(|m| fill == m);
                    candidate = structural && bar.ending.is_none();
                    section_sign = candidate.then_some((index, *bar));
                }
                fill = zero;
                first_note = None;
            }
            _ => {}
        }
    }
    candidates
        .into_iter()
        .filter(|c| {
            if c.after_repeat_start {
                return true;
            }
            // The first repeat back to this section (none if a `|:` comes first).
            let back = bars
                .iter()
                .filter(|(i, _, _)| *i > c.bar)
                .find(|(_, b, _)| b.repeat_end || b.repeat_start);
            !matches!(back, Some((_, b, true)) if b.repeat_end)
        })
        .map(|c| (c.at, c.value))
        .collect()
}

fn length_pieces(length: Frac) -> Option<Vec<Piece>> {
    if length.num <= 0 || length.den <= 0 {
        return None;
    }
    let (num, den) = (length.num as u64, length.den as u64);
    if den.is_power_of_two() {
        return note_values(num, den).map(|values| {
            values
                .into_iter()
                .map(|value| Piece {
                    value,
                    tuplet: None,
                })
                .collect()
        });
    }
    // den = 2^k · q with q odd: q notes of num/(2^k · m) in the time of m, m the power of two
    // below q.
    let q = den >> den.trailing_zeros();
    if q > 63 {
        return None;
    }
    let m = 1u64 << (63 - q.leading_zeros());
    let written_den = (den / q).checked_mul(m)?;
    let values = note_values(num, written_den)?;
    Some(
        values
            .into_iter()
            .map(|value| Piece {
                value,
                tuplet: Some((q as u32, m as u32)),
            })
            .collect(),
    )
}

/// `4=120`, `4.=60`, or a quarter-note tempo where the beat is no note value.
fn tempo_text(beat: Frac, per_minute: f64) -> Option<String> {
    if !(per_minute.is_finite() && per_minute > 0.0) || beat.num <= 0 || beat.den <= 0 {
        return None;
    }
    let single = note_values(beat.num as u64, beat.den as u64).filter(|v| v.len() == 1);
    let (value, bpm) = match single {
        Some(v) => (v[0].clone(), per_minute),
        None => ("4".to_string(), per_minute * beat.to_f64() * 4.0),
    };
    let bpm = bpm.clamp(1.0, 1000.0);
    let number = format!("{bpm:.3}");
    let number = number.trim_end_matches('0').trim_end_matches('.');
    Some(format!("{value}={number}"))
}

/// The ties the language can write: to the next note, of the same pitch, with no repeat sign,
/// ending or written navigation mark between them (a mark that is not written, such as a
/// `\fine` that no jump uses, does not part a tied note).
fn kept_ties(
    items: &[Item],
    navs: &HashMap<usize, Nav>,
    dropped: &mut Vec<String>,
) -> HashSet<usize> {
    let mut kept = HashSet::new();
    let mut lost = 0;
    for (i, item) in items.iter().enumerate() {
        let Item::Note {
            pitch: Some(p),
            tie: true,
            ..
        } = item
        else {
            continue;
        };
        let mut ok = false;
        for (j, next) in items.iter().enumerate().skip(i + 1) {
            match next {
                Item::Note { pitch, .. } => {
                    ok = pitch.is_some_and(|q| q.midi() == p.midi());
                    break;
                }
                Item::Bar(b) if b.repeat_end || b.repeat_start || b.ending.is_some() => break,
                Item::Nav(_) if navs.contains_key(&j) => break,
                _ => {}
            }
        }
        if ok {
            kept.insert(i);
        } else {
            lost += 1;
        }
    }
    if lost > 0 {
        dropped.push(format!(
            "{lost} tie(s) to no note of the same pitch (or across a repeat sign)"
        ));
    }
    kept
}

/// The navigation marks the language can play: one of each, a jump only with the marks it
/// needs (a `\segno` before a D.S., the `\fine` or `\tocoda` and `\coda` of "al fine" and "al
/// coda"); a jump without its `\fine` or coda falls back to a plain `\dc`/`\ds`.
fn kept_navigation(items: &[Item], dropped: &mut Vec<String>) -> HashMap<usize, Nav> {
    let mut first: Vec<(Nav, usize)> = Vec::new();
    for (i, item) in items.iter().enumerate() {
        if let Item::Nav(n) = item {
            if first.iter().any(|(m, _)| m == n) {
                dropped.push(format!("a second {}", n.command()));
            } else {
                first.push((*n, i));
            }
        }
    }
    let at = |n: Nav| first.iter().find(|(m, _)| *m == n).map(|&(_, i)| i);
    let jumps: Vec<(Nav, usize)> = first.iter().copied().filter(|(n, _)| n.is_jump()).collect();
    let mut kept = HashMap::new();
    let Some(&(jump, jump_at)) = jumps.first() else {
        for (n, _) in &first {
            dropped.push(format!("{} with no D.C. or D.S. to use it", n.command()));
        }
        return kept;
    };
    for (n, _) in &jumps[1..] {
        dropped.push(format!("{} (a piece takes one jump)", n.command()));
    }
    let segno = at(Nav::Segno).filter(|&s| s < jump_at);
    let fine = at(Nav::Fine).filter(|&f| f < jump_at);
    let tocoda = at(Nav::ToCoda).filter(|&t| t < jump_at);
    let coda = at(Nav::Coda).filter(|&c| c > jump_at);
    let from_segno = matches!(jump, Nav::Ds | Nav::DsAlFine | Nav::DsAlCoda);
    if from_segno && segno.is_none() {
        dropped.push(format!("{} with no \\segno before it", jump.command()));
        return kept;
    }
    let start = segno.filter(|_| from_segno).unwrap_or(0);
    let fine = fine.filter(|&f| f > start);
    let tocoda = tocoda.filter(|&t| t > start);
    let mut jump = jump;
    let wants_fine = matches!(jump, Nav::DcAlFine | Nav::DsAlFine);
    let wants_coda = matches!(jump, Nav::DcAlCoda | Nav::DsAlCoda);
    if (wants_fine && fine.is_none()) || (wants_coda && (tocoda.is_none() || coda.is_none())) {
        dropped.push(format!(
            "{} lacks its {}: played as a plain D.C./D.S.",
            jump.command(),
            if wants_fine {
                "\\fine"
            } else {
                "\\tocoda or \\coda"
            }
        ));
        jump = if from_segno { Nav::Ds } else { Nav::Dc };
    }
    kept.insert(jump_at, jump);
    if let Some(s) = segno.filter(|_| from_segno) {
        kept.insert(s, Nav::Segno);
    }
    if matches!(jump, Nav::DcAlCoda | Nav::DsAlCoda) {
        kept.extend(tocoda.map(|t| (t, Nav::ToCoda)));
        kept.extend(coda.map(|c| (c, Nav::Coda)));
    } else {
        kept.extend(fine.map(|f| (f, Nav::Fine)));
    }
    kept
}
