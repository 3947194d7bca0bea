//! Pitch arithmetic shared by the engine and plugins: MIDI numbers, Hz and note names.

/// The frequency of A4 unless a score says otherwise.
pub const DEFAULT_A4_HZ: f64 = 440.0;

/// The frequency of fractional MIDI number `midi` (69.0 = A4) with A4 tuned to `a4_hz`.
pub fn midi_to_hz(midi: f64, a4_hz: f64) -> f64 {
    a4_hz * ((midi - 69.0) / 12.0).exp2()
}

/// The fractional MIDI number of `hz` with A4 tuned to `a4_hz`.
pub fn hz_to_midi(hz: f64, a4_hz: f64) -> f64 {
    69.0 + 12.0 * (hz / a4_hz).log2()
}

/// A readable name for a fractional MIDI number: the nearest equal-tempered note in scientific
/// pitch notation with sharps, plus a cents offset when it is off by 0.5 cent or more:
/// `60.0` → `C4`, `64.15` → `E4+15c`, `69.7` → `A#4-30c`.
pub fn note_name(midi: f64) -> String {
    const NAMES: [&str; 12] = [
        "C", "C#", "D", "D#", "E", "F", "F#", "G", "G#", "A", "A#", "B",
    ];
    if !midi.is_finite() {
        return "?".to_string();
    }
    // Half-way between two notes reads as the lower one plus 50 cents.
    let nearest = (midi - 0.5).ceil();
    let cents = ((midi - nearest) * 100.0).round() as i64;
    let n = nearest as i64;
    let octave = n.div_euclid(12) - 1;
    let name = NAMES[n.rem_euclid(12) as usize];
    match cents {
        0 => format!("{name}{octave}"),
        c if c > 0 => format!("{name}{octave}+{c}c"),
        c => format!("{name}{octave}{c}c"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a4_and_middle_c() {
        assert_eq!(midi_to_hz(69.0, 440.0), 440.0);
        assert!((midi_to_hz(60.0, 440.0) - 261.625_565).abs() < 1e-5);
        assert!((hz_to_midi(440.0 * 2.0, 440.0) - 81.0).abs() < 1e-12);
    }

    #[test]
    fn names() {
        assert_eq!(note_name(60.0), "C4");
        assert_eq!(note_name(64.15), "E4+15c");
        assert_eq!(note_name(69.7), "A#4-30c");
        assert_eq!(note_name(59.0), "B3");
        assert_eq!(note_name(0.0), "C-1");
        assert_eq!(note_name(72.5), "C5+50c");
        assert_eq!(note_name(72.51), "C#5-49c");
    }
}
