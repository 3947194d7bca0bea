//! Helpers shared by the test binaries that link the engine. Each test binary uses some.
#![allow(dead_code)]

use servoscore_otamatone::Otamatone;
use servoscore_score::eval::Timeline;
use servoscore_score::keyframes::{Action, Keyframe};
use servoscore_score::{CompileOptions, Compiled, Outcome, SourceFile};

/// Every diagnostic rendered, for assertion messages.
pub fn render_all(source: &SourceFile, diags: &[servoscore::Diagnostic]) -> String {
    diags
        .iter()
        .map(|d| source.render(d))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The timed notes of `text`, which must produce no diagnostic at all (not even a warning).
pub fn performance(text: &str) -> Timeline {
    let source = SourceFile::new("test.score", text);
    let (performance, diags) = servoscore_score::notes(&source);
    assert!(
        diags.is_empty(),
        "unexpected diagnostics for {text:?}:\n{}",
        render_all(&source, &diags)
    );
    performance
}

/// Compiles `text` on the nominal otamatone with `options`.
pub fn outcome_with(text: &str, options: CompileOptions) -> (SourceFile, Outcome) {
    let source = SourceFile::new("test.score", text);
    let mut instrument = Otamatone::nominal();
    let outcome = servoscore_score::compile(&source, &mut instrument, options);
    (source, outcome)
}

/// Compiles `text` on the nominal otamatone; there must be no diagnostic at all.
pub fn compiled(text: &str) -> Compiled {
    let (source, outcome) = outcome_with(text, CompileOptions::default());
    assert!(
        outcome.diagnostics.is_empty(),
        "unexpected diagnostics for {text:?}:\n{}",
        render_all(&source, &outcome.diagnostics)
    );
    outcome.compiled.expect("no errors, so a result")
}

/// The keyframes of note `note`.
pub fn frames_of(frames: &[Keyframe], note: usize) -> Vec<&Keyframe> {
    frames.iter().filter(|k| k.note == note).collect()
}

/// The actions of note `note`'s keyframes, in order.
pub fn actions_of(frames: &[Keyframe], note: usize) -> Vec<Action> {
    frames_of(frames, note).iter().map(|k| k.action).collect()
}

/// Keyframe times strictly increase, and every note has exactly one press or slide.
pub fn check_keyframe_invariants(compiled: &Compiled) -> Result<(), String> {
    let frames = &compiled.keyframes;
    for w in frames.windows(2) {
        if w[1].time_s.partial_cmp(&w[0].time_s) != Some(std::cmp::Ordering::Greater) {
            return Err(format!(
                "keyframe times do not strictly increase: {:?} at {} s then {:?} at {} s (notes {} and {})",
                w[0].action, w[0].time_s, w[1].action, w[1].time_s, w[0].note, w[1].note
            ));
        }
    }
    let mut onsets = vec![0usize; compiled.timeline.notes.len()];
    for k in frames {
        if matches!(k.action, Action::Press | Action::Slide) {
            match onsets.get_mut(k.note) {
                Some(n) => *n += 1,
                None => return Err(format!("keyframe for note {} which does not exist", k.note)),
            }
        }
    }
    if let Some((i, n)) = onsets.iter().enumerate().find(|(_, n)| **n != 1) {
        return Err(format!("note {i} has {n} press/slide keyframes, not 1"));
    }
    Ok(())
}
