//! The otamatone in the simulated world: where its stem lies, how hard the finger presses it,
//! what pitch the contact point sounds, and the sound itself.
//!
//! * **Contact.** The stem's surface is a strip (the ribbon, [`RIBBON_HALF_WIDTH_M`] each side of
//!   its centre line) with an outward normal. A fingertip below the surface presses with force
//!   `k · depth` along the normal (a linear contact stiffness); the reaction pushes back on the
//!   arm through the Jacobian transpose, so a soft servo presses less deep than it was told.
//! * **Pitch.** The ribbon sounds only while the press force exceeds a threshold. The pitch at
//!   the contact point follows the ribbon-potentiometer law of the otamatone plugin's nominal
//!   model, `f(x) = f_head · a / (a + L − x)`, but with this instrument's own `f_head` and `a`:
//!   by default 1.5 % flat at the head and a 2 % shorter `a` than the nominal calibration, as a
//!   real instrument drifts with its batteries and temperature, so an uncalibrated robot plays
//!   flat: 26 cents at the head, 57 cents at the top of the stem.
//! * **Sound.** 44.1 kHz, continuous phase (a slide glides, it never clicks): a band-limited
//!   pulse wave (PolyBLEP, duty 0.35) through two formant resonators (the "mouth"), a little
//!   breath noise, a short attack and release on the force gate.
//! * **Room.** With a `reverb` table the sound reaches the microphone through a room
//!   ([`crate::reverb`]): a seeded feedback-delay network with the table's rt60 and level.
//! * **Mains hum.** With a `mains` table the microphone's signal carries the hum of a badly
//!   grounded cable: the mains frequency's harmonics at the table's levels, steady, added after
//!   the room (the hum is picked up on the way, it does not sound in the room).

use nalgebra::Vector3;
use serde::Deserialize;

use crate::reverb::{Fdn, RoomReverb};

/// Audio sample rate, Hz.
pub const AUDIO_RATE_HZ: f64 = 44_100.0;
/// Half the width of the stem's surface: beyond it the finger misses the instrument, m.
pub const RIBBON_HALF_WIDTH_M: f64 = 0.010;
/// How far the stem's body reaches past either end of the ribbon, mm: the finger rests on it
/// there, but only the ribbon sounds.
pub const STEM_MARGIN_MM: f64 = 20.0;
/// The nominal calibration's head frequency (D6 at A4 = 440 Hz) and `a = L/7` for L = 150 mm:
/// the defaults below are a few percent off these.
const NOMINAL_HEAD_HZ: f64 = 1_174.659_071_669_630_3;
const NOMINAL_A_MM: f64 = 150.0 / 7.0;

/// The `[hardware.config.otamatone]` table: the simulated instrument.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OtamatoneWorld {
    /// The top of the stem (position 0), m, in the arm's base frame.
    pub top: [f64; 3],
    /// A point further along the stem toward the head, m.
    pub toward: [f64; 3],
    /// The outward surface normal.
    pub normal: [f64; 3],
    /// Playable ribbon length, mm.
    pub length_mm: f64,
    /// This instrument's frequency with the contact at the head end, Hz.
    #[serde(default = "default_head_hz")]
    pub head_hz: f64,
    /// This instrument's `a = R0/ρ`, mm.
    #[serde(default = "default_a_mm")]
    pub a_mm: f64,
    /// Contact stiffness, N/mm.
    #[serde(default = "default_stiffness")]
    pub stiffness_n_per_mm: f64,
    /// The ribbon sounds above this press force, N.
    #[serde(default = "default_threshold")]
    pub threshold_n: f64,
    /// Output level of the sound (peak of the dry pulse wave).
    #[serde(default = "default_level")]
    pub level: f64,
    /// The room the instrument plays in (`[hardware.config.otamatone.reverb]`); none: the
    /// microphone hears the dry sound.
    #[serde(default)]
    pub reverb: Option<RoomReverb>,
    /// The mains hum on the microphone's signal (`[hardware.config.otamatone.mains]`); none:
    /// a clean signal.
    #[serde(default)]
    pub mains: Option<MainsHum>,
}

/// `[hardware.config.otamatone.mains]`: hum at `hz` (50 or 60, or a generator's drift off
/// them), harmonic h at `harmonics_dbfs[h − 1]` (dB of full scale, peak), each harmonic
/// starting at phase h rad.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MainsHum {
    pub hz: f64,
    pub harmonics_dbfs: Vec<f64>,
}

fn default_head_hz() -> f64 {
    NOMINAL_HEAD_HZ * 0.985
}
fn default_a_mm() -> f64 {
    NOMINAL_A_MM * 0.98
}
fn default_stiffness() -> f64 {
    2.0
}
fn default_threshold() -> f64 {
    0.25
}
fn default_level() -> f64 {
    0.3
}

/// Where the fingertip is relative to the stem.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Contact {
    /// Position of the fingertip along the stem, mm from the top.
    pub position_mm: f64,
    /// How far the fingertip is pressed into the surface, m (0 when above it or off the ribbon).
    pub depth_m: f64,
    /// Press force, N.
    pub force_n: f64,
}

/// The simulated instrument, ready to use.
#[derive(Debug, Clone)]
pub struct Otamatone {
    config: OtamatoneWorld,
    top: Vector3<f64>,
    along: Vector3<f64>,
    normal: Vector3<f64>,
    synth: Synth,
    room: Option<Fdn>,
    /// Each hum harmonic's peak amplitude, and the audio's sample count (the hum's clock).
    hum: Vec<f64>,
    samples_out: u64,
}

impl Otamatone {
    /// Checks the table and builds the instrument.
    pub fn new(config: &OtamatoneWorld) -> Result<Otamatone, String> {
        let top = Vector3::from(config.top);
        let along = Vector3::from(config.toward) - top;
        if along.norm() < 1e-9 {
            return Err("otamatone: `toward` is the same point as `top`".into());
        }
        let along = along.normalize();
        let n = Vector3::from(config.normal);
        let normal = n - along * n.dot(&along);
        if normal.norm() < 1e-9 {
            return Err("otamatone: `normal` is zero or along the stem".into());
        }
        let positive = |v: f64| v > 0.0 && v.is_finite();
        if !(positive(config.length_mm)
            && positive(config.head_hz)
            && positive(config.a_mm)
            && positive(config.stiffness_n_per_mm)
            && config.threshold_n >= 0.0
            && config.level >= 0.0
            && config.level <= 1.0)
        {
            return Err("otamatone: length_mm, head_hz, a_mm and stiffness_n_per_mm must be positive, threshold_n not negative, level in 0..1".into());
        }
        if let Some(room) = &config.reverb {
            room.check()?;
        }
        if let Some(mains) = &config.mains
            && !(mains.hz > 0.0
                && mains.hz * (mains.harmonics_dbfs.len() as f64) < AUDIO_RATE_HZ / 2.0
                && mains
                    .harmonics_dbfs
                    .iter()
                    .all(|db| db.is_finite() && *db <= 0.0))
        {
            return Err("otamatone: mains.hz must be positive with its harmonics below 22,050 Hz, and each of mains.harmonics_dbfs at most 0 dB".into());
        }
        Ok(Otamatone {
            config: config.clone(),
            top,
            along,
            normal: normal.normalize(),
            synth: Synth::new(config.level),
            room: config
                .reverb
                .as_ref()
                .map(|room| Fdn::new(room, AUDIO_RATE_HZ)),
            hum: config.mains.as_ref().map_or_else(Vec::new, |mains| {
                mains
                    .harmonics_dbfs
                    .iter()
                    .map(|db| 10f64.powf(db / 20.0))
                    .collect()
            }),
            samples_out: 0,
        })
    }

    /// The outward unit normal of the surface.
    pub fn normal(&self) -> Vector3<f64> {
        self.normal
    }

    /// The contact of a fingertip at `p` (m, arm base frame).
    pub fn contact(&self, p: &Vector3<f64>) -> Contact {
        let r = p - self.top;
        let position_mm = r.dot(&self.along) * 1000.0;
        let height = r.dot(&self.normal);
        let lateral = (r - self.along * r.dot(&self.along) - self.normal * height).norm();
        let on_stem = (-STEM_MARGIN_MM..=self.config.length_mm + STEM_MARGIN_MM)
            .contains(&position_mm)
            && lateral <= RIBBON_HALF_WIDTH_M;
        let depth_m = if on_stem { (-height).max(0.0) } else { 0.0 };
        Contact {
            position_mm,
            depth_m,
            force_n: self.config.stiffness_n_per_mm * 1000.0 * depth_m,
        }
    }

    /// The stem law: the frequency sounded when pressed at `position_mm` from the top.
    pub fn hz_at(&self, position_mm: f64) -> f64 {
        let c = &self.config;
        let x = position_mm.clamp(0.0, c.length_mm);
        c.head_hz * c.a_mm / (c.a_mm + c.length_mm - x)
    }

    /// Whether `contact` makes the ribbon sound: pressed hard enough, on the ribbon.
    pub fn sounds(&self, contact: &Contact) -> bool {
        contact.force_n > self.config.threshold_n
            && (0.0..=self.config.length_mm).contains(&contact.position_mm)
    }

    /// The hum at the current sample (0 without a `mains` table).
    fn hum_now(&self) -> f64 {
        let Some(mains) = &self.config.mains else {
            return 0.0;
        };
        let t = self.samples_out as f64 / AUDIO_RATE_HZ;
        self.hum
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let h = (i + 1) as f64;
                a * (std::f64::consts::TAU * h * mains.hz * t + h).sin()
            })
            .sum()
    }

    /// Synthesises the sound of `n` samples while the contact moves linearly from `from` to
    /// `to`, into `out` (which must hold them).
    pub fn synthesise(&mut self, from: &Contact, to: &Contact, out: &mut [f32]) {
        let n = out.len();
        let (f0, f1) = (self.hz_at(from.position_mm), self.hz_at(to.position_mm));
        let (on0, on1) = (self.sounds(from), self.sounds(to));
        for (i, sample) in out.iter_mut().enumerate() {
            let x = (i as f64 + 0.5) / n.max(1) as f64;
            let on = if x < 0.5 { on0 } else { on1 };
            let dry = self.synth.next(f0 + (f1 - f0) * x, on);
            let heard = match &mut self.room {
                Some(room) => room.next(f64::from(dry)) as f32,
                None => dry,
            };
            *sample = heard + self.hum_now() as f32;
            self.samples_out += 1;
        }
    }
}

/// The otamatone-like voice: state carried from sample to sample (phase, envelope, filters).
#[derive(Debug, Clone)]
struct Synth {
    level: f64,
    phase: f64,
    envelope: f64,
    formants: [Resonator; 2],
    dc: (f64, f64),
    noise: u32,
}

/// Formants of the "mouth": (centre Hz, bandwidth Hz, gain).
const FORMANTS: [(f64, f64, f64); 2] = [(750.0, 250.0, 1.0), (1900.0, 400.0, 0.5)];
/// How much of the unfiltered pulse wave is heard beside the formants.
const DRY: f64 = 0.35;
/// Attack and release time constants of the force gate, s.
const ATTACK_S: f64 = 0.002;
const RELEASE_S: f64 = 0.008;
/// Breath noise, relative to the level.
const NOISE: f64 = 0.01;
/// Pulse duty cycle.
const DUTY: f64 = 0.35;

impl Synth {
    fn new(level: f64) -> Synth {
        Synth {
            level,
            phase: 0.0,
            envelope: 0.0,
            formants: FORMANTS.map(|(f, bw, gain)| Resonator::new(f, bw, gain)),
            dc: (0.0, 0.0),
            noise: 0x1234_5678,
        }
    }

    /// PolyBLEP residual for a discontinuity at phase 0 (t in cycles, dt = f/fs).
    fn blep(t: f64, dt: f64) -> f64 {
        if t < dt {
            let x = t / dt;
            x + x - x * x - 1.0
        } else if t > 1.0 - dt {
            let x = (t - 1.0) / dt;
            x * x + x + x + 1.0
        } else {
            0.0
        }
    }

    fn next(&mut self, hz: f64, on: bool) -> f32 {
        let dt = (hz / AUDIO_RATE_HZ).clamp(0.0, 0.5);
        // Band-limited pulse: a rising edge at phase 0, a falling edge at DUTY.
        let mut pulse = if self.phase < DUTY { 1.0 } else { -1.0 };
        pulse += Self::blep(self.phase, dt);
        pulse -= Self::blep((self.phase - DUTY).rem_euclid(1.0), dt);
        // Continuous phase, even while silent.
        self.phase = (self.phase + dt).fract();
        let tau = if on { ATTACK_S } else { RELEASE_S };
        let target = if on { 1.0 } else { 0.0 };
        self.envelope += (target - self.envelope) * (1.0 - (-1.0 / (tau * AUDIO_RATE_HZ)).exp());
        self.noise ^= self.noise << 13;
        self.noise ^= self.noise >> 17;
        self.noise ^= self.noise << 5;
        let noise = (self.noise as f64 / u32::MAX as f64 * 2.0 - 1.0) * NOISE;
        let source = (pulse + noise) * self.envelope;
        let voiced = DRY * source
            + self
                .formants
                .iter_mut()
                .map(|r| r.next(source))
                .sum::<f64>();
        // A DC blocker: the pulse wave has a mean the speaker does not reproduce.
        let (x1, y1) = self.dc;
        let y = voiced - x1 + 0.995 * y1;
        self.dc = (voiced, y);
        (y * self.level) as f32
    }
}

/// A two-pole resonator with unity peak gain (constant-skirt band-pass).
#[derive(Debug, Clone, Copy)]
struct Resonator {
    b0: f64,
    a1: f64,
    a2: f64,
    x: [f64; 2],
    y: [f64; 2],
}

impl Resonator {
    fn new(hz: f64, bandwidth_hz: f64, gain: f64) -> Resonator {
        let w = std::f64::consts::TAU * hz / AUDIO_RATE_HZ;
        let q = hz / bandwidth_hz;
        let alpha = w.sin() / (2.0 * q);
        let a0 = 1.0 + alpha;
        Resonator {
            b0: gain * alpha / a0,
            a1: -2.0 * w.cos() / a0,
            a2: (1.0 - alpha) / a0,
            x: [0.0; 2],
            y: [0.0; 2],
        }
    }

    fn next(&mut self, x: f64) -> f64 {
        let y = self.b0 * (x - self.x[1]) - self.a1 * self.y[0] - self.a2 * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn world() -> OtamatoneWorld {
        toml::from_str(
            "top = [0.25, 0.10, 0.15]\ntoward = [0.25, 0.30, 0.15]\nnormal = [0, 0, 1]\nlength_mm = 150",
        )
        .unwrap()
    }

    #[test]
    fn the_law_is_a_few_percent_off_the_nominal_calibration_and_monotone() {
        let o = Otamatone::new(&world()).unwrap();
        let nominal = |x: f64| NOMINAL_HEAD_HZ * NOMINAL_A_MM / (NOMINAL_A_MM + 150.0 - x);
        let mut previous = 0.0;
        for x in (0..=150).map(f64::from) {
            let cents = 1200.0 * (o.hz_at(x) / nominal(x)).log2();
            assert!((-58.0..-25.0).contains(&cents), "{x} mm: {cents} cents");
            assert!(o.hz_at(x) > previous);
            previous = o.hz_at(x);
        }
    }

    #[test]
    fn mains_hum_is_on_the_signal_at_its_harmonics_levels_and_silence_carries_it() {
        let mut world = world();
        world.mains = Some(MainsHum {
            hz: 50.0,
            harmonics_dbfs: vec![-20.0, -40.0],
        });
        let mut o = Otamatone::new(&world).unwrap();
        let away = Contact::default();
        // One second of a silent instrument: the hum alone.
        let mut out = vec![0.0f32; AUDIO_RATE_HZ as usize];
        o.synthesise(&away, &away, &mut out);
        let n = out.len() as f64;
        let amplitude = |hz: f64| {
            let (re, im) = out
                .iter()
                .enumerate()
                .fold((0.0, 0.0), |(re, im), (i, &v)| {
                    let w = std::f64::consts::TAU * hz * i as f64 / AUDIO_RATE_HZ;
                    (re + f64::from(v) * w.cos(), im + f64::from(v) * w.sin())
                });
            2.0 * re.hypot(im) / n
        };
        assert!((amplitude(50.0) - 0.1).abs() < 1e-4, "{}", amplitude(50.0));
        assert!(
            (amplitude(100.0) - 0.01).abs() < 1e-4,
            "{}",
            amplitude(100.0)
        );
        assert!(amplitude(150.0) < 1e-4);
        // The next second goes on in phase: the hum's clock is the audio's.
        let mut next = vec![0.0f32; 10];
        o.synthesise(&away, &away, &mut next);
        let expected = 0.1 * (std::f64::consts::TAU * 50.0 + 1.0).sin()
            + 0.01 * (std::f64::consts::TAU * 100.0 + 2.0).sin();
        assert!((f64::from(next[0]) - expected).abs() < 1e-6);
        world.mains = Some(MainsHum {
            hz: 50.0,
            harmonics_dbfs: vec![3.0],
        });
        assert!(Otamatone::new(&world).is_err());
    }

    #[test]
    fn contact_force_depends_on_depth_and_the_ribbon() {
        let o = Otamatone::new(&world()).unwrap();
        let pressed = o.contact(&Vector3::new(0.25, 0.20, 0.148));
        assert!((pressed.position_mm - 100.0).abs() < 1e-9);
        assert!((pressed.force_n - 4.0).abs() < 1e-9, "{pressed:?}");
        assert!(o.sounds(&pressed));
        let above = o.contact(&Vector3::new(0.25, 0.20, 0.151));
        assert_eq!(above.force_n, 0.0);
        let beside = o.contact(&Vector3::new(0.28, 0.20, 0.148));
        assert_eq!(beside.force_n, 0.0);
        // Past the end of the ribbon the stem's body carries the finger, silently.
        let past_the_end = o.contact(&Vector3::new(0.25, 0.26, 0.148));
        assert!(past_the_end.force_n > 0.0 && !o.sounds(&past_the_end));
        let off_the_stem = o.contact(&Vector3::new(0.25, 0.30, 0.148));
        assert_eq!(off_the_stem.force_n, 0.0);
        let light = o.contact(&Vector3::new(0.25, 0.20, 0.15 - 0.0001));
        assert!(light.force_n > 0.0 && !o.sounds(&light), "{light:?}");
    }

    #[test]
    fn the_sound_is_bounded_and_silent_without_contact() {
        let mut o = Otamatone::new(&world()).unwrap();
        let on = o.contact(&Vector3::new(0.25, 0.20, 0.147));
        let off = Contact::default();
        let mut out = vec![0.0f32; 4410];
        o.synthesise(&on, &on, &mut out);
        let peak = out.iter().fold(0.0f32, |m, s| m.max(s.abs()));
        assert!(peak > 0.05 && peak < 1.0, "{peak}");
        o.synthesise(&off, &off, &mut out);
        // 90 ms after the release the tail has decayed to silence.
        let tail = out[4000..].iter().fold(0.0f32, |m, s| m.max(s.abs()));
        assert!(tail < 1e-4, "{tail}");
    }
}
