//! What a performance sounded like, judged against the score: per note the pitch heard, its
//! error in cents, how late or early it began, and whether it was heard as its own note; and
//! the study's error norm of the fingertip path.
//!
//! The audio is analysed, not the simulator's internals, so a report on a real robot (with a
//! microphone) means the same thing:
//! * the level envelope (1 ms RMS) finds each sound's onset: the envelope rising through a
//!   threshold (a tenth of the loud level, the 95th percentile of the envelope) near the note's
//!   onset. A note that begins with such a rise is *separated*: silence came before it;
//! * a note that starts without silence (slurred, or the finger never lifted) is still its own
//!   note when its pitch differs from the previous one's by at least [`LEGATO_CHANGE_CENTS`]; its
//!   onset is when the pitch track crosses over to it;
//! * the pitch heard is the median of the pitch track ([`servoscore_listen`], 15 ms windows every
//!   10 ms) over the held part of the note, from [`SETTLE_S`] after its onset to
//!   [`RELEASE_GUARD_S`] before its release.
//!
//! [`write_outputs`] writes the report and its companions: `report.json`, `performance.wav`,
//! `run-log.csv`, `fingertip.svg` and `pitch.svg`.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::Serialize;

use servoscore_plugin_sdk::pitch::cents;

use crate::judge::audio;
use crate::judge::plots::{self, Series, TargetNote};
use crate::plan::stem::Stem;
use crate::plan::stem::StemPoint;
use crate::plan::trajectory::JointTrajectory;
use crate::robot::RobotModel;
use crate::run::executor::{FingerState, RunLog, StopReason};
use servoscore_listen::{DetectorSettings, PitchEstimate};
use servoscore_plugin_sdk::InstrumentInfo;
use servoscore_score::Compiled;
use servoscore_score::keyframes::Action;

/// Time between pitch estimates, s. The detector is [`DetectorSettings::for_instrument`] of the
/// instrument's range at the audio's rate (the otamatone: 140–1300 Hz, a 15 ms window at
/// 44.1 kHz).
pub const PITCH_HOP_S: f64 = 0.010;
/// Time after the onset before the pitch counts, s (the press settles).
pub const SETTLE_S: f64 = 0.040;
/// Time before the release after which the pitch no longer counts, s.
pub const RELEASE_GUARD_S: f64 = 0.025;
/// A slurred note is its own note when it differs from the previous one by this much.
pub const LEGATO_CHANGE_CENTS: f64 = 50.0;
/// How far from its onset a note's sound may begin to count as that note's, s.
pub const ONSET_SEARCH_S: (f64, f64) = (0.100, 0.200);
/// How long the level must have stayed below the threshold for a rise to be a note struck
/// after a silence, s: a dying note's tail flickers across the threshold for a few ms, which is
/// not a new note.
pub const MIN_SILENCE_S: f64 = 0.005;
/// In a room the previous note rings on through the gap before a note struck again: the level
/// never reaches silence, but it falls when the finger lets go and rises at the press. A fall of
/// this much below the previous note's held level where the plan releases and presses, then
/// the rise, is the note struck again, dB. A held note's level in the simulated room is steady
/// to a few tenths of a dB; the dip of a 25 ms gap is 3 dB with the reverberation as loud as
/// the direct sound (`wet = 1`) and 4 dB at `wet = 0.5`.
pub const ROOM_DIP_DB: f64 = 2.0;
/// The level a note is held at, for the room rule, is its level over this long before its
/// release, s.
pub const ROOM_BEFORE_S: f64 = 0.050;
/// The level the room rule reads is the RMS over this long (a pulse wave's period is a few
/// milliseconds: shorter RMS ripples by several dB), s.
pub const ROOM_LEVEL_S: f64 = 0.010;
/// A note is in tune within this many cents (a trained ear hears about 5–10 cents).
pub const IN_TUNE_CENTS: f64 = 10.0;

/// One note as heard.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NoteReport {
    /// 1-based, in playing order.
    pub index: usize,
    pub line: usize,
    pub col: usize,
    pub target_hz: f64,
    /// `null` when nothing was heard.
    pub measured_hz: Option<f64>,
    pub cents_error: Option<f64>,
    /// When the score says the note begins, s.
    pub onset_s: f64,
    /// Heard onset − score onset, ms; `null` when no onset was heard.
    pub onset_error_ms: Option<f64>,
    /// Whether the note was heard as its own note, not run together with the previous one.
    pub separated: bool,
}

/// The study's error norm, mm·s^½.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorNorm {
    pub y: f64,
    pub z: f64,
    /// The same over the piece alone (score time t ≥ 0), without the lead-in from the rest
    /// pose to the first note.
    pub piece_y: f64,
    pub piece_z: f64,
}

/// Totals over the notes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub notes: usize,
    pub heard: usize,
    pub separated: usize,
    pub in_tune: usize,
    pub mean_abs_cents: Option<f64>,
    pub max_abs_cents: Option<f64>,
    pub mean_abs_onset_ms: Option<f64>,
    pub max_abs_onset_ms: Option<f64>,
}

/// The performance report (`report.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub notes: Vec<NoteReport>,
    pub error_norm_mm: ErrorNorm,
    /// Length of the run (lead-in, music, tail), s.
    pub duration_s: f64,
    /// Wall time of the whole performance (compile, plan, run, analyse), s.
    pub wall_s: f64,
    pub summary: Summary,
    /// The loop's worst lateness against its schedule, ms (0 on a simulated clock).
    pub max_jitter_ms: f64,
    /// On a real-time clock: how late the cycles started (p50, p99, max) and the missed
    /// periods, and whether the loop had real-time priority; absent on a simulated clock.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing: Option<Timing>,
    /// Notes the planner let go early so that the arm reaches the next one in time.
    pub adjustments: Vec<AdjustedNote>,
    /// Why the run stopped early and what is known of the finger; absent on a complete run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stop: Option<StopReport>,
    /// When the rig heard through its `[audio]` microphone: the device, the latency taken off,
    /// the samples it dropped (overruns) and how often the audio was put back on its time line.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub microphone: Option<crate::run::microphone::MicrophoneStats>,
    /// What the microphone front end found in the run's audio and did to it before listening
    /// (DC, mains hum, level, clipping); absent when the run heard no microphone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub front_end: Option<servoscore_listen::front_end::Findings>,
    /// On a real-time clock: when the run's first cycle started, the time of sample 0 of
    /// performance.wav, as `CLOCK_MONOTONIC` ns (to line the recording up with another
    /// program's, e.g. the emulator's `click`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub audio_start_monotonic_ns: Option<i64>,
}

/// The control loop's timing on a real-time clock.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Timing {
    #[serde(flatten)]
    pub jitter: crate::run::realtime::Jitter,
    /// "real-time (SCHED_FIFO 50, memory locked)" or "normal scheduler: <why>".
    pub priority: String,
}

/// A safe stop, as `report.json` tells it (the same words as the message `play` prints).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StopReport {
    /// Why the run stopped.
    pub reason: String,
    /// The joint the stop is about, if one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub joint: Option<String>,
    /// Score time of the stop, s.
    pub time_s: f64,
    pub cycle: usize,
    pub finger: FingerReport,
}

/// What is known of the finger after a safe stop ([`FingerState`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FingerReport {
    /// `"lifted_confirmed"`, `"lifted_not_confirmed"` or `"not_lifted"`.
    pub state: String,
    /// The fingertip's height above the stem last measured after the lift, mm (none when nothing
    /// was measured).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height_mm: Option<f64>,
    /// The joints that did not answer when the lift was to be confirmed.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub not_answering: Vec<String>,
    /// In words: "the finger was lifted (confirmed: 28.7 mm above the stem)", "the finger was
    /// lifted but not confirmed: joint l_arm_joint3 did not answer", "the finger could not be
    /// lifted: …".
    pub message: String,
}

impl StopReport {
    /// The stop at `cycle` (score time `time_s`) for `reason`, about `joint`, with `finger`.
    pub fn new(
        cycle: usize,
        time_s: f64,
        reason: &StopReason,
        joint: Option<String>,
        finger: &FingerState,
    ) -> StopReport {
        let (state, height_mm, not_answering) = match finger {
            FingerState::LiftedConfirmed { height_mm } => {
                ("lifted_confirmed", Some(*height_mm), Vec::new())
            }
            FingerState::LiftedNotConfirmed { joints, .. } => {
                ("lifted_not_confirmed", None, joints.clone())
            }
            // A reading that may be late is no height of the finger.
            FingerState::LiftedMeasuredLate { .. } => ("lifted_not_confirmed", None, Vec::new()),
            FingerState::NotLifted { height_mm, .. } => ("not_lifted", *height_mm, Vec::new()),
        };
        StopReport {
            reason: reason.to_string(),
            joint,
            time_s,
            cycle,
            finger: FingerReport {
                state: state.into(),
                height_mm,
                not_answering,
                message: finger.to_string(),
            },
        }
    }
}

/// A note let go early (see [`crate::plan::trajectory::Adjustment`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AdjustedNote {
    pub index: usize,
    pub line: usize,
    pub col: usize,
    pub earlier_ms: f64,
}

/// The sound's analysis, kept for the plots.
#[derive(Debug, Clone, Default)]
pub struct Heard {
    /// Score time of each estimate, s.
    pub track: Vec<PitchEstimate>,
    /// The detector's settings the track was made with (none without audio): what the
    /// score-informed search of each note uses too.
    pub settings: Option<DetectorSettings>,
    /// Audio from a microphone, through the front end (its DC, its room's mains hum and its
    /// level put right): what was listened to. `None`: the run's own audio was (a simulator's
    /// or a hardware plugin's sound, which has none of a room's faults).
    pub conditioned: Option<servoscore_listen::front_end::Conditioned>,
}

impl Heard {
    /// The samples that were listened to: the conditioned ones, or the run's own.
    pub fn audio<'a>(&'a self, log: &'a RunLog) -> &'a [f32] {
        self.conditioned.as_ref().map_or(&log.audio, |c| &c.samples)
    }
}

/// How far around a note's planned pitch the score-informed search looks, cents: less than an
/// octave either way, so that it cannot land an octave off, and wide enough for an instrument
/// a few semitones out.
pub const NEAR_CENTS: f64 = 600.0;
/// Two pitches this close are the same note, cents.
const SAME_NOTE_CENTS: f64 = 50.0;
/// How much clearer (NSDF) the score-informed period must be than the free tracker's to be
/// taken instead of it: a genuinely periodic sound is as clear at its period as at twice it, so
/// a tie keeps the free (shortest) period, and a note played an octave wrong stays wrong.
const CLEARER_BY: f64 = 0.02;

/// The score-informed listener of [`judge_notes`]: the run's audio searched near each note's
/// planned pitch ([`servoscore_listen::PitchDetector::estimate_near`]), frame for frame with
/// the free track.
struct NearListener<'a> {
    detector: servoscore_listen::PitchDetector,
    audio: &'a [f32],
    rate_hz: f64,
    start_s: f64,
    frame: Vec<f32>,
}

impl<'a> NearListener<'a> {
    /// Listens to `audio` (at `rate_hz`; its sample 0 at score time `start_s`) as `settings`
    /// say; `None` where the settings make no detector.
    fn new(
        settings: DetectorSettings,
        audio: &'a [f32],
        rate_hz: f64,
        start_s: f64,
    ) -> Option<NearListener<'a>> {
        let detector = servoscore_listen::PitchDetector::new(settings).ok()?;
        Some(NearListener {
            frame: vec![0.0; detector.window()],
            detector,
            audio,
            rate_hz,
            start_s,
        })
    }

    /// The listener of a run's audio as `heard` analysed it.
    fn of_run(log: &'a RunLog, heard: &'a Heard) -> Option<NearListener<'a>> {
        NearListener::new(
            heard.settings.clone()?,
            heard.audio(log),
            log.audio_rate_hz?,
            log.start_s,
        )
    }

    /// The estimate within `cents` of `expected_hz` of the frame the free track's estimate at
    /// score time `time_s` describes.
    fn near(&mut self, time_s: f64, expected_hz: f64, cents: f64) -> servoscore_listen::Estimate {
        let centre = ((time_s - self.start_s) * self.rate_hz).round() as isize;
        let start = centre - self.detector.centre() as isize;
        for (i, x) in self.frame.iter_mut().enumerate() {
            let k = start + i as isize;
            *x = usize::try_from(k)
                .ok()
                .and_then(|k| self.audio.get(k))
                .copied()
                .unwrap_or(0.0);
        }
        // Each frame on its own: the streaming state belongs to the free track.
        self.detector.reset();
        self.detector.estimate_near(&self.frame, expected_hz, cents)
    }
}

/// The pitch of one frame, score-informed: the free tracker's, unless the search near the
/// planned pitch found a different period that is clearly clearer (an octave or a twelfth the
/// free tracker took, or the previous note ringing on in a room over the new one), or the free
/// tracker heard nothing. 0: unvoiced.
fn informed_hz(free: &PitchEstimate, near: &servoscore_listen::Estimate) -> f64 {
    match (free.hz > 0.0, near.voiced()) {
        (_, false) => free.hz,
        (false, true) => near.hz,
        (true, true) => {
            if cents(free.hz, near.hz).abs() >= SAME_NOTE_CENTS
                && near.confidence >= free.confidence + CLEARER_BY
            {
                near.hz
            } else {
                free.hz
            }
        }
    }
}

/// How far from a note's planned pitch (`target_hz`) its score-informed search looks, cents:
/// [`NEAR_CENTS`], or halfway to the previous note's planned pitch where that is closer, so
/// that the previous note ringing on is not taken for this one.
fn near_cents(target_hz: f64, previous_target_hz: Option<f64>) -> f64 {
    match previous_target_hz {
        Some(before) if cents(target_hz, before).abs() >= 2.0 * SAME_NOTE_CENTS => {
            (cents(target_hz, before).abs() / 2.0).clamp(2.0 * SAME_NOTE_CENTS, NEAR_CENTS)
        }
        _ => NEAR_CENTS,
    }
}

/// The pitch a note was held at: the median of the voiced `(time, hz)` of `heard` over its
/// held part, from [`SETTLE_S`] after its `onset` to [`RELEASE_GUARD_S`] before its `end`
/// (or, for a note too short for that, over all of it).
fn held_hz(heard: &[(f64, f64)], onset: f64, end: f64) -> Option<f64> {
    let voiced_between = |from: f64, to: f64| -> Vec<f64> {
        heard
            .iter()
            .filter(|&&(t, hz)| hz > 0.0 && t >= from && t <= to)
            .map(|&(_, hz)| hz)
            .collect()
    };
    let mut held = voiced_between(onset + SETTLE_S, end - RELEASE_GUARD_S);
    if held.is_empty() {
        held = voiced_between(onset, end);
    }
    median(&mut held)
}

/// A note of a score, where a recording of it should hold it: score times, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpectedNote {
    pub start_s: f64,
    pub end_s: f64,
    pub hz: f64,
}

/// What a recording of a score was heard to play, each note judged from the free `track` made
/// score-informed ([`informed_hz`]): the track itself (the estimates from a little before each
/// note starts, [`ONSET_SEARCH_S`], to its end decided with the search near its pitch; the
/// others as they were) and each note's held pitch ([`held_hz`]; `None`: not heard). `audio`
/// at `rate_hz` is what `track` was made of with `settings`; the score's time 0 is at
/// `score_at_s` in it. For `servoscore pitch --score`.
pub fn informed_recording(
    track: &[PitchEstimate],
    audio: &[f32],
    rate_hz: f64,
    settings: &DetectorSettings,
    notes: &[ExpectedNote],
    score_at_s: f64,
) -> (Vec<PitchEstimate>, Vec<Option<f64>>) {
    let mut informed = track.to_vec();
    let Some(mut listener) = NearListener::new(settings.clone(), audio, rate_hz, -score_at_s)
    else {
        return (informed, vec![None; notes.len()]);
    };
    let mut order: Vec<usize> = (0..notes.len()).collect();
    order.sort_by(|&a, &b| notes[a].start_s.total_cmp(&notes[b].start_s));
    // Each estimate belongs to the latest note whose search has begun, while that note lasts.
    let mut next = 0;
    let mut current: Option<usize> = None;
    let mut previous_target: Option<f64> = None;
    let mut current_cents = NEAR_CENTS;
    let mut heard: Vec<Vec<(f64, f64)>> = vec![Vec::new(); notes.len()];
    for estimate in &mut informed {
        let t = estimate.time_s - score_at_s;
        while next < order.len() && notes[order[next]].start_s - ONSET_SEARCH_S.0 <= t {
            let note = &notes[order[next]];
            previous_target = current.map(|i| notes[i].hz).or(previous_target);
            current_cents = near_cents(note.hz, previous_target);
            current = Some(order[next]);
            next += 1;
        }
        let Some(i) = current.filter(|&i| t <= notes[i].end_s) else {
            continue;
        };
        let near = listener.near(t, notes[i].hz, current_cents);
        let hz = informed_hz(estimate, &near);
        if hz != estimate.hz {
            estimate.confidence = near.confidence;
            estimate.hz = hz;
        }
        heard[i].push((t, hz));
    }
    let held = notes
        .iter()
        .zip(&heard)
        .map(|(note, heard)| held_hz(heard, note.start_s, note.end_s))
        .collect();
    (informed, held)
}

fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    })
}

/// The pitch track of the run's audio, in score time, listening over the range of the
/// `instrument` that played.
pub fn hear(log: &RunLog, instrument: &InstrumentInfo) -> Heard {
    let Some(rate) = log.audio_rate_hz else {
        return Heard::default();
    };
    let mut settings = DetectorSettings::for_instrument(rate, instrument.min_hz, instrument.max_hz);
    // A microphone's audio goes through the front end; the silence gate then sits above what
    // is left of the room.
    let conditioned = log
        .microphone
        .is_some()
        .then(|| servoscore_listen::front_end::condition_recording(&log.audio, rate));
    if let Some(c) = &conditioned {
        settings.min_rms = c.findings.min_rms(settings.min_rms);
    }
    let audio = conditioned
        .as_ref()
        .map_or(&log.audio[..], |c| &c.samples[..]);
    let mut track =
        servoscore_listen::pitch_track(audio, rate, PITCH_HOP_S, &settings).unwrap_or_default();
    for estimate in &mut track {
        estimate.time_s += log.start_s;
    }
    Heard {
        track,
        settings: Some(settings),
        conditioned,
    }
}

/// Analyses the run of `compiled`, whose audio gave `heard` ([`hear`]).
pub fn analyse(
    compiled: &Compiled,
    trajectory: &JointTrajectory,
    log: &RunLog,
    heard: &Heard,
    arm: &RobotModel,
    stem: &Stem,
    tool: &Vector3<f64>,
) -> Report {
    let notes = judge_notes(compiled, &trajectory.frames, log, heard);
    let error_norm_mm = error_norm(&trajectory.joints, log, arm, stem, tool);
    let summary = summarise(&notes);
    Report {
        notes,
        error_norm_mm,
        duration_s: log.commanded.len() as f64 / log.rate_hz,
        wall_s: log.wall_s,
        summary,
        max_jitter_ms: log.max_jitter_s * 1000.0,
        microphone: log.microphone.clone(),
        front_end: heard.conditioned.as_ref().map(|c| c.findings.clone()),
        audio_start_monotonic_ns: log.first_cycle_monotonic_ns,
        timing: log.lateness.summary().map(|jitter| Timing {
            jitter,
            priority: match &log.priority {
                Some(crate::run::realtime::Priority::RealTime { memory_locked }) => format!(
                    "real-time (SCHED_FIFO {}{})",
                    crate::run::realtime::CONTROL_PRIORITY,
                    if *memory_locked {
                        ", memory locked"
                    } else {
                        ""
                    }
                ),
                Some(crate::run::realtime::Priority::Normal { why }) => {
                    format!("normal scheduler: {why}")
                }
                None => "normal scheduler".into(),
            },
        }),
        adjustments: trajectory
            .adjustments
            .iter()
            .map(|a| AdjustedNote {
                index: a.note,
                line: a.line,
                col: a.col,
                earlier_ms: a.earlier_s * 1000.0,
            })
            .collect(),
        stop: None,
    }
}

/// Each note of `compiled`, played as `frames`, as heard in the run's audio.
fn judge_notes(
    compiled: &Compiled,
    frames: &[servoscore_score::keyframes::Keyframe],
    log: &RunLog,
    heard: &Heard,
) -> Vec<NoteReport> {
    let notes = &compiled.timeline.notes;
    // The pitch each note was played at (after transposition) and its release time.
    let mut target = vec![None; notes.len()];
    let mut release = vec![None; notes.len()];
    for k in frames {
        match k.action {
            Action::Press if target.get(k.note) == Some(&None) => target[k.note] = Some(k.hz),
            Action::Release => {
                if let Some(r) = release.get_mut(k.note) {
                    *r = Some(k.time_s);
                }
            }
            _ => {}
        }
    }
    // The level envelope, 1 ms hops, in score time.
    let (envelope, env_dt, threshold) = match log.audio_rate_hz {
        Some(rate) if !log.audio.is_empty() => {
            let hop = (rate / 1000.0).round().max(1.0) as usize;
            let envelope = audio::rms_envelope(heard.audio(log), hop);
            let mut sorted = envelope.clone();
            sorted.sort_by(f32::total_cmp);
            let loud = sorted[(sorted.len() * 95 / 100).min(sorted.len() - 1)];
            (envelope, hop as f64 / rate, (loud * 0.1).max(1e-4))
        }
        _ => (Vec::new(), 1.0, f32::INFINITY),
    };
    let env_time = |i: usize| log.start_s + (i as f64 + 0.5) * env_dt;
    let env_index = |t: f64| ((t - log.start_s) / env_dt).floor().max(0.0) as usize;
    // The level the room rule reads: the envelope's energy averaged over ROOM_LEVEL_S,
    // centred, in dB.
    let level = {
        let half = ((ROOM_LEVEL_S / env_dt / 2.0).round() as usize).max(1);
        let mut energy = Vec::with_capacity(envelope.len() + 1);
        energy.push(0.0f64);
        for &e in &envelope {
            energy.push(energy.last().unwrap_or(&0.0) + f64::from(e) * f64::from(e));
        }
        (0..envelope.len())
            .map(|k| {
                let (a, b) = (k.saturating_sub(half), (k + half + 1).min(envelope.len()));
                10.0 * ((energy[b] - energy[a]) / (b - a) as f64 + 1e-20).log10()
            })
            .collect::<Vec<f64>>()
    };
    let mut previous_held: Option<(f64, f64)> = None;
    let mut listener = NearListener::of_run(log, heard);
    let mut previous_target: Option<f64> = None;
    let mut previous_hz: Option<f64> = None;
    let mut reports = Vec::with_capacity(notes.len());
    for (i, note) in notes.iter().enumerate() {
        let target_hz = target[i].unwrap_or(note.hz);
        let onset = note.start_s;
        let end = release[i].unwrap_or(onset + note.duration_s * note.gate);
        let near_cents = near_cents(target_hz, previous_target);
        // What was heard from the onset search's start to the note's end, each frame
        // score-informed ([`informed_hz`]).
        let heard_here: Vec<(f64, f64)> = heard
            .track
            .iter()
            .filter(|e| e.time_s >= onset - ONSET_SEARCH_S.0 && e.time_s <= end)
            .map(|e| {
                let hz = match &mut listener {
                    Some(l) => informed_hz(e, &l.near(e.time_s, target_hz, near_cents)),
                    None => e.hz,
                };
                (e.time_s, hz)
            })
            .collect();
        let measured_hz = held_hz(&heard_here, onset, end);
        // A rise of the level near the onset: the note was struck after a silence.
        let from = env_index(onset - ONSET_SEARCH_S.0).max(1);
        let to = env_index((onset + ONSET_SEARCH_S.1).min(end)).min(envelope.len());
        let quiet_hops = ((MIN_SILENCE_S / env_dt).round() as usize).max(1);
        let rise = (from..to).find(|&k| {
            envelope[k] >= threshold
                && k >= quiet_hops
                && envelope[k - quiet_hops..k].iter().all(|&e| e < threshold)
        });
        let restruck = || {
            struck_again_in_a_room(
                &level,
                previous_held,
                release.get(i.wrapping_sub(1)).copied().flatten(),
                onset,
                end,
                env_index,
            )
        };
        let (separated, heard_onset) = match (rise, measured_hz, previous_hz) {
            (Some(k), _, _) => {
                // Interpolate the crossing within the hop.
                let (a, b) = (f64::from(envelope[k - 1]), f64::from(envelope[k]));
                let x = (f64::from(threshold) - a) / (b - a).max(1e-12);
                (true, Some(env_time(k - 1) + x * env_dt))
            }
            (None, _, _) if let Some(k) = restruck() => (true, Some(env_time(k))),
            (None, Some(now), Some(before)) if cents(now, before).abs() >= LEGATO_CHANGE_CENTS => {
                // Slurred: the note begins when the pitch crosses over to it.
                let middle = (now * before).sqrt();
                let upward = now > before;
                let crossing = heard_here
                    .iter()
                    .filter(|&&(t, hz)| hz > 0.0 && t <= onset + ONSET_SEARCH_S.1)
                    .find(|&&(_, hz)| (hz > middle) == upward)
                    .map(|&(t, _)| t);
                (true, crossing)
            }
            _ => (false, None),
        };
        if measured_hz.is_some() {
            previous_hz = measured_hz;
        }
        previous_held = Some((onset + SETTLE_S, end - RELEASE_GUARD_S));
        previous_target = Some(target_hz);
        reports.push(NoteReport {
            index: i + 1,
            line: note.line,
            col: note.col,
            target_hz,
            measured_hz,
            cents_error: measured_hz.map(|hz| cents(hz, target_hz)),
            onset_s: onset,
            onset_error_ms: heard_onset.map(|t| (t - onset) * 1000.0),
            separated,
        });
    }
    reports
}

/// Where a note whose sound never fell silent before it was struck again, as in a room: the
/// index into `level` (the smoothed envelope in dB; `index` maps score time to it) where the
/// level, having fallen at least [`ROOM_DIP_DB`] below the previous note's level just before
/// its release (`held`: its held part, score times) between that note's planned `release` and this note's settling,
/// rises back halfway (in dB) to that held level. `None` when the plan has no release before
/// the note (a slur) or the level does not dip so: the finger did not let go and press again.
fn struck_again_in_a_room(
    level: &[f64],
    held: Option<(f64, f64)>,
    release: Option<f64>,
    onset: f64,
    end: f64,
    index: impl Fn(f64) -> usize,
) -> Option<usize> {
    let (held, release) = (held?, release?);
    // The level just before the release: a room's reverberation builds up over a held note.
    let before_from = index((release - RELEASE_GUARD_S - ROOM_BEFORE_S).max(held.0));
    let mut before: Vec<f64> = level
        .get(before_from..index(held.1).min(level.len()))?
        .to_vec();
    let held_db = median(&mut before)?;
    // The low: from the release (less a little: the sound fades as the finger lifts) until the
    // press has settled.
    let from = index(release - RELEASE_GUARD_S);
    let to = index((onset + SETTLE_S).min(end)).min(level.len());
    let (low_at, low_db) = (from..to)
        .map(|k| (k, level[k]))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    if held_db - low_db < ROOM_DIP_DB {
        return None;
    }
    let halfway = (held_db + low_db) / 2.0;
    let until = index((onset + ONSET_SEARCH_S.1).min(end)).min(level.len());
    (low_at..until).find(|&k| level[k] >= halfway)
}

fn summarise(notes: &[NoteReport]) -> Summary {
    let abs_cents: Vec<f64> = notes
        .iter()
        .filter_map(|n| n.cents_error.map(f64::abs))
        .collect();
    let abs_onsets: Vec<f64> = notes
        .iter()
        .filter_map(|n| n.onset_error_ms.map(f64::abs))
        .collect();
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let max = |v: &[f64]| v.iter().copied().reduce(f64::max);
    Summary {
        notes: notes.len(),
        heard: abs_cents.len(),
        separated: notes.iter().filter(|n| n.separated).count(),
        in_tune: abs_cents.iter().filter(|c| **c <= IN_TUNE_CENTS).count(),
        mean_abs_cents: mean(&abs_cents),
        max_abs_cents: max(&abs_cents),
        mean_abs_onset_ms: mean(&abs_onsets),
        max_abs_onset_ms: max(&abs_onsets),
    }
}

/// The report as pretty JSON.
pub fn to_json(report: &Report) -> String {
    serde_json::to_string_pretty(report).expect("a report is plain data") + "\n"
}

/// The summary table `servoscore play` prints.
pub fn to_table(report: &Report) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let opt =
        |v: Option<f64>, digits: usize| v.map_or("—".to_string(), |v| format!("{v:+.digits$}"));
    let _ = writeln!(
        out,
        "{:>4} {:>5} {:>9} {:>9} {:>7} {:>9} {:>9}",
        "note", "line", "target Hz", "heard Hz", "cents", "onset ms", "separated"
    );
    for n in &report.notes {
        let _ = writeln!(
            out,
            "{:>4} {:>5} {:>9.2} {:>9} {:>7} {:>9} {:>9}",
            n.index,
            n.line,
            n.target_hz,
            n.measured_hz
                .map_or("—".to_string(), |hz| format!("{hz:.2}")),
            opt(n.cents_error, 1),
            opt(n.onset_error_ms, 1),
            if n.separated { "yes" } else { "no" }
        );
    }
    let s = &report.summary;
    let plain = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.1}"));
    let _ = writeln!(
        out,
        "\n{} notes: {} heard, {} separated, {} in tune (within {IN_TUNE_CENTS} cents)",
        s.notes, s.heard, s.separated, s.in_tune
    );
    let _ = writeln!(
        out,
        "pitch error: mean |{}| cents, max |{}|; onset error: mean |{}| ms, max |{}|",
        plain(s.mean_abs_cents),
        plain(s.max_abs_cents),
        plain(s.mean_abs_onset_ms),
        plain(s.max_abs_onset_ms)
    );
    if !report.adjustments.is_empty() {
        let _ = writeln!(
            out,
            "{} note(s) let go early so that the arm reaches the next in time (see adjustments in report.json)",
            report.adjustments.len()
        );
    }
    let _ = writeln!(
        out,
        "error norm sqrt(∫(planned − measured)² dt): y {:.2} mm·s^½, z {:.2} mm·s^½ (the piece alone, t ≥ 0: y {:.2}, z {:.2})",
        report.error_norm_mm.y,
        report.error_norm_mm.z,
        report.error_norm_mm.piece_y,
        report.error_norm_mm.piece_z
    );
    let _ = writeln!(
        out,
        "{:.1} s performed in {:.2} s wall ({:.0}× real time)",
        report.duration_s,
        report.wall_s,
        report.duration_s / report.wall_s.max(1e-9)
    );
    if let Some(f) = &report.front_end {
        let _ = writeln!(out, "microphone {}", f.summary());
        if let Some(warning) = f.clipping_warning() {
            let _ = writeln!(out, "warning: the microphone: {warning}");
        }
    }
    if let Some(t) = &report.timing {
        let _ = writeln!(
            out,
            "control loop: {} cycles started late by p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; {} missed period(s); {}",
            t.jitter.cycles,
            t.jitter.p50_ms,
            t.jitter.p99_ms,
            t.jitter.max_ms,
            t.jitter.missed_periods,
            t.priority
        );
    }
    out
}

/// The fingertip in stem coordinates, (planned, measured), one pair per control cycle
/// (`planned`: the trajectory's joints, one row per cycle; the goals sent run early when they
/// are advanced, the plan is where the finger should be).
pub fn fingertip_path(
    planned: &[Vec<f64>],
    log: &RunLog,
    arm: &RobotModel,
    stem: &Stem,
    tool: &Vector3<f64>,
) -> Vec<(StemPoint, StemPoint)> {
    planned
        .iter()
        .zip(&log.measured)
        .map(|(planned, measured)| {
            (
                stem.coordinates(&arm.tool_position(planned, tool)),
                stem.coordinates(&arm.tool_position(measured, tool)),
            )
        })
        .collect()
}

/// The run log as CSV: per control cycle the time, the commanded (sent) and measured joint
/// angles, and the fingertip's planned and measured position in stem coordinates.
pub fn run_log_csv(log: &RunLog, arm: &RobotModel, path: &[(StemPoint, StemPoint)]) -> String {
    use std::fmt::Write;
    let mut out = String::from("cycle,time_s,measured_at_s");
    for which in ["command", "measured"] {
        for joint in &arm.joints {
            let _ = write!(out, ",{which}_{}_rad", joint.name);
        }
    }
    out.push_str(",y_planned_mm,y_measured_mm,z_planned_mm,z_measured_mm\n");
    let cycles = log.commanded.iter().zip(&log.measured).zip(path);
    for (cycle, ((commanded, measured), (c, m))) in cycles.enumerate() {
        let t = log.time_of(cycle);
        let _ = write!(out, "{cycle},{t:.4},{:.4}", t + 1.0 / log.rate_hz);
        for q in commanded.iter().chain(measured) {
            let _ = write!(out, ",{q:.6}");
        }
        let _ = writeln!(
            out,
            ",{:.4},{:.4},{:.4},{:.4}",
            c.position_mm, m.position_mm, c.height_mm, m.height_mm
        );
    }
    out
}

/// The study's error norm of the fingertip path, sqrt(∫(planned − measured)² dt), along the
/// stem (y) and along its normal (z), in mm·s^½, from the joint angles through forward
/// kinematics. The reference is the plan (`planned`, one row per cycle as the log has them),
/// not the goals sent: those run early when the goals are advanced. Over the whole run (the
/// 1.5 s lead-in included, as the study measured) and over the piece alone (t ≥ 0).
pub fn error_norm(
    planned: &[Vec<f64>],
    log: &RunLog,
    arm: &RobotModel,
    stem: &Stem,
    tool: &nalgebra::Vector3<f64>,
) -> ErrorNorm {
    let dt = 1.0 / log.rate_hz;
    let (mut y, mut z, mut piece_y, mut piece_z) = (0.0, 0.0, 0.0, 0.0);
    for (k, (planned, measured)) in planned.iter().zip(&log.measured).enumerate() {
        let c = stem.coordinates(&arm.tool_position(planned, tool));
        let m = stem.coordinates(&arm.tool_position(measured, tool));
        let (dy, dz) = (
            (c.position_mm - m.position_mm).powi(2) * dt,
            (c.height_mm - m.height_mm).powi(2) * dt,
        );
        y += dy;
        z += dz;
        if log.time_of(k) >= 0.0 {
            piece_y += dy;
            piece_z += dz;
        }
    }
    ErrorNorm {
        y: y.sqrt(),
        z: z.sqrt(),
        piece_y: piece_y.sqrt(),
        piece_z: piece_z.sqrt(),
    }
}

/// Why the outputs could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("cannot write {path}: {reason}")]
    Write { path: PathBuf, reason: String },
}

/// What [`write_outputs`] writes from: a run and what it was judged against.
#[derive(Debug, Clone, Copy)]
pub struct Outputs<'a> {
    pub report: &'a Report,
    pub log: &'a RunLog,
    pub heard: &'a Heard,
    pub trajectory: &'a JointTrajectory,
    /// The score's notes (the pitch plot's targets).
    pub notes: &'a [servoscore_score::eval::Note],
    pub stem: &'a Stem,
    pub arm: &'a RobotModel,
    /// The tool point in the last link's frame, m.
    pub tool: &'a Vector3<f64>,
}

/// Writes the report, the audio, the run log and the plots into `dir` (created if needed).
/// Every file is written atomically. Returns the paths written.
pub fn write_outputs(
    dir: &Path,
    title: &str,
    performed: &Outputs<'_>,
) -> Result<Vec<PathBuf>, OutputError> {
    let (arm, tool) = (performed.arm, performed.tool);
    let fail = |path: &Path, reason: String| OutputError::Write {
        path: path.to_path_buf(),
        reason,
    };
    std::fs::create_dir_all(dir).map_err(|e| fail(dir, e.to_string()))?;
    let mut written = Vec::new();
    let log = performed.log;
    let path = dir.join("report.json");
    crate::files::write_atomic(&path, to_json(performed.report).as_bytes())
        .map_err(|e| fail(&path, e.to_string()))?;
    written.push(path);
    if let Some(rate) = log.audio_rate_hz {
        let path = dir.join("performance.wav");
        audio::write_wav(&path, &log.audio, rate.round() as u32)
            .map_err(|e| fail(&path, e.to_string()))?;
        written.push(path);
    }
    let fingertip = fingertip_path(&performed.trajectory.joints, log, arm, performed.stem, tool);
    let path = dir.join("run-log.csv");
    crate::files::write_atomic(&path, run_log_csv(log, arm, &fingertip).as_bytes())
        .map_err(|e| fail(&path, e.to_string()))?;
    written.push(path);
    // The fingertip, planned against measured (the study's Fig. 12/13).
    let times: Vec<f64> = (0..log.commanded.len()).map(|k| log.time_of(k)).collect();
    let column =
        |f: fn(&(StemPoint, StemPoint)) -> f64| fingertip.iter().map(f).collect::<Vec<_>>();
    let y_planned = column(|(c, _)| c.position_mm);
    let y_measured = column(|(_, m)| m.position_mm);
    let z_planned = column(|(c, _)| c.height_mm);
    let z_measured = column(|(_, m)| m.height_mm);
    let path = dir.join("fingertip.svg");
    let series = |label, values| Series {
        label,
        times_s: &times,
        values,
    };
    plots::fingertip_svg(
        &path,
        &format!("{title}: fingertip, planned against measured"),
        [
            series("planned", &y_planned),
            series("measured", &y_measured),
        ],
        [
            series("planned", &z_planned),
            series("measured", &z_measured),
        ],
    )
    .map_err(|e| fail(&path, e.to_string()))?;
    written.push(path);
    // The pitch heard over the notes asked for.
    let heard = performed.heard;
    let track_times: Vec<f64> = heard.track.iter().map(|e| e.time_s).collect();
    let track_hz: Vec<f64> = heard.track.iter().map(|e| e.hz).collect();
    let targets: Vec<TargetNote> = performed
        .report
        .notes
        .iter()
        .zip(performed.notes)
        .map(|(r, n)| TargetNote {
            start_s: n.start_s,
            end_s: n.start_s + n.duration_s * n.gate,
            hz: r.target_hz,
        })
        .collect();
    let path = dir.join("pitch.svg");
    plots::pitch_svg(
        &path,
        &format!("{title}: pitch heard over the notes"),
        &track_times,
        &track_hz,
        &targets,
    )
    .map_err(|e| fail(&path, e.to_string()))?;
    written.push(path);
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn free(hz: f64, confidence: f64) -> PitchEstimate {
        PitchEstimate {
            time_s: 0.0,
            hz,
            confidence,
        }
    }

    fn near(hz: f64, confidence: f64) -> servoscore_listen::Estimate {
        servoscore_listen::Estimate {
            hz,
            confidence,
            candidate_hz: hz,
        }
    }

    #[test]
    fn the_score_informed_pitch_takes_the_clearer_period_and_keeps_a_tie_free() {
        // The free tracker an octave up, less clear than the period near the plan: the plan's.
        assert_eq!(informed_hz(&free(760.0, 0.80), &near(380.0, 0.95)), 380.0);
        // As clear (a note really played an octave up is as periodic at twice its period):
        // the free tracker's, so that a wrong note stays wrong.
        assert_eq!(informed_hz(&free(760.0, 0.95), &near(380.0, 0.96)), 760.0);
        // The same note either way; nothing near the plan; nothing free.
        assert_eq!(informed_hz(&free(381.0, 0.9), &near(380.0, 0.99)), 381.0);
        assert_eq!(informed_hz(&free(500.0, 0.9), &near(0.0, 0.3)), 500.0);
        assert_eq!(informed_hz(&free(0.0, 0.2), &near(380.0, 0.9)), 380.0);
    }
}
