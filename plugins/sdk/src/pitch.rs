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

/// How far `hz` is from `reference`, in cents (positive: sharp).
pub fn cents(hz: f64, reference: f64) -> f64 {
    1200.0 * (hz / reference).log2()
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

/// The MIDI number of a note written in scientific pitch notation, the inverse of
/// [`note_name`] for whole notes: a letter `a`–`g` (either case), any number of sharps (`#`,
/// `s`) or flats (`b`), and an octave number (`-1` to `9`): `"c4"` → 60, `"F#3"` → 54,
/// `"bb3"` → 58, `"C-1"` → 0. `None` for anything else.
pub fn parse_note_name(name: &str) -> Option<i32> {
    let name = name.trim();
    let mut chars = name.char_indices();
    let (_, letter) = chars.next()?;
    let base = match letter.to_ascii_lowercase() {
        'c' => 0,
        'd' => 2,
        'e' => 4,
        'f' => 5,
        'g' => 7,
        'a' => 9,
        'b' => 11,
        _ => return None,
    };
    let rest = &name[letter.len_utf8()..];
    let digits_at = rest.find(|c: char| c == '-' || c.is_ascii_digit())?;
    let (accidentals, octave) = rest.split_at(digits_at);
    let mut shift = 0;
    for c in accidentals.chars() {
        shift += match c {
            '#' | 's' | 'S' => 1,
            'b' | 'B' => -1,
            _ => return None,
        };
    }
    let octave: i32 = octave.parse().ok().filter(|o| (-1..=9).contains(o))?;
    Some((octave + 1) * 12 + base + shift)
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

    #[test]
    fn parsed_names() {
        assert_eq!(parse_note_name("c4"), Some(60));
        assert_eq!(parse_note_name("C4"), Some(60));
        assert_eq!(parse_note_name("F#3"), Some(54));
        assert_eq!(parse_note_name("fs3"), Some(54));
        assert_eq!(parse_note_name("bb3"), Some(58));
        assert_eq!(parse_note_name("Bb3"), Some(58));
        assert_eq!(parse_note_name("b3"), Some(59));
        assert_eq!(parse_note_name("C-1"), Some(0));
        assert_eq!(parse_note_name(" g4 "), Some(67));
        for bad in ["", "h4", "c", "c10", "c#", "cx4", "4c", "c4.5"] {
            assert_eq!(parse_note_name(bad), None, "{bad}");
        }
        for midi in 0..=127 {
            assert_eq!(parse_note_name(&note_name(f64::from(midi))), Some(midi));
        }
    }
}
