//! Diagnostics: errors and warnings with a span in a source file, rendered the way a compiler
//! shows them (`file:line:col`, the line, a caret under the span, a hint).
//!
//! Every stage returns its value *and* a list of [`Diagnostic`]s instead of stopping at the first
//! problem, so that one run reports as much as it can.

use std::fmt::Write as _;
use std::ops::Range;

/// A byte range in a source text.
pub type Span = Range<usize>;

/// How bad a diagnostic is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Severity {
    Warning,
    Error,
}

impl Severity {
    pub fn as_str(self) -> &'static str {
        match self {
            Severity::Warning => "warning",
            Severity::Error => "error",
        }
    }
}

/// One problem found in a source file.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnostic {
    pub severity: Severity,
    /// What is wrong, in a musician's words.
    pub message: String,
    /// Where. An empty span points between two characters.
    pub span: Span,
    /// Extra lines: what to do about it, or related places.
    pub help: Vec<String>,
}

impl Diagnostic {
    pub fn error(span: Span, message: impl Into<String>) -> Diagnostic {
        Diagnostic {
            severity: Severity::Error,
            message: message.into(),
            span,
            help: Vec::new(),
        }
    }

    pub fn warning(span: Span, message: impl Into<String>) -> Diagnostic {
        Diagnostic {
            severity: Severity::Warning,
            message: message.into(),
            span,
            help: Vec::new(),
        }
    }

    /// Adds a line of advice.
    pub fn with_help(mut self, help: impl Into<String>) -> Diagnostic {
        self.help.push(help.into());
        self
    }

    pub fn is_error(&self) -> bool {
        self.severity == Severity::Error
    }
}

/// A source file's name and text, with a line index for turning byte offsets into positions.
#[derive(Debug, Clone)]
pub struct SourceFile {
    name: String,
    text: String,
    line_starts: Vec<usize>,
    /// Columns are counted in characters; in ASCII text that is a subtraction.
    ascii: bool,
}

impl SourceFile {
    /// A UTF-8 byte order mark at the start (which some Windows editors write) is kept in the
    /// text, so that spans from any parser of it stay right, but it is not part of line 1:
    /// columns count from after it, and snippets leave it out.
    pub fn new(name: impl Into<String>, text: impl Into<String>) -> SourceFile {
        let text = text.into();
        let first_line = if text.starts_with('\u{feff}') {
            '\u{feff}'.len_utf8()
        } else {
            0
        };
        let line_starts = std::iter::once(first_line)
            .chain(text.match_indices('\n').map(|(i, _)| i + 1))
            .collect();
        SourceFile {
            name: name.into(),
            ascii: text.is_ascii(),
            text,
            line_starts,
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn text(&self) -> &str {
        &self.text
    }

    /// The 1-based line and column (in characters) of byte `offset`.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        self.line_col_near(offset, &mut 0)
    }

    /// [`line_col`](Self::line_col) for offsets looked up mostly in order, as a score's notes
    /// are: `line_hint` (0-based, updated) is where the last lookup was, and that line and the
    /// next are tried before a search of the whole file.
    pub fn line_col_near(&self, offset: usize, line_hint: &mut usize) -> (usize, usize) {
        // An offset inside the byte order mark is the start of line 1.
        let offset = self
            .floor_char_boundary(offset.min(self.text.len()))
            .max(self.line_starts[0]);
        let on = |line: usize| {
            self.line_starts.get(line).is_some_and(|&s| s <= offset)
                && self
                    .line_starts
                    .get(line + 1)
                    .is_none_or(|&next| offset < next)
        };
        let line = if on(*line_hint) {
            *line_hint
        } else if on(*line_hint + 1) {
            *line_hint + 1
        } else {
            self.line_starts.partition_point(|&s| s <= offset) - 1
        };
        *line_hint = line;
        let start = self.line_starts[line];
        let col = if self.ascii {
            offset - start + 1
        } else {
            self.text[start..offset].chars().count() + 1
        };
        (line + 1, col)
    }

    /// The text of 1-based line `line`, without its line ending.
    pub fn line_text(&self, line: usize) -> &str {
        let start = self.line_starts[line - 1];
        let end = self
            .line_starts
            .get(line)
            .map_or(self.text.len(), |&next| next);
        self.text[start..end].trim_end_matches(['\n', '\r'])
    }

    fn floor_char_boundary(&self, mut offset: usize) -> usize {
        while !self.text.is_char_boundary(offset) {
            offset -= 1;
        }
        offset
    }

    /// Renders `diagnostic` like a compiler message:
    ///
    /// ```text
    /// error: expected a duration like 4 or 8., found 'x'
    ///  --> scores/bad.score:3:7
    ///   |
    /// 3 | o4 c4 dx e
    ///   |        ^
    ///   = help: …
    /// ```
    pub fn render(&self, diagnostic: &Diagnostic) -> String {
        let (line, col) = self.line_col(diagnostic.span.start);
        let text = self.line_text(line);
        let number = line.to_string();
        let pad = " ".repeat(number.len());
        // The caret runs under the span's characters on its first line, at least one wide.
        let span_end = diagnostic.span.end.max(diagnostic.span.start);
        let (end_line, end_col) = self.line_col(span_end);
        let width = if end_line == line {
            end_col.saturating_sub(col).max(1)
        } else {
            text.chars().count().saturating_sub(col - 1).max(1)
        };
        // Tabs are shown as single spaces so that the caret lines up; a long line is cut to a
        // window around the span (found by walking characters from the span, so rendering
        // costs the window, not the line).
        const WINDOW: usize = 60;
        let line_start = self.line_starts[line - 1];
        // A span may start on the line's own `\r` or `\n`, which `text` leaves out.
        let at = (self
            .floor_char_boundary(diagnostic.span.start.min(self.text.len()))
            .saturating_sub(line_start))
        .min(text.len());
        let before: Vec<char> = text[..at].chars().rev().take(WINDOW + 1).collect();
        let cut_before = before.len() > WINDOW;
        let shown_before: String = before.iter().take(WINDOW).rev().collect();
        let after_len = width.min(WINDOW) + WINDOW;
        let mut after = text[at..].chars();
        let shown_after: String = after.by_ref().take(after_len).collect();
        let cut_after = after.next().is_some();
        let mut shown = String::new();
        if cut_before {
            shown.push('…');
        }
        shown.push_str(&shown_before);
        shown.push_str(&shown_after);
        if cut_after {
            shown.push('…');
        }
        let shown = shown.replace('\t', " ");
        let caret_col = shown_before.chars().count() + usize::from(cut_before) + 1;
        let width = width.min(WINDOW);
        let mut out = String::new();
        let _ = writeln!(
            out,
            "{}: {}",
            diagnostic.severity.as_str(),
            diagnostic.message
        );
        let _ = writeln!(out, "{pad}--> {}:{line}:{col}", self.name);
        let _ = writeln!(out, "{pad} |");
        let _ = writeln!(out, "{number} | {shown}");
        let _ = writeln!(
            out,
            "{pad} | {}{}",
            " ".repeat(caret_col - 1),
            "^".repeat(width)
        );
        for help in &diagnostic.help {
            let _ = writeln!(out, "{pad} = help: {help}");
        }
        out
    }

    /// `file:line:col: severity: message` on one line, for tools and tests.
    pub fn short(&self, diagnostic: &Diagnostic) -> String {
        let (line, col) = self.line_col(diagnostic.span.start);
        format!(
            "{}:{line}:{col}: {}: {}",
            self.name,
            diagnostic.severity.as_str(),
            diagnostic.message
        )
    }
}

/// Whether any of `diagnostics` is an error.
pub fn has_errors(diagnostics: &[Diagnostic]) -> bool {
    diagnostics.iter().any(Diagnostic::is_error)
}

/// Sorts diagnostics by position and removes exact repeats (a bar inside a repeat is checked
/// once per pass, but its problem should be reported once).
pub fn sort_and_dedup(diagnostics: &mut Vec<Diagnostic>) {
    diagnostics.sort_by(|a, b| {
        (a.span.start, a.span.end, b.severity)
            .cmp(&(b.span.start, b.span.end, a.severity))
            .then_with(|| a.message.cmp(&b.message))
    });
    diagnostics.dedup_by(|a, b| a.span == b.span && a.message == b.message);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_column() {
        let f = SourceFile::new("x.score", "ab\ncdé f\n");
        assert_eq!(f.line_col(0), (1, 1));
        assert_eq!(f.line_col(3), (2, 1));
        assert_eq!(f.line_col(8), (2, 5)); // after the two-byte é
        assert_eq!(f.line_text(2), "cdé f");
        assert_eq!(f.line_col(100), (3, 1));
    }

    #[test]
    fn a_lookup_near_the_last_one_finds_the_same_line_and_column() {
        let text = "c4 d\n\ne é f\ng a b c' d\n\n\nlast";
        let f = SourceFile::new("near.score", text);
        // By counting, independently of the line table.
        let expected = |offset: usize| {
            let before = &text[..offset];
            let line_start = before.rfind('\n').map_or(0, |i| i + 1);
            (
                before.matches('\n').count() + 1,
                text[line_start..offset].chars().count() + 1,
            )
        };
        let offsets: Vec<usize> = (0..=text.len())
            .filter(|&o| text.is_char_boundary(o))
            .collect();
        // Forwards (the usual order), backwards, and jumping about, with one hint throughout.
        let mut jumping = offsets.clone();
        jumping.sort_by_key(|&o| (o * 7919) % 37);
        let mut hint = 0;
        for order in [
            offsets.clone(),
            offsets.iter().rev().copied().collect(),
            jumping,
        ] {
            for offset in order {
                assert_eq!(
                    f.line_col_near(offset, &mut hint),
                    expected(offset),
                    "{offset}"
                );
                assert_eq!(f.line_col(offset), expected(offset), "{offset}");
            }
        }
    }

    #[test]
    fn a_byte_order_mark_is_not_a_column() {
        let f = SourceFile::new("bom.score", "\u{feff}c4 dx\n");
        // The x is byte 7: after the three bytes of the mark, column 5.
        assert_eq!(f.line_col(7), (1, 5));
        assert_eq!(f.line_col(0), (1, 1));
        assert_eq!(f.line_text(1), "c4 dx");
        let text = f.render(&Diagnostic::error(7..8, "expected a duration"));
        assert!(text.contains("1 | c4 dx\n"), "{text}");
        assert!(text.contains("  |     ^\n"), "{text}");
    }

    #[test]
    fn renders_caret_under_span() {
        let f = SourceFile::new("bad.score", "o4 c4 dx e\n");
        let d = Diagnostic::error(7..8, "expected a duration like 4 or 8., found 'x'")
            .with_help("durations are 1 2 4 8 16 32 64");
        let text = f.render(&d);
        assert_eq!(
            text,
            "error: expected a duration like 4 or 8., found 'x'\n \
             --> bad.score:1:8\n  |\n1 | o4 c4 dx e\n  |        ^\n  = help: durations are 1 2 4 8 16 32 64\n"
        );
    }

    #[test]
    fn a_span_on_a_line_ending_renders_after_the_line() {
        // A span starting on the `\r` of a CRLF line ending (found by the robustness tests).
        let f = SourceFile::new("crlf.score", "composer = \"\r\ntempo\n");
        for start in [12, 13] {
            let text = f.render(&Diagnostic::error(start..start + 1, "unclosed string"));
            assert!(text.contains("1 | composer = \"\n"), "{text}");
            assert!(text.contains("  |             ^\n"), "{text}");
        }
    }
}
