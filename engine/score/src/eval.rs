//! Stage 2: syntax tree → timed [`Note`]s (a [`Timeline`]).
//!
//! Walks the music in playing order with the sticky state a musician expects (octave, duration,
//! key, tempo, velocity, gate, vibrato), expanding repeats, endings, `\repeat`, variables,
//! `\transpose` and tuplets, and converting musical time to seconds through the tempo map
//! (including linear tempo ramps). Bar lines are checked against the meter here.
//!
//! Invariants of the result: notes are in start order, never overlap (a tie merges two notes into
//! one), every duration is positive, and every note keeps the span of the token that started it.

use std::collections::HashMap;
use std::rc::Rc;

use servoscore_plugin_sdk::Articulation;
use servoscore_plugin_sdk::pitch::midi_to_hz;

use crate::bars::{BarCheck, PartialPlace};
use crate::diagnostic::{Diagnostic, SourceFile, Span};
use crate::front_matter::Header;
use crate::syntax::ast::{
    self, BarKind, Hairpin, Item, ItemKind, Length, SlideCurve, SlideSpec, SlideTime,
};
use crate::theory::{self, Frac};

/// At most this many notes after expanding repeats and variables.
pub const MAX_NOTES: usize = 1_000_000;

/// At most this many items (notes, rests, bar lines, commands) are played after expansion.
pub const MAX_STEPS: usize = 4_000_000;

/// Once a score has an error it cannot be compiled: servoscore follows the music for at most
/// this many more steps, for the errors after it, instead of expanding all its repeats (a score
/// with an error before a thousandfold nested `\repeat` is reported at once).
pub const STEPS_AFTER_AN_ERROR: usize = 100_000;

/// Diagnostics are deduplicated while the music is followed whenever their number doubles past
/// this: a problem inside a repeat is found on every pass, and reported once.
const DEDUP_FROM: usize = 1024;

/// The shortest note or rest servoscore will time: below this no robot can act, and keyframes
/// could not keep strictly increasing times.
pub const MIN_LENGTH_S: f64 = 0.001;

/// How a note is reached from the one before it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Approach {
    /// The finger lifts after the previous note and presses again.
    Detached,
    /// Under a slur: the finger stays down and moves quickly to the new note.
    Legato,
    /// An audible slide `~>` from the previous note.
    Slide(SlideShape),
}

/// When and how a slide moves the pitch from the previous note to this one.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(test, derive(serde::Serialize))]
pub struct SlideShape {
    /// When the pitch starts to move, in seconds from the start of the piece.
    pub start_s: f64,
    pub duration_s: f64,
    pub curve: SlideCurve,
}

/// Vibrato of one note.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(test, derive(serde::Serialize))]
pub struct Vibrato {
    /// Peak deviation either side of the pitch, in cents.
    pub depth_cents: f64,
    pub rate_hz: f64,
    /// Time after the note's start before the vibrato begins.
    pub delay_s: f64,
}

/// One note of the performance.
#[derive(Debug, Clone, PartialEq)]
pub struct Note {
    pub index: usize,
    /// Fractional MIDI number (60 = middle C, 64.15 = E4 + 15 cents).
    pub midi: f64,
    pub hz: f64,
    pub start_s: f64,
    /// The written length in seconds (ties summed); how long it is pressed is `gate` of that.
    pub duration_s: f64,
    pub velocity: u8,
    pub articulation: Articulation,
    /// The fraction of `duration_s` the note is held before the finger lifts.
    pub gate: f64,
    pub approach: Approach,
    pub vibrato: Option<Vibrato>,
    /// How the note is spelled: as written, the key signature applied.
    pub spelling: theory::Spelling,
    pub span: Span,
    pub line: usize,
    pub col: usize,
}

impl Note {
    /// The note's name spelled as written: `Eb6` in E flat major, `F#4+15c`.
    pub fn name(&self) -> String {
        self.spelling.name(self.midi)
    }
}

/// An instrument command at its place in the music.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedCommand {
    /// The index of the first note it affects (`notes.len()` if it comes after the last one).
    pub before_note: usize,
    pub time_s: f64,
    pub call: ast::CommandCall,
    pub span: Span,
}

/// A score with its meaning: every note placed in time.
#[derive(Debug, Clone, Default)]
pub struct Timeline {
    pub title: Option<String>,
    pub composer: Option<String>,
    pub a4_hz: f64,
    pub notes: Vec<Note>,
    pub commands: Vec<TimedCommand>,
    /// From the start to the end of the last note or rest.
    pub duration_s: f64,
    /// The tempo as it was played, in time order: from each point's `time_s` on, until the
    /// next, `whole_per_s` whole notes a second (a ramp gives one point per note or rest in
    /// it, its average over that note). MIDI export writes it as the file's tempo map.
    pub tempo: Vec<TempoPoint>,
}

/// One point of [`Timeline::tempo`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TempoPoint {
    pub time_s: f64,
    pub whole_per_s: f64,
}

impl Timeline {
    /// Shifts every note by `semitones` (used by `--transpose`).
    pub fn transpose(&mut self, semitones: f64) {
        for note in &mut self.notes {
            note.midi += semitones;
            note.hz = midi_to_hz(note.midi, self.a4_hz);
            note.spelling = note.spelling.transposed(semitones.round() as i32);
        }
    }
}

/// Evaluates a parsed score.
pub fn evaluate(
    score: &ast::Score,
    header: &Header,
    source: &SourceFile,
    diags: &mut Vec<Diagnostic>,
) -> Timeline {
    let mut ev = Evaluator::new(header, source, diags);
    // About one note per top-level item is the usual shape: reserving that much spares the
    // copies of a growing vector of tens of thousands of notes (repeats may add more).
    ev.notes.reserve(score.items.len());
    ev.sequence(&score.items);
    ev.finish()
}

/// The sticky settings a repeat's passes should start alike with, where one started.
#[derive(Debug, Clone)]
struct Sticky {
    /// The first item of the repeated music.
    at: Span,
    octave: i32,
    octave_at: Option<Span>,
    length: Length,
    length_at: Option<Span>,
}

/// One of the sticky settings a repeat's return is checked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Setting {
    Octave,
    Length,
}

/// `4.`, `250ms`: a length as it is written after a note.
fn describe_length(length: Length) -> String {
    match length {
        Length::Value(v) => format!("{}{}", v.denominator, ".".repeat(v.dots as usize)),
        Length::Seconds(s) if s < 1.0 => format!("{}ms", (s * 1e6).round() / 1e3),
        Length::Seconds(s) => format!("{s}s"),
    }
}

/// Whether the first note of `music` takes the octave in force, or the first note or rest the
/// length in force, before an `o` or a written length replaces it.
/// Variables are looked into as they are played; anything deeper than `depth` 64 counts as
/// taking it.
fn takes_sticky(
    music: &[Item],
    setting: Setting,
    variables: &HashMap<String, (Rc<Vec<Item>>, Span)>,
    depth: usize,
) -> bool {
    sticky_use(music, setting, variables, depth).unwrap_or(false)
}

/// [`takes_sticky`]: `None` when `music` neither takes nor replaces it.
fn sticky_use(
    music: &[Item],
    setting: Setting,
    variables: &HashMap<String, (Rc<Vec<Item>>, Span)>,
    depth: usize,
) -> Option<bool> {
    if depth > crate::syntax::MAX_NESTING {
        return Some(true);
    }
    let octave = setting == Setting::Octave;
    for item in music {
        let found = match &item.kind {
            ItemKind::Note(note) => Some(octave || note.length.is_none()),
            ItemKind::Rest(rest) if !octave => Some(rest.length.is_none()),
            ItemKind::Octave(_) if octave => Some(false),
            ItemKind::Tuplet { body, .. }
            | ItemKind::Repeat { body, .. }
            | ItemKind::Transpose { body, .. }
            | ItemKind::Block(body) => sticky_use(body, setting, variables, depth + 1),
            ItemKind::Reference(name) => variables
                .get(name)
                .and_then(|(body, _)| sticky_use(body, setting, variables, depth + 1)),
            _ => None,
        };
        if found.is_some() {
            return found;
        }
    }
    None
}

/// Grace notes waiting for their principal note.
#[derive(Debug, Clone)]
struct PendingGrace {
    kind: ast::GraceKind,
    /// The grace notes with their spans.
    notes: Vec<(ast::Note, Span)>,
    /// The `\grace` command's span.
    span: Span,
}

/// What a dynamic mark or `\vel` does to the note it is on and to the notes after it.
#[derive(Debug, Clone, Copy)]
struct Loudness {
    /// The note's own level.
    here: u8,
    /// The level from the next note on; `None`: the one before (`\sfz`).
    after: Option<u8>,
}

impl Loudness {
    fn level(v: u8) -> Loudness {
        Loudness {
            here: v,
            after: Some(v),
        }
    }

    fn of(dynamic: ast::Dynamic) -> Loudness {
        Loudness {
            here: theory::dynamic_velocity(dynamic),
            after: theory::dynamic_level_after(dynamic),
        }
    }
}

/// A linear tempo change in progress.
#[derive(Debug, Clone, Copy)]
struct Ramp {
    /// Tempo at the start and end, in whole notes per second.
    from: f64,
    to: f64,
    /// Length of the ramp and how much of it has passed, in whole notes.
    length: f64,
    done: f64,
}

/// Musical time → seconds.
#[derive(Debug, Clone, Copy)]
struct TempoState {
    whole_per_s: f64,
    ramp: Option<Ramp>,
}

impl TempoState {
    /// Seconds taken by `whole` whole notes from here, advancing the state.
    fn advance(&mut self, mut whole: f64) -> f64 {
        let mut seconds = 0.0;
        if let Some(mut ramp) = self.ramp {
            let step = whole.min(ramp.length - ramp.done);
            let speed = |x: f64| ramp.from + (ramp.to - ramp.from) * x / ramp.length;
            let (v0, v1) = (speed(ramp.done), speed(ramp.done + step));
            // ∫ dx / v(x) for v linear in x.
            seconds += if (v1 - v0).abs() < 1e-12 * v0 {
                step / v0
            } else {
                step * (v1 / v0).ln() / (v1 - v0)
            };
            ramp.done += step;
            whole -= step;
            if ramp.done >= ramp.length - 1e-12 {
                self.whole_per_s = ramp.to;
                self.ramp = None;
            } else {
                self.whole_per_s = v1;
                self.ramp = Some(ramp);
            }
        }
        seconds + whole / self.whole_per_s
    }
}

/// Whole notes per second of a tempo mark: `4.=60` is 60 × 3/8.
fn whole_per_second(mark: &ast::TempoMark) -> f64 {
    mark.per_minute * theory::note_value_length(mark.beat).to_f64() / 60.0
}

fn describe_tempo(whole_per_s: f64, beat: ast::NoteValue) -> String {
    let per_minute = whole_per_s * 60.0 / theory::note_value_length(beat).to_f64();
    let dots = ".".repeat(beat.dots as usize);
    format!(
        "{}{dots}={}",
        beat.denominator,
        (per_minute * 100.0).round() / 100.0
    )
}

struct Evaluator<'a> {
    source: &'a SourceFile,
    /// The line of the last note placed (0-based), where the next is looked up first.
    line_hint: usize,
    diags: &'a mut Vec<Diagnostic>,
    a4_hz: f64,
    title: Option<String>,
    composer: Option<String>,

    // Sticky state.
    octave: i32,
    length: Length,
    key: [i32; 7],
    meter: ast::Meter,
    tempo: TempoState,
    /// [`Timeline::tempo`] so far.
    tempo_points: Vec<TempoPoint>,
    /// The beat unit of the last tempo mark, for messages.
    tempo_beat: ast::NoteValue,
    velocity: u8,
    gate: f64,
    vibrato: Option<ast::VibratoSpec>,
    slide_default: SlideSpec,
    /// The note value ornaments are played in (`[defaults] ornament`).
    ornament: ast::NoteValue,
    transpose: i32,
    /// Duration factor of the enclosing tuplets.
    tuplet: Frac,
    /// The last note value, tuplet and the exact length they gave (`None`: too complex).
    last_whole: Option<(ast::NoteValue, Frac, Option<Frac>)>,

    time_s: f64,

    bars: BarCheck,
    /// Where the octave and the length in force were last written (`None`: the defaults).
    octave_at: Option<Span>,
    length_at: Option<Span>,

    // Connections between notes.
    slur: Option<Span>,
    /// True when the last thing that took time was a note (so a slur or slide can join it).
    after_note: bool,
    /// Whether the open slur has had its first note (the notes after it are legato).
    slur_has_note: bool,
    /// A standalone hairpin waiting for the next note.
    pending_hairpin: Option<(Hairpin, Span)>,
    pending_tie: Option<Span>,
    pending_slide: Option<(SlideSpec, Span)>,
    pending_dynamic: Option<(Loudness, Span)>,
    /// Grace notes waiting for their principal note.
    pending_grace: Option<PendingGrace>,
    hairpin: Option<(Hairpin, usize, Span)>,
    /// Each hairpin's first and last note and the level it reaches there.
    hairpins: Vec<(usize, usize, u8)>,
    /// Notes whose velocity a `\sfz` or `\fp` sets, whatever a hairpin around them does.
    fixed_velocities: Vec<(usize, u8)>,

    variables: HashMap<String, (Rc<Vec<Item>>, Span)>,
    expanding: Vec<String>,
    depth: usize,
    stopped: bool,

    notes: Vec<Note>,
    /// Each note's dynamic level: its velocity before an accent is added (hairpins ramp these).
    levels: Vec<u8>,
    commands: Vec<TimedCommand>,
    /// Items executed so far, to stop runaway expansions of rests, bars or empty blocks.
    steps: usize,
    /// Where `steps` stops: [`MAX_STEPS`], or [`STEPS_AFTER_AN_ERROR`] after the first error.
    step_limit: usize,
    /// How many of `diags` `step` has looked at (for the first error and deduplication).
    diags_seen: usize,
    /// The number of diagnostics at which `step` deduplicates them next.
    dedup_at: usize,
    /// Product of the enclosing tuplet factors as a float, for when `tuplet` overflows.
    tuplet_f64: f64,
}

/// The velocity a note sounds at: its dynamic level, plus the accent if it has one.
fn sounding_velocity(level: u8, articulation: Articulation) -> u8 {
    if articulation.contains(Articulation::ACCENT) {
        level.saturating_add(theory::ACCENT_BOOST).min(127)
    } else {
        level
    }
}

const RESERVED: &[&str] = &[
    "tempo",
    "time",
    "key",
    "accel",
    "rit",
    "vel",
    "gate",
    "vib",
    "slide",
    "tuplet",
    "repeat",
    "transpose",
    "partial",
    "breathe",
    "grace",
    "acciaccatura",
    "appoggiatura",
    "fermata",
    "trill",
    "prall",
    "mordent",
    "turn",
    "sfz",
    "fp",
    "segno",
    "coda",
    "tocoda",
    "fine",
    "dc",
    "ds",
    "ppp",
    "pp",
    "p",
    "mp",
    "mf",
    "f",
    "ff",
    "fff",
    "major",
    "minor",
    "ionian",
    "dorian",
    "phrygian",
    "lydian",
    "mixolydian",
    "aeolian",
    "locrian",
];

impl<'a> Evaluator<'a> {
    fn new(header: &Header, source: &'a SourceFile, diags: &'a mut Vec<Diagnostic>) -> Self {
        let step_limit = if crate::diagnostic::has_errors(diags) {
            STEPS_AFTER_AN_ERROR
        } else {
            MAX_STEPS
        };
        let diags_seen = diags.len();
        Evaluator {
            source,
            line_hint: 0,
            diags,
            a4_hz: header.a4_hz,
            title: header.title.clone(),
            composer: header.composer.clone(),
            octave: header.octave,
            length: Length::Value(header.length),
            key: theory::key_signature(&header.key),
            meter: header.meter,
            tempo_points: Vec::new(),
            tempo: TempoState {
                whole_per_s: whole_per_second(&header.tempo),
                ramp: None,
            },
            tempo_beat: header.tempo.beat,
            velocity: header.velocity,
            gate: header.gate,
            vibrato: header.vibrato,
            slide_default: header.slide,
            ornament: header.ornament,
            transpose: 0,
            tuplet: Frac::ONE,
            last_whole: None,
            time_s: 0.0,
            bars: BarCheck::new(),
            octave_at: None,
            length_at: None,
            slur: None,
            after_note: false,
            slur_has_note: false,
            pending_hairpin: None,
            pending_tie: None,
            pending_slide: None,
            pending_dynamic: None,
            pending_grace: None,
            hairpin: None,
            hairpins: Vec::new(),
            fixed_velocities: Vec::new(),
            variables: HashMap::new(),
            expanding: Vec::new(),
            depth: 0,
            stopped: false,
            notes: Vec::new(),
            levels: Vec::new(),
            commands: Vec::new(),
            steps: 0,
            step_limit,
            diags_seen,
            dedup_at: DEDUP_FROM.max(2 * diags_seen),
            tuplet_f64: 1.0,
        }
    }

    fn error(&mut self, span: Span, message: impl Into<String>) -> &mut Diagnostic {
        self.diags.push(Diagnostic::error(span, message));
        self.diags.last_mut().expect("just pushed")
    }

    fn warning(&mut self, span: Span, message: impl Into<String>) -> &mut Diagnostic {
        self.diags.push(Diagnostic::warning(span, message));
        self.diags.last_mut().expect("just pushed")
    }

    /// Plays a sequence of items, expanding its repeat signs and endings.
    fn sequence(&mut self, items: &[Item]) {
        let order = match self.navigation_order(items) {
            Some(order) => order,
            None => self.playing_order(items),
        };
        // Where the repeats go back to: the sticky state there on the first pass is kept, to
        // compare with the state each return brings there.
        let mut returns: Vec<usize> = order
            .windows(2)
            .filter(|w| w[1].start < w[0].end)
            .map(|w| w[1].start)
            .collect();
        returns.sort_unstable();
        returns.dedup();
        let mut first_pass: Vec<Option<Sticky>> = vec![None; returns.len()];
        for (k, range) in order.iter().enumerate() {
            let back = k > 0 && range.start < order[k - 1].end;
            if back {
                self.bars.going_back();
            }
            if back
                && let Ok(r) = returns.binary_search(&range.start)
                && let Some(then) = first_pass[r].clone()
            {
                let sign = &items[order[k - 1].end - 1].span;
                self.check_return(&then, &items[range.clone()], sign);
            }
            for (i, item) in items[range.clone()].iter().enumerate() {
                if self.stopped {
                    return;
                }
                if !returns.is_empty()
                    && let Ok(r) = returns.binary_search(&(range.start + i))
                    && first_pass[r].is_none()
                {
                    first_pass[r] = Some(self.sticky(&item.span));
                }
                self.item(item);
            }
        }
    }

    /// [`Self::playing_order`] of `items[range]`, as indices into `items`.
    fn order_of(
        &mut self,
        items: &[Item],
        range: std::ops::Range<usize>,
    ) -> Vec<std::ops::Range<usize>> {
        let offset = range.start;
        self.playing_order(&items[range])
            .into_iter()
            .map(|r| r.start + offset..r.end + offset)
            .collect()
    }

    /// The playing order of music with a D.C. or D.S. (`None` when it has none): the music up
    /// to the jump with its repeats, then the return from the start or the `\segno`, played
    /// once ([`once_order`]) up to the `\fine` (or the jump), or up to the `\tocoda` and then
    /// the `\coda` to the end with its repeats.
    fn navigation_order(&mut self, items: &[Item]) -> Option<Vec<std::ops::Range<usize>>> {
        use ast::{JumpTo, JumpUntil, Navigation};
        let marks: Vec<(usize, Navigation)> = items
            .iter()
            .enumerate()
            .filter_map(|(i, item)| match item.kind {
                ItemKind::Navigation(n) => Some((i, n)),
                _ => None,
            })
            .collect();
        if marks.is_empty() {
            return None;
        }
        let all = |wanted: Navigation| -> Vec<usize> {
            marks
                .iter()
                .filter(|(_, n)| *n == wanted)
                .map(|(i, _)| *i)
                .collect()
        };
        for mark in [
            Navigation::Segno,
            Navigation::ToCoda,
            Navigation::Coda,
            Navigation::Fine,
        ] {
            if let [first, second, ..] = all(mark)[..] {
                let (line, col) = self.source.line_col(items[first].span.start);
                self.error(
                    items[second].span.clone(),
                    format!(
                        "a second {}: the first is at line {line}, column {col}",
                        mark.written()
                    ),
                )
                .help
                .push("a piece (or block) has one of each navigation mark".into());
            }
        }
        let jumps: Vec<(usize, Navigation)> = marks
            .iter()
            .filter(|(_, n)| matches!(n, Navigation::Jump { .. }))
            .copied()
            .collect();
        let Some(&(j, jump)) = jumps.first() else {
            for (i, mark) in marks {
                self.warning(
                    items[i].span.clone(),
                    format!("{} does nothing without a \\dc or \\ds", mark.written()),
                )
                .help
                .push("the marks \\segno \\fine \\tocoda \\coda say where a D.C. or D.S. goes back to and where its return ends".into());
            }
            return None;
        };
        let Navigation::Jump { to, until } = jump else {
            return None;
        };
        if let Some(&(second, _)) = jumps.get(1) {
            let (line, col) = self.source.line_col(items[j].span.start);
            self.error(
                items[second].span.clone(),
                format!("a second jump: servoscore plays one \\dc or \\ds per piece (or block), and the first is at line {line}, column {col}"),
            );
        }
        let first_of = |wanted: Navigation, range: std::ops::Range<usize>| {
            all(wanted).into_iter().find(|i| range.contains(i))
        };
        let start = match to {
            JumpTo::Start => 0,
            JumpTo::Segno => match first_of(Navigation::Segno, 0..j) {
                Some(segno) => segno,
                None => {
                    self.error(
                        items[j].span.clone(),
                        format!(
                            "{} goes back to the \\segno, but there is no \\segno before it",
                            jump.written()
                        ),
                    )
                    .help
                    .push("write \\segno where the return starts, or use \\dc to go back to the start".into());
                    return None;
                }
            },
        };
        let fine = first_of(Navigation::Fine, start..j);
        let (stop, coda) = match until {
            JumpUntil::Plain => (fine.unwrap_or(j), None),
            JumpUntil::Fine => match fine {
                Some(fine) => (fine, None),
                None => {
                    self.error(
                        items[j].span.clone(),
                        format!("{} plays the return up to the \\fine, but there is no \\fine between where it goes back to and it", jump.written()),
                    )
                    .help
                    .push("write \\fine where the piece ends on the return".into());
                    return None;
                }
            },
            JumpUntil::Coda => {
                let to_coda = first_of(Navigation::ToCoda, start..j);
                let coda = first_of(Navigation::Coda, j + 1..items.len());
                match (to_coda, coda) {
                    (Some(t), Some(c)) => (t, Some(c)),
                    _ => {
                        let missing = if to_coda.is_none() {
                            "\\tocoda between where it goes back to and it"
                        } else {
                            "\\coda after it"
                        };
                        self.error(
                            items[j].span.clone(),
                            format!("{} leaves the return for the coda, but there is no {missing}", jump.written()),
                        )
                        .help
                        .push("write \\tocoda where the return leaves for the coda, and \\coda where the coda starts, after the jump".into());
                        return None;
                    }
                }
            }
        };
        // Music after the jump is reached only through the coda.
        let unplayed = (j + 1..coda.unwrap_or(items.len()))
            .find(|&i| matches!(items[i].kind, ItemKind::Note(_) | ItemKind::Rest(_)));
        if let Some(i) = unplayed {
            self.warning(
                items[i].span.clone(),
                format!("this music after {} is never played", jump.written()),
            )
            .help
            .push("only a coda (\\coda, reached from \\tocoda) is played after a jump: move the jump, or mark the coda".into());
        }
        let mut order = self.order_of(items, 0..j + 1);
        order.extend(once_order(items, start..stop));
        if let Some(coda) = coda {
            order.extend(self.order_of(items, coda..items.len()));
        }
        Some(order)
    }

    /// The octave and length in force now, at the item at `at`.
    fn sticky(&self, at: &Span) -> Sticky {
        Sticky {
            at: at.clone(),
            octave: self.octave,
            octave_at: self.octave_at.clone(),
            length: self.length,
            length_at: self.length_at.clone(),
        }
    }

    /// Warns when a repeat, at its return sign `sign`, goes back to `music` with another
    /// octave or length in force than its first pass started with, and the music there
    /// takes that octave or length: the passes would sound different, silently.
    fn check_return(&mut self, then: &Sticky, music: &[Item], sign: &Span) {
        let (line, col) = self.source.line_col(then.at.start);
        let set_at = |source: &SourceFile, what: &str, at: &Option<Span>| match at {
            Some(span) => {
                let (l, c) = source.line_col(span.start);
                format!("{what} at line {l}, column {c}")
            }
            None => format!("{what} by default"),
        };
        if self.octave != then.octave && takes_sticky(music, Setting::Octave, &self.variables, 0) {
            let now = set_at(
                self.source,
                &format!("o{} is set", self.octave),
                &self.octave_at,
            );
            let before = set_at(
                self.source,
                &format!("o{} was set", then.octave),
                &then.octave_at,
            );
            self.warning(
                sign.clone(),
                format!(
                    "this repeat goes back to line {line}, column {col} in octave {}, but its first pass played there in octave {}",
                    self.octave, then.octave
                ),
            )
            .help
            .extend([
                format!("{now}; {before}"),
                format!("write o{} at the start of the repeat (line {line}, column {col}) so that every pass plays alike", then.octave),
            ]);
        }
        if self.length != then.length && takes_sticky(music, Setting::Length, &self.variables, 0) {
            let now = set_at(
                self.source,
                &format!("the length {} is set", describe_length(self.length)),
                &self.length_at,
            );
            let before = set_at(
                self.source,
                &format!("{} was set", describe_length(then.length)),
                &then.length_at,
            );
            self.warning(
                sign.clone(),
                format!(
                    "this repeat goes back to line {line}, column {col} with the length {} in force, but its first pass played there with {}",
                    describe_length(self.length),
                    describe_length(then.length)
                ),
            )
            .help
            .extend([
                format!("{now}; {before}"),
                format!(
                    "write the length on the first note of the repeat (line {line}, column {col}), as in c{}",
                    describe_length(then.length)
                ),
            ]);
        }
    }

    /// The order in which the parts of `items` are played, as index ranges:
    /// * `|: A :|` is A A; `:|` without `|:` repeats from the start, or from the last `||`, `|]`
    ///   or finished repeat;
    /// * `|: A |1 B :|2 C |]` is A B A C (and so on for more endings); the last ending runs to
    ///   the next `||`, `|]`, `|:` or the end;
    /// * `|: A |1 B :| C` (a first ending closed by `:|` with no `|2` after it) is A B A C: the
    ///   music after `:|` is where the last pass continues; a `:|` after the last of several
    ///   endings just closes it;
    /// * a repeat without `|:` whose start opens with a `\partial` pickup goes back to the bar
    ///   after the pickup: the pickup is played once ([`return_point`]).
    fn playing_order(&mut self, items: &[Item]) -> Vec<std::ops::Range<usize>> {
        struct Volta {
            body: std::ops::Range<usize>,
            /// Where the passes after the first start.
            restart: usize,
            endings: Vec<std::ops::Range<usize>>,
            /// Start of the ending being read, or `None` between `:|` and the next `|n`.
            current: Option<usize>,
            number: u32,
            span: Span,
        }
        /// Plays every ending after the body; with `continue_after`, the body once more.
        fn close(order: &mut Vec<std::ops::Range<usize>>, volta: Volta, continue_after: bool) {
            let mut body = volta.body.clone();
            for ending in volta.endings {
                order.push(body.clone());
                order.push(ending);
                body = volta.restart..volta.body.end;
            }
            if continue_after {
                order.push(body);
            }
        }
        let mut order = Vec::new();
        let mut section = 0;
        let mut volta: Option<Volta> = None;
        for (i, item) in items.iter().enumerate() {
            let ItemKind::Bar(kind) = item.kind else {
                continue;
            };
            // The last ending of a volta ends at a section boundary.
            if matches!(
                kind,
                BarKind::RepeatStart | BarKind::Double | BarKind::Final
            ) {
                let end = if kind == BarKind::RepeatStart {
                    i
                } else {
                    i + 1
                };
                if let Some(mut v) = volta.take() {
                    if let Some(start) = v.current {
                        v.endings.push(start..end);
                    }
                    if v.endings.len() < 2 {
                        self.error(v.span.clone(), "ending 1 is never followed by :|2")
                            .help
                            .push(
                                "write |: … |1 … :|2 … |] — the first ending ends with :|2".into(),
                            );
                    }
                    close(&mut order, v, false);
                } else {
                    order.push(section..end);
                }
                section = end;
                continue;
            }
            match kind {
                BarKind::RepeatEnd(_) | BarKind::RepeatEndStart if volta.is_some() => {
                    let v = volta.as_mut().expect("checked");
                    if let Some(start) = v.current.take() {
                        v.endings.push(start..i + 1);
                    }
                    let expected = v.number + 1;
                    let next = match kind {
                        BarKind::RepeatEnd(next) => next,
                        _ => None,
                    };
                    match next {
                        Some(n) if n == expected => {
                            // `:|n` itself opens ending n: on the pass that skips ending n−1
                            // it is the bar line that closes the common part.
                            v.current = Some(i);
                            v.number = n;
                        }
                        Some(n) => {
                            self.error(
                                item.span.clone(),
                                format!(
                                    "ending {n} follows ending {}: endings are numbered in order",
                                    v.number
                                ),
                            );
                        }
                        None => {
                            let awaits_ending = matches!(
                                items.get(i + 1).map(|it| &it.kind),
                                Some(ItemKind::Bar(BarKind::Ending(n))) if *n == expected
                            );
                            if !awaits_ending {
                                // With one ending, the music after `:|` is the last pass's
                                // way on, and the `:|` is its bar line; with more, the
                                // volta is simply complete.
                                let v = volta.take().expect("checked");
                                let single = v.endings.len() == 1;
                                close(&mut order, v, single);
                                section = if single { i } else { i + 1 };
                            }
                        }
                    }
                }
                BarKind::RepeatEnd(_) | BarKind::RepeatEndStart => {
                    order.push(section..i + 1);
                    order.push(return_point(items, section, i)..i + 1);
                    section = i + 1;
                    if let BarKind::RepeatEnd(Some(n)) = kind {
                        self.error(
                            item.span.clone(),
                            format!("ending {n} has no ending 1 before it"),
                        )
                        .help
                        .push("endings are written |: … |1 … :|2 … |]".into());
                    }
                }
                BarKind::Ending(n) => {
                    match volta.as_mut() {
                        Some(v) if v.current.is_none() && n == v.number + 1 => {
                            v.current = Some(i);
                            v.number = n;
                        }
                        Some(v) => {
                            let expected = v.number + 1;
                            self.error(item.span.clone(), format!("expected :|{expected} to end ending {} here", v.number))
                            .help
                            .push("each ending but the last ends with :| and the number of the next one".into());
                        }
                        None if n == 1 => {
                            volta = Some(Volta {
                                body: section..i,
                                restart: return_point(items, section, i),
                                endings: Vec::new(),
                                current: Some(i),
                                number: 1,
                                span: item.span.clone(),
                            });
                        }
                        None => {
                            self.error(
                                item.span.clone(),
                                format!("ending {n} has no ending 1 before it"),
                            );
                        }
                    }
                }
                _ => {}
            }
        }
        if let Some(mut v) = volta.take() {
            if let Some(start) = v.current {
                v.endings.push(start..items.len());
            }
            if v.endings.len() < 2 {
                self.error(v.span.clone(), "ending 1 is never followed by :|2")
                    .help
                    .push("write |: … |1 … :|2 … |] — the first ending ends with :|2".into());
            }
            close(&mut order, v, false);
        } else {
            order.push(section..items.len());
        }
        order
    }

    /// Counts one step of work; false when the budget is spent: past [`MAX_STEPS`] with an
    /// error, or [`STEPS_AFTER_AN_ERROR`] after the first error with a warning (once).
    fn step(&mut self, span: &Span) -> bool {
        self.steps += 1;
        if self.diags.len() > self.diags_seen {
            if self.step_limit == MAX_STEPS
                && self.diags[self.diags_seen..]
                    .iter()
                    .any(Diagnostic::is_error)
            {
                self.step_limit = (self.steps + STEPS_AFTER_AN_ERROR).min(MAX_STEPS);
            }
            if self.diags.len() >= self.dedup_at {
                crate::diagnostic::sort_and_dedup(self.diags);
                self.dedup_at = DEDUP_FROM.max(2 * self.diags.len());
            }
            self.diags_seen = self.diags.len();
        }
        if self.steps <= self.step_limit {
            return true;
        }
        if self.stopped {
            return false;
        }
        self.stopped = true;
        if self.steps <= MAX_STEPS {
            self.warning(
                span.clone(),
                format!(
                    "servoscore stopped following the music here, {STEPS_AFTER_AN_ERROR} steps after its first error, instead of expanding all its repeats"
                ),
            )
            .help
            .push("fix the errors and check again: the music after this point is checked then".into());
            return false;
        }
        self.error(
            span.clone(),
            format!("the score expands to more than {MAX_STEPS} steps after repeats and variables"),
        )
        .help
        .push("check the \\repeat counts and variables around here".into());
        false
    }

    fn item(&mut self, item: &Item) {
        let span = item.span.clone();
        if !self.step(&span) {
            return;
        }
        match &item.kind {
            ItemKind::Note(note) => self.note(note, span),
            ItemKind::Rest(rest) => self.rest(rest, span),
            ItemKind::Octave(o) => {
                self.octave = *o;
                self.octave_at = Some(span);
            }
            ItemKind::Bar(kind) => self.bars.bar_line(*kind, span, self.meter, self.diags),
            ItemKind::Tempo(mark) => {
                self.tempo = TempoState {
                    whole_per_s: whole_per_second(mark),
                    ramp: None,
                };
                self.tempo_beat = mark.beat;
            }
            ItemKind::Time(meter) => {
                if self.bars.in_bar() {
                    self.warning(span, "\\time changes the meter in the middle of a bar")
                        .help
                        .push("put \\time right after a bar line".into());
                }
                self.meter = *meter;
            }
            ItemKind::Key(key) => self.key = theory::key_signature(key),
            ItemKind::Ramp {
                accelerando,
                target,
                bars,
            } => self.ramp(*accelerando, target, *bars, span),
            ItemKind::Velocity(v) => self.pending_dynamic = Some((Loudness::level(*v), span)),
            ItemKind::Gate(g) => self.gate = *g,
            ItemKind::Vibrato(v) => self.vibrato = v.filter(|v| v.depth_cents > 0.0),
            ItemKind::SlideDefault(spec) => {
                if spec.time.is_some() {
                    self.slide_default.time = spec.time;
                }
                if spec.curve.is_some() {
                    self.slide_default.curve = spec.curve;
                }
            }
            ItemKind::Partial(value) => match self.bars.partial_place() {
                PartialPlace::PieceStart | PartialPlace::SectionStart => {
                    self.bars.declare_pickup(theory::note_value_length(*value))
                }
                PartialPlace::Elsewhere => {
                    self.error(
                        span,
                        "\\partial must come before the first note, or right after the sign that starts a section",
                    )
                    .help
                    .push("write \\partial 8 right after |: :| :|: || or |] (before the pickup's first note), or at the very start".into());
                }
            },
            ItemKind::Dynamic(d) => {
                self.pending_dynamic = Some((Loudness::of(*d), span));
            }
            // `\!` closes at the note before it; `\<` and `\>` start at the note after them,
            // like a standalone dynamic.
            ItemKind::Hairpin(Hairpin::End) => {
                self.start_hairpin(Hairpin::End, span, self.notes.len().checked_sub(1))
            }
            ItemKind::Hairpin(h) => self.pending_hairpin = Some((*h, span)),
            ItemKind::Slide(spec) => self.start_slide(*spec, span),
            ItemKind::Tie => self.start_tie(span),
            ItemKind::SlurOpen => {
                if let Some(open) = &self.slur {
                    let (line, col) = self.source.line_col(open.start);
                    self.error(span, format!("a slur is already open (since line {line}, column {col}): slurs do not nest"))
                        .help
                        .push("close the first slur with ) before opening another".into());
                } else {
                    self.slur = Some(span);
                    self.slur_has_note = false;
                }
            }
            ItemKind::SlurClose => {
                if self.slur.take().is_none() {
                    self.error(span, "this ) closes a slur that was never opened")
                        .help
                        .push("a slur is written ( c d e ), with ( before its first note".into());
                }
            }
            ItemKind::Tuplet { num, den, body } => {
                let saved = self.tuplet;
                let factor =
                    Frac::new(*den as i128, *num as i128).unwrap_or(Frac { num: 1, den: 1 });
                match self.tuplet.checked_mul(factor) {
                    Some(t) => self.tuplet = t,
                    None => {
                        self.error(span, "tuplets nest too deeply to count");
                        return;
                    }
                }
                let saved_f64 = self.tuplet_f64;
                self.tuplet_f64 *= *den as f64 / *num as f64;
                self.nested(body, &item.span);
                self.tuplet = saved;
                self.tuplet_f64 = saved_f64;
            }
            ItemKind::Repeat { count, body } => {
                for _ in 0..*count {
                    self.nested(body, &item.span);
                    if self.stopped {
                        break;
                    }
                }
            }
            ItemKind::Transpose { semitones, body } => {
                self.transpose += semitones;
                self.nested(body, &item.span);
                self.transpose -= semitones;
            }
            ItemKind::Define {
                name,
                name_span,
                body,
            } => self.define(name, name_span.clone(), body),
            ItemKind::Reference(name) => self.reference(name, span),
            ItemKind::Block(body) => self.nested(body, &item.span),
            ItemKind::Grace { kind, notes } => self.grace(*kind, notes, span),
            ItemKind::Chord(notes) => self.chord(notes, span),
            ItemKind::Breathe => self.breathe(span),
            // Navigation marks shape the playing order (`navigation_order`); played, they are silent.
            ItemKind::Navigation(_) => {}
            ItemKind::InstrumentCommand(call) => self.commands.push(TimedCommand {
                before_note: self.notes.len(),
                time_s: self.time_s,
                call: call.clone(),
                span,
            }),
        }
    }

    fn nested(&mut self, body: &[Item], span: &Span) {
        // Entering a body is a step too, so that empty passes are counted.
        if !self.step(span) {
            return;
        }
        if self.depth >= crate::syntax::MAX_NESTING {
            self.error(
                span.clone(),
                "the music nests too deeply here (variables or blocks inside each other)",
            );
            self.stopped = true;
            return;
        }
        self.depth += 1;
        self.sequence(body);
        self.depth -= 1;
    }

    fn define(&mut self, name: &str, span: Span, body: &[Item]) {
        if RESERVED.contains(&name) {
            self.error(span, format!("'{name}' is the name of a built-in command; choose another name for the variable"));
            return;
        }
        if let Some((_, old)) = self.variables.get(name) {
            let (line, col) = self.source.line_col(old.start);
            if *old != span {
                self.warning(
                    span.clone(),
                    format!(
                        "this replaces the variable '{name}' defined at line {line}, column {col}"
                    ),
                );
            }
        }
        self.variables
            .insert(name.to_string(), (Rc::new(body.to_vec()), span));
    }

    fn reference(&mut self, name: &str, span: Span) {
        let Some((body, _)) = self.variables.get(name).cloned() else {
            let mut known: Vec<String> = self.variables.keys().cloned().collect();
            known.sort_unstable();
            let close = closest(
                name,
                known
                    .iter()
                    .map(String::as_str)
                    .chain(RESERVED.iter().copied()),
            )
            .map(str::to_string);
            let d = self.error(span, format!("unknown command or variable \\{name}"));
            if let Some(instead) = spelled_otherwise(name) {
                d.help.push(instead.into());
            } else if let Some(close) = close {
                d.help.push(format!("did you mean \\{close}?"));
            } else if known.is_empty() {
                d.help.push(format!(
                    "define it before its first use: {name} = {{ c d e }}"
                ));
            }
            if !known.is_empty() {
                d.help
                    .push(format!("variables defined so far: {}", known.join(", ")));
            }
            return;
        };
        if self.expanding.iter().any(|n| n == name) {
            self.error(
                span,
                format!("the variable \\{name} uses itself, which would never end"),
            );
            return;
        }
        self.expanding.push(name.to_string());
        self.nested(&body, &span);
        self.expanding.pop();
    }

    // ------------------------------------------------------------ time

    /// The length of the next note or rest: (whole notes for the bar count, seconds).
    fn take_length(&mut self, written: Option<Length>, span: &Span) -> (Option<Frac>, f64) {
        if let Some(length) = written {
            self.length = length;
            self.length_at = Some(span.clone());
        }
        match self.length {
            Length::Value(value) => {
                // Most notes keep the length and the tuplet of the note before.
                let whole = match self.last_whole {
                    Some((v, tuplet, whole)) if v == value && tuplet == self.tuplet => whole,
                    _ => {
                        let whole = theory::note_value_length(value).checked_mul(self.tuplet);
                        self.last_whole = Some((value, self.tuplet, whole));
                        whole
                    }
                };
                // Too complex to count exactly (the bar check is skipped): time it in floats.
                let w = whole.map_or_else(
                    || theory::note_value_length(value).to_f64() * self.tuplet_f64,
                    Frac::to_f64,
                );
                let seconds = self.tempo.advance(w);
                if seconds > 0.0 {
                    let whole_per_s = w / seconds;
                    let same = self.tempo_points.last().is_some_and(|p| {
                        (p.whole_per_s - whole_per_s).abs() <= 1e-12 * whole_per_s
                    });
                    if !same {
                        self.tempo_points.push(TempoPoint {
                            time_s: self.time_s,
                            whole_per_s,
                        });
                    }
                }
                (whole, seconds)
            }
            // A time is a time: tuplets scale note values only.
            Length::Seconds(s) => (None, s),
        }
    }

    fn ramp(&mut self, accelerando: bool, target: &ast::TempoMark, bars: f64, span: Span) {
        let to = whole_per_second(target);
        let from = self.tempo.whole_per_s;
        if accelerando && to < from {
            self.warning(
                span.clone(),
                format!(
                    "\\accel goes to a slower tempo ({} is slower than {}); did you mean \\rit?",
                    describe_tempo(to, target.beat),
                    describe_tempo(from, target.beat)
                ),
            );
        } else if !accelerando && to > from {
            self.warning(
                span.clone(),
                format!(
                    "\\rit goes to a faster tempo ({} is faster than {}); did you mean \\accel?",
                    describe_tempo(to, target.beat),
                    describe_tempo(from, target.beat)
                ),
            );
        }
        let length = bars * theory::bar_length(self.meter.beats, self.meter.unit).to_f64();
        self.tempo = TempoState {
            whole_per_s: from,
            ramp: Some(Ramp {
                from,
                to,
                length,
                done: 0.0,
            }),
        };
        self.tempo_beat = target.beat;
    }

    // ------------------------------------------------------------ notes

    /// The length of a note or rest of `seconds` held by `fermata`. The time it adds is no
    /// musical time (the bar count is the written one): in the tempo map the note is played
    /// slower, so that MIDI export keeps the hold. `written` is the note's written length.
    fn hold(
        &mut self,
        seconds: f64,
        fermata: Option<ast::Fermata>,
        written: Option<Length>,
    ) -> f64 {
        let Some(fermata) = fermata else {
            return seconds;
        };
        let held = fermata.hold(seconds);
        // A time in seconds is outside the tempo map already.
        let by_tempo = !matches!(written.unwrap_or(self.length), Length::Seconds(_));
        if by_tempo
            && seconds > 0.0
            && let Some(last) = self.tempo_points.last().copied()
        {
            // `take_length` left the note's own tempo as the last point.
            let slowed = TempoPoint {
                time_s: self.time_s,
                whole_per_s: last.whole_per_s * seconds / held,
            };
            match self.tempo_points.last_mut() {
                Some(point) if point.time_s >= self.time_s => *point = slowed,
                _ => self.tempo_points.push(slowed),
            }
        }
        held
    }

    /// Refuses a note or rest too short to time.
    fn check_length(&mut self, seconds: f64, span: &Span, what: &str) -> bool {
        if seconds >= MIN_LENGTH_S {
            return true;
        }
        self.error(
            span.clone(),
            format!(
                "this {what} lasts {:.3} ms, less than the {} ms servoscore can time",
                seconds * 1000.0,
                MIN_LENGTH_S * 1000.0
            ),
        )
        .help
        .push("use a longer duration, or fewer nested tuplets".into());
        false
    }

    fn rest(&mut self, rest: &ast::Rest, span: Span) {
        if let Some(grace) = self.pending_grace.take() {
            self.grace_without_note(grace.span);
        }
        if let Some((_, slide_span)) = self.pending_slide.take() {
            let (line, col) = self.source.line_col(span.start);
            self.error(
                slide_span,
                "a slide ~> must be followed by a note, not a rest",
            )
            .help
            .push(format!("the rest is at line {line}, column {col}"));
        }
        if let Some(tie) = self.pending_tie.take() {
            self.error(
                tie,
                "a tie ~ must be followed by a note of the same pitch, not a rest",
            );
        }
        let (whole, seconds) = self.take_length(rest.length, &span);
        self.bars.count(whole);
        let seconds = self.hold(seconds, rest.fermata, rest.length);
        self.check_length(seconds, &span, "rest");
        self.time_s += seconds;
        self.after_note = false;
    }

    fn note(&mut self, note: &ast::Note, span: Span) {
        let (whole, seconds) = self.take_length(note.length, &span);
        self.bars.count(whole);
        let fermata = note.marks.iter().find_map(|m| match m.kind {
            ast::NoteMarkKind::Fermata(f) => Some(f),
            _ => None,
        });
        let seconds = self.hold(seconds, fermata, note.length);
        let start_s = self.time_s;
        self.time_s += seconds;
        if !self.check_length(seconds, &span, "note") {
            self.after_note = false;
            return;
        }

        let Some((midi, spelling)) = self.pitch(note, &span) else {
            self.pending_grace = None;
            self.after_note = false;
            return;
        };
        // Grace notes before this one take their time from its start.
        let (start_s, seconds, graced) = match self.pending_grace.take() {
            Some(grace) => {
                let taken = self.play_graces(grace.kind, &grace.notes, note, start_s, seconds);
                (start_s + taken, seconds - taken, taken > 0.0)
            }
            None => (start_s, seconds, false),
        };

        // A tie extends the previous note instead of starting a new one.
        if let Some(tie_span) = self.pending_tie.take() {
            match self.notes.last_mut() {
                Some(prev) if (prev.midi - midi).abs() < 1e-9 && self.after_note => {
                    prev.duration_s += seconds;
                    self.marks_after_tie(note);
                    return;
                }
                _ => {
                    self.error(tie_span, "a tie ~ joins two notes of the same pitch")
                        .help
                        .push("to move to another pitch without lifting use a slur ( c d ) or a slide c ~> d".into());
                }
            }
        }

        let mut articulation = Articulation::NORMAL;
        let mut velocity = self.velocity;
        let mut vibrato = self.vibrato;
        let mut hairpin_here = None;
        let mut tie_after = None;
        let mut slide_after = None;
        let mut dynamic_here = self.pending_dynamic.take();
        let mut ornament = None;
        let pending_hairpin = self.pending_hairpin.take();
        for mark in &note.marks {
            match &mark.kind {
                ast::NoteMarkKind::Staccato => {
                    articulation = articulation.with(Articulation::STACCATO)
                }
                ast::NoteMarkKind::Staccatissimo => {
                    articulation = articulation.with(Articulation::STACCATISSIMO)
                }
                ast::NoteMarkKind::Tenuto => articulation = articulation.with(Articulation::TENUTO),
                ast::NoteMarkKind::Accent => articulation = articulation.with(Articulation::ACCENT),
                ast::NoteMarkKind::Dynamic(d) => {
                    dynamic_here = Some((Loudness::of(*d), mark.span.clone()))
                }
                ast::NoteMarkKind::Hairpin(h) => hairpin_here = Some((*h, mark.span.clone())),
                ast::NoteMarkKind::Vibrato(v) => vibrato = v.filter(|v| v.depth_cents > 0.0),
                ast::NoteMarkKind::Slide(spec) => slide_after = Some((*spec, mark.span.clone())),
                ast::NoteMarkKind::Tie => tie_after = Some(mark.span.clone()),
                // Already in the note's length (`hold`).
                ast::NoteMarkKind::Fermata(_) => {}
                ast::NoteMarkKind::Ornament(o) => ornament = Some(*o),
            }
        }
        let index = self.notes.len();
        // The level the note is ramped on (by hairpins around it).
        let mut level = velocity;
        if let Some((loudness, _)) = dynamic_here {
            velocity = loudness.here;
            // `\sfz` is this note's alone: it neither ends a hairpin nor sets the level.
            if let Some(after) = loudness.after {
                if let Some((kind, start, hspan)) = self.hairpin.take() {
                    self.end_hairpin(kind, start, index, loudness.here, hspan);
                }
                self.velocity = after;
                level = after;
            }
            if loudness.after != Some(loudness.here) {
                self.fixed_velocities.push((index, loudness.here));
            }
        }

        let approach = if graced {
            // From the last grace note without lifting, like a slur.
            articulation = articulation.with(Articulation::LEGATO);
            Approach::Legato
        } else if let Some((spec, _)) = self.pending_slide.take() {
            articulation = articulation.with(Articulation::SLIDE);
            match self.notes.last() {
                Some(prev) if self.after_note => {
                    Approach::Slide(self.slide_shape(&spec, prev, start_s))
                }
                _ => Approach::Detached,
            }
        } else if self.slur.is_some()
            && self.slur_has_note
            && self.after_note
            && self
                .notes
                .last()
                .is_none_or(|prev| (prev.midi - midi).abs() > 1e-9)
        {
            articulation = articulation.with(Articulation::LEGATO);
            Approach::Legato
        } else {
            Approach::Detached
        };
        let gate = if articulation.contains(Articulation::STACCATISSIMO) {
            0.25
        } else if articulation.contains(Articulation::STACCATO) {
            0.5
        } else if articulation.contains(Articulation::TENUTO) {
            1.0
        } else {
            self.gate
        };
        let (line, col) = self.source.line_col_near(span.start, &mut self.line_hint);
        if self.notes.len() >= MAX_NOTES {
            self.error(
                span,
                format!("the score plays more than {MAX_NOTES} notes after repeats are expanded"),
            );
            self.stopped = true;
            return;
        }
        self.notes.push(Note {
            index,
            midi,
            hz: midi_to_hz(midi, self.a4_hz),
            start_s,
            duration_s: seconds,
            velocity: sounding_velocity(velocity, articulation),
            articulation,
            gate,
            approach,
            vibrato: vibrato.map(|v| Vibrato {
                depth_cents: v.depth_cents,
                rate_hz: v.rate_hz,
                delay_s: v.delay_s,
            }),
            spelling,
            span: span.clone(),
            line,
            col,
        });
        self.levels.push(level);
        if let Some(ornament) = ornament {
            self.play_ornament(ornament, note, &span);
        }
        self.after_note = true;
        if self.slur.is_some() {
            self.slur_has_note = true;
        }
        if let Some((h, hspan)) = pending_hairpin.or(hairpin_here) {
            self.start_hairpin(h, hspan, Some(index));
        }
        if let Some(tspan) = tie_after {
            self.start_tie(tspan);
        }
        if let Some((spec, sspan)) = slide_after {
            self.start_slide(spec, sspan);
        }
    }

    /// The fractional MIDI number and the spelling of `note` in the state in force; `None`
    /// (with an error at `span`) outside the MIDI range.
    fn pitch(&mut self, note: &ast::Note, span: &Span) -> Option<(f64, theory::Spelling)> {
        let accidental = note.accidental.unwrap_or(self.key[note.letter as usize]);
        let octave = self.octave + note.octave_shift;
        let semitone = 12 * (octave + 1)
            + theory::NATURAL_SEMITONES[note.letter as usize]
            + accidental
            + self.transpose;
        let midi = semitone as f64 + note.cents / 100.0;
        if !(0.0..=127.0).contains(&midi) {
            self.error(
                span.clone(),
                format!("this note is outside the MIDI range (MIDI {midi:.0}; 0–127 is C-1 to G9)"),
            )
            .help
            .push("check the octave (o4 is middle C's) and any \\transpose".into());
            return None;
        }
        let flats = theory::has_flats(&self.key);
        // Theoretical keys can give triple accidentals, which no name has: spell those anew.
        let spelling = if (-2..=2).contains(&accidental) && (-1..=9).contains(&octave) {
            theory::Spelling {
                letter: note.letter,
                accidental: accidental as i8,
                octave: octave as i8,
                flats,
            }
        } else {
            theory::Spelling::of_semitone(semitone - self.transpose, flats)
        }
        .transposed(self.transpose);
        Some((midi, spelling))
    }

    /// `<c e g>4`: the instruments play one note at a time, so a chord (written by mistake,
    /// or from an import) plays its top note, with a warning that says which.
    fn chord(&mut self, notes: &[ast::Note], span: Span) {
        let written = |ev: &Self, n: &ast::Note| {
            12 * (ev.octave + n.octave_shift)
                + theory::NATURAL_SEMITONES[n.letter as usize]
                + n.accidental.unwrap_or(ev.key[n.letter as usize])
        };
        let Some(top) = notes.iter().max_by_key(|n| written(self, n)) else {
            return;
        };
        if notes.len() > 1
            && let Some((midi, spelling)) = self.pitch(top, &span)
        {
            self.warning(
                span.clone(),
                format!(
                    "the instrument plays one note at a time: this chord of {} notes plays its top note, {}",
                    notes.len(),
                    spelling.name(midi)
                ),
            )
            .help
            .push("write the melody's note alone, as in g4 for <c e g>4".into());
        }
        self.note(top, span);
    }

    /// `\breathe`: the note before is let go early for a breath, which takes a quarter of it
    /// (at most 250 ms); the next note keeps its time, and is pressed anew even in a slur.
    fn breathe(&mut self, span: Span) {
        match self.notes.last_mut() {
            Some(prev) if self.after_note => {
                let breath = (prev.duration_s * 0.25).min(0.25);
                prev.gate = prev.gate.min(1.0 - breath / prev.duration_s);
                self.after_note = false;
            }
            _ => {
                self.warning(
                    span,
                    "\\breathe has no note right before it to take the breath from",
                )
                .help
                .push("write it right after a note: c2 \\breathe d2".into());
            }
        }
    }

    /// `\grace`, `\acciaccatura`, `\appoggiatura`: the notes wait for their principal note.
    fn grace(&mut self, kind: ast::GraceKind, items: &[Item], span: Span) {
        if self.pending_tie.is_some() || self.pending_slide.is_some() {
            self.error(
                span,
                "grace notes cannot stand between a tie or slide and the note it goes to",
            )
            .help
            .push("put the grace notes before the tie's or slide's first note".into());
            return;
        }
        if let Some(old) = self.pending_grace.take() {
            self.grace_without_note(old.span);
        }
        let notes = items
            .iter()
            .filter_map(|item| match &item.kind {
                ItemKind::Note(n) => Some((n.clone(), item.span.clone())),
                _ => None,
            })
            .collect();
        self.pending_grace = Some(PendingGrace { kind, notes, span });
    }

    fn grace_without_note(&mut self, span: Span) {
        self.error(
            span,
            "these grace notes have no note after them to take their time from",
        )
        .help
        .push("grace notes come right before their principal note, as in \\grace d16 c4".into());
    }

    /// Plays grace notes from `start_s` in the time of the principal note `principal`
    /// (`seconds` long); returns the time they take. Written lengths are at the tempo in
    /// force (a grace note without one is a 16th) and do not change the sticky length:
    /// an acciaccatura (and `\grace`) takes them as written, squeezed into at most half the
    /// principal note; an appoggiatura takes half of it (two thirds of a dotted note), shared
    /// in proportion to their lengths.
    fn play_graces(
        &mut self,
        kind: ast::GraceKind,
        graces: &[(ast::Note, Span)],
        principal: &ast::Note,
        start_s: f64,
        seconds: f64,
    ) -> f64 {
        let written: Vec<f64> = graces
            .iter()
            .map(|(g, _)| match g.length {
                Some(Length::Seconds(s)) => s,
                Some(Length::Value(v)) => {
                    theory::note_value_length(v).to_f64() / self.tempo.whole_per_s
                }
                None => 1.0 / 16.0 / self.tempo.whole_per_s,
            })
            .collect();
        let total: f64 = written.iter().sum();
        let dotted = matches!(
            principal.length.unwrap_or(self.length),
            Length::Value(v) if v.dots > 0
        );
        let share = match kind {
            ast::GraceKind::Appoggiatura if dotted => 2.0 / 3.0,
            _ => 0.5,
        };
        let room = seconds * share;
        let scale = match kind {
            ast::GraceKind::Appoggiatura => room / total,
            _ => (room / total).min(1.0),
        };
        let mut t = start_s;
        for (i, ((grace, span), length)) in graces.iter().zip(&written).enumerate() {
            let duration = length * scale;
            if !self.check_length(duration, span, "grace note") {
                return t - start_s;
            }
            let Some((midi, spelling)) = self.pitch(grace, span) else {
                return t - start_s;
            };
            if self.notes.len() >= MAX_NOTES {
                return t - start_s;
            }
            let first = i == 0;
            let (line, col) = self.source.line_col(span.start);
            self.notes.push(Note {
                index: self.notes.len(),
                midi,
                hz: midi_to_hz(midi, self.a4_hz),
                start_s: t,
                duration_s: duration,
                velocity: self.velocity,
                // Slurred into each other and into the principal note: quick and without a lift.
                articulation: if first {
                    Articulation::TENUTO
                } else {
                    Articulation::TENUTO.with(Articulation::LEGATO)
                },
                gate: 1.0,
                approach: if first {
                    Approach::Detached
                } else {
                    Approach::Legato
                },
                vibrato: None,
                spelling,
                span: span.clone(),
                line,
                col,
            });
            self.levels.push(self.velocity);
            t += duration;
        }
        t - start_s
    }

    /// Plays the note just pushed as `ornament`: notes of the ornament value (`[defaults]
    /// ornament`, a 32nd by default) at the tempo in force, shorter when the note is too short
    /// for them all, slurred into each other (on the otamatone: pitch alternations, the finger
    /// kept down); the last, the note itself, takes what is left and keeps the note's gate.
    /// The auxiliary notes are the letters above and below by the key, unless the ornament
    /// gives an accidental.
    fn play_ornament(&mut self, ornament: ast::Ornament, written: &ast::Note, span: &Span) {
        use ast::OrnamentKind::*;
        #[derive(Clone, Copy)]
        enum Step {
            Main,
            Upper,
            Lower,
        }
        let Some(main) = self.notes.pop() else {
            return;
        };
        let level = self.levels.pop().unwrap_or(self.velocity);
        let name = match ornament.kind {
            Trill => "\\trill",
            Prall => "\\prall",
            Mordent => "\\mordent",
            Turn => "\\turn",
        };
        // The letter above or below the written one, by the key unless the ornament says.
        let neighbour = |ev: &mut Self, up: bool, accidental: Option<i32>| {
            let mut aux = written.clone();
            let (letter, wraps) = if up {
                ((written.letter + 1) % 7, written.letter == 6)
            } else {
                ((written.letter + 6) % 7, written.letter == 0)
            };
            aux.letter = letter;
            if wraps {
                aux.octave_shift += if up { 1 } else { -1 };
            }
            aux.accidental = accidental;
            let midi = 12 * (ev.octave + aux.octave_shift + 1)
                + theory::NATURAL_SEMITONES[letter as usize]
                + accidental.unwrap_or(ev.key[letter as usize])
                + ev.transpose;
            if !(0..=127).contains(&midi) {
                ev.error(
                    span.clone(),
                    format!(
                        "the note {} this {name} is outside the MIDI range (MIDI {midi}; 0–127 is C-1 to G9)",
                        if up { "above" } else { "below" }
                    ),
                )
                .help
                .push("the note is played without its ornament; check the octave or leave the ornament out".into());
                return None;
            }
            ev.pitch(&aux, span)
        };
        let upper_accidental = match ornament.kind {
            Mordent => None,
            _ => ornament.accidental,
        };
        let lower_accidental = match ornament.kind {
            Mordent => ornament.accidental,
            _ => None,
        };
        let here = Some((main.midi, main.spelling));
        let upper = match ornament.kind {
            Mordent => here,
            _ => neighbour(self, true, upper_accidental),
        };
        let lower = match ornament.kind {
            Mordent | Turn => neighbour(self, false, lower_accidental),
            _ => here,
        };
        let total = main.duration_s;
        let fewest = match ornament.kind {
            Turn => 4.0,
            _ => 3.0,
        };
        let step = (theory::note_value_length(self.ornament).to_f64() / self.tempo.whole_per_s)
            .min(total / fewest);
        let steps: Vec<Step> = match ornament.kind {
            // Pairs of the note and the one above while a pair and the last note fit.
            Trill => {
                let pairs = (((total - step) / (2.0 * step)) + 1e-9).floor().max(1.0) as usize;
                let mut v = Vec::with_capacity(2 * pairs + 1);
                for _ in 0..pairs {
                    v.extend([Step::Main, Step::Upper]);
                }
                v.push(Step::Main);
                v
            }
            Prall => vec![Step::Main, Step::Upper, Step::Main],
            Mordent => vec![Step::Main, Step::Lower, Step::Main],
            Turn => vec![Step::Upper, Step::Main, Step::Lower, Step::Main],
        };
        let (Some(upper), Some(lower)) = (upper, lower) else {
            // Out of the MIDI range: `pitch` said so; the note is played plain.
            self.notes.push(main);
            self.levels.push(level);
            return;
        };
        if !self.check_length(step, span, "ornament note") {
            self.notes.push(main);
            self.levels.push(level);
            return;
        }
        if self.notes.len() + steps.len() > MAX_NOTES {
            self.notes.push(main);
            self.levels.push(level);
            self.error(
                span.clone(),
                format!("the score plays more than {MAX_NOTES} notes after repeats are expanded (this ornament's notes counted)"),
            );
            self.stopped = true;
            return;
        }
        // A `\sfz` or `\fp` on the note is on every note of its ornament.
        let fixed = self
            .fixed_velocities
            .last()
            .filter(|&&(index, _)| index == main.index)
            .map(|&(_, here)| here);
        let last = steps.len() - 1;
        for (i, s) in steps.iter().enumerate() {
            let (midi, spelling) = match s {
                Step::Main => (main.midi, main.spelling),
                Step::Upper => upper,
                Step::Lower => lower,
            };
            let mut n = main.clone();
            n.index = self.notes.len();
            n.midi = midi;
            n.hz = midi_to_hz(midi, self.a4_hz);
            n.spelling = spelling;
            n.start_s = main.start_s + step * i as f64;
            n.duration_s = if i == last {
                total - step * last as f64
            } else {
                step
            };
            if i > 0 {
                n.approach = Approach::Legato;
                n.articulation = n.articulation.with(Articulation::LEGATO);
            }
            if i < last {
                n.gate = 1.0;
                n.vibrato = None;
            }
            if let Some(here) = fixed.filter(|_| i > 0) {
                self.fixed_velocities.push((n.index, here));
            }
            self.notes.push(n);
            self.levels.push(level);
        }
    }

    /// Marks on the second note of a tie: a tie or slide continues from it; others are ignored.
    fn marks_after_tie(&mut self, note: &ast::Note) {
        for mark in &note.marks {
            match &mark.kind {
                ast::NoteMarkKind::Tie => self.start_tie(mark.span.clone()),
                // A fermata on the last note of a tie holds the tied note: already counted.
                ast::NoteMarkKind::Fermata(_) => {}
                ast::NoteMarkKind::Slide(spec) => self.start_slide(*spec, mark.span.clone()),
                _ => {
                    self.warning(
                        mark.span.clone(),
                        "this mark is on the second note of a tie and is ignored",
                    )
                    .help
                    .push("a tie makes one note: put its marks on the first note".into());
                }
            }
        }
        self.after_note = true;
    }

    fn start_tie(&mut self, span: Span) {
        if self.notes.is_empty() || !self.after_note {
            self.error(span, "a tie ~ must come right after a note");
            return;
        }
        self.pending_tie = Some(span);
    }

    fn start_slide(&mut self, spec: SlideSpec, span: Span) {
        if self.notes.is_empty() || !self.after_note {
            self.error(
                span,
                "a slide ~> must stand between two notes, as in c4 ~> e4",
            );
            return;
        }
        self.pending_slide = Some((spec, span));
    }

    /// When and how the slide from `prev` into the note starting at `onset` moves.
    fn slide_shape(&self, spec: &SlideSpec, prev: &Note, onset: f64) -> SlideShape {
        let time = spec.time.or(self.slide_default.time);
        let seconds = time.map(|t| match t {
            SlideTime::Seconds(s) => s,
            SlideTime::Fraction { num, den } => num as f64 / den as f64 / self.tempo.whole_per_s,
        });
        let curve = spec
            .curve
            .or(self.slide_default.curve)
            .unwrap_or(SlideCurve::Linear);
        // The slide never starts before the previous note does.
        let (start_s, duration_s) = match spec.start {
            Some(fraction) => {
                let start = prev.start_s + fraction * prev.duration_s;
                let duration = match spec.time {
                    Some(_) => seconds.unwrap_or(onset - start),
                    None => onset - start,
                };
                (start, duration)
            }
            None => {
                let duration = seconds.unwrap_or(0.0).min(onset - prev.start_s);
                (onset - duration, duration)
            }
        };
        SlideShape {
            start_s,
            duration_s: duration_s.max(1e-3),
            curve,
        }
    }

    // ------------------------------------------------------------ dynamics

    fn start_hairpin(&mut self, kind: Hairpin, span: Span, at_note: Option<usize>) {
        let start = at_note.unwrap_or(self.notes.len());
        if kind == Hairpin::End {
            match self.hairpin.take() {
                Some((k, from, _)) => {
                    // `\!` without a new dynamic: change by one dynamic step.
                    let v = self.levels.get(from).copied().unwrap_or(self.velocity);
                    let target = match k {
                        Hairpin::Crescendo => v.saturating_add(16).min(127),
                        _ => v.saturating_sub(16).max(1),
                    };
                    let end = start;
                    self.end_hairpin(k, from, end, target, span);
                    if let Some(n) = self.notes.get_mut(end) {
                        n.velocity = sounding_velocity(target, n.articulation);
                        self.levels[end] = target;
                    }
                    self.velocity = target;
                }
                None => {
                    self.warning(span, "\\! ends a hairpin, but none is open");
                }
            }
            return;
        }
        if let Some((_, _, old)) = self.hairpin.replace((kind, start, span.clone())) {
            let (line, col) = self.source.line_col(old.start);
            self.warning(span, format!("a new hairpin starts before the one at line {line}, column {col} reached a dynamic"));
        }
    }

    fn end_hairpin(&mut self, kind: Hairpin, start: usize, end: usize, target: u8, span: Span) {
        let Some(from) = self.levels.get(start).copied() else {
            return;
        };
        if kind == Hairpin::Crescendo && target < from {
            self.warning(span, "this crescendo \\< ends on a softer dynamic");
        } else if kind == Hairpin::Decrescendo && target > from {
            self.warning(span, "this decrescendo \\> ends on a louder dynamic");
        }
        self.hairpins.push((start, end, target));
    }

    /// Velocities inside each hairpin, interpolated in time between its two ends.
    fn apply_hairpins(&mut self) {
        for &(start, end, target) in &self.hairpins {
            if start >= end || end >= self.notes.len() {
                continue;
            }
            let (t0, v0) = (self.notes[start].start_s, self.levels[start] as f64);
            let (t1, v1) = (self.notes[end].start_s, target as f64);
            for (note, level) in self.notes[start + 1..end]
                .iter_mut()
                .zip(&mut self.levels[start + 1..end])
            {
                let x = if t1 > t0 {
                    (note.start_s - t0) / (t1 - t0)
                } else {
                    0.0
                };
                *level = (v0 + (v1 - v0) * x).round().clamp(1.0, 127.0) as u8;
                note.velocity = sounding_velocity(*level, note.articulation);
            }
        }
        for &(index, here) in &self.fixed_velocities {
            if let Some(note) = self.notes.get_mut(index) {
                note.velocity = sounding_velocity(here, note.articulation);
            }
        }
    }

    fn finish(mut self) -> Timeline {
        self.bars.finish(self.meter, self.diags);
        // An empty file, or one with only comments or definitions, would compile to nothing
        // without a word; an error already explains a missing note.
        if self.notes.is_empty() && !crate::diagnostic::has_errors(self.diags) {
            self.warning(0..0, "this score plays no notes")
                .help
                .push("write the melody after the front matter, as in o4 c4 d e f (a line starting with % is a comment)".into());
        }
        if let Some(span) = self.slur.take() {
            self.error(span, "this slur ( is never closed")
                .help
                .push("add ) after its last note".into());
        }
        if let Some(grace) = self.pending_grace.take() {
            self.grace_without_note(grace.span);
        }
        if let Some(span) = self.pending_tie.take() {
            self.error(span, "a tie ~ must be followed by a note of the same pitch");
        }
        if let Some((_, span)) = self.pending_slide.take() {
            self.error(span, "a slide ~> must be followed by the note it slides to");
        }
        if let Some((_, _, span)) = self.hairpin.take() {
            self.warning(span, "this hairpin never reaches a dynamic")
                .help
                .push("end it with a dynamic on a later note, like e4\\f, or with \\!".into());
        }
        self.apply_hairpins();
        Timeline {
            title: self.title,
            composer: self.composer,
            a4_hz: self.a4_hz,
            notes: self.notes,
            commands: self.commands,
            duration_s: self.time_s,
            tempo: self.tempo_points,
        }
    }
}

/// What to write instead of a command other score languages have under another name
/// (LilyPond's mostly), when no variable is called so.
fn spelled_otherwise(name: &str) -> Option<&'static str> {
    Some(match name {
        "crescendo" | "cresc" | "startcresc" => {
            "a crescendo is written \\< (it ends at the next dynamic, or at \\!): c4\\< d e f\\f"
        }
        "decrescendo" | "decresc" | "diminuendo" | "dim" | "startdecresc" | "startdim" => {
            "a decrescendo is written \\> (it ends at the next dynamic, or at \\!): c4\\> d e f\\p"
        }
        "endcresc" | "enddecresc" | "enddim" => "a hairpin ends with \\! or at the next dynamic",
        "staccato" => "staccato is written -. after the note: c4-.",
        "fermata" => {
            "a fermata is written onto its note or rest, without a space: c2\\fermata, c2\\fermata(3x), r4\\fermata(1.5s)"
        }
        "trill" | "prall" | "mordent" | "turn" | "tr" => {
            "an ornament is written onto its note, without a space: c4\\trill, c4\\prall, c4\\mordent, c4\\turn, c4\\trill(#)"
        }
        "staccatissimo" => "staccatissimo is written -! after the note: c4-!",
        "tenuto" => "tenuto is written -- after the note: c4--",
        "accent" => "an accent is written -> after the note: c4->",
        "glissando" | "portamento" | "gliss" => "a slide is written ~> between two notes: c4 ~> e4",
        "tie" => "a tie is written ~ after the note: c2~ c8",
        "bar" => "bar lines are written | || |] |: :| and :|:",
        "tuplet3" | "triplet" | "times" => "a triplet is written \\tuplet 3/2 { c8 d e }",
        "relative" => {
            "servoscore has no relative octaves: set the octave with o4, and move one note with ' or ,"
        }
        _ => return None,
    })
}

/// The music in `range` played once, as on the return after a D.C. or D.S. (the common
/// convention): repeat signs are not taken again, and of a repeat's endings only the last is
/// played (a lone first ending, `|: A |1 B :| C`, is skipped: A C).
fn once_order(items: &[Item], range: std::ops::Range<usize>) -> Vec<std::ops::Range<usize>> {
    let mut order = Vec::new();
    let mut from = range.start;
    let mut i = range.start;
    while i < range.end {
        let opens = match items[i].kind {
            ItemKind::Bar(BarKind::Ending(n) | BarKind::RepeatEnd(Some(n))) => Some(n),
            _ => None,
        };
        if let Some(next) = opens.and_then(|n| after_ending(items, i, range.end, n)) {
            if from < i {
                order.push(from..i);
            }
            from = next;
            i = next;
            continue;
        }
        i += 1;
    }
    if from < range.end {
        order.push(from..range.end);
    }
    order
}

/// Where the music goes on when ending `n`, which the sign at `at` opens, is left out: at the
/// sign that opens ending n + 1, or after the `:|` that closes a lone first ending. `None`
/// when ending `n` is the last (it is played).
fn after_ending(items: &[Item], at: usize, end: usize, n: u32) -> Option<usize> {
    for j in at + 1..end.min(items.len()) {
        match items[j].kind {
            ItemKind::Bar(BarKind::Ending(m) | BarKind::RepeatEnd(Some(m))) if m == n + 1 => {
                return Some(j);
            }
            ItemKind::Bar(BarKind::RepeatEnd(None) | BarKind::RepeatEndStart) => {
                let opens_next = matches!(
                    items.get(j + 1).map(|item| &item.kind),
                    Some(ItemKind::Bar(BarKind::Ending(m))) if *m == n + 1
                );
                return if opens_next {
                    Some(j + 1)
                } else {
                    (n == 1).then_some(j + 1)
                };
            }
            ItemKind::Bar(BarKind::Double | BarKind::Final | BarKind::RepeatStart) => return None,
            _ => {}
        }
    }
    None
}

/// Where a repeat that goes back to `start` (the start of the piece or of a section) resumes,
/// for a repeat closed before `end`: after the pickup bar when the section opens with
/// `\partial` (only commands that take no time may come before it), so that the pickup is
/// played once, as musicians read it; `start` itself otherwise. A `|:` before the pickup
/// (`|: \partial 8 c8 | …`) repeats the pickup too: then `start` is the `|:`.
fn return_point(items: &[Item], start: usize, end: usize) -> usize {
    let end = end.min(items.len());
    let partial = items[start.min(end)..end].iter().position(|item| {
        !matches!(
            item.kind,
            ItemKind::Octave(_)
                | ItemKind::Tempo(_)
                | ItemKind::Time(_)
                | ItemKind::Key(_)
                | ItemKind::Ramp { .. }
                | ItemKind::Velocity(_)
                | ItemKind::Gate(_)
                | ItemKind::Vibrato(_)
                | ItemKind::SlideDefault(_)
                | ItemKind::Dynamic(_)
                | ItemKind::Define { .. }
                | ItemKind::InstrumentCommand(_)
                | ItemKind::Navigation(_)
        )
    });
    let Some(p) = partial.map(|p| start + p) else {
        return start;
    };
    if !matches!(items[p].kind, ItemKind::Partial(_)) {
        return start;
    }
    // The bar line that ends the pickup, if the repeat reaches past it.
    items[p..end]
        .iter()
        .position(|item| matches!(item.kind, ItemKind::Bar(_)))
        .map_or(start, |b| p + b + 1)
}

/// The candidate nearest to `name` by edit distance, if it is close enough to be a likely typo.
pub(crate) fn closest<'n>(
    name: &str,
    candidates: impl Iterator<Item = &'n str>,
) -> Option<&'n str> {
    /// Edit distance counting a swap of two neighbouring letters as one typo
    /// (optimal string alignment).
    fn distance(a: &str, b: &str) -> usize {
        let a: Vec<char> = a.chars().collect();
        let b: Vec<char> = b.chars().collect();
        let mut d = vec![vec![0usize; b.len() + 1]; a.len() + 1];
        for (i, row) in d.iter_mut().enumerate() {
            row[0] = i;
        }
        for (j, cell) in d[0].iter_mut().enumerate() {
            *cell = j;
        }
        for i in 1..=a.len() {
            for j in 1..=b.len() {
                let cost = usize::from(a[i - 1] != b[j - 1]);
                d[i][j] = (d[i - 1][j] + 1)
                    .min(d[i][j - 1] + 1)
                    .min(d[i - 1][j - 1] + cost);
                if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                    d[i][j] = d[i][j].min(d[i - 2][j - 2] + 1);
                }
            }
        }
        d[a.len()][b.len()]
    }
    candidates
        .map(|c| (distance(name, c), c))
        // Allow one typo per three letters, and at least one.
        .filter(|(d, c)| *d <= (c.len().max(name.len()) / 3).max(1))
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}
