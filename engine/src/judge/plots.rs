//! SVG plots of a performance: the fingertip path, commanded against measured (the study's
//! Fig. 12/13), and the detected pitch track over the target notes.
//!
//! Both plots are rendered with plotters' SVG backend into a string and written atomically
//! ([`crate::files::write_atomic`]). Text is emitted as SVG `<text>` elements in the viewer's
//! sans-serif font, so no font files are needed. The input is taken as it comes: non-finite
//! samples are skipped, times and values of unequal length are paired up to the shorter of the
//! two, and empty input gives a valid, empty plot over a default range.

use std::ops::Range;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Size of the fingertip plot (two panels), in pixels.
const FINGERTIP_SIZE: (u32, u32) = (1000, 800);
/// Size of the pitch plot, in pixels.
const PITCH_SIZE: (u32, u32) = (1000, 600);
/// The font family of all text; SVG viewers substitute their own sans-serif font.
const FONT: &str = "sans-serif";
/// Commanded fingertip position.
const COMMANDED: RGBColor = RGBColor(31, 119, 180);
/// Measured fingertip position.
const MEASURED: RGBColor = RGBColor(214, 39, 40);
/// Target notes, drawn as broad bars under the pitch track.
const TARGET: RGBColor = RGBColor(170, 170, 170);
/// The detected pitch track.
const TRACK: RGBColor = RGBColor(31, 119, 180);
/// Note names within an octave, from C.
const NOTE_NAMES: [&str; 12] = [
    "C", "C#", "D", "D#", "E", "F", "F#", "G", "G#", "A", "A#", "B",
];

/// One series of samples over time.
///
/// `times_s[i]` is paired with `values[i]`; extra entries in the longer slice are ignored and
/// pairs with a non-finite time or value are skipped.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    /// The name shown in the legend.
    pub label: &'a str,
    /// Sample times, in seconds.
    pub times_s: &'a [f64],
    /// Sample values, in the plot's unit.
    pub values: &'a [f64],
}

/// A target note: its time span and frequency.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetNote {
    /// When the note starts, in seconds.
    pub start_s: f64,
    /// When the note ends, in seconds.
    pub end_s: f64,
    /// Its frequency, in hertz.
    pub hz: f64,
}

/// Why a plot could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Plotters failed to draw the plot.
    #[error("drawing the plot failed: {0}")]
    Draw(String),
    /// The finished plot could not be written.
    #[error("cannot write the plot to {}: {source}", path.display())]
    Write {
        /// Where the plot was to be written.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: std::io::Error,
    },
}

/// The study's Fig. 12/13: fingertip position along the stem (`y`, mm) and along its normal
/// (`z`, mm), commanded against measured, over time.
///
/// Each of `y` and `z` is `[commanded, measured]`. The SVG holds two panels stacked vertically
/// over the same time axis (top: y, bottom: z), each with its two lines, a legend and labelled
/// axes, under `title`.
pub fn fingertip_svg(
    path: &Path,
    title: &str,
    y: [Series<'_>; 2],
    z: [Series<'_>; 2],
) -> Result<(), PlotError> {
    let time = tight_range(
        y.iter()
            .chain(z.iter())
            .flat_map(|s| finite_points(s).map(|(t, _)| t)),
    );
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, FINGERTIP_SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        let body = root.titled(title, (FONT, 24)).map_err(drawing)?;
        let panels = body.split_evenly((2, 1));
        let axes = [
            ("y: along the stem", "y along the stem (mm)", &y),
            ("z: normal to the surface", "z above the surface (mm)", &z),
        ];
        for (area, (caption, y_desc, series)) in panels.iter().zip(axes) {
            draw_fingertip_panel(area, caption, y_desc, series, time.clone())?;
        }
        root.present().map_err(drawing)?;
    }
    write(path, &svg)
}

/// One panel of two series over time (`[reference, compared]`: e.g. a joint's measured angle
/// against its identified model's), as the fingertip plot draws each axis.
pub fn two_series_svg(
    path: &Path,
    title: &str,
    y_desc: &str,
    series: [Series<'_>; 2],
) -> Result<(), PlotError> {
    let time = tight_range(series.iter().flat_map(|s| finite_points(s).map(|(t, _)| t)));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PITCH_SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        draw_fingertip_panel(&root, title, y_desc, &series, time)?;
        root.present().map_err(drawing)?;
    }
    write(path, &svg)
}

/// The detected pitch track over the target notes.
///
/// `track_times_s[i]` is paired with `track_hz[i]`; `hz = 0` (or any non-positive or
/// non-finite value) means unvoiced and leaves a gap in the track. Target notes are broad grey
/// bars over their time spans. The vertical axis is in semitones, labelled with note names
/// (A4 = 440 Hz, middle C = C4), so it is logarithmic in frequency.
pub fn pitch_svg(
    path: &Path,
    title: &str,
    track_times_s: &[f64],
    track_hz: &[f64],
    targets: &[TargetNote],
) -> Result<(), PlotError> {
    let runs = voiced_runs(track_times_s, track_hz);
    let bars: Vec<(f64, f64, f64)> = targets
        .iter()
        .filter_map(|n| {
            let midi = hz_to_midi(n.hz)?;
            (n.start_s.is_finite() && n.end_s.is_finite()).then_some((n.start_s, n.end_s, midi))
        })
        .collect();

    let time = tight_range(
        track_times_s
            .iter()
            .copied()
            .chain(bars.iter().flat_map(|&(s, e, _)| [s, e])),
    );
    let pitch = semitone_range(
        runs.iter()
            .flatten()
            .map(|&(_, m)| m)
            .chain(bars.iter().map(|&(_, _, m)| m)),
    );
    // One label per semitone while they fit; otherwise plotters picks a step of 2, 5, 10, …,
    // which still lands on whole semitones because the range's ends are whole.
    let y_labels = ((pitch.end - pitch.start) as usize + 1).min(25);

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PITCH_SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 24))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(time, pitch)
            .map_err(drawing)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("pitch (note; A4 = 440 Hz)")
            .y_labels(y_labels)
            .y_label_formatter(&|m: &f64| note_name(*m))
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .max_light_lines(0)
            .draw()
            .map_err(drawing)?;

        let bar_style = TARGET.stroke_width(8);
        chart
            .draw_series(
                bars.iter()
                    .map(|&(s, e, m)| PathElement::new(vec![(s, m), (e, m)], bar_style)),
            )
            .map_err(drawing)?;

        let track_style = TRACK.stroke_width(2);
        // Lines for runs of two or more voiced frames, dots for isolated ones (a one-point
        // polyline would be invisible).
        chart
            .draw_series(
                runs.iter()
                    .filter(|r| r.len() >= 2)
                    .map(|r| PathElement::new(r.clone(), track_style)),
            )
            .map_err(drawing)?;
        chart
            .draw_series(
                runs.iter()
                    .filter(|r| r.len() == 1)
                    .map(|r| Circle::new(r[0], 2, TRACK.filled())),
            )
            .map_err(drawing)?;

        // The bars count towards where the legend goes, sampled along their length.
        let bar_points = bars
            .iter()
            .flat_map(|&(s, e, m)| (0..=16).map(move |k| (s + (e - s) * f64::from(k) / 16.0, m)));
        draw_legend(
            &chart,
            &[("target notes", bar_style), ("detected pitch", track_style)],
            runs.iter().flatten().copied().chain(bar_points),
        )?;
        root.present().map_err(drawing)?;
    }
    write(path, &svg)
}

/// The chart type both plots draw on.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws one panel of the fingertip plot: `series` is `[commanded, measured]`.
fn draw_fingertip_panel(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    caption: &str,
    y_desc: &str,
    series: &[Series<'_>; 2],
    time: Range<f64>,
) -> Result<(), PlotError> {
    let values = padded_range(series.iter().flat_map(|s| finite_points(s).map(|(_, v)| v)));
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 18))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(time, values)
        .map_err(drawing)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(y_desc)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .max_light_lines(0)
        .draw()
        .map_err(drawing)?;
    let styles = [COMMANDED.stroke_width(2), MEASURED.stroke_width(1)];
    for (s, style) in series.iter().zip(styles) {
        chart
            .draw_series(LineSeries::new(finite_points(s), style))
            .map_err(drawing)?;
    }
    draw_legend(
        &chart,
        &[(series[0].label, styles[0]), (series[1].label, styles[1])],
        series.iter().flat_map(finite_points),
    )
}

/// Draws a legend of `entries` (label, line style) in the corner of the chart's plotting area
/// that covers the fewest of `points` (data coordinates), preferring the upper right.
///
/// Plotters' own legend sizes its box from a crude text-width estimate that is too narrow for
/// common fonts, so the box is laid out here with a more generous one.
fn draw_legend(
    chart: &Chart<'_, '_>,
    entries: &[(&str, ShapeStyle)],
    points: impl Iterator<Item = (f64, f64)>,
) -> Result<(), PlotError> {
    const SIZE: i32 = 14;
    const LINE: i32 = 20;
    const SAMPLE: i32 = 24;
    const PAD: i32 = 8;
    const INSET: i32 = 10;
    // About 0.6 em per character: DejaVu Sans' average, wider than Arial or Helvetica.
    let text_w = entries
        .iter()
        .map(|(label, _)| (label.chars().count() as f64 * 0.6 * f64::from(SIZE)).ceil() as i32)
        .max()
        .unwrap_or(0);
    let (w, h) = (
        PAD + SAMPLE + PAD + text_w + PAD,
        PAD * 2 + LINE * entries.len() as i32,
    );

    let area = chart.plotting_area().strip_coord_spec();
    let (x_px, y_px) = chart.plotting_area().get_pixel_range();
    let (area_w, area_h) = (x_px.end - x_px.start, y_px.end - y_px.start);
    let (left, right) = (INSET, area_w - INSET - w);
    let (top, bottom) = (INSET, area_h - INSET - h);
    // Upper right, upper left, lower right, lower left: the first with the fewest points wins.
    let corners = [(right, top), (left, top), (right, bottom), (left, bottom)];
    let mut covered = [0usize; 4];
    for p in points {
        let (px, py) = chart.backend_coord(&p);
        let (px, py) = (px - x_px.start, py - y_px.start);
        for (n, &(x0, y0)) in covered.iter_mut().zip(&corners) {
            if (x0..=x0 + w).contains(&px) && (y0..=y0 + h).contains(&py) {
                *n += 1;
            }
        }
    }
    let best = (0..corners.len()).min_by_key(|&i| covered[i]).unwrap_or(0);
    let (x0, y0) = corners[best];

    let corners = [(x0, y0), (x0 + w, y0 + h)];
    area.draw(&Rectangle::new(corners, WHITE.mix(0.85).filled()))
        .map_err(drawing)?;
    area.draw(&Rectangle::new(corners, BLACK.stroke_width(1)))
        .map_err(drawing)?;
    let text = TextStyle::from((FONT, SIZE).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    for (k, (label, style)) in entries.iter().enumerate() {
        let y = y0 + PAD + LINE * k as i32 + LINE / 2;
        let x = x0 + PAD;
        area.draw(&PathElement::new(vec![(x, y), (x + SAMPLE, y)], *style))
            .map_err(drawing)?;
        area.draw(&Text::new(*label, (x + SAMPLE + PAD, y), text.clone()))
            .map_err(drawing)?;
    }
    Ok(())
}

/// The pairs of `series` whose time and value are both finite.
fn finite_points<'a>(series: &Series<'a>) -> impl Iterator<Item = (f64, f64)> + 'a {
    series
        .times_s
        .iter()
        .zip(series.values)
        .map(|(&t, &v)| (t, v))
        .filter(|(t, v)| t.is_finite() && v.is_finite())
}

/// The pitch track cut at unvoiced or non-finite frames into runs of `(time, MIDI number)`.
fn voiced_runs(times_s: &[f64], hz: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut run = Vec::new();
    for (&t, &f) in times_s.iter().zip(hz) {
        match hz_to_midi(f).filter(|_| t.is_finite()) {
            Some(m) => run.push((t, m)),
            None if !run.is_empty() => runs.push(std::mem::take(&mut run)),
            None => {}
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

/// The MIDI number (fractional) of a frequency; `None` for unvoiced (non-positive) or
/// non-finite frequencies.
fn hz_to_midi(hz: f64) -> Option<f64> {
    let midi = 69.0 + 12.0 * (hz / 440.0).log2();
    (hz > 0.0 && midi.is_finite()).then_some(midi)
}

/// The name of a MIDI number, `C4` for 60; a value between semitones is shown as a number.
fn note_name(midi: f64) -> String {
    let whole = midi.round();
    if (midi - whole).abs() > 1e-6 || whole.abs() > 1e9 {
        return format!("{midi:.1}");
    }
    let n = whole as i64;
    let name = NOTE_NAMES[n.rem_euclid(12) as usize];
    format!("{name}{}", n.div_euclid(12) - 1)
}

/// The smallest and largest of `values`, all finite; `None` for none or a span that overflows.
fn extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    (lo <= hi && (hi - lo).is_finite()).then_some((lo, hi))
}

/// The range of `values` without margins (for time axes); `0..1` when empty, one unit wide
/// around a single value.
fn tight_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    match extent(values) {
        None => 0.0..1.0,
        Some((lo, hi)) if hi - lo < 1e-9 => lo - 0.5..hi + 0.5,
        Some((lo, hi)) => lo..hi,
    }
}

/// The range of `values` with a 5 % margin each side (for value axes); `0..1` when empty, one
/// unit either side of a single value.
fn padded_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    match extent(values) {
        None => 0.0..1.0,
        Some((lo, hi)) if hi - lo < 1e-9 => lo - 1.0..hi + 1.0,
        Some((lo, hi)) => {
            let pad = 0.05 * (hi - lo);
            lo - pad..hi + pad
        }
    }
}

/// A range of whole semitones holding `values` with at least a semitone to spare each side and
/// spanning at least an octave; C4..C5 when empty.
fn semitone_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    let Some((lo, hi)) = extent(values) else {
        return 60.0..72.0;
    };
    let (mut lo, mut hi) = (lo.floor() - 1.0, hi.ceil() + 1.0);
    let short = 12.0 - (hi - lo);
    if short > 0.0 {
        lo -= (short / 2.0).floor();
        hi += (short / 2.0).ceil();
    }
    lo..hi
}

/// Turns a plotters drawing error into a [`PlotError`].
fn drawing<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> PlotError {
    PlotError::Draw(e.to_string())
}

/// Writes the finished SVG to `path` atomically.
fn write(path: &Path, svg: &str) -> Result<(), PlotError> {
    crate::files::write_atomic(path, svg.as_bytes()).map_err(|source| PlotError::Write {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads a plot back and checks that it is an SVG document holding all of `texts`.
    fn read_svg(path: &Path, texts: &[&str]) -> String {
        let svg = std::fs::read_to_string(path).expect("plot written");
        assert!(
            svg.starts_with("<svg"),
            "not an SVG: {}",
            &svg[..svg.len().min(80)]
        );
        assert!(svg.trim_end().ends_with("</svg>"), "SVG not closed");
        for text in texts {
            assert!(svg.contains(text), "missing {text:?}");
        }
        svg
    }

    /// Times and `[y commanded, y measured, z commanded, z measured]` of `n` samples at 200 Hz.
    fn fingertip_data(n: usize) -> [Vec<f64>; 5] {
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.005).collect();
        let y_cmd: Vec<f64> = t.iter().map(|t| 60.0 + 40.0 * (t * 0.7).sin()).collect();
        let y_meas: Vec<f64> = y_cmd.iter().map(|y| y + 0.3).collect();
        let z_cmd: Vec<f64> = t.iter().map(|t| 5.0 * (t * 3.0).cos().max(0.0)).collect();
        let z_meas: Vec<f64> = z_cmd.iter().map(|z| z - 0.2).collect();
        [t, y_cmd, y_meas, z_cmd, z_meas]
    }

    #[test]
    fn fingertip_plot_has_title_labels_legend_and_lines() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("fingertip.svg");
        let [t, mut y_cmd, y_meas, z_cmd, z_meas] = fingertip_data(6000);
        y_cmd[10] = f64::NAN;
        y_cmd[11] = f64::INFINITY;
        let start = std::time::Instant::now();
        fingertip_svg(
            &path,
            "Fig. 12 & <twinkle>",
            [
                Series {
                    label: "commanded",
                    times_s: &t,
                    values: &y_cmd,
                },
                Series {
                    label: "measured",
                    times_s: &t,
                    values: &y_meas,
                },
            ],
            [
                Series {
                    label: "commanded",
                    times_s: &t,
                    values: &z_cmd,
                },
                Series {
                    label: "measured",
                    times_s: &t,
                    values: &z_meas,
                },
            ],
        )
        .expect("plot");
        let elapsed = start.elapsed();
        let svg = read_svg(
            &path,
            &[
                "Fig. 12 &amp; &lt;twinkle&gt;",
                "time (s)",
                "y along the stem (mm)",
                "z above the surface (mm)",
                "commanded",
                "measured",
            ],
        );
        // Four data lines plus the four legend samples at least.
        assert!(svg.matches("<polyline").count() >= 8);
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        eprintln!(
            "6000-point fingertip plot: {} bytes in {elapsed:?}",
            svg.len()
        );
    }

    #[test]
    fn empty_fingertip_plot_is_valid() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("empty.svg");
        let empty = Series {
            label: "commanded",
            times_s: &[],
            values: &[],
        };
        let nan = Series {
            label: "measured",
            times_s: &[f64::NAN],
            values: &[1.0],
        };
        fingertip_svg(&path, "nothing", [empty, nan], [empty, empty]).expect("plot");
        read_svg(&path, &["nothing", "time (s)", "y along the stem (mm)"]);
    }

    #[test]
    fn pitch_plot_has_title_labels_notes_and_gaps() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("pitch.svg");
        let times: Vec<f64> = (0..2500).map(|i| i as f64 * 0.004).collect();
        let hz: Vec<f64> = times
            .iter()
            .enumerate()
            .map(|(i, &t)| match i % 250 {
                0..=19 => 0.0,
                100 => f64::NAN,
                _ => 440.0 * 2f64.powf((t.floor() - 3.0) / 12.0),
            })
            .collect();
        let targets: Vec<TargetNote> = (0..10)
            .map(|k| TargetNote {
                start_s: k as f64,
                end_s: k as f64 + 0.9,
                hz: 440.0 * 2f64.powf((k as f64 - 3.0) / 12.0),
            })
            .collect();
        pitch_svg(&path, "Twinkle pitch", &times, &hz, &targets).expect("plot");
        let svg = read_svg(
            &path,
            &[
                "Twinkle pitch",
                "time (s)",
                "pitch (note",
                "A4",
                "C5",
                "target notes",
                "detected pitch",
            ],
        );
        // 10 notes × 2 voiced runs (split by the NaN) + 10 target bars + 2 legend samples.
        assert!(svg.matches("<polyline").count() >= 32);
        assert!(!svg.contains("NaN"));
    }

    #[test]
    fn empty_pitch_plot_is_valid() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("empty_pitch.svg");
        pitch_svg(&path, "silence", &[], &[], &[]).expect("plot");
        read_svg(&path, &["silence", "time (s)", "C4", "C5"]);
        // All unvoiced, and a target with a nonsense frequency.
        let bad = [TargetNote {
            start_s: 0.0,
            end_s: 1.0,
            hz: -3.0,
        }];
        pitch_svg(&path, "unvoiced", &[0.0, 0.1], &[0.0, 0.0], &bad).expect("plot");
        read_svg(&path, &["unvoiced"]);
    }

    #[test]
    fn extreme_values_do_not_panic() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("extreme.svg");
        let times = [0.0, 1e-12, 1e15, f64::NEG_INFINITY, 3.0];
        let values = [1e300, -1e300, 5e-324, 1.0, f64::NAN];
        let s = Series {
            label: "",
            times_s: &times,
            values: &values,
        };
        let short = Series {
            label: "short",
            times_s: &times[..1],
            values: &values,
        };
        fingertip_svg(&path, "", [s, short], [short, s]).expect("plot");
        read_svg(&path, &["time (s)"]);
        let hz = [1e-300, 1e300, 5e-324, f64::INFINITY, 440.0];
        let odd = [
            TargetNote {
                start_s: 2.0,
                end_s: 1.0,
                hz: 440.0,
            },
            TargetNote {
                start_s: f64::NAN,
                end_s: 1.0,
                hz: 440.0,
            },
        ];
        pitch_svg(&path, "", &times, &hz, &odd).expect("plot");
        read_svg(&path, &["time (s)"]);
    }

    #[test]
    fn missing_directory_is_an_error_naming_the_path() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("no such dir").join("plot.svg");
        let s = Series {
            label: "a",
            times_s: &[0.0, 1.0],
            values: &[0.0, 1.0],
        };
        let e = fingertip_svg(&path, "t", [s, s], [s, s]).expect_err("no directory");
        assert!(matches!(e, PlotError::Write { .. }));
        assert!(e.to_string().contains(&path.display().to_string()), "{e}");
        let e = pitch_svg(&path, "t", &[0.0], &[440.0], &[]).expect_err("no directory");
        assert!(e.to_string().contains(&path.display().to_string()), "{e}");
    }

    #[test]
    fn note_names_and_ranges() {
        assert_eq!(note_name(60.0), "C4");
        assert_eq!(note_name(69.0), "A4");
        assert_eq!(note_name(61.0), "C#4");
        assert_eq!(note_name(-1.0), "B-2");
        assert_eq!(note_name(60.5), "60.5");
        assert_eq!(hz_to_midi(440.0), Some(69.0));
        assert_eq!(hz_to_midi(0.0), None);
        assert_eq!(hz_to_midi(f64::NAN), None);
        assert_eq!(semitone_range([69.0].into_iter()), 63.0..75.0);
        assert_eq!(tight_range(std::iter::empty()), 0.0..1.0);
        assert_eq!(padded_range([2.0].into_iter()), 1.0..3.0);
        assert_eq!(tight_range([f64::MAX, -f64::MAX].into_iter()), 0.0..1.0);
    }
}
