//! Stage 1: score text → syntax tree ([`ast::Score`]) plus diagnostics.
//!
//! The pest grammar (`grammar/score.pest`) accepts every text: malformed tokens come back as
//! `garbage`, `bad_arg` or `stray` pairs, which this module turns into precise messages. So
//! [`parse`] always returns a tree, and a list of every syntax problem found.

pub mod ast;

use ast::*;
use servoscore_grammar::{Pair, Parser, Rule, ScoreParser};

use crate::diagnostic::{Diagnostic, Span};

/// How deeply `{ … }` may nest. Far beyond any real score; it keeps recursion bounded.
pub const MAX_NESTING: usize = 64;

/// Parses a whole score file.
pub fn parse(text: &str) -> (Score, Vec<Diagnostic>) {
    let mut diags = Vec::new();
    if let Some(span) = too_deep(text) {
        diags.push(
            Diagnostic::error(
                span,
                format!("blocks {{ … }} nest more than {MAX_NESTING} deep here"),
            )
            .with_help("flatten the music: use variables instead of nesting blocks"),
        );
        return (Score::default(), diags);
    }
    let pairs = match ScoreParser::parse(Rule::file, text) {
        Ok(pairs) => pairs,
        Err(err) => {
            diags.push(pest_error(text, &err));
            return (Score::default(), diags);
        }
    };
    let mut builder = Builder {
        diags: &mut diags,
        depth: 0,
    };
    let mut score = Score::default();
    for pair in pairs.flatten().take(1) {
        // `file` is the single top pair; walk its children.
        for child in pair.into_inner() {
            match child.as_rule() {
                Rule::front_matter => score.front_matter = builder.front_matter(child),
                Rule::EOI => {}
                _ => {
                    if let Some(item) = builder.item(child) {
                        score.items.push(item);
                    }
                }
            }
        }
    }
    (score, diags)
}

/// The span of the first `{` that is nested deeper than [`MAX_NESTING`], if any.
///
/// A byte scan cannot always tell a comment `%` from the `%` of `50%`, so it counts twice —
/// once treating `%` as a comment, once ignoring it — and reports the deeper. Inside an
/// argument list (`\\name(…`, `~>[…`) a brace belongs to the arguments, as in the grammar,
/// up to the closing bracket or the end of the line. The builder checks the depth exactly
/// as well; this scan only keeps pest from recursing that deep in the first place.
fn too_deep(text: &str) -> Option<Span> {
    let bytes = text.as_bytes();
    // Nesting deeper than the limit needs more opening braces than the limit: a count, which
    // is many times cheaper than the two scans below, settles almost every real score.
    if bytes.iter().filter(|&&b| b == b'{').count() <= MAX_NESTING {
        return None;
    }
    for percent_is_comment in [true, false] {
        let mut depth = 0usize;
        let mut in_comment = false;
        let mut args_close: Option<u8> = None;
        for (i, &b) in bytes.iter().enumerate() {
            if b == b'\n' {
                in_comment = false;
                args_close = None;
                continue;
            }
            if in_comment {
                continue;
            }
            if let Some(close) = args_close {
                if b == close {
                    args_close = None;
                }
                continue;
            }
            match b {
                b'%' if percent_is_comment => in_comment = true,
                b'(' if i > 0 && is_command_name_end(bytes, i) => args_close = Some(b')'),
                b'[' if i > 1 && &bytes[i - 2..i] == b"~>" => args_close = Some(b']'),
                b'{' => {
                    depth += 1;
                    if depth > MAX_NESTING {
                        return Some(i..i + 1);
                    }
                }
                b'}' => depth = depth.saturating_sub(1),
                _ => {}
            }
        }
    }
    None
}

/// Whether the `(` at `open` directly follows `\\name`, opening an argument list.
fn is_command_name_end(bytes: &[u8], open: usize) -> bool {
    let mut j = open;
    while j > 0 && (bytes[j - 1].is_ascii_alphanumeric() || bytes[j - 1] == b'_') {
        j -= 1;
    }
    j < open && j > 0 && bytes[j - 1] == b'\\'
}

/// Converts a pest failure (which the recovery rules should make impossible) into our own
/// message: pest's own wording names grammar rules, not music.
pub(crate) fn pest_error(text: &str, err: &pest::error::Error<Rule>) -> Diagnostic {
    let pos = match err.location {
        pest::error::InputLocation::Pos(p) => p,
        pest::error::InputLocation::Span((s, _)) => s,
    };
    let found = token_at(text, pos);
    if let pest::error::ErrorVariant::CustomError { message } = &err.variant {
        return Diagnostic::error(pos..pos, format!("the parser had to stop here: {message}"))
            .with_help("this usually means the music nests too deeply; flatten it with variables");
    }
    let expected = match &err.variant {
        pest::error::ErrorVariant::ParsingError { positives, .. } => {
            let mut words: Vec<&str> = positives.iter().map(|r| describe_rule(*r)).collect();
            words.sort_unstable();
            words.dedup();
            words.join(" or ")
        }
        pest::error::ErrorVariant::CustomError { message } => message.clone(),
    };
    let end = (pos + found.len()).min(text.len());
    if found.is_empty() {
        Diagnostic::error(pos..pos, format!("expected {expected}, but the text ends"))
    } else {
        Diagnostic::error(pos..end, format!("expected {expected}, found '{found}'"))
    }
}

/// Grammar rules in a musician's words, for the rare error pest reports itself.
fn describe_rule(rule: Rule) -> &'static str {
    match rule {
        Rule::note | Rule::pitch => "a note like c4",
        Rule::note_value | Rule::length => "a duration like 4 or 8.",
        Rule::tempo_spec => "a tempo like 4=100",
        Rule::meter => "a meter like 3/4",
        Rule::key_tonic => "a key note like g or bb",
        Rule::mode_name | Rule::key_mode => "a mode like major or dorian",
        Rule::percent => "a percentage like 90%",
        Rule::slide_time => "a time like 1/16 or 80ms",
        Rule::cents_amount => "a depth like 30c",
        Rule::hz_amount => "a rate like 5.5Hz",
        Rule::ms_amount => "a time like 150ms",
        Rule::EOI => "the end of the text",
        _ => "valid music",
    }
}

/// The whitespace-delimited token that starts at `pos` (at most 20 characters).
fn token_at(text: &str, pos: usize) -> &str {
    let rest = &text[pos.min(text.len())..];
    let end = rest
        .char_indices()
        .find(|(_, c)| c.is_whitespace())
        .map_or(rest.len(), |(i, _)| i);
    let token = &rest[..end];
    match token.char_indices().nth(20) {
        Some((i, _)) => &token[..i],
        None => token,
    }
}

/// Whether the unreadable end of a note token is another note or a rest (`d4` in `c4d4`).
fn starts_note(text: &str) -> bool {
    let mut chars = text.chars();
    let first = chars.next();
    let second = chars.next();
    matches!(first, Some('a'..='g' | 'r'))
        && second.is_none_or(|c| c.is_ascii_digit() || "#b,'♯♭".contains(c))
}

/// Two notes written as one token, `c4d4`.
fn separate_notes(span: Span, text: &str) -> Diagnostic {
    Diagnostic::error(
        span,
        format!(
            "separate notes with a space: {} starts a new note or rest",
            quote(text)
        ),
    )
    .with_help("write c4 d4, not c4d4: every note, rest and bar line is a word of its own")
}

/// Shows a token in a message, shortened if long.
fn quote(text: &str) -> String {
    let mut chars = text.chars();
    let head: String = chars.by_ref().take(24).collect();
    if chars.next().is_some() {
        format!("'{head}…'")
    } else {
        format!("'{head}'")
    }
}

struct Builder<'d> {
    diags: &'d mut Vec<Diagnostic>,
    /// How many blocks enclose the pair being built (bounded by [`MAX_NESTING`]).
    depth: usize,
}

fn span_of(pair: &Pair<'_, Rule>) -> Span {
    let s = pair.as_span();
    s.start()..s.end()
}

impl Builder<'_> {
    fn error(&mut self, span: Span, message: impl Into<String>) -> &mut Diagnostic {
        self.diags.push(Diagnostic::error(span, message));
        self.diags.last_mut().expect("just pushed")
    }

    fn front_matter(&mut self, pair: Pair<'_, Rule>) -> Option<FrontMatterText> {
        let open = span_of(&pair).start..span_of(&pair).start + 3;
        let mut result = None;
        for part in pair.into_inner() {
            match part.as_rule() {
                Rule::front_matter_text => {
                    result = Some(FrontMatterText {
                        text: part.as_str().to_string(),
                        offset: part.as_span().start(),
                    });
                }
                Rule::fm_unclosed => {
                    self.error(open.clone(), "the front matter opened here is never closed")
                        .help
                        .push("end the TOML front matter with a line holding only +++".into());
                }
                _ => {}
            }
        }
        result
    }

    /// A `block` pair's items; reports a missing `}`.
    fn block(&mut self, pair: Pair<'_, Rule>) -> Vec<Item> {
        let open = span_of(&pair).start..span_of(&pair).start + 1;
        let items = Vec::new();
        // The pre-scan in `parse` cannot tell a `%` comment from a `50%`, so the depth is
        // enforced here too, exactly, before recursing.
        if self.depth >= MAX_NESTING {
            self.error(
                open,
                format!("blocks {{ … }} nest more than {MAX_NESTING} deep here"),
            )
            .help
            .push("flatten the music: use variables instead of nesting blocks".into());
            return items;
        }
        self.depth += 1;
        let items = self.block_items(pair, open, items);
        self.depth -= 1;
        items
    }

    fn block_items(&mut self, pair: Pair<'_, Rule>, open: Span, mut items: Vec<Item>) -> Vec<Item> {
        for child in pair.into_inner() {
            match child.as_rule() {
                Rule::block_close => {}
                Rule::unclosed => {
                    self.error(open.clone(), "this { is never closed")
                        .help
                        .push("add } after the music it groups".into());
                }
                _ => items.extend(self.item(child)),
            }
        }
        items
    }

    fn item(&mut self, pair: Pair<'_, Rule>) -> Option<Item> {
        let span = span_of(&pair);
        let kind = match pair.as_rule() {
            Rule::note => ItemKind::Note(self.note(pair)?),
            Rule::rest => ItemKind::Rest(self.rest(pair)?),
            Rule::octave => ItemKind::Octave(self.octave(pair)?),
            Rule::bar => ItemKind::Bar(self.bar(pair)?),
            Rule::tempo => {
                let mut inner = pair.into_inner();
                let kw = inner.next()?;
                ItemKind::Tempo(self.tempo_arg(&kw, inner.next())?)
            }
            Rule::time => {
                let mut inner = pair.into_inner();
                let kw = inner.next()?;
                ItemKind::Time(self.meter_arg(&kw, inner.next())?)
            }
            Rule::key => ItemKind::Key(self.key(pair)?),
            Rule::ramp => self.ramp(pair)?,
            Rule::vel => {
                let mut inner = pair.into_inner();
                let kw = inner.next()?;
                let arg = inner.next();
                ItemKind::Velocity(self.velocity_arg(&kw, arg)?)
            }
            Rule::gate => {
                let mut inner = pair.into_inner();
                let kw = inner.next()?;
                let arg = inner.next();
                ItemKind::Gate(self.gate_arg(&kw, arg)?)
            }
            Rule::vib => {
                let mut inner = pair.into_inner();
                let kw = inner.next()?;
                ItemKind::Vibrato(self.vibrato(&kw, inner.next())?)
            }
            Rule::slide_default => self.slide_default(pair)?,
            Rule::partial_cmd => {
                let mut inner = pair.into_inner();
                let kw = inner.next()?;
                let arg = inner.next()?;
                if arg.as_rule() == Rule::partial_value {
                    ItemKind::Partial(note_value(arg.into_inner().next()?))
                } else {
                    self.bad_arg(&kw, &arg, "a note value like 4 or 8.");
                    return None;
                }
            }
            Rule::dynamic => ItemKind::Dynamic(dynamic(pair.into_inner().next()?.as_str())),
            Rule::hairpin => ItemKind::Hairpin(hairpin(pair.as_str())),
            Rule::slide => {
                let mut spec = SlideSpec::default();
                for part in pair.into_inner() {
                    match part.as_rule() {
                        Rule::slide_args => spec = self.slide_args(part),
                        Rule::garbage => {
                            self.garbage_after_slide(&part);
                        }
                        _ => {}
                    }
                }
                ItemKind::Slide(spec)
            }
            Rule::tie => ItemKind::Tie,
            Rule::slur_open => ItemKind::SlurOpen,
            Rule::slur_close => ItemKind::SlurClose,
            Rule::tuplet => self.tuplet(pair)?,
            Rule::chord => {
                let pitches: Vec<(u8, Option<i32>, i32)> = pair
                    .clone()
                    .into_inner()
                    .filter(|p| p.as_rule() == Rule::chord_pitch)
                    .map(|p| {
                        let mut pitch = (0, None, 0);
                        for part in p.into_inner() {
                            match part.as_rule() {
                                Rule::pitch => (pitch.0, pitch.1) = pitch_of(part.as_str()),
                                _ => pitch.2 = octave_shift(part.as_str()),
                            }
                        }
                        pitch
                    })
                    .collect();
                // The chord's length, cents and marks, read as a note's.
                let shared = self.note(pair)?;
                ItemKind::Chord(
                    pitches
                        .into_iter()
                        .map(|(letter, accidental, octave_shift)| Note {
                            letter,
                            accidental,
                            octave_shift,
                            ..shared.clone()
                        })
                        .collect(),
                )
            }
            Rule::breathe => ItemKind::Breathe,
            Rule::grace => self.grace(pair)?,
            Rule::repeat_block => self.repeat(pair)?,
            Rule::transpose => self.transpose(pair)?,
            Rule::definition => {
                let mut inner = pair.into_inner();
                let name = inner.next()?.into_inner().next()?;
                let body = inner.next()?;
                ItemKind::Define {
                    name: name.as_str().to_string(),
                    name_span: span_of(&name),
                    body: self.block(body),
                }
            }
            Rule::reference => ItemKind::Reference(pair.into_inner().next()?.as_str().to_string()),
            Rule::block => ItemKind::Block(self.block(pair)),
            Rule::instrument_cmd => ItemKind::InstrumentCommand(self.command(pair)?),
            Rule::navigation => ItemKind::Navigation(Navigation::from_written(pair.as_str())?),
            Rule::unmatched_close => {
                self.error(span, "this } has no matching {");
                return None;
            }
            Rule::stray => {
                self.stray(&pair);
                return None;
            }
            Rule::EOI => return None,
            other => {
                self.error(span, format!("internal: unexpected grammar rule {other:?}"));
                return None;
            }
        };
        Some(Item { kind, span })
    }

    fn stray(&mut self, pair: &Pair<'_, Rule>) {
        let text = pair.as_str();
        let span = span_of(pair);
        let first = text.chars().next().unwrap_or(' ');
        let d = match first {
            'A'..='G' => Diagnostic::error(
                span,
                format!(
                    "note names are lower case: write '{}', not '{first}'",
                    first.to_ascii_lowercase()
                ),
            ),
            'h' | 'H' => Diagnostic::error(span, format!("there is no note {}", quote(text)))
                .with_help("write b for B natural and bb for B flat"),
            '0'..='9' => Diagnostic::error(
                span,
                format!(
                    "a duration must be written onto its note, as in c4; found {} on its own",
                    quote(text)
                ),
            ),
            '\\' => Diagnostic::error(span, "expected a command name after \\, like \\tempo"),
            ':' => Diagnostic::error(
                span,
                format!(
                    "expected a repeat sign like :| or :|:, found {}",
                    quote(text)
                ),
            ),
            '<' => Diagnostic::error(
                span,
                format!(
                    "expected a chord like <c e g>4, found {}",
                    quote(text)
                ),
            )
            .with_help("a chord's notes stand between < and > on one line, separated by spaces; its length follows the >"),
            _ => Diagnostic::error(
                span,
                format!(
                    "expected a note (c d e f g a b), a rest (r), a bar line (|) or a command like \\tempo, found {}",
                    quote(text)
                ),
            ),
        };
        self.diags.push(d);
    }

    /// Reports the argument of command `kw` that could not be read.
    fn bad_arg(&mut self, kw: &Pair<'_, Rule>, arg: &Pair<'_, Rule>, expected: &str) {
        let command = kw.as_str().trim();
        if arg.as_str().is_empty() {
            let at = span_of(kw).end;
            self.error(at..at, format!("{command} needs {expected} after it"));
        } else {
            self.error(
                span_of(arg),
                format!(
                    "expected {expected} after {command}, found {}",
                    quote(arg.as_str())
                ),
            );
        }
    }

    /// Like [`Self::bad_arg`] for an argument that is missing entirely (`None`).
    fn missing_or_bad(
        &mut self,
        kw: &Pair<'_, Rule>,
        arg: Option<&Pair<'_, Rule>>,
        expected: &str,
    ) {
        match arg {
            Some(arg) => self.bad_arg(kw, arg, expected),
            None => {
                let at = span_of(kw).end;
                self.error(
                    at..at,
                    format!("{} needs {expected} after it", kw.as_str().trim()),
                );
            }
        }
    }

    // ------------------------------------------------------------ notes

    fn note(&mut self, pair: Pair<'_, Rule>) -> Option<Note> {
        let mut note = Note {
            letter: 0,
            accidental: None,
            octave_shift: 0,
            length: None,
            cents: 0.0,
            marks: Vec::new(),
        };
        let mut ok = true;
        for part in pair.into_inner() {
            let span = span_of(&part);
            match part.as_rule() {
                Rule::pitch => (note.letter, note.accidental) = pitch_of(part.as_str()),
                Rule::octave_marks => note.octave_shift = octave_shift(part.as_str()),
                Rule::length => note.length = self.length(part),
                Rule::cents => match part.as_str()[..part.as_str().len() - 1].parse::<f64>() {
                    Ok(c) if c.abs() <= 1200.0 => note.cents = c,
                    _ => {
                        self.error(span, "a cents offset must lie between -1200c and +1200c")
                            .help
                            .push("write whole semitones with an accidental, e.g. c# instead of c+100c".into());
                        ok = false;
                    }
                },
                Rule::articulation => {
                    let kind = match part.as_str() {
                        "-." => NoteMarkKind::Staccato,
                        "-!" => NoteMarkKind::Staccatissimo,
                        "--" => NoteMarkKind::Tenuto,
                        _ => NoteMarkKind::Accent,
                    };
                    note.marks.push(NoteMark { kind, span });
                }
                Rule::note_dynamic => {
                    let level = part.into_inner().next().map(|p| dynamic(p.as_str()));
                    if let Some(level) = level {
                        note.marks.push(NoteMark {
                            kind: NoteMarkKind::Dynamic(level),
                            span,
                        });
                    }
                }
                Rule::note_hairpin => note.marks.push(NoteMark {
                    kind: NoteMarkKind::Hairpin(hairpin(part.as_str())),
                    span,
                }),
                Rule::note_fermata => match self.fermata(part) {
                    Some(f) => note.marks.push(NoteMark {
                        kind: NoteMarkKind::Fermata(f),
                        span,
                    }),
                    None => ok = false,
                },
                // A bad accidental is an error, but the note stays (plain), so that its bar
                // still counts it and no bar check warns about it too.
                Rule::note_ornament => {
                    if let Some(o) = self.ornament(part) {
                        note.marks.push(NoteMark {
                            kind: NoteMarkKind::Ornament(o),
                            span,
                        });
                    }
                }
                Rule::note_vib => {
                    let args = part.into_inner().next();
                    match args.map(|a| self.vibrato_args(a)) {
                        Some(Some(v)) => note.marks.push(NoteMark {
                            kind: NoteMarkKind::Vibrato(v),
                            span,
                        }),
                        _ => ok = false,
                    }
                }
                Rule::note_slide => {
                    let spec = part
                        .into_inner()
                        .next()
                        .map(|a| self.slide_args(a))
                        .unwrap_or_default();
                    note.marks.push(NoteMark {
                        kind: NoteMarkKind::Slide(spec),
                        span,
                    });
                }
                Rule::note_tie => note.marks.push(NoteMark {
                    kind: NoteMarkKind::Tie,
                    span,
                }),
                Rule::note_command => {
                    let name = part.as_str().split('(').next().unwrap_or("").to_string();
                    self.error(span, format!("{name}(…) cannot be written onto a note"))
                        .help
                        .push(format!("instrument commands stand on their own: write {name}(…) before the note, separated by a space"));
                    ok = false;
                }
                Rule::garbage => {
                    self.note_garbage(&part, &note);
                    ok = false;
                }
                _ => {}
            }
        }
        ok.then_some(note)
    }

    /// Explains what is wrong with the unreadable end of a note token.
    fn note_garbage(&mut self, part: &Pair<'_, Rule>, note: &Note) {
        let text = part.as_str();
        let span = span_of(part);
        let first = text.chars().next().unwrap_or(' ');
        let has_marks = !note.marks.is_empty();
        let last_mark_slides = note
            .marks
            .last()
            .is_some_and(|m| matches!(m.kind, NoteMarkKind::Slide(_) | NoteMarkKind::Tie));
        let d = if last_mark_slides {
            Diagnostic::error(
                span,
                format!(
                    "expected a space before the next note, found {}",
                    quote(text)
                ),
            )
            .with_help("write c4 ~> e4 or c2~ c8: the slide or tie sign ends the first note")
        } else if (first == '\'' || first == ',') && note.length.is_some() {
            Diagnostic::error(
                span,
                "octave marks ' and , go between the note name and its duration",
            )
            .with_help("write c'4, not c4'")
        } else if note.length.is_none() && !has_marks && note.cents == 0.0 {
            let d = Diagnostic::error(
                span.clone(),
                format!("expected a duration like 4 or 8., found {}", quote(text)),
            );
            if first.is_ascii_digit() {
                d.with_help("note values are 1 2 4 8 16 32 64 (dots lengthen them: 4.), or a time like 250ms; for triplets use \\tuplet 3/2 { … }")
            } else if matches!(first, '#' | 'b' | 'n' | '♯' | '♭' | '♮') {
                d.with_help("a note takes one accidental: # b ## bb or n")
            } else if starts_note(text) {
                separate_notes(span, text)
            } else {
                d
            }
        } else if starts_note(text) {
            separate_notes(span, text)
        } else if first == '.' {
            Diagnostic::error(
                span,
                "dots lengthen note values like 4., not times like 250ms",
            )
        } else if first == '+'
            || (first == '-' && text[1..].starts_with(|c: char| c.is_ascii_digit()))
        {
            Diagnostic::error(
                span,
                format!("expected a cents offset like +15c, found {}", quote(text)),
            )
            .with_help("cents come right after the duration: e4+15c-.")
        } else {
            Diagnostic::error(
                span,
                format!(
                    "expected an articulation (-. -! -- ->), a dynamic like \\mf, or the end of the note, found {}",
                    quote(text)
                ),
            )
        };
        self.diags.push(d);
    }

    /// `\fermata`, `\fermata(3x)`, `\fermata(1.5s)`; `None` (with an error) when its
    /// argument cannot be read or is out of range.
    fn fermata(&mut self, pair: Pair<'_, Rule>) -> Option<Fermata> {
        let Some(arg) = pair.into_inner().next() else {
            return Some(Fermata::DEFAULT);
        };
        let span = span_of(&arg);
        let text = arg.as_str();
        let fermata = match arg.as_rule() {
            Rule::fermata_arg if text.ends_with('x') => text[..text.len() - 1]
                .parse::<f64>()
                .ok()
                .filter(|f| *f > 1.0 && *f <= 10.0)
                .map(Fermata::Factor),
            Rule::fermata_arg => Some(seconds_of(text))
                .filter(|s| *s > 0.0 && *s <= 60.0)
                .map(Fermata::Seconds),
            _ => None,
        };
        if fermata.is_none() {
            let found = match text.trim_end_matches(')') {
                "" => "nothing".to_string(),
                arg => quote(arg),
            };
            self.error(
                span,
                format!(
                    "a fermata holds a note by a factor over 1x and at most 10x, or for a time up to 60s; found {found}"
                ),
            )
            .help
            .push("write c2\\fermata (twice as long), c2\\fermata(3x) or c2\\fermata(1.5s)".into());
        }
        fermata
    }

    /// `\trill`, `\trill(#)`, `\mordent(b)`…; `None` (with an error) when the accidental in
    /// the parentheses cannot be read.
    fn ornament(&mut self, pair: Pair<'_, Rule>) -> Option<Ornament> {
        let mut parts = pair.into_inner();
        let name = parts.next()?;
        let kind = match name.as_str() {
            "\\trill" => OrnamentKind::Trill,
            "\\prall" => OrnamentKind::Prall,
            "\\mordent" => OrnamentKind::Mordent,
            _ => OrnamentKind::Turn,
        };
        let Some(arg) = parts.next() else {
            return Some(Ornament {
                kind,
                accidental: None,
            });
        };
        if arg.as_rule() == Rule::ornament_accidental {
            let accidental = match arg.as_str() {
                "##" | "♯♯" => 2,
                "#" | "♯" => 1,
                "bb" | "♭♭" => -2,
                "b" | "♭" => -1,
                _ => 0,
            };
            return Some(Ornament {
                kind,
                accidental: Some(accidental),
            });
        }
        let found = match arg.as_str().trim_end_matches(')') {
            "" => "nothing".to_string(),
            text => quote(text),
        };
        self.error(
            span_of(&arg),
            format!(
                "{} takes the accidental of its auxiliary note (# b ## bb n), found {found}",
                name.as_str()
            ),
        )
        .help
        .push(format!(
            "write c4{0} (the neighbour by the key) or c4{0}(#) for a sharpened one",
            name.as_str()
        ));
        None
    }

    fn garbage_after_slide(&mut self, part: &Pair<'_, Rule>) {
        self.error(
            span_of(part),
            format!(
                "expected a space before the next note, found {}",
                quote(part.as_str())
            ),
        )
        .help
        .push("write c4 ~> e4: the slide sign stands between the two notes".into());
    }

    fn rest(&mut self, pair: Pair<'_, Rule>) -> Option<Rest> {
        let mut rest = Rest {
            length: None,
            fermata: None,
        };
        let mut ok = true;
        for part in pair.into_inner() {
            match part.as_rule() {
                Rule::length => rest.length = self.length(part),
                Rule::note_fermata => match self.fermata(part) {
                    Some(f) => rest.fermata = Some(f),
                    None => ok = false,
                },
                Rule::garbage => {
                    let text = part.as_str();
                    let span = span_of(&part);
                    let d = if rest.length.is_none() {
                        Diagnostic::error(
                            span,
                            format!(
                                "expected a duration like 4 or 8. after the rest r, found {}",
                                quote(text)
                            ),
                        )
                    } else {
                        Diagnostic::error(
                            span,
                            format!("expected the end of the rest, found {}", quote(text)),
                        )
                    };
                    self.diags.push(d);
                    ok = false;
                }
                _ => {}
            }
        }
        ok.then_some(rest)
    }

    fn length(&mut self, pair: Pair<'_, Rule>) -> Option<Length> {
        if pair.as_str().ends_with('s') {
            self.absolute(pair).map(Length::Seconds)
        } else {
            Some(Length::Value(note_value(pair)))
        }
    }

    /// `250ms` / `1.5s` in seconds, which must be positive and at most an hour.
    fn absolute(&mut self, pair: Pair<'_, Rule>) -> Option<f64> {
        let span = span_of(&pair);
        let text = pair.as_str();
        let seconds = seconds_of(text);
        if seconds <= 0.0 || seconds > 3600.0 {
            self.error(span, "a time must be longer than 0 and at most 3600s");
            return None;
        }
        Some(seconds)
    }

    fn octave(&mut self, pair: Pair<'_, Rule>) -> Option<i32> {
        let span = span_of(&pair);
        let inner = pair.into_inner().next()?;
        match inner.as_rule() {
            Rule::octave_number => inner.as_str().parse().ok(),
            _ => {
                let d = if inner.as_str().is_empty() {
                    Diagnostic::error(span, "o needs an octave number after it, like o4")
                } else {
                    Diagnostic::error(
                        span_of(&inner),
                        format!(
                            "expected an octave number 0–9 after o, found {}",
                            quote(inner.as_str())
                        ),
                    )
                    .with_help("o4 is the octave of middle C (o4 c) and of A 440 (o4 a)")
                };
                self.diags.push(d);
                None
            }
        }
    }

    fn bar(&mut self, pair: Pair<'_, Rule>) -> Option<BarKind> {
        let span = span_of(&pair);
        let mut kind = None;
        for part in pair.into_inner() {
            kind = match part.as_rule() {
                Rule::bar_sign => match bar_kind(part.as_str()) {
                    Some(kind) => Some(kind),
                    None => {
                        self.error(span_of(&part), "this ending number is too large");
                        return None;
                    }
                },
                Rule::garbage => {
                    self.error(
                        span_of(&part),
                        format!(
                            "expected a space after the bar line, found {}",
                            quote(part.as_str())
                        ),
                    )
                    .help
                    .push("bar lines are | || |] |: :| :|: and endings |1 :|2".into());
                    return None;
                }
                _ => kind,
            };
        }
        if let Some(BarKind::Ending(0) | BarKind::RepeatEnd(Some(0))) = kind {
            self.error(span, "endings are numbered from 1");
            return None;
        }
        kind
    }

    // ------------------------------------------------------------ commands

    fn tempo_arg(&mut self, kw: &Pair<'_, Rule>, arg: Option<Pair<'_, Rule>>) -> Option<TempoMark> {
        match arg {
            Some(arg) if arg.as_rule() == Rule::tempo_spec => self.tempo_spec(arg),
            Some(arg) if arg.as_rule() == Rule::tempo_spaced => {
                let written: String = arg.as_str().split_whitespace().collect();
                self.error(
                    span_of(&arg),
                    format!(
                        "a tempo is written without spaces: {} {written}, not {} {}",
                        kw.as_str().trim(),
                        kw.as_str().trim(),
                        arg.as_str()
                    ),
                )
                .help
                .push(
                    "no spaces around the =: the beat, = and the beats per minute are one word"
                        .into(),
                );
                // Read it all the same, so that nothing after it is misread.
                self.tempo_spec(arg)
            }
            other => {
                self.missing_or_bad(kw, other.as_ref(), "a tempo like 4=100 or 4.=60");
                None
            }
        }
    }

    pub(crate) fn tempo_spec(&mut self, pair: Pair<'_, Rule>) -> Option<TempoMark> {
        let span = span_of(&pair);
        let mut inner = pair.into_inner();
        let beat = note_value(inner.next()?);
        let per_minute: f64 = inner.next()?.as_str().parse().ok()?;
        if !(1.0..=1000.0).contains(&per_minute) {
            self.error(
                span,
                format!("a tempo of {per_minute} beats per minute is out of range"),
            )
            .help
            .push("tempos run from 1 to 1000 beats per minute".into());
            return None;
        }
        Some(TempoMark { beat, per_minute })
    }

    fn meter_arg(&mut self, kw: &Pair<'_, Rule>, arg: Option<Pair<'_, Rule>>) -> Option<Meter> {
        match arg {
            Some(arg) if arg.as_rule() == Rule::meter => self.meter(arg),
            other => {
                self.missing_or_bad(kw, other.as_ref(), "a meter like 4/4 or 6/8");
                None
            }
        }
    }

    pub(crate) fn meter(&mut self, pair: Pair<'_, Rule>) -> Option<Meter> {
        let span = span_of(&pair);
        let mut inner = pair.into_inner();
        let beats: u32 = inner.next()?.as_str().parse().unwrap_or(0);
        let unit: u32 = inner.next()?.as_str().parse().unwrap_or(0);
        if !(1..=64).contains(&beats) || !matches!(unit, 1 | 2 | 4 | 8 | 16 | 32 | 64) {
            self.error(
                span,
                format!("{beats}/{unit} is not a meter servoscore can count"),
            )
            .help
            .push("the top number is 1–64 beats, the bottom a note value 1 2 4 8 16 32 64".into());
            return None;
        }
        Some(Meter { beats, unit })
    }

    fn key(&mut self, pair: Pair<'_, Rule>) -> Option<KeyMark> {
        let mut inner = pair.into_inner();
        let kw = inner.next()?;
        let tonic = inner.next();
        let mode = inner.next();
        let tonic = match tonic {
            Some(t) if t.as_rule() == Rule::key_tonic => Some(key_tonic(t)),
            other => {
                self.missing_or_bad(&kw, other.as_ref(), "a key note like g, bb or f#");
                None
            }
        };
        let mode = match mode {
            Some(m) if m.as_rule() == Rule::key_mode => {
                Some(mode_of(m.into_inner().next()?.as_str()))
            }
            other => {
                let hint = other
                    .as_ref()
                    .map(|p| p.as_str())
                    .filter(|s| MODE_NAMES.contains(s))
                    .map(|s| format!("write \\{s} with a backslash"));
                self.missing_or_bad(
                    &kw,
                    other.as_ref(),
                    "a mode like \\major, \\minor or \\dorian",
                );
                if let Some(hint) = hint {
                    self.diags.last_mut().expect("just pushed").help.push(hint);
                }
                None
            }
        };
        let (letter, accidental) = tonic?;
        Some(KeyMark {
            letter,
            accidental,
            mode: mode?,
        })
    }

    fn ramp(&mut self, pair: Pair<'_, Rule>) -> Option<ItemKind> {
        let mut inner = pair.into_inner();
        let kw = inner.next()?;
        let accelerando = kw.as_rule() == Rule::kw_accel;
        let target = inner.next();
        let bars = inner.next();
        let target = self.tempo_arg(&kw, target);
        let bars = match bars {
            Some(b) if b.as_rule() == Rule::bar_count => match b.as_str().parse::<f64>() {
                Ok(n) if n > 0.0 && n <= 1000.0 => Some(n),
                _ => {
                    self.error(
                        span_of(&b),
                        "a tempo change lasts more than 0 and at most 1000 bars",
                    );
                    None
                }
            },
            other => {
                self.missing_or_bad(
                    &kw,
                    other.as_ref(),
                    "the number of bars the change lasts, like 2",
                );
                None
            }
        };
        Some(ItemKind::Ramp {
            accelerando,
            target: target?,
            bars: bars?,
        })
    }

    fn velocity_arg(&mut self, kw: &Pair<'_, Rule>, arg: Option<Pair<'_, Rule>>) -> Option<u8> {
        match arg {
            Some(a) if a.as_rule() == Rule::velocity_value => match a.as_str().parse::<u32>() {
                Ok(v @ 1..=127) => Some(v as u8),
                _ => {
                    self.error(
                        span_of(&a),
                        format!("a velocity must be 1–127, found {}", a.as_str()),
                    );
                    None
                }
            },
            other => {
                self.missing_or_bad(kw, other.as_ref(), "a velocity 1–127");
                None
            }
        }
    }

    fn gate_arg(&mut self, kw: &Pair<'_, Rule>, arg: Option<Pair<'_, Rule>>) -> Option<f64> {
        match arg {
            Some(a) if a.as_rule() == Rule::percent => self.percent(a, "the gate"),
            other => {
                self.missing_or_bad(kw, other.as_ref(), "a percentage like 90%");
                None
            }
        }
    }

    /// `90%` → 0.9; must lie in (0, 100].
    pub(crate) fn percent(&mut self, pair: Pair<'_, Rule>, what: &str) -> Option<f64> {
        let span = span_of(&pair);
        let value: f64 = pair.into_inner().next()?.as_str().parse().ok()?;
        if value <= 0.0 || value > 100.0 {
            self.error(
                span,
                format!("{what} must be more than 0% and at most 100%"),
            );
            return None;
        }
        Some(value / 100.0)
    }

    fn vibrato(
        &mut self,
        kw: &Pair<'_, Rule>,
        arg: Option<Pair<'_, Rule>>,
    ) -> Option<Option<VibratoSpec>> {
        match arg {
            Some(a) if a.as_rule() == Rule::vib_off => Some(None),
            Some(a) if a.as_rule() == Rule::vib_args => self.vibrato_args(a),
            Some(a) if a.as_rule() == Rule::vib_plain => {
                let mut depth = None;
                let mut rate = None;
                let mut delay = 0.0;
                for p in a.into_inner() {
                    match p.as_rule() {
                        Rule::cents_amount => depth = Some(leading_number(p.as_str())),
                        Rule::hz_amount => rate = Some(leading_number(p.as_str())),
                        Rule::ms_amount => delay = seconds_of(p.as_str()),
                        _ => self.bad_arg(kw, &p, "a rate like 5.5Hz"),
                    }
                }
                self.vibrato_spec(span_of(kw), depth?, rate?, delay)
                    .map(Some)
            }
            other => {
                self.missing_or_bad(
                    kw,
                    other.as_ref(),
                    "a depth and a rate like 30c 5.5Hz, or off",
                );
                None
            }
        }
    }

    /// `(25c, 5Hz)` or `(depth=40c, rate=6Hz, delay=150ms)`.
    fn vibrato_args(&mut self, pair: Pair<'_, Rule>) -> Option<Option<VibratoSpec>> {
        let span = span_of(&pair);
        let args = self.args(pair)?;
        let (mut depth, mut rate, mut delay) = (None, None, 0.0);
        let mut ok = true;
        for (i, arg) in args.iter().enumerate() {
            let key = arg.key.as_deref().unwrap_or(match i {
                0 => "depth",
                1 => "rate",
                _ => "delay",
            });
            match (key, &arg.value) {
                ("depth", ArgValue::Quantity { value, unit }) if unit == "c" => {
                    depth = Some(*value)
                }
                ("rate", ArgValue::Quantity { value, unit }) if unit.eq_ignore_ascii_case("hz") => {
                    rate = Some(*value)
                }
                ("delay", ArgValue::Quantity { value, unit }) if unit == "ms" => {
                    delay = value / 1000.0
                }
                ("delay", ArgValue::Quantity { value, unit }) if unit == "s" => delay = *value,
                ("depth" | "rate" | "delay", _) => {
                    let example = match key {
                        "depth" => "a depth in cents like 30c",
                        "rate" => "a rate like 5.5Hz",
                        _ => "a delay like 150ms",
                    };
                    self.error(arg.span.clone(), format!("vibrato {key} must be {example}"));
                    ok = false;
                }
                (other, _) => {
                    self.error(
                        arg.span.clone(),
                        format!("vibrato has no setting '{other}'"),
                    )
                    .help
                    .push("vibrato takes depth=30c, rate=5.5Hz and delay=150ms".into());
                    ok = false;
                }
            }
        }
        if !ok {
            return None;
        }
        let Some(depth) = depth else {
            self.error(span, "vibrato needs a depth like 30c");
            return None;
        };
        let Some(rate) = rate else {
            self.error(span, "vibrato needs a rate like 5.5Hz");
            return None;
        };
        self.vibrato_spec(span, depth, rate, delay).map(Some)
    }

    fn vibrato_spec(
        &mut self,
        span: Span,
        depth: f64,
        rate: f64,
        delay: f64,
    ) -> Option<VibratoSpec> {
        if !(0.0..=1200.0).contains(&depth) {
            self.error(span, "vibrato depth must be 0c–1200c");
            return None;
        }
        if !(0.1..=30.0).contains(&rate) {
            self.error(span, "vibrato rate must be 0.1Hz–30Hz");
            return None;
        }
        if !(0.0..=60.0).contains(&delay) {
            self.error(span, "vibrato delay must be 0–60s");
            return None;
        }
        Some(VibratoSpec {
            depth_cents: depth,
            rate_hz: rate,
            delay_s: delay,
        })
    }

    fn slide_default(&mut self, pair: Pair<'_, Rule>) -> Option<ItemKind> {
        let mut inner = pair.into_inner();
        let kw = inner.next()?;
        let time = inner.next();
        let mut spec = SlideSpec::default();
        match time {
            Some(t) if t.as_rule() == Rule::slide_time => spec.time = Some(self.slide_time(t)?),
            other => {
                self.missing_or_bad(&kw, other.as_ref(), "a slide time like 1/16 or 80ms");
                return None;
            }
        }
        if let Some(curve) = inner.next() {
            spec.curve = Some(curve_of(curve.as_str()));
        }
        Some(ItemKind::SlideDefault(spec))
    }

    pub(crate) fn slide_time(&mut self, pair: Pair<'_, Rule>) -> Option<SlideTime> {
        let inner = pair.into_inner().next()?;
        match inner.as_rule() {
            Rule::fraction => {
                let (num, den) = self.fraction(inner, "a slide time")?;
                Some(SlideTime::Fraction { num, den })
            }
            _ => self.absolute(inner).map(SlideTime::Seconds),
        }
    }

    fn fraction(&mut self, pair: Pair<'_, Rule>, what: &str) -> Option<(u32, u32)> {
        let span = span_of(&pair);
        let mut inner = pair.into_inner();
        let num = inner.next()?.as_str().parse::<u32>().unwrap_or(0);
        let den = inner.next()?.as_str().parse::<u32>().unwrap_or(0);
        if !(1..=64).contains(&num) || !(1..=64).contains(&den) {
            self.error(
                span,
                format!("{what} needs numbers 1–64 on both sides of /"),
            );
            return None;
        }
        Some((num, den))
    }

    /// `[80ms, start=50%, curve=exp]`
    fn slide_args(&mut self, pair: Pair<'_, Rule>) -> SlideSpec {
        let mut spec = SlideSpec::default();
        let Some(args) = self.args(pair) else {
            return spec;
        };
        for (i, arg) in args.iter().enumerate() {
            let key = arg
                .key
                .as_deref()
                .unwrap_or(if i == 0 { "time" } else { "" });
            match (key, &arg.value) {
                ("time", ArgValue::Fraction { num, den }) => {
                    spec.time = Some(SlideTime::Fraction {
                        num: *num,
                        den: *den,
                    })
                }
                ("time", ArgValue::Quantity { value, unit })
                    if (unit == "ms" || unit == "s") && *value > 0.0 =>
                {
                    spec.time = Some(SlideTime::Seconds(if unit == "ms" {
                        value / 1000.0
                    } else {
                        *value
                    }))
                }
                ("start", ArgValue::Quantity { value, unit })
                    if unit == "%" && (0.0..100.0).contains(value) =>
                {
                    spec.start = Some(value / 100.0)
                }
                ("curve", ArgValue::Word(w)) if w == "linear" || w == "exp" => {
                    spec.curve = Some(curve_of(w))
                }
                ("time" | "start" | "curve", _) => {
                    let example = match key {
                        "time" => "a time like 1/16 or 80ms",
                        "start" => "a percentage of the first note, at least 0% and less than 100%",
                        _ => "linear or exp",
                    };
                    self.error(arg.span.clone(), format!("slide {key} must be {example}"));
                }
                _ => {
                    self.error(
                        arg.span.clone(),
                        "a slide takes a time (1/16 or 80ms), start=50% and curve=linear|exp",
                    )
                    .help
                    .push("write ~>[80ms, start=50%, curve=exp]".into());
                }
            }
        }
        spec
    }

    /// The arguments of `( … )` or `[ … ]`; `None` (with an error) when they cannot be read.
    fn args(&mut self, pair: Pair<'_, Rule>) -> Option<Vec<Arg>> {
        let mut args = Vec::new();
        let mut ok = true;
        for part in pair.into_inner() {
            match part.as_rule() {
                Rule::arg => {
                    let span = span_of(&part);
                    let mut key = None;
                    let mut value = None;
                    for p in part.into_inner() {
                        match p.as_rule() {
                            Rule::ident => key = Some(p.as_str().to_string()),
                            Rule::arg_value => value = self.arg_value(p),
                            _ => {}
                        }
                    }
                    match value {
                        Some(value) => args.push(Arg { key, value, span }),
                        None => ok = false,
                    }
                }
                Rule::bad_paren_args | Rule::bad_args => {
                    let text = part.as_str();
                    let closed = text.ends_with(')') || text.ends_with(']');
                    let d = if closed || !text.is_empty() {
                        Diagnostic::error(
                            span_of(&part),
                            format!("could not read the arguments {}", quote(text)),
                        )
                        .with_help("arguments are key=value pairs separated by commas, like (depth=30c, rate=5Hz)")
                    } else {
                        Diagnostic::error(span_of(&part), "the argument list is never closed")
                    };
                    if !closed {
                        self.diags
                            .push(d.with_help("close the list on the same line with ) or ]"));
                    } else {
                        self.diags.push(d);
                    }
                    ok = false;
                }
                _ => {}
            }
        }
        ok.then_some(args)
    }

    fn arg_value(&mut self, pair: Pair<'_, Rule>) -> Option<ArgValue> {
        let inner = pair.into_inner().next()?;
        match inner.as_rule() {
            Rule::fraction => {
                let (num, den) = self.fraction(inner, "a fraction")?;
                Some(ArgValue::Fraction { num, den })
            }
            Rule::quantity => {
                let mut q = inner.into_inner();
                let value: f64 = q.next()?.as_str().parse().ok()?;
                let unit = q.next().map(|u| u.as_str().to_string()).unwrap_or_default();
                Some(ArgValue::Quantity { value, unit })
            }
            _ => Some(ArgValue::Word(inner.as_str().to_string())),
        }
    }

    fn tuplet(&mut self, pair: Pair<'_, Rule>) -> Option<ItemKind> {
        let mut inner = pair.into_inner();
        let kw = inner.next()?;
        let ratio = inner.next();
        let body = inner.next();
        let ratio = match ratio {
            Some(r) if r.as_rule() == Rule::fraction => self.fraction(r, "\\tuplet"),
            other => {
                self.missing_or_bad(
                    &kw,
                    other.as_ref(),
                    "a ratio like 3/2 (3 notes in the time of 2)",
                );
                None
            }
        };
        let body = self.block_arg(&kw, body, "the notes in braces, like { c8 d e }")?;
        let (num, den) = ratio?;
        Some(ItemKind::Tuplet { num, den, body })
    }

    fn grace(&mut self, pair: Pair<'_, Rule>) -> Option<ItemKind> {
        let mut inner = pair.into_inner();
        let kw = inner.next()?;
        let kind = match kw.as_rule() {
            Rule::kw_appoggiatura => GraceKind::Appoggiatura,
            Rule::kw_acciaccatura => GraceKind::Acciaccatura,
            _ => GraceKind::Grace,
        };
        let arg = inner.next();
        let notes = match arg {
            Some(b) if b.as_rule() == Rule::block => self.block(b),
            Some(n) if n.as_rule() == Rule::note => vec![self.item(n)?],
            other => {
                self.missing_or_bad(
                    &kw,
                    other.as_ref(),
                    "a grace note like d16, or several in braces { d16 e }",
                );
                return None;
            }
        };
        let mut ok = !notes.is_empty();
        for item in &notes {
            if !matches!(item.kind, ItemKind::Note(_)) {
                self.error(
                    item.span.clone(),
                    format!("{} takes notes only", kw.as_str().trim()),
                )
                .help
                .push(
                    "write the grace notes alone in the braces, as in \\grace { c16 d } e4".into(),
                );
                ok = false;
            }
        }
        if notes.is_empty() {
            self.error(
                span_of(&kw),
                format!(
                    "{} needs at least one note in its braces",
                    kw.as_str().trim()
                ),
            );
        }
        ok.then_some(ItemKind::Grace { kind, notes })
    }

    fn block_arg(
        &mut self,
        kw: &Pair<'_, Rule>,
        arg: Option<Pair<'_, Rule>>,
        expected: &str,
    ) -> Option<Vec<Item>> {
        match arg {
            Some(b) if b.as_rule() == Rule::block => Some(self.block(b)),
            other => {
                self.missing_or_bad(kw, other.as_ref(), expected);
                None
            }
        }
    }

    fn repeat(&mut self, pair: Pair<'_, Rule>) -> Option<ItemKind> {
        let mut inner = pair.into_inner();
        let kw = inner.next()?;
        let count = inner.next();
        let body = inner.next();
        let count = match count {
            Some(c) if c.as_rule() == Rule::repeat_count => match c.as_str().parse::<u32>() {
                Ok(n @ 1..=1000) => Some(n),
                _ => {
                    self.error(span_of(&c), "a repeat count must be 1–1000");
                    None
                }
            },
            other => {
                self.missing_or_bad(&kw, other.as_ref(), "how many times to play, like 3");
                None
            }
        };
        let body = self.block_arg(&kw, body, "the music to repeat in braces, like { c d e }")?;
        Some(ItemKind::Repeat {
            count: count?,
            body,
        })
    }

    fn transpose(&mut self, pair: Pair<'_, Rule>) -> Option<ItemKind> {
        let mut inner = pair.into_inner();
        let kw = inner.next()?;
        let amount = inner.next();
        let body = inner.next();
        let semitones = match amount {
            Some(a) if a.as_rule() == Rule::semitones => {
                match a.as_str().trim_start_matches('+').parse::<i32>() {
                    Ok(n) if n.abs() <= 48 => Some(n),
                    _ => {
                        self.error(
                            span_of(&a),
                            "\\transpose moves at most 48 semitones up or down",
                        );
                        None
                    }
                }
            }
            other => {
                self.missing_or_bad(&kw, other.as_ref(), "a number of semitones like +2 or -3");
                None
            }
        };
        let body = match body {
            Some(b) if b.as_rule() == Rule::block => Some(self.block(b)),
            Some(r) if r.as_rule() == Rule::reference => {
                let span = span_of(&r);
                let name = r.into_inner().next()?.as_str().to_string();
                Some(vec![Item {
                    kind: ItemKind::Reference(name),
                    span,
                }])
            }
            other => {
                self.missing_or_bad(
                    &kw,
                    other.as_ref(),
                    "a variable like \\riff or music in braces { … }",
                );
                None
            }
        };
        Some(ItemKind::Transpose {
            semitones: semitones?,
            body: body?,
        })
    }

    fn command(&mut self, pair: Pair<'_, Rule>) -> Option<CommandCall> {
        let mut inner = pair.into_inner();
        let name = inner.next()?.as_str().to_string();
        let args = self.args(inner.next()?)?;
        Some(CommandCall { name, args })
    }
}

pub(crate) const MODE_NAMES: [&str; 9] = [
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

pub(crate) fn mode_of(name: &str) -> Mode {
    match name {
        "major" => Mode::Major,
        "minor" => Mode::Minor,
        "ionian" => Mode::Ionian,
        "dorian" => Mode::Dorian,
        "phrygian" => Mode::Phrygian,
        "lydian" => Mode::Lydian,
        "mixolydian" => Mode::Mixolydian,
        "aeolian" => Mode::Aeolian,
        _ => Mode::Locrian,
    }
}

fn letter_index(s: &str) -> u8 {
    match s {
        "c" => 0,
        "d" => 1,
        "e" => 2,
        "f" => 3,
        "g" => 4,
        "a" => 5,
        _ => 6,
    }
}

fn accidental(s: &str) -> i32 {
    match s {
        "##" | "♯♯" => 2,
        "#" | "♯" => 1,
        "bb" | "♭♭" => -2,
        "b" | "♭" => -1,
        _ => 0,
    }
}

/// The bar sign written as `text` (one of the forms of the `bar_sign` rule).
fn bar_kind(text: &str) -> Option<BarKind> {
    let number = |digits: &str| digits.parse::<u32>().ok();
    Some(match text {
        ":|:" => BarKind::RepeatEndStart,
        ":|" => BarKind::RepeatEnd(None),
        "|]" => BarKind::Final,
        "||" => BarKind::Double,
        "|:" => BarKind::RepeatStart,
        "|" => BarKind::Single,
        _ => match text.strip_prefix(":|") {
            Some(digits) => BarKind::RepeatEnd(Some(number(digits)?)),
            None => BarKind::Ending(number(text.strip_prefix('|')?)?),
        },
    })
}

/// The octaves that octave marks move a note: `'''` up three, `,` down one.
fn octave_shift(marks: &str) -> i32 {
    let n = marks.chars().count() as i32;
    if marks.starts_with('\'') { n } else { -n }
}

/// `"f#"` → (3, Some(1)); `"e"` → (2, None).
fn pitch_of(text: &str) -> (u8, Option<i32>) {
    let (letter, accidental_text) = text.split_at(1);
    let accidental = (!accidental_text.is_empty()).then(|| accidental(accidental_text));
    (letter_index(letter), accidental)
}

pub(crate) fn key_tonic(pair: Pair<'_, Rule>) -> (u8, i32) {
    let (letter, accidental) = pitch_of(pair.as_str().trim());
    (letter, accidental.unwrap_or(0))
}

/// `"4.."` → quarter with two dots.
pub(crate) fn note_value(pair: Pair<'_, Rule>) -> NoteValue {
    let text = pair.as_str().trim();
    let digits = text.trim_end_matches('.');
    NoteValue {
        denominator: digits.parse().unwrap_or(4),
        dots: (text.len() - digits.len()) as u32,
    }
}

fn dynamic(s: &str) -> Dynamic {
    match s.trim_start_matches('\\') {
        "ppp" => Dynamic::Ppp,
        "pp" => Dynamic::Pp,
        "p" => Dynamic::P,
        "mp" => Dynamic::Mp,
        "mf" => Dynamic::Mf,
        "f" => Dynamic::F,
        "ff" => Dynamic::Ff,
        "sfz" => Dynamic::Sfz,
        "fp" => Dynamic::Fp,
        _ => Dynamic::Fff,
    }
}

fn hairpin(s: &str) -> Hairpin {
    match s {
        "\\<" => Hairpin::Crescendo,
        "\\>" => Hairpin::Decrescendo,
        _ => Hairpin::End,
    }
}

pub(crate) fn curve_of(s: &str) -> SlideCurve {
    if s == "exp" {
        SlideCurve::Exp
    } else {
        SlideCurve::Linear
    }
}

/// The number at the start of `30c`, `5.5Hz`, `150ms`.
fn leading_number(s: &str) -> f64 {
    let end = s
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(s.len());
    s[..end].parse().unwrap_or(0.0)
}

/// `150ms` → 0.15, `2s` → 2.
pub(crate) fn seconds_of(s: &str) -> f64 {
    let n = leading_number(s);
    if s.ends_with("ms") { n / 1000.0 } else { n }
}

/// Parses a front-matter value with one of the `*_value` rules; the error is a message only,
/// the caller knows the span.
pub(crate) fn parse_value(rule: Rule, text: &str) -> Result<Pair<'_, Rule>, ()> {
    ScoreParser::parse(rule, text)
        .ok()
        .and_then(|mut p| p.next())
        .ok_or(())
}

/// Front-matter helpers: reuse the music's value parsers on a string, collecting errors.
pub(crate) struct ValueParser<'d> {
    pub diags: &'d mut Vec<Diagnostic>,
}

impl ValueParser<'_> {
    fn with_builder<T>(&mut self, f: impl FnOnce(&mut Builder<'_>) -> Option<T>) -> Option<T> {
        let mut inner = Vec::new();
        let mut builder = Builder {
            diags: &mut inner,
            depth: 0,
        };
        let result = f(&mut builder);
        self.diags.extend(inner);
        result
    }

    /// `"4=100"`. Errors from the value's own checks get the span `span`.
    pub fn tempo(&mut self, text: &str, span: Span) -> Option<TempoMark> {
        let pair = parse_value(Rule::tempo_value, text).ok()?;
        let spec = pair.into_inner().next()?;
        let n = self.diags.len();
        let r = self.with_builder(|b| b.tempo_spec(spec));
        relocate(&mut self.diags[n..], &span);
        r
    }

    pub fn meter(&mut self, text: &str, span: Span) -> Option<Meter> {
        let pair = parse_value(Rule::meter_value, text).ok()?;
        let m = pair.into_inner().next()?;
        let n = self.diags.len();
        let r = self.with_builder(|b| b.meter(m));
        relocate(&mut self.diags[n..], &span);
        r
    }

    pub fn percent(&mut self, text: &str, span: Span, what: &str) -> Option<f64> {
        let pair = parse_value(Rule::percent_value, text).ok()?;
        let p = pair.into_inner().next()?;
        let n = self.diags.len();
        let r = self.with_builder(|b| b.percent(p, what));
        relocate(&mut self.diags[n..], &span);
        r
    }

    pub fn slide_time(&mut self, text: &str, span: Span) -> Option<SlideTime> {
        let pair = parse_value(Rule::slide_time_value, text).ok()?;
        let p = pair.into_inner().next()?;
        let n = self.diags.len();
        let r = self.with_builder(|b| b.slide_time(p));
        relocate(&mut self.diags[n..], &span);
        r
    }
}

/// Moves diagnostics found inside a front-matter string onto the string's span in the file.
fn relocate(diags: &mut [Diagnostic], span: &Span) {
    for d in diags {
        d.span = span.clone();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kinds(text: &str) -> Vec<ItemKind> {
        let (score, diags) = parse(text);
        assert!(diags.is_empty(), "{diags:?}");
        score.items.into_iter().map(|i| i.kind).collect()
    }

    #[test]
    fn note_with_everything() {
        let items = kinds("c#'4.+15c-.->\\mf");
        let ItemKind::Note(n) = &items[0] else {
            panic!()
        };
        assert_eq!(n.letter, 0);
        assert_eq!(n.accidental, Some(1));
        assert_eq!(n.octave_shift, 1);
        assert_eq!(
            n.length,
            Some(Length::Value(NoteValue {
                denominator: 4,
                dots: 1
            }))
        );
        assert_eq!(n.cents, 15.0);
        assert_eq!(n.marks.len(), 3);
    }

    #[test]
    fn bb_is_b_flat() {
        let items = kinds("bb4 b b,");
        let ItemKind::Note(n) = &items[0] else {
            panic!()
        };
        assert_eq!((n.letter, n.accidental), (6, Some(-1)));
        assert_eq!(items.len(), 3);
    }

    #[test]
    fn every_token_error_is_reported() {
        let (_, diags) = parse("c4 dx e | C4 \\tempo x c3");
        let messages: Vec<_> = diags.iter().map(|d| d.message.as_str()).collect();
        assert_eq!(messages.len(), 4, "{messages:?}");
        assert_eq!(messages[0], "expected a duration like 4 or 8., found 'x'");
    }

    #[test]
    fn never_closed_block_is_one_error() {
        let (_, diags) = parse("\\repeat 2 { c d");
        assert_eq!(diags.len(), 1);
        assert_eq!(diags[0].message, "this { is never closed");
        assert_eq!(diags[0].span, 10..11);
    }
}
