//! One monophonic MIDI voice: the pitch the instrument sounds each control cycle (or silence)
//! in, MIDI channel voice messages out.
//!
//! The otamatone is one continuous pitch, so the voice is one note whose pitch bend follows
//! it: a note starts on the nearest key with the bend for the rest of its pitch sent first (so
//! the onset is in tune), a slide or vibrato moves the bend, and a pitch further than the bend
//! range from the key that sounds starts a new note (the old one ends first: never two at once).
//! Nothing here touches a device: the messages go to a sink, so the logic is tested alone.

use servoscore_plugin_sdk::pitch::hz_to_midi;

/// The centre of the 14-bit pitch-bend range: no bend.
pub const BEND_CENTRE: u16 = 8192;

const NOTE_OFF: u8 = 0x80;
const NOTE_ON: u8 = 0x90;
const CONTROL_CHANGE: u8 = 0xB0;
const PITCH_BEND: u8 = 0xE0;
/// Control change 123: All Notes Off.
const ALL_NOTES_OFF: u8 = 123;

/// How the voice speaks MIDI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoiceSettings {
    /// MIDI channel, 1–16 as musicians count them.
    pub channel: u8,
    /// Note-on velocity, 1–127.
    pub velocity: u8,
    /// The synthesiser's pitch-bend range, semitones each way (General MIDI's default is 2).
    pub bend_range_semitones: f64,
    /// Concert pitch, Hz.
    pub a4_hz: f64,
}

impl VoiceSettings {
    /// Checks the settings; the message names the key a rig sets.
    pub fn check(&self) -> Result<(), String> {
        if !(1..=16).contains(&self.channel) {
            return Err(format!("channel = {} must be 1 to 16", self.channel));
        }
        if !(1..=127).contains(&self.velocity) {
            return Err(format!("velocity = {} must be 1 to 127", self.velocity));
        }
        if !(self.bend_range_semitones > 0.0 && self.bend_range_semitones <= 24.0) {
            return Err(format!(
                "bend_range_semitones = {} must be more than 0 and at most 24 (set it to the synthesiser's)",
                self.bend_range_semitones
            ));
        }
        if !(self.a4_hz > 0.0 && self.a4_hz.is_finite()) {
            return Err(format!("a4_hz = {} must be positive", self.a4_hz));
        }
        Ok(())
    }
}

/// The note now sounding.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sounding {
    key: u8,
}

/// One monophonic voice.
#[derive(Debug, Clone)]
pub struct Voice {
    settings: VoiceSettings,
    sounding: Option<Sounding>,
    /// The bend last sent on the channel (the synthesiser holds it between notes).
    bend: u16,
}

impl Voice {
    /// A silent voice; `settings` must have passed [`VoiceSettings::check`]. The first message
    /// it sends sets the bend, so whatever the synthesiser held before does not matter.
    pub fn new(settings: VoiceSettings) -> Voice {
        Voice {
            settings,
            sounding: None,
            // Not a value a 14-bit bend can take: the first note sends its bend.
            bend: u16::MAX,
        }
    }

    /// The key now sounding, if any.
    pub fn key(&self) -> Option<u8> {
        self.sounding.map(|s| s.key)
    }

    fn status(&self, kind: u8) -> u8 {
        kind | (self.settings.channel - 1)
    }

    /// The bend that raises `key` to fractional MIDI pitch `pitch` (clamped to the range).
    fn bend_for(&self, pitch: f64, key: u8) -> u16 {
        let fraction = (pitch - f64::from(key)) / self.settings.bend_range_semitones;
        (f64::from(BEND_CENTRE) + fraction * 8192.0)
            .round()
            .clamp(0.0, 16383.0) as u16
    }

    fn send_bend(&mut self, bend: u16, sink: &mut impl FnMut(&[u8])) {
        if bend != self.bend {
            sink(&[
                self.status(PITCH_BEND),
                (bend & 0x7F) as u8,
                (bend >> 7) as u8,
            ]);
            self.bend = bend;
        }
    }

    fn note_off(&mut self, sink: &mut impl FnMut(&[u8])) {
        if let Some(s) = self.sounding.take() {
            sink(&[self.status(NOTE_OFF), s.key, 0]);
        }
    }

    /// One control cycle: `hz` is the pitch the instrument sounds now, `None` when silent.
    /// Sends what changes the synthesiser's sound to it, nothing when nothing changed.
    pub fn update(&mut self, hz: Option<f64>, sink: &mut impl FnMut(&[u8])) {
        let pitch = hz
            .filter(|hz| *hz > 0.0 && hz.is_finite())
            .map(|hz| hz_to_midi(hz, self.settings.a4_hz))
            // Below the lowest or above the highest key, even with the bend: no note.
            .filter(|p| {
                (-self.settings.bend_range_semitones..=127.0 + self.settings.bend_range_semitones)
                    .contains(p)
            });
        let Some(pitch) = pitch else {
            self.note_off(sink);
            return;
        };
        if let Some(s) = self.sounding
            && (pitch - f64::from(s.key)).abs() <= self.settings.bend_range_semitones
        {
            let bend = self.bend_for(pitch, s.key);
            self.send_bend(bend, sink);
            return;
        }
        self.note_off(sink);
        let key = pitch.round().clamp(0.0, 127.0) as u8;
        let bend = self.bend_for(pitch, key);
        self.send_bend(bend, sink);
        sink(&[self.status(NOTE_ON), key, self.settings.velocity]);
        self.sounding = Some(Sounding { key });
    }

    /// Ends any note, then All Notes Off and the bend centred: the synthesiser is left silent
    /// and as it was found, whatever a lost message did.
    pub fn silence(&mut self, sink: &mut impl FnMut(&[u8])) {
        self.note_off(sink);
        sink(&[self.status(CONTROL_CHANGE), ALL_NOTES_OFF, 0]);
        self.send_bend(BEND_CENTRE, sink);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use servoscore_plugin_sdk::pitch::midi_to_hz;

    fn voice() -> Voice {
        Voice::new(VoiceSettings {
            channel: 3,
            velocity: 90,
            bend_range_semitones: 2.0,
            a4_hz: 440.0,
        })
    }

    fn run(voice: &mut Voice, hz: Option<f64>) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        voice.update(hz, &mut |m| out.push(m.to_vec()));
        out
    }

    #[test]
    fn a_note_in_tune_sends_a_centred_bend_then_its_note_on_its_channel() {
        let mut v = voice();
        let a4 = run(&mut v, Some(440.0));
        assert_eq!(a4, vec![vec![0xE2, 0x00, 0x40], vec![0x92, 69, 90]]);
        // The same pitch again: nothing to say.
        assert!(run(&mut v, Some(440.0)).is_empty());
        assert_eq!(run(&mut v, None), vec![vec![0x82, 69, 0]]);
        assert!(run(&mut v, None).is_empty());
        // The bend is already centred: the next in-tune note sends only its note-on.
        assert_eq!(
            run(&mut v, Some(midi_to_hz(60.0, 440.0))),
            vec![vec![0x92, 60, 90]]
        );
    }

    #[test]
    fn a_pitch_between_keys_is_bent_from_the_nearest_one() {
        let mut v = voice();
        // 30 cents above C4: bend 8192 + 0.3/2 · 8192 = 9421 = 0x24CD → lsb 0x4D, msb 0x49.
        let m = run(&mut v, Some(midi_to_hz(60.3, 440.0)));
        assert_eq!(m, vec![vec![0xE2, 0x4D, 0x49], vec![0x92, 60, 90]]);
        // 45 cents below D4 rounds to D4 (62), bent down.
        let mut w = voice();
        let m = run(&mut w, Some(midi_to_hz(61.55, 440.0)));
        let bend = 8192 - (0.45 / 2.0 * 8192.0f64).round() as u16;
        assert_eq!(
            m,
            vec![
                vec![0xE2, (bend & 0x7F) as u8, (bend >> 7) as u8],
                vec![0x92, 62, 90]
            ]
        );
    }

    #[test]
    fn a_slide_moves_the_bend_and_a_leap_past_its_range_starts_a_new_note() {
        let mut v = voice();
        run(&mut v, Some(midi_to_hz(60.0, 440.0)));
        // Up a tone, still inside ±2 semitones of C4: the bend alone, at its top.
        assert_eq!(
            run(&mut v, Some(midi_to_hz(62.0, 440.0))),
            vec![vec![0xE2, 0x7F, 0x7F]]
        );
        assert_eq!(v.key(), Some(60));
        // A third above C4: past the range, so C4 ends and E4 starts, in tune.
        assert_eq!(
            run(&mut v, Some(midi_to_hz(64.0, 440.0))),
            vec![
                vec![0x82, 60, 0],
                vec![0xE2, 0x00, 0x40],
                vec![0x92, 64, 90]
            ]
        );
        assert_eq!(v.key(), Some(64));
    }

    #[test]
    fn silence_ends_the_note_and_resets_the_synthesiser() {
        let mut v = voice();
        run(&mut v, Some(midi_to_hz(60.5, 440.0)));
        let mut out = Vec::new();
        v.silence(&mut |m| out.push(m.to_vec()));
        assert_eq!(
            out,
            vec![
                vec![0x82, 61, 0],
                vec![0xB2, 123, 0],
                vec![0xE2, 0x00, 0x40]
            ]
        );
        assert_eq!(v.key(), None);
    }

    #[test]
    fn pitches_no_key_can_reach_are_silence() {
        let mut v = voice();
        assert!(run(&mut v, Some(1.0)).is_empty());
        assert!(run(&mut v, Some(f64::NAN)).is_empty());
        assert!(run(&mut v, Some(-5.0)).is_empty());
        run(&mut v, Some(440.0));
        assert_eq!(run(&mut v, Some(1e6)), vec![vec![0x82, 69, 0]]);
    }

    #[test]
    fn bad_settings_name_their_key() {
        let mut s = voice().settings;
        s.channel = 0;
        assert!(s.check().unwrap_err().contains("channel = 0"));
        s.channel = 16;
        s.velocity = 0;
        assert!(s.check().unwrap_err().contains("velocity = 0"));
        s.velocity = 127;
        s.bend_range_semitones = 0.0;
        assert!(s.check().unwrap_err().contains("bend_range_semitones"));
        s.bend_range_semitones = 12.0;
        assert!(s.check().is_ok());
    }
}
