//! Music theory the evaluator needs: key signatures of the church modes, note values as exact
//! fractions of a whole note, and the dynamics → velocity table.

use crate::syntax::ast::{Dynamic, KeyMark, Mode, NoteValue};

/// Semitones above C of the natural notes C D E F G A B.
pub const NATURAL_SEMITONES: [i32; 7] = [0, 2, 4, 5, 7, 9, 11];

/// The accidental (in semitones) that key `key` gives each letter C…B.
///
/// The mode's scale is spelled one letter per degree from the tonic, so theoretical keys come
/// out right too (G# major gives F a double sharp).
pub fn key_signature(key: &KeyMark) -> [i32; 7] {
    // Semitone steps of each mode, starting on its tonic.
    const IONIAN: [i32; 7] = [0, 2, 4, 5, 7, 9, 11];
    let rotation = match key.mode {
        Mode::Major | Mode::Ionian => 0,
        Mode::Dorian => 1,
        Mode::Phrygian => 2,
        Mode::Lydian => 3,
        Mode::Mixolydian => 4,
        Mode::Minor | Mode::Aeolian => 5,
        Mode::Locrian => 6,
    };
    let tonic_pc = NATURAL_SEMITONES[key.letter as usize] + key.accidental;
    let mut signature = [0; 7];
    for degree in 0..7 {
        let interval = (IONIAN[(rotation + degree) % 7] - IONIAN[rotation]).rem_euclid(12);
        let letter = (key.letter as usize + degree) % 7;
        let wanted = (tonic_pc + interval).rem_euclid(12);
        let natural = NATURAL_SEMITONES[letter];
        // The alteration that turns the natural letter into the wanted pitch class, in -6..6.
        let mut alteration = (wanted - natural).rem_euclid(12);
        if alteration > 6 {
            alteration -= 12;
        }
        signature[letter] = alteration;
    }
    signature
}

/// How a note is spelled: a letter, an accidental and an octave, as in "Eb6". The engine spells
/// notes as they are written (the key signature applied), so that messages and output name
/// the note the musician wrote; a note moved by a transposition is spelled with the flats or
/// sharps of the key it was written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Spelling {
    /// 0 = C … 6 = B.
    pub letter: u8,
    /// In semitones: −2 (double flat) … 2 (double sharp).
    pub accidental: i8,
    /// The octave of the letter (B#3 sounds as C4).
    pub octave: i8,
    /// Whether a transposed note is respelled with flats.
    pub flats: bool,
}

impl Spelling {
    /// The spelling of MIDI semitone `semitone` in a key with flats (`flats`) or without.
    pub fn of_semitone(semitone: i32, flats: bool) -> Spelling {
        // (letter, accidental) of each pitch class, by sharps and by flats.
        const SHARPS: [(u8, i8); 12] = [
            (0, 0),
            (0, 1),
            (1, 0),
            (1, 1),
            (2, 0),
            (3, 0),
            (3, 1),
            (4, 0),
            (4, 1),
            (5, 0),
            (5, 1),
            (6, 0),
        ];
        const FLATS: [(u8, i8); 12] = [
            (0, 0),
            (1, -1),
            (1, 0),
            (2, -1),
            (2, 0),
            (3, 0),
            (4, -1),
            (4, 0),
            (5, -1),
            (5, 0),
            (6, -1),
            (6, 0),
        ];
        let (letter, accidental) =
            if flats { FLATS } else { SHARPS }[semitone.rem_euclid(12) as usize];
        Spelling {
            letter,
            accidental,
            octave: (semitone.div_euclid(12) - 1).clamp(-2, 10) as i8,
            flats,
        }
    }

    /// The MIDI semitone this spelling names.
    pub fn semitone(self) -> i32 {
        12 * (self.octave as i32 + 1)
            + NATURAL_SEMITONES[self.letter as usize]
            + self.accidental as i32
    }

    /// The name of a note of fractional MIDI number `midi` spelled so: `Eb6`, `F#4+15c`. A
    /// spelling more than an octave from `midi` (which the engine never makes) falls back to
    /// the nearest note in this spelling's flats or sharps.
    pub fn name(self, midi: f64) -> String {
        let spelling = if (midi - self.semitone() as f64).abs() < 12.0 {
            self
        } else {
            Spelling::of_semitone((midi - 0.5).ceil() as i32, self.flats)
        };
        let letter = ["C", "D", "E", "F", "G", "A", "B"][spelling.letter as usize];
        let accidental = match spelling.accidental {
            -2 => "bb",
            -1 => "b",
            1 => "#",
            2 => "##",
            _ => "",
        };
        let cents = ((midi - spelling.semitone() as f64) * 100.0).round() as i64;
        let octave = spelling.octave;
        match cents {
            0 => format!("{letter}{accidental}{octave}"),
            c if c > 0 => format!("{letter}{accidental}{octave}+{c}c"),
            c => format!("{letter}{accidental}{octave}{c}c"),
        }
    }

    /// This note moved by `semitones`, respelled in its flats or sharps.
    pub fn transposed(self, semitones: i32) -> Spelling {
        if semitones == 0 {
            self
        } else {
            Spelling::of_semitone(self.semitone() + semitones, self.flats)
        }
    }
}

/// Whether key signature `signature` (from [`key_signature`]) has flats.
pub fn has_flats(signature: &[i32; 7]) -> bool {
    signature.iter().any(|&a| a < 0)
}

/// The MIDI velocity of a dynamic mark (MuseScore's table, which most notation programs share).
pub fn dynamic_velocity(dynamic: Dynamic) -> u8 {
    match dynamic {
        Dynamic::Ppp => 16,
        Dynamic::Pp => 33,
        Dynamic::P => 49,
        Dynamic::Mp => 64,
        Dynamic::Mf => 80,
        Dynamic::F => 96,
        Dynamic::Ff => 112,
        Dynamic::Fff => 127,
        // MuseScore's too: sforzando as ff, and fp's attack as f.
        Dynamic::Sfz => 112,
        Dynamic::Fp => 96,
    }
}

/// The level the music goes on at after a dynamic mark: `None` for `\sfz`, which is its note's
/// only (the level before it goes on); piano after `\fp`.
pub fn dynamic_level_after(dynamic: Dynamic) -> Option<u8> {
    match dynamic {
        Dynamic::Sfz => None,
        Dynamic::Fp => Some(dynamic_velocity(Dynamic::P)),
        other => Some(dynamic_velocity(other)),
    }
}

/// The velocity before any dynamic is written: mezzo-forte.
pub const DEFAULT_VELOCITY: u8 = 80;

/// What an accent `->` adds to the velocity.
pub const ACCENT_BOOST: u8 = 20;

/// An exact fraction of a whole note, for bar checks.
///
/// Kept in lowest terms with a positive denominator; arithmetic is done in `i128` and checked,
/// so a pathological rhythm gives `None` instead of overflowing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frac {
    pub num: i64,
    pub den: i64,
}

/// Stein's binary GCD: no divisions, which matters at one fraction per note. Defined for u64
/// (the common case, where it is fastest) and u128 (the fallback) from one body.
macro_rules! binary_gcd {
    ($name:ident, $t:ty) => {
        fn $name(a: $t, b: $t) -> $t {
            if a == 0 || b == 0 {
                return (a | b).max(1);
            }
            let shift = (a | b).trailing_zeros();
            let mut a = a >> a.trailing_zeros();
            let mut b = b;
            loop {
                b >>= b.trailing_zeros();
                if a > b {
                    std::mem::swap(&mut a, &mut b);
                }
                b -= a;
                if b == 0 {
                    return a << shift;
                }
            }
        }
    };
}
binary_gcd!(gcd64, u64);
binary_gcd!(gcd, u128);

impl Frac {
    pub const ZERO: Frac = Frac { num: 0, den: 1 };
    pub const ONE: Frac = Frac { num: 1, den: 1 };

    pub fn new(num: i128, den: i128) -> Option<Frac> {
        if den == 0 {
            return None;
        }
        // The common case fits in 64 bits, where division is several times cheaper.
        if let (Ok(n), Ok(d)) = (i64::try_from(num), i64::try_from(den)) {
            let g = gcd64(n.unsigned_abs(), d.unsigned_abs()) as i64;
            // Most fractions a score makes are already in lowest terms (1/4, 3/8): skip the
            // two divisions, each tens of cycles.
            let (n, d) = if g == 1 { (n, d) } else { (n / g, d / g) };
            let sign = if d < 0 { -1 } else { 1 };
            return Some(Frac {
                num: n.checked_mul(sign)?,
                den: d.checked_mul(sign)?,
            });
        }
        let g = gcd(num.unsigned_abs(), den.unsigned_abs()) as i128;
        let sign = if den < 0 { -1 } else { 1 };
        Some(Frac {
            num: i64::try_from(sign * num / g).ok()?,
            den: i64::try_from(sign * den / g).ok()?,
        })
    }

    pub fn checked_add(self, other: Frac) -> Option<Frac> {
        if self.den == other.den {
            return Frac::new(self.num as i128 + other.num as i128, self.den as i128);
        }
        let num = self.num as i128 * other.den as i128 + other.num as i128 * self.den as i128;
        Frac::new(num, self.den as i128 * other.den as i128)
    }

    pub fn checked_mul(self, other: Frac) -> Option<Frac> {
        if other == Frac::ONE {
            return Some(self);
        }
        Frac::new(
            self.num as i128 * other.num as i128,
            self.den as i128 * other.den as i128,
        )
    }

    pub fn to_f64(self) -> f64 {
        self.num as f64 / self.den as f64
    }
}

/// The length of a note value in whole notes: `4.` → 3/8.
pub fn note_value_length(value: NoteValue) -> Frac {
    // A value with d dots lasts (2 − 2^−d) times the plain value.
    let dots = value.dots.min(16);
    let num = (1i128 << (dots + 1)) - 1;
    let den = (value.denominator as i128) << dots;
    Frac::new(num, den).unwrap_or(Frac::ZERO)
}

/// A bar's length in whole notes.
pub fn bar_length(beats: u32, unit: u32) -> Frac {
    Frac::new(beats as i128, unit as i128).unwrap_or(Frac::ZERO)
}

/// A length in whole notes as a musician counts it in a meter's beat unit: "3 beats",
/// "5 eighths", "2 1/2 beats".
pub fn describe_in_beats(length: Frac, unit: u32) -> String {
    let beats = length.checked_mul(Frac::new(unit as i128, 1).unwrap_or(Frac::ZERO));
    let Some(beats) = beats else {
        return format!("{:.3} whole notes", length.to_f64());
    };
    let whole = beats.num / beats.den;
    let rest = beats.num % beats.den;
    let count = if rest == 0 {
        whole.to_string()
    } else if whole == 0 {
        format!("{rest}/{}", beats.den)
    } else {
        format!("{whole} {rest}/{}", beats.den)
    };
    let unit_name = match unit {
        1 => "whole notes",
        2 => "halves",
        4 => "beats",
        8 => "eighths",
        16 => "sixteenths",
        32 => "32nds",
        _ => "64ths",
    };
    if unit == 4 && beats.num == beats.den {
        return "1 beat".into();
    }
    format!("{count} {unit_name}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fractions_are_in_lowest_terms_with_a_positive_denominator() {
        fn euclid(a: i128, b: i128) -> i128 {
            if b == 0 { a.abs() } else { euclid(b, a % b) }
        }
        for num in -40i128..=40 {
            for den in (-40i128..=40).filter(|&d| d != 0) {
                let f = Frac::new(num, den).unwrap();
                let g = euclid(num, den).max(1) * den.signum();
                assert_eq!(
                    (f.num as i128, f.den as i128),
                    (num / g, den / g),
                    "{num}/{den}"
                );
            }
        }
        assert_eq!(Frac::new(3, 0), None);
        // Beyond 64 bits on the way in, in lowest terms after.
        let big = 1i128 << 70;
        assert_eq!(Frac::new(3 * big, 4 * big), Frac::new(3, 4));
    }

    fn key(letter: u8, accidental: i32, mode: Mode) -> [i32; 7] {
        key_signature(&KeyMark {
            letter,
            accidental,
            mode,
        })
    }

    #[test]
    fn common_keys() {
        // C D E F G A B
        assert_eq!(key(4, 0, Mode::Major), [0, 0, 0, 1, 0, 0, 0]); // G major: F#
        assert_eq!(key(2, 0, Mode::Minor), [0, 0, 0, 1, 0, 0, 0]); // E minor: F#
        assert_eq!(key(1, 0, Mode::Dorian), [0; 7]); // D dorian: no accidentals
        assert_eq!(key(6, -1, Mode::Major), [0, 0, -1, 0, 0, 0, -1]); // Bb major
        assert_eq!(key(3, 1, Mode::Minor), [1, 0, 0, 1, 1, 0, 0]); // F# minor: F# C# G#
        assert_eq!(key(4, 1, Mode::Major), [1, 1, 1, 2, 1, 1, 1]); // G# major: F##
        assert_eq!(key(3, 0, Mode::Lydian), [0; 7]);
        assert_eq!(key(6, 0, Mode::Locrian), [0; 7]);
        assert_eq!(key(0, 0, Mode::Mixolydian), [0, 0, 0, 0, 0, 0, -1]);
        assert_eq!(key(2, 0, Mode::Phrygian), [0; 7]);
    }

    #[test]
    fn note_values() {
        let v = |d, dots| {
            note_value_length(NoteValue {
                denominator: d,
                dots,
            })
        };
        assert_eq!(v(4, 0), Frac::new(1, 4).unwrap());
        assert_eq!(v(4, 1), Frac::new(3, 8).unwrap());
        assert_eq!(v(4, 2), Frac::new(7, 16).unwrap());
        assert_eq!(v(1, 0), Frac::new(1, 1).unwrap());
    }

    #[test]
    fn spellings() {
        // E flat major: E is Eb; a transposed note keeps the flats.
        let eb = Spelling {
            letter: 2,
            accidental: -1,
            octave: 6,
            flats: true,
        };
        assert_eq!(eb.semitone(), 87);
        assert_eq!(eb.name(87.0), "Eb6");
        assert_eq!(eb.name(87.15), "Eb6+15c");
        assert_eq!(eb.transposed(2).name(89.0), "F6");
        assert_eq!(eb.transposed(-1).name(86.0), "D6");
        assert_eq!(eb.transposed(3).name(90.0), "Gb6");
        // B#3 is C4's pitch, spelled as written.
        let b_sharp = Spelling {
            letter: 6,
            accidental: 1,
            octave: 3,
            flats: false,
        };
        assert_eq!(b_sharp.semitone(), 60);
        assert_eq!(b_sharp.name(60.0), "B#3");
        assert_eq!(Spelling::of_semitone(61, false).name(61.0), "C#4");
        assert_eq!(Spelling::of_semitone(61, true).name(61.0), "Db4");
        assert_eq!(Spelling::of_semitone(-1, false).name(-1.0), "B-2");
    }

    #[test]
    fn beats() {
        assert_eq!(describe_in_beats(Frac::new(3, 4).unwrap(), 4), "3 beats");
        assert_eq!(describe_in_beats(Frac::new(5, 8).unwrap(), 8), "5 eighths");
        assert_eq!(
            describe_in_beats(Frac::new(5, 8).unwrap(), 4),
            "2 1/2 beats"
        );
    }
}
