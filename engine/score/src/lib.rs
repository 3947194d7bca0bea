//! # servoscore-score: score text → timed notes → keyframes
//!
//! The musical half of servoscore, in stages that each live in their own module and read top
//! to bottom:
//!
//! 1. [`syntax`]: text → syntax tree, with every syntax problem as a [`Diagnostic`];
//! 2. [`front_matter`]: the TOML header → the starting state ([`front_matter::Header`]);
//! 3. [`eval`]: syntax tree → timed notes ([`eval::Timeline`]): tempo map, repeats, variables,
//!    and the bar check (`bars`);
//! 4. [`keyframes`]: notes → press/release keyframes through an [`Instrument`]'s pitch map;
//! 5. [`output`]: JSON and tables for people and tools;
//! 6. [`midi`]: MIDI files as scores (the score writer the import uses) and notes as MIDI.
//!
//! [`compile`] runs stages 1–4. Every stage returns its result *and* diagnostics, so one run
//! reports every problem it can find; nothing panics on bad input.
//!
//! This crate knows nothing of robots, rigs, plugin loading or hardware: its only contact with
//! the rest of the system is the [`Instrument`] trait of the plugin SDK.

mod bars;
pub mod diagnostic;
pub mod eval;
pub mod front_matter;
pub mod import;
pub mod keyframes;
pub mod midi;
pub mod output;
pub mod syntax;
pub mod theory;

pub use diagnostic::{Diagnostic, Severity, SourceFile};
use servoscore_plugin_sdk::{Instrument, InstrumentInfo};

/// How `compile` may shift the melody.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Transpose {
    #[default]
    None,
    /// By whole octaves, as little as possible, into the instrument's range.
    Auto,
    Semitones(i32),
}

#[derive(Debug, Clone, Copy, Default)]
pub struct CompileOptions {
    pub transpose: Transpose,
    /// Treat warnings as errors.
    pub strict: bool,
}

/// A compiled score.
#[derive(Debug, Clone)]
pub struct Compiled {
    pub timeline: eval::Timeline,
    pub keyframes: Vec<keyframes::Keyframe>,
    /// Semitones the melody was moved by `--transpose`.
    pub transposed_by: i32,
    pub instrument: InstrumentInfo,
}

/// The outcome of [`compile`]: the result when there were no errors, and every diagnostic.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub compiled: Option<Compiled>,
    pub diagnostics: Vec<Diagnostic>,
}

impl Outcome {
    pub fn has_errors(&self) -> bool {
        diagnostic::has_errors(&self.diagnostics)
    }
}

/// Parses and evaluates a score to timed notes only (no instrument needed).
pub fn notes(source: &SourceFile) -> (eval::Timeline, Vec<Diagnostic>) {
    let mut diags = Vec::new();
    let (score, syntax_diags) = syntax::parse(source.text());
    diags.extend(syntax_diags);
    let header = front_matter::read(score.front_matter.as_ref(), &mut diags);
    let timeline = eval::evaluate(&score, &header, source, &mut diags);
    diagnostic::sort_and_dedup(&mut diags);
    (timeline, diags)
}

/// Compiles `source` all the way to keyframes on `instrument`.
pub fn compile(
    source: &SourceFile,
    instrument: &mut dyn Instrument,
    options: CompileOptions,
) -> Outcome {
    let (mut timeline, mut diags) = notes(source);
    let info = instrument.describe();
    let transposed_by = match options.transpose {
        Transpose::None => 0,
        Transpose::Semitones(n) => n,
        Transpose::Auto => {
            match keyframes::octave_shift_into_range(&timeline.notes, info.min_hz, info.max_hz) {
                Ok(n) => n,
                Err(miss) => {
                    let span = timeline.notes[miss.highest_note].span.clone();
                    diags.push(
                    Diagnostic::error(
                        span,
                        format!(
                            "--transpose auto cannot fit this melody on the {}: it spans {} to {} ({:.1} semitones), the instrument {:.1}",
                            info.name,
                            timeline.notes[miss.lowest_note].name(),
                            timeline.notes[miss.highest_note].name(),
                            miss.highest_midi - miss.lowest_midi,
                            12.0 * (info.max_hz / info.min_hz).log2()
                        ),
                    )
                    .with_help("simplify the melody's range, or split it between takes"),
                );
                    0
                }
            }
        }
    };
    if transposed_by != 0 {
        timeline.transpose(transposed_by as f64);
    }
    let mut key_diags = Vec::new();
    let frames = keyframes::build(&timeline, instrument, &mut key_diags);
    diags.extend(key_diags);
    diagnostic::sort_and_dedup(&mut diags);
    if options.strict {
        for d in &mut diags {
            d.severity = Severity::Error;
        }
    }
    let compiled = (!diagnostic::has_errors(&diags)).then(|| Compiled {
        timeline,
        keyframes: frames,
        transposed_by,
        instrument: instrument.describe(),
    });
    Outcome {
        compiled,
        diagnostics: diags,
    }
}
