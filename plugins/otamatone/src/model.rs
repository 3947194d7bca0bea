//! A physical model of the otamatone's stem, from which the nominal calibration is computed.
//!
//! # The stem
//!
//! The otamatone's stem is a ribbon (membrane) potentiometer: a resistive strip running the length
//! of the stem, with a conductive membrane held just above it. Pressing the stem at some point
//! pushes the membrane onto the strip there, which puts the strip's resistance between the contact
//! point and the head end of the stem into the timing path of the oscillator in the head, in
//! series with a fixed resistance `R0`. If the contact is a distance `d` (mm) from the head end
//! and the strip has a resistance of `ρ` ohms per mm, the timing resistance is `R0 + ρ·d`.
//!
//! The oscillator is a relaxation oscillator, whose frequency is inversely proportional to its
//! timing resistance (`f ∝ 1/(R·C)`). Writing `f_head` for the frequency with the contact at the
//! head end itself (`d = 0`, resistance `R0` alone):
//!
//! ```text
//! f(d) = f_head · R0 / (R0 + ρ·d) = f_head · a / (a + d),     a = R0/ρ  (in mm)
//! ```
//!
//! so the pitch rises hyperbolically toward the head: equal steps along the stem give ever larger
//! intervals near the head, and the notes crowd together there. Only the ratio `a = R0/ρ`
//! matters, which is why the model is parameterised by it.
//!
//! # Coordinates
//!
//! servoscore measures press positions `x` in mm from the **top** of the stem (the free end, away
//! from the head), over a playable ribbon length `L`, so `d = L − x` and
//!
//! ```text
//! f(x) = f_head · a / (a + L − x)          (pitch rises with x)
//! x(f) = L + a · (1 − f_head / f)          (the closed-form inverse)
//! ```
//!
//! # Nominal parameters
//!
//! A typical otamatone plays about three octaves, D3 to D6, over a ribbon of about 150 mm. Take:
//!
//! * `L = 150 mm`;
//! * `f_head = D6 = 1174.659 Hz` (MIDI 86 at A4 = 440 Hz): the head end, `x = L`, sounds D6;
//! * the top, `x = 0`, must sound D3 = 146.832 Hz, three octaves (a factor 8) lower:
//!   `f(0)/f_head = a/(a + L) = 1/8`, so `8a = a + L` and **`a = R0/ρ = L/7 = 21.4286 mm`**
//!   (the fixed resistance equals the resistance of 21.4 mm of strip, one seventh of the ribbon).
//!
//! With these, A4 (440 Hz) lies at `x = 150 + (150/7)·(1 − 1174.659/440) = 114.22 mm`; a
//! semitone is 9.6 mm long at the top of the stem and 1.3 mm long next to the head.
//!
//! A real instrument differs (strip resistance, the fixed resistor's tolerance, battery voltage,
//! the contact's own resistance), which is why this model only gives the *nominal* calibration,
//! to be replaced by measurements (`servoscore calibrate`, the scale search).

use std::collections::BTreeMap;

use servoscore_plugin_sdk::pitch::{DEFAULT_A4_HZ, midi_to_hz, note_name};
use servoscore_plugin_sdk::{Calibration, CalibrationPoint, PitchMap, PitchMapError};

/// The MIDI number of the lowest note of the nominal calibration: D3.
pub const NOMINAL_LOWEST_MIDI: i32 = 50;
/// The MIDI number of the highest note of the nominal calibration: D6.
pub const NOMINAL_HIGHEST_MIDI: i32 = 86;
/// The playable ribbon length of the nominal model, in mm.
pub const NOMINAL_LENGTH_MM: f64 = 150.0;

/// The ribbon-stem model: `f(x) = f_head · a / (a + L − x)`, see the [module docs](self).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StemModel {
    /// `L`: the playable ribbon length, from the top of the stem (`x = 0`) to the head end.
    pub length_mm: f64,
    /// `f_head`: the frequency with the contact at the head end (`x = L`).
    pub f_head_hz: f64,
    /// `a = R0/ρ`: the fixed timing resistance, as a length of ribbon.
    pub r0_over_rho_mm: f64,
}

impl StemModel {
    /// The nominal model: `L = 150 mm`, `f_head` = D6 (1174.659 Hz), `R0/ρ = L/7`, so that the
    /// top of the stem sounds D3 (146.832 Hz).
    pub fn nominal() -> StemModel {
        StemModel {
            length_mm: NOMINAL_LENGTH_MM,
            f_head_hz: midi_to_hz(f64::from(NOMINAL_HIGHEST_MIDI), DEFAULT_A4_HZ),
            r0_over_rho_mm: NOMINAL_LENGTH_MM / 7.0,
        }
    }

    /// The frequency sounded when pressed at `x_mm` from the top: `f_head · a / (a + L − x)`.
    ///
    /// The formula itself; meaningful for `0 ≤ x ≤ L` (the ribbon), NaN or negative past the
    /// pole at `x = L + a`.
    pub fn hz_at(&self, x_mm: f64) -> f64 {
        let a = self.r0_over_rho_mm;
        self.f_head_hz * a / (a + self.length_mm - x_mm)
    }

    /// Where to press for `hz`, in mm from the top: `L + a · (1 − f_head / hz)`, the exact
    /// inverse of [`hz_at`](Self::hz_at). Lies on the ribbon for `hz_at(0) ≤ hz ≤ f_head`.
    pub fn position_at(&self, hz: f64) -> f64 {
        self.length_mm + self.r0_over_rho_mm * (1.0 - self.f_head_hz / hz)
    }

    /// The frequency at the top of the stem (`x = 0`), the lowest note.
    pub fn top_hz(&self) -> f64 {
        self.hz_at(0.0)
    }

    /// The model's parameters, as the `[model]` table of a calibration file.
    pub fn parameters(&self) -> BTreeMap<String, f64> {
        BTreeMap::from([
            ("length_mm".to_string(), self.length_mm),
            ("f_head_hz".to_string(), self.f_head_hz),
            ("r0_over_rho_mm".to_string(), self.r0_over_rho_mm),
        ])
    }

    /// A nominal calibration sampling the model at every equal-tempered semitone from MIDI
    /// `lowest_midi` to `highest_midi` inclusive (A4 = `a4_hz`). Positions are rounded to 1e-9 mm
    /// so that the file reads cleanly. Fails for fewer than two notes, or parameters that do not
    /// give finite, strictly monotone positions (`a = 0`, NaN).
    pub fn sampled_calibration(
        &self,
        lowest_midi: i32,
        highest_midi: i32,
        a4_hz: f64,
    ) -> Result<Calibration, PitchMapError> {
        let points = (lowest_midi..=highest_midi)
            .map(|midi| {
                let hz = midi_to_hz(f64::from(midi), a4_hz);
                // `+ 0.0` turns a rounded −0 into 0.
                let position_mm = (self.position_at(hz) * 1e9).round() / 1e9 + 0.0;
                CalibrationPoint { hz, position_mm }
            })
            .collect();
        let map = PitchMap::new(points)?;
        let source = format!(
            "nominal model of the otamatone stem (servoscore-otamatone StemModel), not a \
             measurement: a ribbon potentiometer in the timing path of a relaxation oscillator, \
             f = f_head * R0 / (R0 + rho * (L - x)) with x in mm from the top of the stem; \
             L = {l} mm, f_head = {fh:.3} Hz ({fh_name}), R0/rho = {a:.4} mm (L/7, so that x = 0 \
             sounds {top_name} = {top:.3} Hz); sampled at every semitone from {lo} to {hi} with \
             A4 = {a4} Hz",
            l = self.length_mm,
            fh = self.f_head_hz,
            fh_name = note_name(servoscore_plugin_sdk::pitch::hz_to_midi(
                self.f_head_hz,
                a4_hz
            )),
            a = self.r0_over_rho_mm,
            top_name = note_name(servoscore_plugin_sdk::pitch::hz_to_midi(
                self.top_hz(),
                a4_hz
            )),
            top = self.top_hz(),
            lo = note_name(f64::from(lowest_midi)),
            hi = note_name(f64::from(highest_midi)),
            a4 = a4_hz,
        );
        let mut calibration = Calibration::new("otamatone", true, source, map);
        calibration.a4_hz = a4_hz;
        calibration.model = self.parameters();
        Ok(calibration)
    }
}

/// The nominal calibration: [`StemModel::nominal`] sampled at every semitone from D3 to D6
/// (37 points, A4 = 440 Hz, `nominal = true`). This is what `nominal-calibration.toml` holds.
pub fn nominal_calibration() -> Calibration {
    StemModel::nominal()
        .sampled_calibration(NOMINAL_LOWEST_MIDI, NOMINAL_HIGHEST_MIDI, DEFAULT_A4_HZ)
        .expect("the nominal stem model is monotone from D3 to D6")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_model_spans_d3_to_d6() {
        let m = StemModel::nominal();
        assert!((m.top_hz() - 146.832_383_958_7).abs() < 1e-6);
        assert!((m.hz_at(m.length_mm) - 1_174.659_071_669_6).abs() < 1e-6);
        assert!((m.r0_over_rho_mm - 21.428_571_428_571).abs() < 1e-9);
    }

    #[test]
    fn inverse_is_exact() {
        let m = StemModel::nominal();
        for i in 0..=150 {
            let x = f64::from(i);
            assert!((m.position_at(m.hz_at(x)) - x).abs() < 1e-9, "{x}");
        }
        // A4, by hand: 150 + (150/7)(1 − 1174.659/440).
        assert!((m.position_at(440.0) - 114.2211).abs() < 1e-3);
    }

    #[test]
    fn nominal_calibration_has_37_semitones() {
        let c = nominal_calibration();
        assert_eq!(c.instrument, "otamatone");
        assert!(c.nominal);
        assert_eq!(c.map.points().len(), 37);
        assert!(c.source.contains("R0/rho = 21.4286 mm"), "{}", c.source);
        assert!(c.source.contains("from D3 to D6"), "{}", c.source);
        assert_eq!(c.model.get("length_mm"), Some(&150.0));
        let first = c.map.points()[0];
        let last = c.map.points()[36];
        assert_eq!(first.position_mm, 0.0);
        assert!((last.position_mm - 150.0).abs() < 1e-9);
        for p in c.map.points() {
            let model = StemModel::nominal().position_at(p.hz);
            assert!((p.position_mm - model).abs() <= 1e-9);
        }
    }

    #[test]
    fn a_degenerate_model_is_refused() {
        let m = StemModel::nominal();
        assert!(m.sampled_calibration(50, 86, 440.0).is_ok());
        // a = 0: every note at the head end.
        let flat = StemModel {
            r0_over_rho_mm: 0.0,
            ..m
        };
        assert!(matches!(
            flat.sampled_calibration(50, 86, 440.0),
            Err(PitchMapError::NotMonotone { .. })
        ));
        let nan = StemModel {
            f_head_hz: f64::NAN,
            ..m
        };
        assert!(matches!(
            nan.sampled_calibration(50, 86, 440.0),
            Err(PitchMapError::BadPosition { .. })
        ));
        // Fewer than two notes.
        assert!(m.sampled_calibration(60, 60, 440.0).is_err());
    }
}
