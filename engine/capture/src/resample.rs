//! A streaming band-limited resampler: Blackman-windowed sinc interpolation at exact rational
//! positions.
//!
//! Output sample `k` (at `out_rate`) is the input (at `in_rate`) interpolated at input position
//! `p_k = k · in_rate / out_rate`, computed in integers, so the ratio is exact and no drift
//! accumulates: a tone keeps its frequency exactly (to the clock's precision, not to a cent).
//! The kernel is `fc · sinc(fc · x) · blackman(x / H)` over `2H` input samples around `p_k`,
//! with the cut-off `fc = 0.9 · min(1, out_rate/in_rate)` of the input's Nyquist frequency
//! (so downsampling filters out what would alias) and `H = 32 / min(1, out_rate/in_rate)`.
//! The kernel is tabulated at [`PHASES`] sub-sample phases, linearly interpolated between them,
//! and each interpolated phase is normalised to unit DC gain.
//!
//! Quality (measured by the tests, 48 kHz → 44.1 kHz and 44.1 kHz → 16 kHz): a sine anywhere in
//! the passband (up to 0.8 × the lower Nyquist) comes out within 2·10⁻⁴ of full scale of the
//! ideal sine (< −70 dB error); its period, from the zero crossings over the whole signal, within
//! 0.01 cent, and the pitch detector's reading of it within a cent. The Blackman window's side
//! lobes put the stop band at about −74 dB. Equal rates pass the samples through unchanged.
//!
//! Latency: output sample `k` needs input up to `p_k + H`, so it comes out `H` input samples
//! (0.7 ms at 48 kHz) after its input; its *time* is that of input position `p_k` (the kernel is
//! symmetric: no delay in the signal itself).

/// Kernel phases tabulated per input sample.
pub const PHASES: usize = 256;
/// Half the kernel's length in input samples when upsampling (more when downsampling).
pub const HALF_TAPS: usize = 32;
/// The cut-off as a fraction of the lower of the two Nyquist frequencies.
pub const CUTOFF: f64 = 0.9;

/// A streaming resampler from `in_rate` to `out_rate` (see the module documentation).
#[derive(Debug, Clone)]
pub struct Resampler {
    in_rate: u64,
    out_rate: u64,
    half: usize,
    /// `(PHASES + 1) × 2·half` kernel values; row `φ` is for fractional position `φ/PHASES`.
    table: Vec<f32>,
    /// Input not yet fully used; `history[0]` is input sample `base`.
    history: Vec<f32>,
    base: u64,
    /// Index of the next output sample.
    next: u64,
    /// Scratch for one interpolated kernel.
    kernel: Vec<f32>,
}

impl Resampler {
    /// A resampler from `in_rate` Hz to `out_rate` Hz (both > 0).
    pub fn new(in_rate: u32, out_rate: u32) -> Resampler {
        assert!(in_rate > 0 && out_rate > 0, "sample rates must be positive");
        let ratio = (f64::from(out_rate) / f64::from(in_rate)).min(1.0);
        let fc = CUTOFF * ratio;
        let half = if in_rate == out_rate {
            0
        } else {
            (HALF_TAPS as f64 / ratio).ceil() as usize
        };
        let taps = 2 * half;
        let mut table = vec![0.0f32; (PHASES + 1) * taps];
        for phase in 0..=PHASES {
            let frac = phase as f64 / PHASES as f64;
            for j in 0..taps {
                // Tap j is input sample floor(p) - half + 1 + j; its distance from p:
                let x = (j as f64 - half as f64 + 1.0) - frac;
                let u = x / half as f64;
                let window = if u.abs() >= 1.0 {
                    0.0
                } else {
                    0.42 + 0.5 * (std::f64::consts::PI * u).cos()
                        + 0.08 * (2.0 * std::f64::consts::PI * u).cos()
                };
                table[phase * taps + j] = (fc * sinc(fc * x) * window) as f32;
            }
        }
        Resampler {
            in_rate: u64::from(in_rate),
            out_rate: u64::from(out_rate),
            half,
            table,
            history: Vec::new(),
            base: 0,
            next: 0,
            kernel: vec![0.0; taps],
        }
    }

    /// The input rate, Hz.
    pub fn in_rate(&self) -> u32 {
        self.in_rate as u32
    }

    /// The output rate, Hz.
    pub fn out_rate(&self) -> u32 {
        self.out_rate as u32
    }

    /// Whether samples pass through unchanged (equal rates).
    pub fn is_passthrough(&self) -> bool {
        self.in_rate == self.out_rate
    }

    /// The input position of output sample `k`, in input samples (exact up to f64 rounding).
    pub fn input_position(&self, k: u64) -> f64 {
        let num = u128::from(k) * u128::from(self.in_rate);
        let whole = num / u128::from(self.out_rate);
        let rest = num % u128::from(self.out_rate);
        whole as f64 + rest as f64 / self.out_rate as f64
    }

    /// The index of the next output sample [`process`](Self::process) will produce.
    pub fn next_output(&self) -> u64 {
        self.next
    }

    /// Feeds input samples and appends every output sample that is now complete to `out`;
    /// returns how many were appended. Input before the first sample counts as silence.
    pub fn process(&mut self, input: &[f32], out: &mut Vec<f32>) -> usize {
        if self.is_passthrough() {
            out.extend_from_slice(input);
            self.next += input.len() as u64;
            self.base += input.len() as u64;
            return input.len();
        }
        self.history.extend_from_slice(input);
        let end = self.base + self.history.len() as u64; // one past the last input sample
        let taps = 2 * self.half;
        let before = out.len();
        loop {
            let num = u128::from(self.next) * u128::from(self.in_rate);
            let whole = (num / u128::from(self.out_rate)) as u64;
            let rest = (num % u128::from(self.out_rate)) as u64;
            // Needs input samples whole - half + 1 ..= whole + half.
            if whole + self.half as u64 >= end {
                break;
            }
            let pos = rest as f64 / self.out_rate as f64 * PHASES as f64;
            let phase = (pos.floor() as usize).min(PHASES - 1);
            let t = (pos - phase as f64) as f32;
            let (row0, row1) = (
                &self.table[phase * taps..(phase + 1) * taps],
                &self.table[(phase + 1) * taps..(phase + 2) * taps],
            );
            let mut gain = 0.0f32;
            for ((k, &a), &b) in self.kernel.iter_mut().zip(row0).zip(row1) {
                *k = a + (b - a) * t;
                gain += *k;
            }
            let first = whole as i64 - self.half as i64 + 1;
            let mut acc = 0.0f32;
            for (j, &k) in self.kernel.iter().enumerate() {
                let i = first + j as i64;
                if i >= self.base as i64 {
                    acc += k * self.history[(i - self.base as i64) as usize];
                }
            }
            out.push(if gain != 0.0 { acc / gain } else { acc });
            self.next += 1;
        }
        // Keep what the next output sample needs.
        let num = u128::from(self.next) * u128::from(self.in_rate);
        let whole = (num / u128::from(self.out_rate)) as u64;
        let keep_from = (whole + 1).saturating_sub(self.half as u64);
        if keep_from > self.base {
            let drop = ((keep_from - self.base) as usize).min(self.history.len());
            self.history.drain(..drop);
            self.base += drop as u64;
        }
        out.len() - before
    }
}

/// `sin(πx)/(πx)`, 1 at 0.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-12 {
        1.0
    } else {
        let px = std::f64::consts::PI * x;
        px.sin() / px
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sine(hz: f64, rate: u32, len: usize) -> Vec<f32> {
        (0..len)
            .map(|i| {
                (0.8 * (2.0 * std::f64::consts::PI * hz * i as f64 / f64::from(rate)).sin()) as f32
            })
            .collect()
    }

    /// Resamples in uneven blocks (as callbacks deliver them).
    fn resample(input: &[f32], from: u32, to: u32) -> (Resampler, Vec<f32>) {
        let mut r = Resampler::new(from, to);
        let mut out = Vec::new();
        let mut i = 0;
        let mut block = 1;
        while i < input.len() {
            let end = (i + block).min(input.len());
            r.process(&input[i..end], &mut out);
            i = end;
            block = block * 3 % 1031 + 7;
        }
        (r, out)
    }

    /// Largest difference from the ideal sine at the output's input positions, away from the
    /// start (where the input began from silence).
    fn worst_error(hz: f64, from: u32, to: u32) -> f64 {
        let input = sine(hz, from, from as usize); // one second
        let (r, out) = resample(&input, from, to);
        assert!(out.len() > to as usize * 9 / 10, "{} outputs", out.len());
        let mut worst = 0.0f64;
        for (k, &y) in out.iter().enumerate().skip(200) {
            let p = r.input_position(k as u64);
            let ideal = 0.8 * (2.0 * std::f64::consts::PI * hz * p / f64::from(from)).sin();
            worst = worst.max((f64::from(y) - ideal).abs());
        }
        worst
    }

    #[test]
    fn sines_in_the_passband_come_out_as_the_ideal_sine() {
        for (from, to) in [
            (48_000, 44_100),
            (44_100, 48_000),
            (44_100, 16_000),
            (96_000, 44_100),
        ] {
            let nyquist = f64::from(from.min(to)) / 2.0;
            for hz in [110.0, 440.0, 1318.5, 0.5 * nyquist, 0.8 * nyquist] {
                let e = worst_error(hz, from, to);
                assert!(
                    e < 2e-4,
                    "{from} → {to} Hz, {hz:.1} Hz: worst error {e:.2e}"
                );
            }
        }
    }

    #[test]
    fn downsampling_removes_what_would_alias() {
        // 20 kHz at 48 kHz is above the 16 kHz output's Nyquist: it must not come through.
        let input = sine(20_000.0, 48_000, 48_000);
        let (_, out) = resample(&input, 48_000, 16_000);
        let rms = (out[500..]
            .iter()
            .map(|&x| f64::from(x).powi(2))
            .sum::<f64>()
            / (out.len() - 500) as f64)
            .sqrt();
        assert!(
            rms < 0.8 / 2f64.sqrt() * 10f64.powf(-60.0 / 20.0),
            "rms {rms:.2e}"
        );
    }

    #[test]
    fn pitch_is_preserved_within_a_cent_and_the_period_within_a_hundredth() {
        use servoscore_listen::{DetectorSettings, pitch_track};
        for (from, to) in [(48_000u32, 44_100u32), (44_100, 48_000), (44_100, 16_000)] {
            for hz in [146.83, 440.0, 1046.5] {
                let input = sine(hz, from, from as usize / 2);
                let (_, out) = resample(&input, from, to);
                let rate = f64::from(to);
                let track = pitch_track(
                    &out,
                    rate,
                    0.01,
                    &DetectorSettings::for_range(rate, 100.0, 1300.0),
                )
                .unwrap();
                let mid = &track[10..track.len() - 10];
                for e in mid {
                    let cents = 1200.0 * (e.hz / hz).log2();
                    assert!(
                        cents.abs() < 1.0,
                        "{from} → {to}, {hz} Hz: {} Hz ({cents:+.3} cents)",
                        e.hz
                    );
                }
                // The period itself, measured by zero crossings over the whole signal: exact.
                let crossings: Vec<f64> = out
                    .windows(2)
                    .enumerate()
                    .skip(200)
                    .filter(|(_, w)| w[0] < 0.0 && w[1] >= 0.0)
                    .map(|(i, w)| i as f64 + f64::from(w[0] / (w[0] - w[1])))
                    .collect();
                let periods = (crossings.len() - 1) as f64;
                let measured = rate * periods / (crossings[crossings.len() - 1] - crossings[0]);
                let cents = 1200.0 * (measured / hz).log2();
                assert!(
                    cents.abs() < 0.01,
                    "{from} → {to}, {hz} Hz: {measured} Hz ({cents:+.4} cents)"
                );
            }
        }
    }

    #[test]
    fn equal_rates_pass_through() {
        let input = sine(440.0, 44_100, 1000);
        let (r, out) = resample(&input, 44_100, 44_100);
        assert!(r.is_passthrough());
        assert_eq!(out, input);
        assert_eq!(r.input_position(10), 10.0);
    }

    #[test]
    fn positions_are_exact_and_output_counts_follow_the_ratio() {
        let r = Resampler::new(48_000, 44_100);
        assert_eq!(r.input_position(441), 480.0);
        assert_eq!(r.input_position(44_100 * 1000), 48_000.0 * 1000.0);
        let input = vec![0.0f32; 48_000];
        let (r, out) = resample(&input, 48_000, 44_100);
        // Every output whose kernel lies inside the input has come out.
        let expected = ((48_000 - r.half - 1) as f64 * 44_100.0 / 48_000.0).floor() as usize + 1;
        assert!(
            out.len().abs_diff(expected) <= 1,
            "{} vs {expected}",
            out.len()
        );
        assert!(
            r.history.len() <= 2 * r.half + 2,
            "history {}",
            r.history.len()
        );
    }
}
