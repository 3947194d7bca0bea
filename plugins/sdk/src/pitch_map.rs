//! A monotone map from pitch (Hz) to press position (mm), built from calibration points.
//!
//! The points are interpolated in **log-frequency** (so equal musical intervals are equal steps
//! of the abscissa) with the Fritsch–Carlson monotone piecewise cubic Hermite interpolant
//! ("PCHIP", as in Fritsch & Carlson 1980, and in the form Moler's *Numerical Computing with
//! MATLAB*, MATLAB's `pchip` and SciPy's `PchipInterpolator` use):
//!
//! * on each interval the curve is the cubic Hermite polynomial through the two end points with
//!   the slopes chosen at those points;
//! * at an interior point the slope is the weighted harmonic mean of the two neighbouring secant
//!   slopes, with weights `2h_k + h_{k-1}` and `h_k + 2h_{k-1}` (`h` = interval widths), and zero
//!   where the secants change sign or one is zero;
//! * at each end the slope is the three-point, non-centred estimate
//!   `((2h_0 + h_1)·δ_0 − h_0·δ_1) / (h_0 + h_1)`, set to zero if its sign differs from the end
//!   secant `δ_0`, and limited to `3·δ_0` when the first two secants differ in sign; with only two
//!   points the map is the straight line between them.
//!
//! Because the calibration positions must be strictly monotone, every secant has the same sign and
//! every slope lies between 0 and 3 times each adjacent secant. That is Fritsch and Carlson's
//! sufficient condition for a monotone interpolant: between two calibration points the position
//! never leaves the range of those two points (no overshoot), and the map is exact at the points.
//!
//! Positions may increase or decrease with pitch; [`PitchMap::mm_per_cent`] is signed.
//!
//! Nothing here panics, and neither [`PitchMap::position_mm`] nor [`PitchMap::hz_at`] allocates.

use std::fmt;

/// One measured (or modelled) point: pressing at `position_mm` sounds `hz`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationPoint {
    pub hz: f64,
    pub position_mm: f64,
}

/// Why a set of calibration points cannot make a [`PitchMap`].
///
/// The `index` fields are 0-based positions in the `Vec` given to [`PitchMap::new`] (for a
/// calibration file: the order of its `[[point]]` entries); the messages count from 1, as a
/// person reading the file would.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PitchMapError {
    /// Fewer than two points.
    #[error(
        "a pitch map needs at least 2 calibration points (found {count}); add [[point]] entries \
         with hz and position_mm covering the playable range"
    )]
    TooFewPoints { count: usize },
    /// A frequency that is NaN, infinite, zero or negative.
    #[error(
        "calibration point {} has hz = {hz}, which is not a frequency; write a positive number \
         of Hz such as 440",
        ordinal(*index)
    )]
    BadFrequency { index: usize, hz: f64 },
    /// A position that is NaN, infinite, or absurdly large (see [`MAX_POSITION_MM`]).
    #[error(
        "calibration point {} (hz = {hz}) has position_mm = {position_mm}; write a distance in \
         mm (a finite number, at most {:e} in size)",
        ordinal(*index),
        MAX_POSITION_MM
    )]
    BadPosition {
        index: usize,
        hz: f64,
        position_mm: f64,
    },
    /// Two points with the same frequency.
    #[error(
        "calibration points {} and {} both have hz = {hz}; each point must have its own \
         frequency: remove or correct one of them",
        ordinal(*first_index),
        ordinal(*second_index)
    )]
    DuplicateFrequency {
        first_index: usize,
        second_index: usize,
        hz: f64,
    },
    /// Two frequencies so close together that their logarithms are equal in floating point.
    #[error(
        "calibration points {} and {} (hz = {first_hz} and {second_hz}) are too close in \
         frequency to interpolate between; remove one of them",
        ordinal(*first_index),
        ordinal(*second_index)
    )]
    TooClose {
        first_index: usize,
        second_index: usize,
        first_hz: f64,
        second_hz: f64,
    },
    /// A position that breaks the monotone order: in pitch order, it does not move the same way as
    /// the others (or repeats its neighbour's position).
    #[error(
        "calibration point {} (hz = {hz}) is not monotone: position {position_mm} mm after \
         {previous_position_mm} mm (at {previous_hz} Hz); the positions must all increase or all \
         decrease with pitch, and the other points {}",
        ordinal(*index),
        if *increasing { "increase" } else { "decrease" }
    )]
    NotMonotone {
        /// The offending point.
        index: usize,
        hz: f64,
        position_mm: f64,
        /// The point just below it in pitch.
        previous_index: usize,
        previous_hz: f64,
        previous_position_mm: f64,
        /// The direction the rest of the points go in (true: position increases with pitch).
        increasing: bool,
    },
}

/// The largest position magnitude accepted, in mm (a kilometre of instrument), so that no
/// arithmetic on positions can overflow.
pub const MAX_POSITION_MM: f64 = 1e6;

/// 1-based number for messages.
fn ordinal(index: usize) -> usize {
    index.saturating_add(1)
}

/// A monotone Hz → mm map. See the [module documentation](self) for the interpolation.
#[derive(Clone, PartialEq)]
pub struct PitchMap {
    /// Sorted by `hz`, strictly increasing; positions strictly monotone.
    points: Vec<CalibrationPoint>,
    /// `ln(hz)` of each point: the interpolation abscissa.
    log_hz: Vec<f64>,
    /// d(position_mm)/d(ln hz) at each point.
    slopes: Vec<f64>,
    /// True when position increases with pitch.
    increasing: bool,
}

impl fmt::Debug for PitchMap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PitchMap")
            .field("points", &self.points)
            .field("increasing", &self.increasing)
            .finish()
    }
}

/// ln(2)/1200: d(ln hz)/d(cents).
const LN_PER_CENT: f64 = std::f64::consts::LN_2 / 1200.0;

impl PitchMap {
    /// Builds the map from calibration points given in any order.
    ///
    /// Requires at least two points, every `hz` finite and positive, every `position_mm` finite,
    /// no two points with the same `hz`, and positions strictly monotone in pitch (all increasing
    /// or all decreasing).
    pub fn new(points: Vec<CalibrationPoint>) -> Result<PitchMap, PitchMapError> {
        if points.len() < 2 {
            return Err(PitchMapError::TooFewPoints {
                count: points.len(),
            });
        }
        for (index, p) in points.iter().enumerate() {
            if !(p.hz.is_finite() && p.hz > 0.0) {
                return Err(PitchMapError::BadFrequency { index, hz: p.hz });
            }
            if p.position_mm.is_nan() || p.position_mm.abs() > MAX_POSITION_MM {
                return Err(PitchMapError::BadPosition {
                    index,
                    hz: p.hz,
                    position_mm: p.position_mm,
                });
            }
        }

        // Sort, remembering where each point came from so that errors name it as given.
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.sort_by(|&a, &b| points[a].hz.total_cmp(&points[b].hz).then(a.cmp(&b)));

        for w in order.windows(2) {
            let (a, b) = (w[0], w[1]);
            if points[a].hz == points[b].hz {
                return Err(PitchMapError::DuplicateFrequency {
                    first_index: a.min(b),
                    second_index: a.max(b),
                    hz: points[a].hz,
                });
            }
        }

        // The direction is the one most steps take (ties: the first step that moves), so that
        // one bad point is blamed rather than the good ones around it.
        let (mut up, mut down) = (0usize, 0usize);
        let mut first_move = None;
        for w in order.windows(2) {
            let d = points[w[1]].position_mm - points[w[0]].position_mm;
            if d > 0.0 {
                up += 1;
                first_move.get_or_insert(true);
            } else if d < 0.0 {
                down += 1;
                first_move.get_or_insert(false);
            }
        }
        let increasing = match up.cmp(&down) {
            std::cmp::Ordering::Greater => true,
            std::cmp::Ordering::Less => false,
            std::cmp::Ordering::Equal => first_move.unwrap_or(true),
        };
        for w in order.windows(2) {
            let (prev, cur) = (&points[w[0]], &points[w[1]]);
            let d = cur.position_mm - prev.position_mm;
            let ok = if increasing { d > 0.0 } else { d < 0.0 };
            if !ok {
                return Err(PitchMapError::NotMonotone {
                    index: w[1],
                    hz: cur.hz,
                    position_mm: cur.position_mm,
                    previous_index: w[0],
                    previous_hz: prev.hz,
                    previous_position_mm: prev.position_mm,
                    increasing,
                });
            }
        }

        let sorted: Vec<CalibrationPoint> = order.iter().map(|&i| points[i]).collect();
        let log_hz: Vec<f64> = sorted.iter().map(|p| p.hz.ln()).collect();
        for k in 0..log_hz.len() - 1 {
            if log_hz[k + 1] <= log_hz[k] {
                return Err(PitchMapError::TooClose {
                    first_index: order[k].min(order[k + 1]),
                    second_index: order[k].max(order[k + 1]),
                    first_hz: sorted[k].hz,
                    second_hz: sorted[k + 1].hz,
                });
            }
        }
        let ys: Vec<f64> = sorted.iter().map(|p| p.position_mm).collect();
        // Positions are bounded and log-frequency steps non-zero, so every slope is finite.
        let slopes = pchip_slopes(&log_hz, &ys);
        Ok(PitchMap {
            points: sorted,
            log_hz,
            slopes,
            increasing,
        })
    }

    /// The calibration points, sorted by frequency.
    pub fn points(&self) -> &[CalibrationPoint] {
        &self.points
    }

    /// The lowest calibrated frequency.
    pub fn min_hz(&self) -> f64 {
        self.points[0].hz
    }

    /// The highest calibrated frequency.
    pub fn max_hz(&self) -> f64 {
        self.points[self.points.len() - 1].hz
    }

    /// The (smallest, largest) calibrated position in mm.
    pub fn position_range(&self) -> (f64, f64) {
        let a = self.points[0].position_mm;
        let b = self.points[self.points.len() - 1].position_mm;
        (a.min(b), a.max(b))
    }

    /// Whether position increases with pitch.
    pub fn is_increasing(&self) -> bool {
        self.increasing
    }

    /// The press position for `hz`; `None` outside `[min_hz, max_hz]` (or for NaN). Exact at the
    /// calibration points.
    pub fn position_mm(&self, hz: f64) -> Option<f64> {
        let k = self.segment_for_hz(hz)?;
        match k {
            Segment::Knot(i) => Some(self.points[i].position_mm),
            Segment::Inside(k) => {
                let (h, t) = self.locate(k, hz.ln());
                Some(self.eval(k, h, t))
            }
        }
    }

    /// The local slope d(position_mm)/d(cents) at `hz` (signed: negative when position falls as
    /// pitch rises); `None` outside `[min_hz, max_hz]`.
    pub fn mm_per_cent(&self, hz: f64) -> Option<f64> {
        let k = self.segment_for_hz(hz)?;
        let per_ln = match k {
            Segment::Knot(i) => self.slopes[i],
            Segment::Inside(k) => {
                let (h, t) = self.locate(k, hz.ln());
                self.derivative(k, h, t)
            }
        };
        Some(per_ln * LN_PER_CENT)
    }

    /// The frequency that [`position_mm`](Self::position_mm) maps to `position_mm`: the inverse
    /// map, found by safeguarded Newton iteration on the same interpolant, so that
    /// `position_mm(hz_at(p))` equals `p` to about 1e-12 of the position range. `None` outside
    /// [`position_range`](Self::position_range) (or for NaN). Exact at the calibration points.
    pub fn hz_at(&self, position_mm: f64) -> Option<f64> {
        let (lo, hi) = self.position_range();
        if !(position_mm >= lo && position_mm <= hi) {
            return None;
        }
        let n = self.points.len();
        // Number of points at or "before" the target in the direction of travel.
        let i = if self.increasing {
            self.points
                .partition_point(|p| p.position_mm <= position_mm)
        } else {
            self.points
                .partition_point(|p| p.position_mm >= position_mm)
        };
        if i == 0 {
            return None; // unreachable given the range check
        }
        if self.points[i - 1].position_mm == position_mm {
            return Some(self.points[i - 1].hz);
        }
        let k = (i - 1).min(n - 2);
        let y0 = self.points[k].position_mm;
        let y1 = self.points[k + 1].position_mm;
        let h = self.log_hz[k + 1] - self.log_hz[k];
        // Work with g(t) = s·(p(t) − target), increasing in t on [0, 1].
        let s = if self.increasing { 1.0 } else { -1.0 };
        let tol = 4.0 * f64::EPSILON * y0.abs().max(y1.abs()).max((y1 - y0).abs());
        let (mut a, mut b) = (0.0_f64, 1.0_f64);
        let mut t = ((position_mm - y0) / (y1 - y0)).clamp(0.0, 1.0);
        for _ in 0..200 {
            let g = s * (self.eval(k, h, t) - position_mm);
            if g.abs() <= tol {
                break;
            }
            if g < 0.0 {
                a = t;
            } else {
                b = t;
            }
            if b - a <= f64::EPSILON * 2.0 {
                break;
            }
            let dg = s * self.derivative(k, h, t) * h;
            let newton = t - g / dg;
            t = if dg > 0.0 && newton > a && newton < b {
                newton
            } else {
                0.5 * (a + b)
            };
        }
        let hz = (self.log_hz[k] + t * h).exp();
        Some(hz.clamp(self.points[k].hz, self.points[k + 1].hz))
    }

    /// Where `hz` falls: on a calibration point, or inside segment `k` (between points `k` and
    /// `k + 1`). `None` outside the range or for NaN.
    fn segment_for_hz(&self, hz: f64) -> Option<Segment> {
        if !(hz >= self.min_hz() && hz <= self.max_hz()) {
            return None;
        }
        let i = self.points.partition_point(|p| p.hz <= hz);
        if i == 0 {
            return None; // unreachable given the range check
        }
        if self.points[i - 1].hz == hz {
            return Some(Segment::Knot(i - 1));
        }
        Some(Segment::Inside((i - 1).min(self.points.len() - 2)))
    }

    /// Width and local parameter `t ∈ [0, 1]` of `u = ln hz` in segment `k`.
    fn locate(&self, k: usize, u: f64) -> (f64, f64) {
        let h = self.log_hz[k + 1] - self.log_hz[k];
        let t = ((u - self.log_hz[k]) / h).clamp(0.0, 1.0);
        (h, t)
    }

    /// The Hermite cubic of segment `k` at local parameter `t`.
    fn eval(&self, k: usize, h: f64, t: f64) -> f64 {
        let y0 = self.points[k].position_mm;
        let y1 = self.points[k + 1].position_mm;
        let (m0, m1) = (self.slopes[k], self.slopes[k + 1]);
        let t2 = t * t;
        let t3 = t2 * t;
        let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
        let h10 = t3 - 2.0 * t2 + t;
        let h01 = -2.0 * t3 + 3.0 * t2;
        let h11 = t3 - t2;
        h00 * y0 + h10 * h * m0 + h01 * y1 + h11 * h * m1
    }

    /// d(position)/d(ln hz) of segment `k` at local parameter `t`.
    fn derivative(&self, k: usize, h: f64, t: f64) -> f64 {
        let y0 = self.points[k].position_mm;
        let y1 = self.points[k + 1].position_mm;
        let (m0, m1) = (self.slopes[k], self.slopes[k + 1]);
        let t2 = t * t;
        let d00 = 6.0 * t2 - 6.0 * t;
        let d10 = 3.0 * t2 - 4.0 * t + 1.0;
        let d01 = -6.0 * t2 + 6.0 * t;
        let d11 = 3.0 * t2 - 2.0 * t;
        (d00 * y0 + d01 * y1) / h + d10 * m0 + d11 * m1
    }
}

#[derive(Debug, Clone, Copy)]
enum Segment {
    Knot(usize),
    Inside(usize),
}

/// Fritsch–Carlson PCHIP slopes at the points `(x, y)` (`x` strictly increasing, at least 2).
fn pchip_slopes(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
    let delta: Vec<f64> = (0..n - 1).map(|k| (y[k + 1] - y[k]) / h[k]).collect();
    if n == 2 {
        return vec![delta[0], delta[0]];
    }
    let mut m = vec![0.0; n];
    for k in 1..n - 1 {
        let (d0, d1) = (delta[k - 1], delta[k]);
        if d0 == 0.0 || d1 == 0.0 || (d0 > 0.0) != (d1 > 0.0) {
            m[k] = 0.0;
        } else {
            let w1 = 2.0 * h[k] + h[k - 1];
            let w2 = h[k] + 2.0 * h[k - 1];
            m[k] = (w1 + w2) / (w1 / d0 + w2 / d1);
        }
    }
    m[0] = edge_slope(h[0], h[1], delta[0], delta[1]);
    m[n - 1] = edge_slope(h[n - 2], h[n - 3], delta[n - 2], delta[n - 3]);
    // Belt and braces: keep every slope within Fritsch and Carlson's monotone box
    // (0 ≤ m/δ ≤ 3 for both adjacent secants). The formulas above already do for monotone data.
    for k in 0..n {
        let mut limit = f64::INFINITY;
        if k > 0 {
            limit = limit.min(3.0 * delta[k - 1].abs());
        }
        if k < n - 1 {
            limit = limit.min(3.0 * delta[k].abs());
        }
        if m[k].abs() > limit {
            m[k] = limit.copysign(m[k]);
        }
    }
    m
}

/// The end slope: a three-point estimate that keeps the shape (SciPy/MATLAB `pchip`).
/// `h0`, `d0` are the end interval; `h1`, `d1` the next one in.
fn edge_slope(h0: f64, h1: f64, d0: f64, d1: f64) -> f64 {
    let d = ((2.0 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
    if d.signum() != d0.signum() || d == 0.0 {
        0.0
    } else if d0.signum() != d1.signum() && d.abs() > 3.0 * d0.abs() {
        3.0 * d0
    } else {
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pt(hz: f64, position_mm: f64) -> CalibrationPoint {
        CalibrationPoint { hz, position_mm }
    }

    fn three() -> PitchMap {
        PitchMap::new(vec![pt(400.0, 60.0), pt(100.0, 0.0), pt(200.0, 40.0)]).unwrap()
    }

    #[test]
    fn sorts_and_reports_range() {
        let m = three();
        let hz: Vec<f64> = m.points().iter().map(|p| p.hz).collect();
        assert_eq!(hz, vec![100.0, 200.0, 400.0]);
        assert_eq!(m.min_hz(), 100.0);
        assert_eq!(m.max_hz(), 400.0);
        assert_eq!(m.position_range(), (0.0, 60.0));
        assert!(m.is_increasing());
    }

    #[test]
    fn exact_at_points_and_none_outside() {
        let m = three();
        assert_eq!(m.position_mm(100.0), Some(0.0));
        assert_eq!(m.position_mm(200.0), Some(40.0));
        assert_eq!(m.position_mm(400.0), Some(60.0));
        assert_eq!(m.position_mm(99.999), None);
        assert_eq!(m.position_mm(400.001), None);
        assert_eq!(m.position_mm(f64::NAN), None);
        assert_eq!(m.position_mm(f64::INFINITY), None);
        assert_eq!(m.position_mm(-1.0), None);
        assert_eq!(m.hz_at(0.0), Some(100.0));
        assert_eq!(m.hz_at(40.0), Some(200.0));
        assert_eq!(m.hz_at(60.0), Some(400.0));
        assert_eq!(m.hz_at(-0.001), None);
        assert_eq!(m.hz_at(60.001), None);
        assert_eq!(m.hz_at(f64::NAN), None);
        assert_eq!(m.mm_per_cent(f64::NAN), None);
        assert_eq!(m.mm_per_cent(50.0), None);
    }

    #[test]
    fn two_points_are_linear_in_log_frequency() {
        let m = PitchMap::new(vec![pt(100.0, 10.0), pt(400.0, 30.0)]).unwrap();
        // 200 Hz is halfway in log-frequency.
        assert!((m.position_mm(200.0).unwrap() - 20.0).abs() < 1e-12);
        // 20 mm over 2400 cents.
        assert!((m.mm_per_cent(150.0).unwrap() - 20.0 / 2400.0).abs() < 1e-12);
        assert!((m.hz_at(20.0).unwrap() - 200.0).abs() < 1e-9);
    }

    #[test]
    fn decreasing_maps_work_and_slope_is_negative() {
        let m = PitchMap::new(vec![pt(100.0, 150.0), pt(200.0, 90.0), pt(400.0, 50.0)]).unwrap();
        assert!(!m.is_increasing());
        assert_eq!(m.position_range(), (50.0, 150.0));
        let p = m.position_mm(300.0).unwrap();
        assert!(p < 90.0 && p > 50.0);
        assert!(m.mm_per_cent(300.0).unwrap() < 0.0);
        let hz = m.hz_at(p).unwrap();
        assert!((hz - 300.0).abs() < 300.0 * 1e-9, "{hz}");
        assert_eq!(m.hz_at(90.0), Some(200.0));
    }

    #[test]
    fn reproduces_a_hyperbolic_stem_closely() {
        // x = L + a(1 − f_head/f), sampled every semitone over three octaves.
        let (l, a, f_head) = (150.0, 150.0 / 7.0, 1174.659);
        let x = |f: f64| l + a * (1.0 - f_head / f);
        let points = (0..=36)
            .map(|s| {
                let f = f_head / 8.0 * (s as f64 / 12.0).exp2();
                pt(f, x(f))
            })
            .collect();
        let m = PitchMap::new(points).unwrap();
        for i in 0..=360 {
            let f = f_head / 8.0 * (i as f64 / 120.0).exp2();
            let f = f.clamp(m.min_hz(), m.max_hz());
            let p = m.position_mm(f).unwrap();
            assert!((p - x(f)).abs() < 0.01, "{f} Hz: {p} vs {}", x(f));
            let back = m.hz_at(p).unwrap();
            assert!((back - f).abs() <= f * 1e-9, "{f} → {p} → {back}");
            // d x / d cents = a·f_head/f · ln2/1200
            let slope = a * f_head / f * LN_PER_CENT;
            assert!((m.mm_per_cent(f).unwrap() - slope).abs() < slope * 0.02);
        }
    }

    #[test]
    fn no_overshoot_on_a_step() {
        // Flat, then a big jump, then flat: a plain cubic spline would overshoot here.
        let m = PitchMap::new(vec![
            pt(100.0, 0.0),
            pt(110.0, 0.1),
            pt(120.0, 0.2),
            pt(130.0, 50.0),
            pt(140.0, 50.1),
            pt(150.0, 50.2),
        ])
        .unwrap();
        let mut last = f64::NEG_INFINITY;
        for i in 0..=1000 {
            let f = 100.0 * (1.5_f64.ln() * i as f64 / 1000.0).exp();
            let f = f.clamp(100.0, 150.0);
            let p = m.position_mm(f).unwrap();
            assert!(p >= last, "not monotone at {f}");
            assert!((-1e-12..=50.2 + 1e-12).contains(&p));
            last = p;
        }
    }

    #[test]
    fn too_few_points() {
        assert_eq!(
            PitchMap::new(vec![]),
            Err(PitchMapError::TooFewPoints { count: 0 })
        );
        let e = PitchMap::new(vec![pt(100.0, 1.0)]).unwrap_err();
        assert_eq!(e, PitchMapError::TooFewPoints { count: 1 });
        assert!(e.to_string().contains("at least 2"));
    }

    #[test]
    fn bad_values() {
        for hz in [0.0, -5.0, f64::NAN, f64::INFINITY] {
            let e = PitchMap::new(vec![pt(100.0, 1.0), pt(hz, 2.0)]).unwrap_err();
            assert!(
                matches!(e, PitchMapError::BadFrequency { index: 1, .. }),
                "{e:?}"
            );
            assert!(e.to_string().starts_with("calibration point 2 has hz ="));
        }
        for pos in [f64::NAN, f64::NEG_INFINITY] {
            let e = PitchMap::new(vec![pt(100.0, pos), pt(200.0, 2.0)]).unwrap_err();
            assert!(
                matches!(e, PitchMapError::BadPosition { index: 0, .. }),
                "{e:?}"
            );
        }
    }

    #[test]
    fn duplicate_frequency_names_both_points() {
        let e = PitchMap::new(vec![pt(200.0, 1.0), pt(100.0, 0.0), pt(200.0, 2.0)]).unwrap_err();
        assert_eq!(
            e,
            PitchMapError::DuplicateFrequency {
                first_index: 0,
                second_index: 2,
                hz: 200.0
            }
        );
        assert_eq!(
            e.to_string(),
            "calibration points 1 and 3 both have hz = 200; each point must have its own \
             frequency: remove or correct one of them"
        );
    }

    #[test]
    fn non_monotone_blames_the_odd_point() {
        let e = PitchMap::new(vec![
            pt(100.0, 90.0),
            pt(150.0, 75.0),
            pt(200.0, 80.0),
            pt(300.0, 60.0),
            pt(400.0, 50.0),
        ])
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "calibration point 3 (hz = 200) is not monotone: position 80 mm after 75 mm (at 150 \
             Hz); the positions must all increase or all decrease with pitch, and the other \
             points decrease"
        );
        assert!(matches!(
            e,
            PitchMapError::NotMonotone {
                index: 2,
                previous_index: 1,
                increasing: false,
                ..
            }
        ));
        // A repeated position is not strictly monotone.
        let e = PitchMap::new(vec![pt(100.0, 1.0), pt(200.0, 1.0)]).unwrap_err();
        assert!(matches!(e, PitchMapError::NotMonotone { index: 1, .. }));
    }

    /// Random strictly monotone calibration data: (points in shuffled order, increasing?).
    fn monotone_points() -> impl Strategy<Value = Vec<CalibrationPoint>> {
        (
            prop::collection::vec((0.0005_f64..1.0, 0.001_f64..80.0), 1..14),
            20.0_f64..2000.0,
            -300.0_f64..300.0,
            any::<bool>(),
            any::<u64>(),
        )
            .prop_map(|(steps, hz0, y0, up, seed)| {
                let sign = if up { 1.0 } else { -1.0 };
                let mut points = vec![pt(hz0, y0)];
                let (mut hz, mut y) = (hz0, y0);
                for (dlog, dy) in steps {
                    hz *= dlog.exp();
                    y += sign * dy;
                    points.push(pt(hz, y));
                }
                // Deterministic shuffle so that `new` has to sort.
                let n = points.len();
                let mut s = seed | 1;
                for i in (1..n).rev() {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    points.swap(i, (s % (i as u64 + 1)) as usize);
                }
                points
            })
    }

    proptest! {
        #[test]
        fn exact_at_knots(points in monotone_points()) {
            let m = PitchMap::new(points.clone()).unwrap();
            for p in &points {
                prop_assert_eq!(m.position_mm(p.hz), Some(p.position_mm));
                prop_assert_eq!(m.hz_at(p.position_mm), Some(p.hz));
            }
        }

        #[test]
        fn monotone_between_points_without_overshoot(points in monotone_points()) {
            let m = PitchMap::new(points).unwrap();
            let sorted = m.points().to_vec();
            let (lo, hi) = m.position_range();
            let tol = 1e-12 * (hi - lo).max(lo.abs()).max(hi.abs());
            let sign = if m.is_increasing() { 1.0 } else { -1.0 };
            for w in sorted.windows(2) {
                let (a, b) = (w[0], w[1]);
                let (ylo, yhi) = (a.position_mm.min(b.position_mm), a.position_mm.max(b.position_mm));
                let mut last = a.position_mm;
                for i in 1..=64 {
                    let f = (a.hz.ln() + (b.hz.ln() - a.hz.ln()) * i as f64 / 64.0).exp();
                    let f = f.clamp(a.hz, b.hz);
                    let y = m.position_mm(f).unwrap();
                    prop_assert!(sign * (y - last) >= -tol, "not monotone at {} Hz", f);
                    prop_assert!(y >= ylo - tol && y <= yhi + tol, "overshoot at {} Hz: {}", f, y);
                    let slope = m.mm_per_cent(f).unwrap();
                    prop_assert!(sign * slope >= -tol, "slope has the wrong sign at {} Hz", f);
                    last = y;
                }
            }
        }

        #[test]
        fn inverse_round_trip(points in monotone_points(), fractions in prop::collection::vec(0.0_f64..=1.0, 1..20)) {
            let m = PitchMap::new(points).unwrap();
            let (lo, hi) = m.position_range();
            let scale = (hi - lo).max(lo.abs()).max(hi.abs());
            for q in fractions {
                let target = (lo + q * (hi - lo)).clamp(lo, hi);
                let hz = m.hz_at(target).unwrap();
                prop_assert!(hz >= m.min_hz() && hz <= m.max_hz());
                let back = m.position_mm(hz).unwrap();
                prop_assert!((back - target).abs() <= 1e-9 * scale,
                    "{} mm → {} Hz → {} mm", target, hz, back);
                // And from the frequency side: wherever the map is not flat, hz comes back too.
                let f = (m.min_hz().ln() + q * (m.max_hz().ln() - m.min_hz().ln())).exp()
                    .clamp(m.min_hz(), m.max_hz());
                let y = m.position_mm(f).unwrap();
                let f2 = m.hz_at(y).unwrap();
                prop_assert!((m.position_mm(f2).unwrap() - y).abs() <= 1e-9 * scale);
                let per_cent = m.mm_per_cent(f).unwrap().abs();
                if per_cent > 1e-6 * (hi - lo) {
                    prop_assert!((f2 - f).abs() <= 1e-9 * f, "{} Hz → {} mm → {} Hz", f, y, f2);
                }
            }
        }

        #[test]
        fn never_panics(hz in proptest::num::f64::ANY, pos in proptest::num::f64::ANY,
                        raw in prop::collection::vec((proptest::num::f64::ANY, proptest::num::f64::ANY), 0..6)) {
            let m = three();
            let _ = m.position_mm(hz);
            let _ = m.hz_at(pos);
            let _ = m.mm_per_cent(hz);
            let pts = raw.into_iter().map(|(hz, position_mm)| pt(hz, position_mm)).collect();
            if let Ok(m) = PitchMap::new(pts) {
                let _ = m.position_mm(hz);
                let _ = m.hz_at(pos);
                let _ = m.mm_per_cent(hz);
            }
        }
    }
}
