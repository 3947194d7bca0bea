//! The bar check: every bar, in playing order, against the meter, counted the way engravers
//! count bars around pickups, repeat signs, double bars and endings.
//!
//! A bar is a full bar of the meter, with these exceptions, which printed music uses all the
//! time and which are therefore not warnings:
//!
//! * the piece's first bar may be short: a pickup (anacrusis), or exactly as long as a
//!   `\partial` before the first note says;
//! * a sign other than `|` (`|:` `:|` `:|:` `||` `|]` `|1` `:|2`) may split a bar in two: the
//!   part before the sign and the part played after it make one bar together (a section that
//!   ends short before the next section's pickup, an ending that starts in the middle of a bar);
//! * the part before a sign that ends a section may also complete the pickup of the section it
//!   closes, or the piece's pickup: a repeat that goes back to a pickup, or a final bar that
//!   makes a whole bar with the first;
//! * the first bar after such a sign may be short (the pickup of a new section) if the section
//!   ends with the part that completes it, or if a `\partial` right after the sign says how long
//!   it is.
//!
//! A bar never completes itself: `|: c4 d8 :|` in 6/8 is a short bar, however often it repeats.

use std::collections::HashSet;

use crate::diagnostic::{Diagnostic, Span};
use crate::syntax::ast::{BarKind, Meter};
use crate::theory::{self, Frac};

/// The first part of a bar split by a sign, waiting for the part played after the sign.
#[derive(Debug, Clone)]
struct Carry {
    length: Frac,
    /// The sign that split it: where a warning about it points.
    span: Span,
    /// Whether it may stand alone: it completes the pickup of its section or of the piece.
    alone_ok: bool,
}

/// The short first bar of the section being played.
#[derive(Debug, Clone)]
struct Opening {
    length: Frac,
    span: Span,
    /// Completed by the section's end, declared by `\partial`, or already reported.
    settled: bool,
}

/// Where `\partial` may stand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PartialPlace {
    /// Before the first note of the piece.
    PieceStart,
    /// Right after a sign that starts a section (`|:`, `:|`, `||` …).
    SectionStart,
    /// Anywhere else: an error.
    Elsewhere,
}

#[derive(Debug)]
pub(crate) struct BarCheck {
    /// The length counted since the last bar line.
    pos: Frac,
    /// False once a time-based duration (250ms) is in the bar: it cannot be counted.
    metered: bool,
    /// Whether anything has sounded or rested since the last bar line.
    used: bool,
    /// Bars closed so far.
    closed: usize,
    /// The length a `\partial` gave the bar being counted.
    declared: Option<Frac>,
    /// The piece's pickup (the first bar, when short).
    pickup: Option<Frac>,
    /// Whether the bar being counted started right after a sign other than `|`.
    after_sign: bool,
    /// … right after a sign that ends a section (any but `|` and an ending's `|1`).
    after_close: bool,
    /// Whether the bar being counted is where a repeat went back to.
    went_back: bool,
    carry: Option<Carry>,
    opening: Option<Opening>,
    /// A bar inside a repeat is checked on every pass; each is reported once.
    warned: HashSet<usize>,
}

impl BarCheck {
    pub(crate) fn new() -> BarCheck {
        BarCheck {
            pos: Frac::ZERO,
            metered: true,
            used: false,
            closed: 0,
            declared: None,
            pickup: None,
            after_sign: false,
            after_close: false,
            went_back: false,
            carry: None,
            opening: None,
            warned: HashSet::new(),
        }
    }

    /// Whether anything has sounded or rested since the last bar line.
    pub(crate) fn in_bar(&self) -> bool {
        self.used
    }

    /// Adds a note or rest of `whole` whole notes (`None`: a length that cannot be counted).
    pub(crate) fn count(&mut self, whole: Option<Frac>) {
        self.used = true;
        match whole.and_then(|w| self.pos.checked_add(w)) {
            Some(pos) if self.metered => self.pos = pos,
            _ => self.metered = false,
        }
    }

    /// Where a `\partial` written now would stand.
    pub(crate) fn partial_place(&self) -> PartialPlace {
        if self.used {
            PartialPlace::Elsewhere
        } else if self.closed == 0 {
            PartialPlace::PieceStart
        } else if self.after_sign {
            PartialPlace::SectionStart
        } else {
            PartialPlace::Elsewhere
        }
    }

    /// A repeat (or a D.C. or D.S.) goes back: the music that follows continues its section,
    /// and between two bars the return is a section boundary like a repeat sign.
    pub(crate) fn going_back(&mut self) {
        self.went_back = true;
        if !self.used {
            self.after_sign = true;
            self.after_close = true;
        }
    }

    /// `\partial`: the bar that starts here is a pickup of `length`.
    pub(crate) fn declare_pickup(&mut self, length: Frac) {
        self.declared = Some(length);
    }

    /// Checks the bar that a bar line of `kind` at `span` closes.
    pub(crate) fn bar_line(
        &mut self,
        kind: BarKind,
        span: Span,
        meter: Meter,
        diags: &mut Vec<Diagnostic>,
    ) {
        let sign = kind != BarKind::Single;
        let closes = closes_section(kind);
        if !self.used {
            // `|:` right after a bar line: the next bar starts the repeated part.
            self.after_sign |= sign;
            self.after_close |= closes;
            return;
        }
        if self.metered {
            let mut check = Check {
                bars: self,
                bar: theory::bar_length(meter.beats, meter.unit),
                meter,
                diags,
            };
            check.bar(kind, span);
        } else {
            // A bar timed in seconds cannot be counted, nor can a bar split around it.
            self.carry = None;
            self.declared = None;
        }
        self.closed += 1;
        self.pos = Frac::ZERO;
        self.metered = true;
        self.used = false;
        self.after_sign = sign;
        self.after_close = closes;
        self.went_back = false;
    }

    /// At the end of the music: a split bar that was never completed, a section pickup that
    /// nothing completed.
    pub(crate) fn finish(&mut self, meter: Meter, diags: &mut Vec<Diagnostic>) {
        let mut check = Check {
            bars: self,
            bar: theory::bar_length(meter.beats, meter.unit),
            meter,
            diags,
        };
        if let Some(carry) = check.bars.carry.take()
            && !carry.alone_ok
        {
            check.warn(carry.length, &carry.span, true);
        }
        if let Some(opening) = check.bars.opening.take()
            && !opening.settled
        {
            check.warn(opening.length, &opening.span, false);
        }
    }
}

/// Whether a sign ends a section: the music after it starts anew, or goes back (all but `|`
/// and an ending's start `|1`).
fn closes_section(kind: BarKind) -> bool {
    !matches!(kind, BarKind::Single | BarKind::Ending(_))
}

/// One bar being checked.
struct Check<'b> {
    bars: &'b mut BarCheck,
    bar: Frac,
    meter: Meter,
    diags: &'b mut Vec<Diagnostic>,
}

impl Check<'_> {
    fn bar(&mut self, kind: BarKind, span: Span) {
        let pos = self.bars.pos;
        let sign = kind != BarKind::Single;
        let closes = closes_section(kind);
        let after_sign = self.bars.after_sign;
        let carry = self.bars.carry.take();

        if let Some(declared) = self.bars.declared.take() {
            if let Some(carry) = carry
                && carry.length.checked_add(pos) != Some(self.bar)
                && !carry.alone_ok
            {
                self.warn(carry.length, &carry.span, true);
            }
            if pos != declared {
                self.warn_pickup(pos, declared, &span);
            }
            if self.bars.closed == 0 {
                self.bars.pickup = Some(declared);
            } else {
                self.bars.opening = Some(Opening {
                    length: declared,
                    span,
                    settled: true,
                });
            }
            return;
        }

        if self.bars.closed == 0 {
            if pos.to_f64() < self.bar.to_f64() {
                self.bars.pickup = Some(pos);
            } else if pos != self.bar {
                self.warn(pos, &span, false);
            }
            return;
        }

        // The part after a sign that split a bar: with the part before, one bar.
        let mut length = pos;
        let mut split_at = span.clone();
        if let Some(carry) = carry {
            // The same sign again means the same bar again (a one-bar repeat).
            let total = carry.length.checked_add(pos).filter(|_| carry.span != span);
            match total {
                Some(total) if total == self.bar => {
                    if after_sign && pos.to_f64() < self.bar.to_f64() {
                        // The pickup of the section that starts after the sign.
                        self.bars.opening = Some(Opening {
                            length: pos,
                            span: span.clone(),
                            settled: true,
                        });
                    }
                    if closes {
                        self.end_section(self.bar);
                    }
                    return;
                }
                // Split again: an ending that starts in the middle of a split bar.
                Some(total) if sign && total.to_f64() < self.bar.to_f64() => {
                    length = total;
                    split_at = carry.span;
                }
                _ => {
                    if !carry.alone_ok {
                        self.warn(carry.length, &carry.span, true);
                    }
                }
            }
        }

        if length == self.bar {
            if self.bars.after_close
                && !self.bars.went_back
                && let Some(old) = self.bars.opening.take()
                && !old.settled
            {
                // A new section that starts with a full bar has no pickup; the last one's
                // was never completed.
                self.warn(old.length, &old.span, false);
            }
            if closes {
                self.end_section(length);
            }
            return;
        }
        let short = length.to_f64() < self.bar.to_f64();
        if short && sign {
            if closes {
                self.end_section(length);
            }
            let completes =
                |p: Option<Frac>| p.and_then(|p| p.checked_add(length)) == Some(self.bar);
            let alone_ok = completes(self.bars.pickup)
                || completes(self.bars.opening.as_ref().map(|o| o.length));
            self.bars.carry = Some(Carry {
                length,
                span: split_at,
                alone_ok,
            });
            return;
        }
        if short && after_sign {
            // The pickup of a new section: its end must complete it.
            if let Some(old) = self.bars.opening.take()
                && !old.settled
            {
                self.warn(old.length, &old.span, false);
            }
            self.bars.opening = Some(Opening {
                length,
                span,
                settled: false,
            });
            return;
        }
        self.warn(length, &span, false);
        if closes {
            self.end_section(length);
        }
    }

    /// A section ends with a bar (or the part of a bar) `last` long: it completes the section's
    /// pickup, or the pickup is reported.
    fn end_section(&mut self, last: Frac) {
        let bar = self.bar;
        let Some(opening) = self.bars.opening.as_mut() else {
            return;
        };
        if opening.settled {
            return;
        }
        opening.settled = true;
        if opening.length.checked_add(last) != Some(bar) {
            let (length, span) = (opening.length, opening.span.clone());
            self.warn(length, &span, false);
        }
    }

    fn warn(&mut self, length: Frac, span: &Span, split: bool) {
        if !self.bars.warned.insert(span.start) {
            return;
        }
        let unit = self.meter.unit;
        let has = theory::describe_in_beats(length, unit);
        let needs = theory::describe_in_beats(self.bar, unit);
        let meter = format!("{}/{}", self.meter.beats, self.meter.unit);
        let mut d = Diagnostic::warning(
            span.clone(),
            format!("this bar has {has}, but the meter {meter} needs {needs}"),
        )
        .with_help(
            "check the durations in this bar (a rest like r4 fills a gap); --strict makes this an error",
        );
        if split {
            d = d.with_help(
                "a bar that a repeat sign, double bar or ending splits must make a full bar with the music played after the sign (or complete the pickup its repeat goes back to)",
            );
        }
        self.diags.push(d);
    }

    fn warn_pickup(&mut self, length: Frac, declared: Frac, span: &Span) {
        if !self.bars.warned.insert(span.start) {
            return;
        }
        let unit = self.meter.unit;
        self.diags.push(
            Diagnostic::warning(
                span.clone(),
                format!(
                    "the pickup bar has {}, but \\partial says {}",
                    theory::describe_in_beats(length, unit),
                    theory::describe_in_beats(declared, unit)
                ),
            )
            .with_help(
                "check the durations in this bar (a rest like r4 fills a gap); --strict makes this an error",
            ),
        );
    }
}
