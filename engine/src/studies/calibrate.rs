//! The scale search: finding, by listening, where on the instrument each pitch is.
//!
//! The study's robot calibrated its otamatone this way: press where the current map says a
//! pitch is, listen, and move the press point with a PID loop on the pitch error until the note
//! is right. [`calibrate`] does that for every target pitch (by default the instrument's whole
//! chromatic range), on the rig's own hardware, through the same [`executor::Session`] that
//! plays scores, so what it measures includes everything between the command and the sound:
//! the arm's sag under gravity and under the press, the servos' resolution and the instrument's
//! own stem law.
//!
//! ## One target
//! 1. Lift, travel over the map's position for the target, press (the depth the instrument asks
//!    for at the default velocity), wait [`SearchSettings::settle_s`].
//! 2. Listen for [`SearchSettings::listen_s`]: the pitch detector's estimates over that time,
//!    their median (the measured pitch) and standard deviation (its spread, in cents).
//! 3. The error e = 1200·log2(target / measured) cents drives a PID in *positional* form on the
//!    commanded press position: x = x₀ + s·(Kp·e + Ki·Σe + Kd·Δe), where s is the current map's
//!    local slope (mm per cent) at the target, so the gains are dimensionless and the same for
//!    every note whatever its spacing on the stem. The finger slides there, still pressed, and
//!    settles; back to 2.
//! 4. The target is found when the error is within [`SearchSettings::tolerance_cents`] on
//!    [`SearchSettings::confirm`] listens in a row without moving ("and stays there").
//!
//! The gains (Kp = 0.1, Ki = 0.8, Kd = 0) come from the loop's own dynamics: the instrument is a
//! static map from position to pitch, so with a correct slope the positional PI gives
//! eₖ₊₁ = (1 − Kp − Ki)·eₖ + Kp·eₖ₋₁, whose roots (0.37, −0.27) settle the error by about 10× in
//! two steps, and stay stable for a slope wrong by −50 % … +50 % (roots up to 0.63 and −0.6). The
//! integral does the work; the small proportional part damps it. The study's gains
//! (Kp = 5.0e-4, Ki = 1.0e-3, Kd = 1.0e-3) acted on the error in Hz and its own position units,
//! which do not carry over.
//!
//! A target that cannot be found is reported by name with the reason, and the search goes on
//! with the next: a pitch outside what the stem gives (the search pushes against an end of the
//! stem), no sound (the press does not reach the ribbon, or the rig hears nothing), a position
//! out of the arm's reach, or no convergence in [`SearchSettings::max_steps`] corrections.
//!
//! ## The map, and its check
//! The found points (measured pitch, commanded position) become the [`PitchMap`] (monotone
//! piecewise cubic in log-frequency, exact at the points). Each target is then played again as a
//! score plays it, pressed from above at the fitted map's position for the target pitch, and its
//! error is the point's residual. The calibration ([`CalibrationRun::calibration`]) records the
//! rig, the date, the search's and the detector's settings, what could not be reached, and for
//! each point the target, the spread, the residual, the joint angles and the time taken. Nothing
//! is written here: the caller writes the file (atomically), so an interrupted search leaves the
//! previous file as it was.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use nalgebra::Vector3;
use servoscore_plugin_sdk::pitch::{cents, hz_to_midi, midi_to_hz, note_name};
use servoscore_plugin_sdk::{
    Articulation, Calibration, CalibrationPoint, Gains, InstrumentInfo, Measurement, NoteRequest,
    PitchMap, PitchMapError, PointRecord,
};

use crate::plan::stem::Stem;
use crate::plan::stem::StemPoint;
use crate::plan::trajectory::min_jerk;
use crate::rig::setup::{RigSetup, SetupError};
use crate::rig::{Rig, RigError};
use crate::robot::{IkOptions, RobotModel};
use crate::run::executor::{ExecError, RunLog, Session, StopReason};
use servoscore_listen::front_end::{FrontEnd, RoomNoise, measure_room};
use servoscore_listen::{DetectorSettings, PitchDetector};

/// How long the search listens to the room before its first press, hovering over the stem
/// (the instrument silent), s: long enough for the front end to find the mains hum
/// ([`servoscore_listen::front_end::MIN_QUIET_S`]) with a margin.
pub const ROOM_LISTEN_S: f64 = 1.0;

/// How the search moves, listens and decides.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchSettings {
    /// A target is found when its error stays within ± this, cents.
    pub tolerance_cents: f64,
    /// The PID's gains, dimensionless (the error in cents times the map's mm per cent).
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Corrections per target before it counts as not found.
    pub max_steps: usize,
    /// Listens in a row within the tolerance, without moving, that make a target found.
    pub confirm: usize,
    /// How long the finger rests after a press or a correction before listening, s.
    pub settle_s: f64,
    /// How long each listen lasts, s.
    pub listen_s: f64,
    /// How long a press or a lift takes, s.
    pub press_s: f64,
    /// How long a correction's slide takes, s.
    pub slide_s: f64,
    /// How fast the lifted finger travels between targets, mm/s.
    pub travel_mm_per_s: f64,
    /// The fraction of a listen's estimates that must be voiced for it to count as sounding.
    pub min_voiced: f64,
}

impl Default for SearchSettings {
    fn default() -> SearchSettings {
        SearchSettings {
            tolerance_cents: 3.0,
            kp: 0.1,
            ki: 0.8,
            kd: 0.0,
            max_steps: 16,
            confirm: 2,
            settle_s: 0.25,
            listen_s: 0.1,
            press_s: 0.08,
            slide_s: 0.06,
            travel_mm_per_s: 150.0,
            min_voiced: 0.8,
        }
    }
}

impl SearchSettings {
    /// The settings as name → value, for the calibration file.
    pub fn describe(&self) -> std::collections::BTreeMap<String, f64> {
        [
            ("tolerance_cents", self.tolerance_cents),
            ("kp", self.kp),
            ("ki", self.ki),
            ("kd", self.kd),
            ("max_steps", self.max_steps as f64),
            ("confirm", self.confirm as f64),
            ("settle_s", self.settle_s),
            ("listen_s", self.listen_s),
            ("press_s", self.press_s),
            ("slide_s", self.slide_s),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }
}

/// A pitch to find.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// Its name, e.g. `C4`.
    pub name: String,
    pub hz: f64,
}

impl Target {
    /// The equal-tempered note `midi` at tuning `a4_hz`.
    pub fn note(midi: i32, a4_hz: f64) -> Target {
        Target {
            name: note_name(f64::from(midi)),
            hz: midi_to_hz(f64::from(midi), a4_hz),
        }
    }
}

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({:.2} Hz)", self.name, self.hz)
    }
}

/// Every semitone from `low` to `high` (MIDI numbers, inclusive, either order).
pub fn chromatic(low: i32, high: i32, a4_hz: f64) -> Vec<Target> {
    (low.min(high)..=low.max(high))
        .map(|m| Target::note(m, a4_hz))
        .collect()
}

/// The instrument's whole chromatic range: every semitone between its lowest and highest
/// pitch (with a hundredth of a cent to spare at each end).
pub fn instrument_range(info: &InstrumentInfo, a4_hz: f64) -> Vec<Target> {
    let low = (hz_to_midi(info.min_hz, a4_hz) - 1e-4).ceil() as i32;
    let high = (hz_to_midi(info.max_hz, a4_hz) + 1e-4).floor() as i32;
    if high < low {
        return Vec::new();
    }
    chromatic(low, high, a4_hz)
}

/// What [`calibrate`] is asked to do.
#[derive(Debug, Clone, Default)]
pub struct CalibrateOptions<'a> {
    /// The pitches to find; empty: the instrument's whole range ([`instrument_range`]).
    pub targets: Vec<Target>,
    /// The calibration to start from (overriding the rig's); its map gives the first guesses.
    pub calibration: Option<&'a Path>,
    /// Gains overriding the rig's controller-tuning plugin.
    pub gains: Option<Gains>,
    /// Overrides the simulator's seed.
    pub seed: Option<u64>,
    pub search: SearchSettings,
    /// Set (by Ctrl-C) to stop safely; nothing is returned but the error.
    pub interrupt: Option<&'a AtomicBool>,
}

/// A target found: pressing at `position_mm` sounds it.
#[derive(Debug, Clone, PartialEq)]
pub struct Found {
    pub target: Target,
    /// The commanded press position, mm.
    pub position_mm: f64,
    /// The measured pitch there (median of the last listen), Hz.
    pub measured_hz: f64,
    /// Its error against the target, cents.
    pub cents_error: f64,
    /// The standard deviation of the last listen's estimates, cents.
    pub spread_cents: f64,
    /// The joint angles measured during the last listen (mean), rad.
    pub joints_rad: Vec<f64>,
    /// Corrections made.
    pub steps: usize,
    /// From the lift toward it to its confirmation, s.
    pub search_s: f64,
}

/// A target not found, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Missed {
    pub target: Target,
    pub reason: String,
}

impl std::fmt::Display for Missed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.target, self.reason)
    }
}

/// A found target played again at the fitted map's position.
#[derive(Debug, Clone, PartialEq)]
pub struct Checked {
    pub target: Target,
    pub position_mm: f64,
    /// What was heard, Hz; `None` when nothing sounded.
    pub measured_hz: Option<f64>,
    /// Its error against the target, cents (`None` when nothing sounded).
    pub residual_cents: Option<f64>,
}

/// What the search did, as it goes (for a progress bar).
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// The search starts: `total` targets.
    Searching { total: usize },
    /// Target `index` (0-based) is done.
    Searched {
        index: usize,
        outcome: Result<&'a Found, &'a Missed>,
    },
    /// The check of the fitted map starts: `total` targets.
    Checking { total: usize },
    /// Target `index` of the check is done.
    Checked { index: usize, checked: &'a Checked },
}

/// Everything a calibration produced.
#[derive(Debug, Clone)]
pub struct CalibrationRun {
    pub found: Vec<Found>,
    pub missed: Vec<Missed>,
    /// The check of the fitted map, one per found target.
    pub checked: Vec<Checked>,
    /// The fitted calibration, with its measurement records, ready to write.
    pub calibration: Calibration,
    /// Everything commanded and measured (with the audio).
    pub log: RunLog,
}

impl CalibrationRun {
    /// The largest |residual| of the check, cents (`None` if a checked target was silent).
    pub fn worst_residual_cents(&self) -> Option<f64> {
        self.checked
            .iter()
            .map(|c| c.residual_cents.map(f64::abs))
            .try_fold(0.0f64, |worst, r| r.map(|r| worst.max(r)))
    }
}

/// Why a calibration could not be made.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error("{}", .0.render())]
    Rig(RigError),
    #[error("{0}")]
    Setup(#[from] SetupError),
    #[error("{0}")]
    Stem(#[from] crate::plan::stem::StemError),
    #[error(
        "the rig's hardware has no audio input and the rig no [audio] microphone: the scale search listens to the instrument; add an [audio] table naming the input (docs/microphone.md), or use a rig whose hardware plugin records sound"
    )]
    NoAudio,
    #[error(
        "no pitch to calibrate: the targets are outside the instrument's range ({min_hz:.1}–{max_hz:.1} Hz)"
    )]
    NoTargets { min_hz: f64, max_hz: f64 },
    #[error("the pitch detector cannot run: {0}")]
    Detector(String),
    #[error(
        "only {found} pitch(es) found, a calibration needs at least 2; not found:\n  {}",
        missed.iter().map(ToString::to_string).collect::<Vec<_>>().join("\n  ")
    )]
    TooFewFound { found: usize, missed: Vec<Missed> },
    #[error(
        "the found points do not make a monotone map ({0}); the instrument moved or its sound is unsteady: check it and run again"
    )]
    NotMonotone(PitchMapError),
    #[error("{0}; no calibration was written")]
    Stopped(ExecError),
}

/// How many times, and how far each, a search whose first press is silent moves toward the
/// middle of the stem before it reports "no sound", mm.
const MAX_SILENT_PROBES: usize = 3;
const SILENT_PROBE_MM: f64 = 2.0;

/// Why one motion did not finish.
enum Halt {
    /// The run must stop (interrupt, hardware fault): safe stop.
    Stop(StopReason),
    /// The fingertip cannot get there; this target is missed, the run goes on.
    Unreachable { miss_mm: f64 },
}

impl From<StopReason> for Halt {
    fn from(reason: StopReason) -> Halt {
        Halt::Stop(reason)
    }
}

/// What one listen heard.
#[derive(Debug, Clone, PartialEq)]
struct Listened {
    /// Median pitch of the voiced estimates, Hz; `None` when too few were voiced.
    hz: Option<f64>,
    spread_cents: f64,
    /// Mean measured joint angles over the listen.
    joints: Vec<f64>,
}

/// The finger on the rig: moves in stem coordinates through IK, one control cycle at a time.
struct Finger<'a, 'h, 's> {
    session: Session<'h, 's>,
    arm: &'a RobotModel,
    stem: &'a Stem,
    tool: &'a Vector3<f64>,
    rate_hz: f64,
    /// The last commanded joint angles (before snapping) and fingertip point.
    q: Vec<f64>,
    at: StemPoint,
    detector: PitchDetector,
    /// The room as heard before the search, and the audio sample it was heard from.
    room: Option<(RoomNoise, usize)>,
    /// The servos' step sizes, rad, and the weight of a fingertip error (see
    /// [`RobotModel::snap_to_steps`]): a still finger stands on the step grid, as in a score.
    steps: &'a [f64],
    metric: nalgebra::Matrix3<f64>,
}

impl Finger<'_, '_, '_> {
    fn cycles(&self, seconds: f64) -> usize {
        (seconds * self.rate_hz).ceil().max(1.0) as usize
    }

    /// From the rest pose to hovering over `to`, in joint space over `seconds`.
    fn lead_in(&mut self, to: StemPoint, seconds: f64) -> Result<(), Halt> {
        let goal = self.solve(to, &self.arm.init_pose.clone())?;
        let start = self.q.clone();
        let n = self.cycles(seconds);
        for k in 1..=n {
            let x = min_jerk(k as f64 / n as f64);
            let q: Vec<f64> = start
                .iter()
                .zip(&goal)
                .map(|(a, b)| a + (b - a) * x)
                .collect();
            self.session.step(&q)?;
            self.q = q;
        }
        self.at = to;
        Ok(())
    }

    fn solve(&self, point: StemPoint, from: &[f64]) -> Result<Vec<f64>, Halt> {
        let solution = self.arm.ik(
            &self.stem.target(point.position_mm, point.height_mm),
            self.tool,
            from,
            &self.arm.init_pose,
            &IkOptions::default(),
        );
        if !solution.reached() {
            return Err(Halt::Unreachable {
                miss_mm: solution.error_m * 1000.0,
            });
        }
        Ok(solution.q)
    }

    /// A minimum-jerk move of the fingertip to `to` (stem coordinates) over `seconds`.
    fn glide(&mut self, to: StemPoint, seconds: f64) -> Result<(), Halt> {
        let from = self.at;
        let n = self.cycles(seconds);
        for k in 1..=n {
            let x = min_jerk(k as f64 / n as f64);
            let point = StemPoint {
                position_mm: from.position_mm + (to.position_mm - from.position_mm) * x,
                height_mm: from.height_mm + (to.height_mm - from.height_mm) * x,
            };
            let q = self.solve(point, &self.q)?;
            self.session.step(&q)?;
            self.q = q;
            self.at = point;
        }
        Ok(())
    }

    /// Stands still for `seconds` as a held note does: IK each cycle (the arm relaxes toward its
    /// posture, see [`IkOptions::posture_steps_on_target`]) and the goals on the servos' step
    /// grid.
    fn hold(&mut self, seconds: f64) -> Result<(), Halt> {
        for _ in 0..self.cycles(seconds) {
            self.q = self.solve(self.at, &self.q)?;
            let q = self
                .arm
                .snap_to_steps(&self.q, self.tool, self.steps, &self.metric);
            self.session.step(&q)?;
        }
        Ok(())
    }

    /// Holds still for `seconds`: the control cycles and the audio samples of the hold (the
    /// audio clamped to what has come in).
    fn hold_and_record(&mut self, seconds: f64) -> Result<(usize, std::ops::Range<usize>), Halt> {
        let cycles_from = self.session.log().measured.len();
        self.hold(seconds)?;
        // The window is the hold's time on the run's audio time line (sample 0 at the first
        // cycle). Its end may still be on its way, a microphone's latency behind the loop:
        // hold on until it is in (a second at most; the hardware's own audio is in already).
        let rate = self.audio_rate();
        let sample_at = |cycle: usize| (cycle as f64 / self.rate_hz * rate).floor() as usize;
        let (audio_from, audio_to) = (
            sample_at(cycles_from),
            sample_at(self.session.log().measured.len()),
        );
        let mut waited = 0;
        while self.session.log().audio.len() < audio_to && waited < self.cycles(1.0) {
            self.hold(0.0)?;
            waited += 1;
        }
        let have = self.session.log().audio.len();
        Ok((cycles_from, audio_from.min(have)..audio_to.min(have)))
    }

    fn audio_rate(&self) -> f64 {
        self.session.log().audio_rate_hz.unwrap_or(44_100.0)
    }

    /// Holds still, the instrument silent, for `seconds`, and measures the room on what was
    /// heard (its DC offset, noise floor and mains hum) for the front end every later listen
    /// goes through.
    fn hear_the_room(&mut self, seconds: f64) -> Result<(), Halt> {
        let (_, audio) = self.hold_and_record(seconds)?;
        let room = measure_room(&self.session.log().audio[audio.clone()], self.audio_rate());
        self.room = Some((room, audio.start));
        Ok(())
    }

    /// Holds still for `seconds` and analyses what was heard, expecting about `expected_hz`:
    /// through the front end (the room's hum subtracted and its offset taken off) once the
    /// room has been heard.
    fn listen(
        &mut self,
        seconds: f64,
        expected_hz: f64,
        min_voiced: f64,
    ) -> Result<Listened, Halt> {
        let (cycles_from, audio) = self.hold_and_record(seconds)?;
        let rate = self.audio_rate();
        let audio_start = audio.start;
        let log = self.session.log();
        let measured = &log.measured[cycles_from..];
        let n = measured.len().max(1) as f64;
        let mut joints = vec![0.0; self.q.len()];
        for q in measured {
            for (sum, q) in joints.iter_mut().zip(q) {
                *sum += q / n;
            }
        }
        let mut audio = log.audio[audio].to_vec();
        if let Some((room, room_from)) = &self.room {
            let at = audio_start as i64 - *room_from as i64;
            FrontEnd::new(rate, room, at, false).process(&mut audio);
        }
        let window = self.detector.window();
        let hop = (window / 2).max(1);
        let mut voiced = Vec::new();
        let mut frames = 0usize;
        let mut start = 0;
        while start + window <= audio.len() {
            frames += 1;
            // ±700 cents (a fifth): wide enough for any first guess worth refining, and less
            // than an octave either way, so the detector cannot land on a neighbouring octave.
            let estimate =
                self.detector
                    .estimate_near(&audio[start..start + window], expected_hz, 700.0);
            if estimate.voiced() {
                voiced.push(estimate.hz);
            }
            start += hop;
        }
        if frames == 0 || (voiced.len() as f64) < min_voiced * frames as f64 {
            return Ok(Listened {
                hz: None,
                spread_cents: 0.0,
                joints,
            });
        }
        voiced.sort_by(f64::total_cmp);
        let median = voiced[voiced.len() / 2];
        let cents: Vec<f64> = voiced.iter().map(|&hz| cents(hz, median)).collect();
        let mean = cents.iter().sum::<f64>() / cents.len() as f64;
        let spread =
            (cents.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / cents.len() as f64).sqrt();
        Ok(Listened {
            hz: Some(median),
            spread_cents: spread,
            joints,
        })
    }

    /// Lifts to the hover height, travels over `position_mm` and presses `depth_mm` deep.
    fn press_at(
        &mut self,
        position_mm: f64,
        depth_mm: f64,
        search: &SearchSettings,
    ) -> Result<(), Halt> {
        let hover = self.stem.lift_mm;
        if self.at.height_mm < hover {
            let up = StemPoint {
                height_mm: hover,
                ..self.at
            };
            self.glide(up, search.press_s)?;
        }
        let distance = (position_mm - self.at.position_mm).abs();
        let travel = (distance / search.travel_mm_per_s).max(0.15);
        self.glide(
            StemPoint {
                position_mm,
                height_mm: hover,
            },
            travel,
        )?;
        self.glide(
            StemPoint {
                position_mm,
                height_mm: -depth_mm,
            },
            search.press_s,
        )?;
        Ok(())
    }
}

/// Runs the scale search on `rig` (see the [module documentation](self)), reporting as it goes
/// to `progress`. Returns the fitted calibration; writes nothing.
pub fn calibrate(
    rig: &Rig,
    options: &CalibrateOptions<'_>,
    progress: &mut dyn FnMut(Event<'_>),
) -> Result<CalibrationRun, CalibrateError> {
    let search = options.search;
    let instrument = rig
        .instrument(options.calibration)
        .map_err(CalibrateError::Rig)?;
    let info = instrument.describe();
    let start_map_source = info.calibration_source.clone();
    let a4_hz = servoscore_plugin_sdk::pitch::DEFAULT_A4_HZ;
    let targets = if options.targets.is_empty() {
        instrument_range(&info, a4_hz)
    } else {
        options.targets.clone()
    };
    if targets.is_empty() {
        return Err(CalibrateError::NoTargets {
            min_hz: info.min_hz,
            max_hz: info.max_hz,
        });
    }
    let mut setup = RigSetup::new(rig, options.gains.as_ref(), options.seed)?;
    let hardware_info = setup.hardware.describe();
    if !hardware_info.has_audio && setup.microphone.is_none() {
        return Err(CalibrateError::NoAudio);
    }
    let request = |hz: f64| NoteRequest {
        hz,
        midi: hz_to_midi(hz, a4_hz),
        velocity: servoscore_score::theory::DEFAULT_VELOCITY,
        articulation: Articulation::NORMAL,
    };
    // The press depth the instrument asks for (at the default velocity); the deepest is checked
    // for reach before anything moves.
    let depth_mm = targets
        .iter()
        .filter_map(|t| instrument.press_target(&request(t.hz)).ok())
        .map(|p| p.depth_mm)
        .fold(f64::NAN, f64::max);
    // No target the instrument can press: each is reported as such by the search; the reach
    // check then only asks for the surface.
    let depth_mm = if depth_mm.is_finite() { depth_mm } else { 0.0 };
    setup
        .stem
        .check_reach(&setup.arm, &setup.tool, depth_mm, 5.0)?;

    let detector = PitchDetector::new(DetectorSettings::for_instrument(
        44_100.0,
        info.min_hz,
        info.max_hz,
    ))
    .map_err(|e| CalibrateError::Detector(e.to_string()))?;
    let detector_settings = detector.settings().describe();
    let safety = setup.safety(options.interrupt);
    let (arm, stem, tool) = (&setup.arm, &setup.stem, &setup.tool);
    let mut session = Session::open(
        &mut *setup.hardware,
        Some(&setup.gains),
        setup.clock,
        safety,
        setup.rate_hz,
        0.0,
    )
    .map_err(CalibrateError::Stopped)?;
    session
        .listen(setup.microphone.as_ref())
        .map_err(CalibrateError::Stopped)?;
    let mut finger = Finger {
        session,
        arm,
        stem,
        tool,
        rate_hz: setup.rate_hz,
        q: arm.init_pose.clone(),
        at: StemPoint {
            position_mm: 0.0,
            height_mm: stem.lift_mm,
        },
        detector,
        room: None,
        steps: &setup.steps,
        metric: stem.snap_metric(),
    };

    // The first guesses: the starting map (clamped onto the stem).
    let map_slope = |hz: f64| -> f64 {
        // mm per cent from the starting map around hz (one cent either side, through the
        // instrument); outside the map, the slope at its nearest end.
        let clamp = hz.clamp(info.min_hz, info.max_hz);
        let lo = clamp * 2f64.powf(-1.0 / 1200.0);
        let hi = clamp * 2f64.powf(1.0 / 1200.0);
        match (
            guess_hz(&*instrument, lo, &request),
            guess_hz(&*instrument, hi, &request),
        ) {
            (Some(a), Some(b)) => (b - a) / 2.0,
            _ => 0.05,
        }
    };

    let mut found = Vec::new();
    let mut missed = Vec::new();
    let mut started_arm = false;
    progress(Event::Searching {
        total: targets.len(),
    });
    for (index, target) in targets.iter().enumerate() {
        let first = guess_hz(&*instrument, target.hz, &request).unwrap_or_else(|| {
            // Outside the starting map: begin at its nearest end.
            if target.hz < info.min_hz {
                guess_hz(&*instrument, info.min_hz, &request).unwrap_or(0.0)
            } else {
                guess_hz(&*instrument, info.max_hz, &request).unwrap_or(stem.length_mm)
            }
        });
        let first = first.clamp(0.0, stem.length_mm);
        if !started_arm {
            let hover = StemPoint {
                position_mm: first,
                height_mm: stem.lift_mm,
            };
            match finger
                .lead_in(hover, 1.5)
                .and_then(|()| finger.hear_the_room(ROOM_LISTEN_S))
            {
                Ok(()) => started_arm = true,
                Err(Halt::Stop(reason)) => {
                    return Err(CalibrateError::Stopped(
                        finger.session.stop(reason, &arm.init_pose),
                    ));
                }
                Err(Halt::Unreachable { miss_mm }) => {
                    missed.push(Missed {
                        target: target.clone(),
                        reason: format!(
                            "its first guess, {first:.1} mm along the stem, is out of the arm's reach ({miss_mm:.1} mm short)"
                        ),
                    });
                    progress(Event::Searched {
                        index,
                        outcome: Err(missed.last().expect("just pushed")),
                    });
                    continue;
                }
            }
        }
        let slope = map_slope(target.hz);
        let outcome = search_one(&mut finger, target, first, slope, depth_mm, &search);
        match outcome {
            Ok(Ok(f)) => {
                found.push(f);
                progress(Event::Searched {
                    index,
                    outcome: Ok(found.last().expect("just pushed")),
                });
            }
            Ok(Err(reason)) => {
                missed.push(Missed {
                    target: target.clone(),
                    reason,
                });
                progress(Event::Searched {
                    index,
                    outcome: Err(missed.last().expect("just pushed")),
                });
            }
            Err(reason) => {
                let q = finger.q.clone();
                return Err(CalibrateError::Stopped(finger.session.stop(reason, &q)));
            }
        }
    }

    if found.len() < 2 {
        let _ = lift_home(&mut finger, &search);
        finger.session.finish();
        return Err(CalibrateError::TooFewFound {
            found: found.len(),
            missed,
        });
    }
    let map = match fit(&found) {
        Ok(map) => map,
        Err(e) => {
            let _ = lift_home(&mut finger, &search);
            finger.session.finish();
            return Err(CalibrateError::NotMonotone(e));
        }
    };

    // The check: each found target pressed from above at the fitted position, as a score plays.
    let mut checked = Vec::with_capacity(found.len());
    progress(Event::Checking { total: found.len() });
    for (index, f) in found.iter().enumerate() {
        let position_mm = map.position_mm(f.target.hz).unwrap_or(f.position_mm);
        let heard = finger
            .press_at(position_mm, depth_mm, &search)
            .and_then(|()| finger.hold(search.settle_s))
            .and_then(|()| finger.listen(search.listen_s, f.target.hz, search.min_voiced));
        let heard = match heard {
            Ok(heard) => heard.hz,
            Err(Halt::Unreachable { .. }) => None,
            Err(Halt::Stop(reason)) => {
                let q = finger.q.clone();
                return Err(CalibrateError::Stopped(finger.session.stop(reason, &q)));
            }
        };
        checked.push(Checked {
            target: f.target.clone(),
            position_mm,
            measured_hz: heard,
            residual_cents: heard.map(|hz| cents(hz, f.target.hz)),
        });
        progress(Event::Checked {
            index,
            checked: checked.last().expect("just pushed"),
        });
    }
    if let Err(Halt::Stop(reason)) = lift_home(&mut finger, &search) {
        let q = finger.q.clone();
        return Err(CalibrateError::Stopped(finger.session.stop(reason, &q)));
    }
    let heard_room = finger.room.as_ref().map(|(room, _)| room.summary());
    let log = finger.session.finish();

    let mut calibration = Calibration::new(
        info.name.clone(),
        false,
        format!(
            "measured by `servoscore calibrate` (the scale search) on rig `{}`, starting from {}",
            rig.name, start_map_source
        ),
        map,
    );
    calibration.a4_hz = a4_hz;
    calibration.measurement = Some(Measurement {
        rig: rig.name.clone(),
        date: crate::files::utc_now(),
        search: search.describe(),
        room: heard_room,
        detector: detector_settings,
        unreached: missed.iter().map(ToString::to_string).collect(),
    });
    calibration.records = calibration
        .map
        .points()
        .iter()
        .map(|p| {
            let f = found.iter().position(|f| f.target.hz == p.hz)?;
            let (f, c) = (&found[f], &checked[f]);
            Some(PointRecord {
                measured_hz: Some(f.measured_hz),
                commanded_mm: Some(f.position_mm),
                spread_cents: Some(f.spread_cents),
                residual_cents: c.residual_cents,
                search_s: Some(f.search_s),
                steps: Some(f.steps as u32),
                joints_rad: f.joints_rad.clone(),
            })
        })
        .collect();
    Ok(CalibrationRun {
        found,
        missed,
        checked,
        calibration,
        log,
    })
}

/// The map: the monotone interpolant through the found points (measured pitch, commanded
/// position), read at each target's exact pitch (linearly in cents, by the end slope, for a
/// target a few cents beyond the measured ends), so that the notes a score asks for are the
/// map's points.
fn fit(found: &[Found]) -> Result<PitchMap, PitchMapError> {
    let measured = PitchMap::new(
        found
            .iter()
            .map(|f| CalibrationPoint {
                hz: f.measured_hz,
                position_mm: f.position_mm,
            })
            .collect(),
    )?;
    let at_target = |hz: f64| {
        measured.position_mm(hz).unwrap_or_else(|| {
            let end = if hz < measured.min_hz() {
                measured.min_hz()
            } else {
                measured.max_hz()
            };
            let end_mm = measured.position_mm(end).unwrap_or_default();
            end_mm + measured.mm_per_cent(end).unwrap_or_default() * cents(hz, end)
        })
    };
    PitchMap::new(
        found
            .iter()
            .map(|f| CalibrationPoint {
                hz: f.target.hz,
                position_mm: at_target(f.target.hz),
            })
            .collect(),
    )
}

/// The instrument's press position for `hz`, if it has one.
fn guess_hz(
    instrument: &dyn servoscore_plugin_sdk::Instrument,
    hz: f64,
    request: &dyn Fn(f64) -> NoteRequest,
) -> Option<f64> {
    instrument
        .press_target(&request(hz))
        .ok()
        .map(|p| p.position_mm)
}

/// Lifts the finger to the hover height where it is.
fn lift_home(finger: &mut Finger<'_, '_, '_>, search: &SearchSettings) -> Result<(), Halt> {
    let up = StemPoint {
        height_mm: finger.stem.lift_mm,
        ..finger.at
    };
    finger.glide(up, search.press_s)?;
    finger.hold(0.2)
}

/// The search for one target from `first` (mm): `Ok(Ok(found))`, `Ok(Err(why not))`, or
/// `Err(stop)` when the whole run must stop.
fn search_one(
    finger: &mut Finger<'_, '_, '_>,
    target: &Target,
    first: f64,
    slope_mm_per_cent: f64,
    depth_mm: f64,
    search: &SearchSettings,
) -> Result<Result<Found, String>, StopReason> {
    let started_cycle = finger.session.log().commanded.len();
    let elapsed = |finger: &Finger<'_, '_, '_>| {
        (finger.session.log().commanded.len() - started_cycle) as f64 / finger.rate_hz
    };
    let unreachable = |x: f64, miss_mm: f64| {
        format!("{x:.1} mm along the stem is out of the arm's reach ({miss_mm:.1} mm short)")
    };
    match finger.press_at(first, depth_mm, search) {
        Ok(()) => {}
        Err(Halt::Stop(reason)) => return Err(reason),
        Err(Halt::Unreachable { miss_mm }) => return Ok(Err(unreachable(first, miss_mm))),
    }
    let (low_end, high_end) = (0.0, finger.stem.length_mm);
    let mut first = first;
    let mut x = first;
    let mut probes = 0usize;
    let mut integral = 0.0;
    let mut previous: Option<f64> = None;
    let mut steps = 0usize;
    let mut in_tolerance = 0usize;
    let mut at_end = 0usize;
    let mut best: Option<(f64, f64)> = None;
    loop {
        let heard = match finger
            .hold(search.settle_s)
            .and_then(|()| finger.listen(search.listen_s, target.hz, search.min_voiced))
        {
            Ok(heard) => heard,
            Err(Halt::Stop(reason)) => return Err(reason),
            Err(Halt::Unreachable { miss_mm }) => return Ok(Err(unreachable(x, miss_mm))),
        };
        let Some(hz) = heard.hz else {
            // Silent at the first guess: the guess may be just past an end of the ribbon (a
            // dead zone); probe a little toward the middle before giving up.
            if steps == 0 && probes < MAX_SILENT_PROBES {
                probes += 1;
                let middle = finger.stem.length_mm / 2.0;
                x += SILENT_PROBE_MM * (middle - x).signum();
                first = x;
                let to = StemPoint {
                    position_mm: x,
                    height_mm: -depth_mm,
                };
                match finger.glide(to, search.slide_s) {
                    Ok(()) => continue,
                    Err(Halt::Stop(reason)) => return Err(reason),
                    Err(Halt::Unreachable { miss_mm }) => {
                        return Ok(Err(unreachable(x, miss_mm)));
                    }
                }
            }
            return Ok(Err(format!(
                "no sound when pressed {depth_mm:.1} mm deep at {x:.1} mm: the press does not reach the ribbon, or the rig hears nothing; check where the instrument lies ([instrument.placement]) and its power"
            )));
        };
        let error = cents(target.hz, hz);
        if best.is_none_or(|(_, e)| error.abs() < e.abs()) {
            best = Some((x, error));
        }
        if error.abs() <= search.tolerance_cents {
            in_tolerance += 1;
            if in_tolerance >= search.confirm {
                return Ok(Ok(Found {
                    target: target.clone(),
                    position_mm: x,
                    measured_hz: hz,
                    cents_error: -error,
                    spread_cents: heard.spread_cents,
                    joints_rad: heard.joints,
                    steps,
                    search_s: elapsed(finger),
                }));
            }
            // Within tolerance: stay, and listen again.
            continue;
        }
        in_tolerance = 0;
        if steps >= search.max_steps {
            let (bx, be) = best.expect("at least one listen");
            return Ok(Err(format!(
                "did not settle within ±{} cents in {} corrections (closest: {:+.1} cents at {bx:.2} mm); the stem's pitch there may be unsteady, or finer than the arm can position",
                search.tolerance_cents, search.max_steps, -be
            )));
        }
        integral += error;
        let derivative = previous.map_or(0.0, |p| error - p);
        previous = Some(error);
        let wanted = first
            + slope_mm_per_cent
                * (search.kp * error + search.ki * integral + search.kd * derivative);
        let next = wanted.clamp(low_end, high_end);
        if next != wanted && (next - x).abs() < 1e-9 {
            at_end += 1;
            if at_end >= 2 {
                let (end, side) = if next <= low_end {
                    (low_end, "below the lowest")
                } else {
                    (high_end, "above the highest")
                };
                return Ok(Err(format!(
                    "{side} pitch the stem gives: {hz:.1} Hz ({}) at its end, {end:.0} mm",
                    note_name(hz_to_midi(hz, servoscore_plugin_sdk::pitch::DEFAULT_A4_HZ))
                )));
            }
        } else {
            at_end = 0;
        }
        // Anti-windup: at an end of the stem the integral stops growing.
        if next != wanted {
            integral -= error;
        }
        steps += 1;
        x = next;
        let to = StemPoint {
            position_mm: x,
            height_mm: -depth_mm,
        };
        match finger.glide(to, search.slide_s) {
            Ok(()) => {}
            Err(Halt::Stop(reason)) => return Err(reason),
            Err(Halt::Unreachable { miss_mm }) => return Ok(Err(unreachable(x, miss_mm))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use servoscore_score::diagnostic::SourceFile;
    use std::sync::atomic::Ordering;

    /// The built-in rig with its simulated otamatone `lower_mm` below where the rig says it is.
    fn rig_with_instrument_lower_by(lower_mm: f64) -> Rig {
        let z = 0.15 - lower_mm / 1000.0;
        let text = crate::rig::BUILTIN_RIG_TOML.replace(
            "[hardware.config.otamatone]\ntop = [0.25, 0.10, 0.15]\ntoward = [0.25, 0.30, 0.15]",
            &format!(
                "[hardware.config.otamatone]\ntop = [0.25, 0.10, {z}]\ntoward = [0.25, 0.30, {z}]"
            ),
        );
        assert_ne!(text, crate::rig::BUILTIN_RIG_TOML);
        Rig::parse(&SourceFile::new("lowered.toml", text), Path::new(".")).unwrap()
    }

    #[test]
    fn the_search_finds_every_note_of_the_range_and_the_fitted_map_holds_them() {
        let rig = Rig::builtin();
        let mut events = Vec::new();
        let run = calibrate(&rig, &CalibrateOptions::default(), &mut |e| {
            events.push(match e {
                Event::Searched { outcome, .. } => format!("{}", outcome.is_ok()),
                other => format!("{other:?}"),
            })
        })
        .unwrap();
        // The nominal map's range is D3..D6; the simulated stem tops out below D6.
        let names: Vec<&str> = run.found.iter().map(|f| f.target.name.as_str()).collect();
        assert_eq!(names.len(), 36, "{names:?}");
        assert_eq!((names[0], names[35]), ("D3", "C#6"));
        assert_eq!(run.missed.len(), 1);
        assert_eq!(run.missed[0].target.name, "D6");
        assert!(
            run.missed[0]
                .reason
                .contains("above the highest pitch the stem gives"),
            "{}",
            run.missed[0]
        );
        for f in &run.found {
            assert!(
                f.cents_error.abs() <= 3.0,
                "{}: {:+.2} cents",
                f.target,
                f.cents_error
            );
            assert!(
                f.spread_cents < 3.0,
                "{}: spread {}",
                f.target,
                f.spread_cents
            );
            assert_eq!(f.joints_rad.len(), 7);
            assert!(f.search_s > 0.0);
        }
        // Every point played again from the fitted map is within ±3 cents.
        assert_eq!(run.checked.len(), 36);
        for c in &run.checked {
            let r = c.residual_cents.unwrap_or(f64::NAN);
            assert!(
                r.abs() <= 3.0,
                "{}: {r:+.2} cents at {:.2} mm",
                c.target,
                c.position_mm
            );
        }
        // The progress: 37 searches and 36 checks.
        assert_eq!(events.iter().filter(|e| *e == "true").count(), 36);
        assert_eq!(events.iter().filter(|e| *e == "false").count(), 1);
        assert!(events.iter().filter(|e| e.starts_with("Checked")).count() == 36);
        // The calibration: measured, the targets as its points, with its records; it reads back.
        let c = &run.calibration;
        assert!(!c.nominal);
        assert_eq!(c.map.points().len(), 36);
        let m = c.measurement.as_ref().unwrap();
        assert_eq!(m.rig, "sim");
        assert_eq!(m.unreached.len(), 1);
        assert_eq!(m.search.get("tolerance_cents"), Some(&3.0));
        assert!(!m.detector.is_empty());
        assert!(
            c.records
                .iter()
                .all(|r| r.as_ref().is_some_and(|r| r.residual_cents.is_some()))
        );
        let back = Calibration::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(back.map, c.map);
        assert_eq!(back.records, c.records);
        // The simulated stem is not the nominal one: the map moved.
        let nominal = servoscore_otamatone::nominal_calibration();
        let c4 = Target::note(60, 440.0).hz;
        let moved = c.map.position_mm(c4).unwrap() - nominal.map.position_mm(c4).unwrap();
        assert!(moved.abs() > 0.5, "C4 moved {moved} mm");
    }

    #[test]
    fn a_pitch_beyond_the_stem_is_reported_by_name_and_the_rest_go_on() {
        let rig = Rig::builtin();
        let options = CalibrateOptions {
            targets: vec![
                Target::note(86, 440.0),
                Target::note(60, 440.0),
                Target::note(67, 440.0),
            ],
            ..CalibrateOptions::default()
        };
        let run = calibrate(&rig, &options, &mut |_| {}).unwrap();
        assert_eq!(run.found.len(), 2);
        assert_eq!(run.missed.len(), 1);
        let text = run.missed[0].to_string();
        assert!(
            text.starts_with("D6 (1174.66 Hz): above the highest pitch"),
            "{text}"
        );
    }

    #[test]
    fn a_press_that_does_not_reach_the_ribbon_is_no_sound_named_by_note() {
        // The instrument lies 20 mm lower than the rig says: the finger presses air.
        let rig = rig_with_instrument_lower_by(20.0);
        let options = CalibrateOptions {
            targets: vec![Target::note(60, 440.0), Target::note(64, 440.0)],
            ..CalibrateOptions::default()
        };
        let err = calibrate(&rig, &options, &mut |_| {}).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("only 0 pitch(es) found"), "{text}");
        assert!(text.contains("C4 (261.63 Hz): no sound"), "{text}");
        assert!(text.contains("E4 (329.63 Hz): no sound"), "{text}");
        assert!(text.contains("[instrument.placement]"), "{text}");
    }

    #[test]
    fn an_interrupt_stops_the_search_safely_with_no_calibration() {
        let rig = Rig::builtin();
        let interrupt = AtomicBool::new(false);
        let options = CalibrateOptions {
            targets: chromatic(60, 67, 440.0),
            interrupt: Some(&interrupt),
            ..CalibrateOptions::default()
        };
        let mut searched = 0;
        let err = calibrate(&rig, &options, &mut |e| {
            if let Event::Searched { .. } = e {
                searched += 1;
                if searched == 2 {
                    interrupt.store(true, Ordering::Relaxed);
                }
            }
        })
        .unwrap_err();
        assert_eq!(searched, 2);
        let CalibrateError::Stopped(ExecError::SafeStop { reason, log, .. }) = &err else {
            panic!("{err}")
        };
        assert_eq!(*reason, StopReason::Interrupted);
        assert!(!log.measured.is_empty());
        assert!(
            err.to_string().contains("no calibration was written"),
            "{err}"
        );
    }

    #[test]
    fn targets_cover_the_instrument_range_in_semitones() {
        let otamatone = servoscore_otamatone::Otamatone::nominal();
        let info = servoscore_plugin_sdk::Instrument::describe(&otamatone);
        let range = instrument_range(&info, 440.0);
        assert_eq!(range.len(), 37);
        assert_eq!(range[0].name, "D3");
        assert_eq!(range[36].name, "D6");
        assert_eq!(chromatic(62, 60, 440.0).len(), 3);
    }

    #[test]
    fn the_date_is_rfc3339_utc() {
        let date = crate::files::utc_now();
        assert_eq!(date.len(), 20, "{date}");
        assert!(
            date.starts_with("20") && date.ends_with('Z') && &date[10..11] == "T",
            "{date}"
        );
    }
}
