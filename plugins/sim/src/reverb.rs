//! A room around the simulated instrument: a feedback-delay network (Jot's FDN) that turns the
//! dry sound into what a microphone a few metres away in a reverberant room hears.
//!
//! Eight delay lines of 23–67 ms (mutually prime lengths, drawn from the table's `seed`, so a run
//! repeats exactly) feed back through an orthogonal 8 × 8 Hadamard matrix. Each line's loop gain
//! `10^(−3·d/(rt60·fs))` makes every path decay by 60 dB in `rt60_s`, and a one-pole low-pass in
//! each loop (`damping`) makes the highs die first, as walls and air do. The reverberant part is
//! scaled so that in a held note it carries `wet²` times the direct sound's energy: `wet = 1` is
//! a microphone at the room's critical distance, heavier is further away.

use serde::Deserialize;

/// The `[hardware.config.otamatone.reverb]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomReverb {
    /// Time for the reverberation to decay by 60 dB, s.
    pub rt60_s: f64,
    /// Level of the reverberation against the direct sound (amplitude; 1: equal energy).
    #[serde(default = "default_wet")]
    pub wet: f64,
    /// How much faster the highs decay: the loop low-pass's pole, 0 (none) to below 1.
    #[serde(default = "default_damping")]
    pub damping: f64,
    /// Time from the direct sound to the first reflection, s.
    #[serde(default = "default_predelay")]
    pub predelay_s: f64,
    /// Seed of the delay lengths.
    #[serde(default)]
    pub seed: u64,
}

fn default_wet() -> f64 {
    1.0
}
fn default_damping() -> f64 {
    0.3
}
fn default_predelay() -> f64 {
    0.008
}

/// Delay lines in the network.
const LINES: usize = 8;
/// The range of the delay lengths, s.
const DELAY_RANGE_S: (f64, f64) = (0.023, 0.067);

impl RoomReverb {
    /// Why the table cannot be used, if it cannot.
    pub fn check(&self) -> Result<(), String> {
        if !(self.rt60_s > 0.0 && self.rt60_s <= 20.0) {
            return Err(format!(
                "otamatone.reverb: rt60_s = {} must be in (0, 20] seconds",
                self.rt60_s
            ));
        }
        if !(self.wet >= 0.0 && self.wet <= 10.0) {
            return Err(format!(
                "otamatone.reverb: wet = {} must be in [0, 10]",
                self.wet
            ));
        }
        if !(0.0..0.95).contains(&self.damping) {
            return Err(format!(
                "otamatone.reverb: damping = {} must be in [0, 0.95)",
                self.damping
            ));
        }
        if !(0.0..=0.5).contains(&self.predelay_s) {
            return Err(format!(
                "otamatone.reverb: predelay_s = {} must be in [0, 0.5] seconds",
                self.predelay_s
            ));
        }
        Ok(())
    }
}

/// The running network at one sample rate.
#[derive(Debug, Clone)]
pub struct Fdn {
    predelay: Vec<f64>,
    predelay_at: usize,
    lines: Vec<Vec<f64>>,
    at: [usize; LINES],
    gains: [f64; LINES],
    lowpass: [f64; LINES],
    damping: f64,
    output_gain: f64,
}

fn is_prime(n: usize) -> bool {
    n >= 2
        && (2..)
            .take_while(|d| d * d <= n)
            .all(|d| !n.is_multiple_of(d))
}

impl Fdn {
    /// The network of `room` at `rate_hz` (the table must pass [`RoomReverb::check`]).
    pub fn new(room: &RoomReverb, rate_hz: f64) -> Fdn {
        // splitmix64: the delay lengths from the seed.
        let mut state = room.seed ^ 0x5DEE_CE66_D1CE_4E5B;
        let mut uniform = move || {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            (z ^ (z >> 31)) as f64 / u64::MAX as f64
        };
        let mut lengths = [0usize; LINES];
        for i in 0..LINES {
            // One length per stretch of the range, jittered: spread, never two alike.
            let (lo, hi) = DELAY_RANGE_S;
            let span = (hi - lo) / LINES as f64;
            let seconds = lo + span * (i as f64 + 0.1 + 0.8 * uniform());
            let mut n = (seconds * rate_hz).round().max(2.0) as usize;
            while !is_prime(n) || lengths[..i].contains(&n) {
                n += 1;
            }
            lengths[i] = n;
        }
        let gains = lengths.map(|n| 10f64.powf(-3.0 * n as f64 / (room.rt60_s * rate_hz)));
        let predelay = ((room.predelay_s * rate_hz).round() as usize).max(1);
        let mut fdn = Fdn {
            predelay: vec![0.0; predelay],
            predelay_at: 0,
            lines: lengths.iter().map(|&n| vec![0.0; n]).collect(),
            at: [0; LINES],
            gains,
            lowpass: [0.0; LINES],
            damping: room.damping,
            output_gain: 1.0,
        };
        // The reverberation's level: its impulse response's energy (to 60 dB down, the rest
        // is a millionth) scaled to wet², so that a broadband sound gets wet² times its own
        // energy from the room. Measured, not derived: the loops' low-pass and the mixing make
        // the closed form only approximate.
        let mut probe = fdn.clone();
        let samples = ((room.rt60_s + room.predelay_s) * rate_hz).ceil() as usize;
        let energy: f64 = (0..samples)
            .map(|i| {
                let x = if i == 0 { 1.0 } else { 0.0 };
                (probe.next(x) - x).powi(2)
            })
            .sum();
        fdn.output_gain = if energy > 0.0 {
            room.wet / energy.sqrt()
        } else {
            0.0
        };
        fdn
    }

    /// The direct sound `x` and the room's answer to everything so far.
    pub fn next(&mut self, x: f64) -> f64 {
        let delayed = std::mem::replace(&mut self.predelay[self.predelay_at], x);
        self.predelay_at = (self.predelay_at + 1) % self.predelay.len();
        let mut outs = [0.0; LINES];
        for (i, out) in outs.iter_mut().enumerate() {
            let raw = self.lines[i][self.at[i]] * self.gains[i];
            // The loop's low-pass: highs lose more on every pass.
            self.lowpass[i] = raw * (1.0 - self.damping) + self.lowpass[i] * self.damping;
            *out = self.lowpass[i];
        }
        let mixed = hadamard(outs);
        let input = delayed / (LINES as f64).sqrt();
        for (i, m) in mixed.iter().enumerate() {
            let len = self.lines[i].len();
            self.lines[i][self.at[i]] = m + input;
            self.at[i] = (self.at[i] + 1) % len;
        }
        let wet = outs.iter().sum::<f64>() / (LINES as f64).sqrt();
        x + self.output_gain * wet
    }
}

/// The orthonormal 8-point Hadamard transform (fast butterflies).
fn hadamard(mut v: [f64; LINES]) -> [f64; LINES] {
    let mut h = 1;
    while h < LINES {
        for i in (0..LINES).step_by(h * 2) {
            for j in i..i + h {
                let (a, b) = (v[j], v[j + h]);
                v[j] = a + b;
                v[j + h] = a - b;
            }
        }
        h *= 2;
    }
    let scale = 1.0 / (LINES as f64).sqrt();
    v.map(|x| x * scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room(rt60_s: f64, seed: u64) -> RoomReverb {
        RoomReverb {
            rt60_s,
            wet: 1.0,
            damping: 0.0,
            predelay_s: 0.008,
            seed,
        }
    }

    /// The energy of the impulse response in 50 ms blocks, dB.
    fn decay_db(room: &RoomReverb, seconds: f64) -> Vec<f64> {
        let rate = 44_100.0;
        let mut fdn = Fdn::new(room, rate);
        let n = (seconds * rate) as usize;
        let response: Vec<f64> = (0..n)
            .map(|i| fdn.next(if i == 0 { 1.0 } else { 0.0 }) - if i == 0 { 1.0 } else { 0.0 })
            .collect();
        response
            .chunks(2205)
            .map(|c| 10.0 * (c.iter().map(|x| x * x).sum::<f64>() + 1e-300).log10())
            .collect()
    }

    #[test]
    fn the_tail_decays_by_60_db_in_rt60() {
        let blocks = decay_db(&room(1.0, 0), 1.6);
        // From the block at 0.2 s to the block at 1.2 s: one rt60 later, 60 dB down.
        let drop = blocks[4] - blocks[24];
        assert!((50.0..70.0).contains(&drop), "{drop} dB in 1 s: {blocks:?}");
        assert!(blocks.iter().all(|b| b.is_finite()));
    }

    #[test]
    fn a_broadband_sound_gets_wet_squared_times_its_energy_from_the_room() {
        let rate = 44_100.0;
        for wet_level in [1.0, 0.5] {
            let mut fdn = Fdn::new(
                &RoomReverb {
                    wet: wet_level,
                    ..room(1.0, 3)
                },
                rate,
            );
            // xorshift noise, flat in [-1, 1].
            let mut state = 0x2545_F491_4F6C_DD1Du64;
            let (mut direct, mut wet) = (0.0, 0.0);
            for i in 0..(6.0 * rate) as usize {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let x = state as f64 / u64::MAX as f64 * 2.0 - 1.0;
                let y = fdn.next(x);
                if i > rate as usize {
                    direct += x * x;
                    wet += (y - x).powi(2);
                }
            }
            let ratio_db = 10.0 * (wet / direct).log10();
            let expected_db = 20.0 * f64::log10(wet_level);
            assert!(
                (ratio_db - expected_db).abs() < 1.0,
                "wet {wet_level}: reverberant / direct = {ratio_db:.2} dB, not {expected_db:.2}"
            );
        }
    }

    #[test]
    fn the_seed_picks_the_room_and_repeats() {
        let a = decay_db(&room(0.8, 1), 0.5);
        assert_eq!(a, decay_db(&room(0.8, 1), 0.5));
        assert_ne!(a, decay_db(&room(0.8, 2), 0.5));
    }

    #[test]
    fn bad_tables_are_refused_naming_the_key() {
        let mut bad = room(0.0, 0);
        assert!(bad.check().unwrap_err().contains("rt60_s"));
        bad.rt60_s = 1.0;
        bad.damping = 1.0;
        assert!(bad.check().unwrap_err().contains("damping"));
    }
}
