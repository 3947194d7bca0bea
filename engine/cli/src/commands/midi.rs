//! `servoscore import` and `servoscore export`, and MIDI files wherever a score is accepted
//! (`read_midi_source`, which `read_source` calls for `.mid`, `.midi` and `.rmi` paths).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::ValueEnum;
use servoscore::SourceFile;
use servoscore_score::midi::{self, ImportOptions, smf};
use servoscore_plugin_sdk::Instrument;
use servoscore_plugin_sdk::pitch::hz_to_midi;

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  servoscore import song.mid -o song.score\n  servoscore import song.mid --track 3 --channel 2 --priority last\n  servoscore import song.mid --transpose auto | less\n  servoscore play song.mid\n\nWithout -o the score is printed. The melody is chosen from the parts (a channel of a track):\ntrack names like melody, lead, vocal or solo, a higher mean pitch, less polyphony and more notes\ncount for a part; channel 10 (drums) is left out unless named. The parts, and what the skyline\ndropped or shortened, are in the score's header comment. Repairs of a damaged file are printed\nas warnings naming the track, the byte offset and the time. See docs/midi.md."
)]
pub struct ImportArgs {
    /// The MIDI file (.mid, .midi, or RIFF .rmi).
    #[arg(value_name = "MIDI")]
    pub file: PathBuf,
    /// Write the score here (atomically) instead of to standard output.
    #[arg(short = 'o', long = "output", value_name = "OUT")]
    pub output: Option<PathBuf>,
    /// Take the melody from this track (counting from 1; all its channels unless --channel).
    #[arg(long, value_name = "N")]
    pub track: Option<usize>,
    /// Take the melody from this channel (1–16; channel 10 is drums).
    #[arg(long, value_name = "N")]
    pub channel: Option<u8>,
    /// Format 2 files: which sequence to read (counting from 1); default the first with notes.
    #[arg(long, value_name = "N")]
    pub sequence: Option<usize>,
    /// Which note plays when several sound at once.
    #[arg(long, value_enum, default_value_t = PriorityArg::Highest)]
    pub priority: PriorityArg,
    /// Move the melody: `auto` (by octaves into the otamatone's range) or a number of semitones.
    #[arg(long, value_name = "auto|N", allow_hyphen_values = true, value_parser = parse_transpose)]
    pub transpose: Option<smf::Transpose>,
    /// Let the automatic choice take channel 10 (drums) too.
    #[arg(long)]
    pub drums: bool,
    /// Ignore the sustain pedal (controller 64): notes end at their note-off.
    #[arg(long)]
    pub no_sustain: bool,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum PriorityArg {
    /// The highest note (the melody on top).
    Highest,
    /// The lowest note (a bass line).
    Lowest,
    /// The newest note.
    Last,
}

#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  servoscore export scores/mary.score -o mary.mid\n  servoscore export scores/otamatone-showcase.score\n  servoscore export song.mid -o cleaned.mid\n\nA type-1 file: a conductor track (title, the score's starting tempo, meter and key) and the\nmelody on channel 1 with its velocities, each note as long as it is pressed, cents and slides\nas pitch bend (its range set by RPN 0). Default output: the score's path with .mid. Importing\nthe file gives back the same notes. See docs/midi.md."
)]
pub struct ExportArgs {
    /// The score file (or a MIDI file, which is imported first).
    #[arg(value_name = "SCORE")]
    pub file: PathBuf,
    /// Where to write the MIDI file (atomically); default the score's path with .mid.
    #[arg(short = 'o', long = "output", value_name = "OUT.mid")]
    pub output: Option<PathBuf>,
}

fn parse_transpose(text: &str) -> Result<smf::Transpose, String> {
    if text == "auto" {
        return Ok(smf::Transpose::Auto);
    }
    match text.trim_start_matches('+').parse::<i32>() {
        Ok(n) if n.abs() <= 48 => Ok(smf::Transpose::Semitones(n)),
        _ => Err(format!(
            "expected `auto` or a number of semitones from -48 to 48, found '{text}'"
        )),
    }
}

/// True when `path` names a MIDI file (by extension).
pub fn is_midi(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "mid" | "midi" | "rmi"))
}

/// The built-in otamatone's range as MIDI numbers, for transposition and range warnings.
fn otamatone_range() -> (f64, f64) {
    let info = servoscore_otamatone::Otamatone::nominal().describe();
    let a4 = servoscore_plugin_sdk::pitch::DEFAULT_A4_HZ;
    (hz_to_midi(info.min_hz, a4), hz_to_midi(info.max_hz, a4))
}

/// Reads and imports `path`, printing every warning to standard error.
fn import_file(path: &Path, options: ImportOptions) -> Result<midi::Imported> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read '{}'", path.display()))?;
    let imported = midi::import(&bytes, &options).map_err(|e| {
        anyhow::anyhow!(
            "'{}' cannot be imported: {e}{}",
            path.display(),
            match e {
                smf::MidiError::NotMidi { .. } | smf::MidiError::BadRiff { .. } =>
                    "\n  help: servoscore reads Standard MIDI Files (.mid, .midi) and RIFF .rmi",
                smf::MidiError::ZeroDivision
                | smf::MidiError::ShortHeader { .. }
                | smf::MidiError::BadFps { .. }
                | smf::MidiError::BadFormat { .. }
                | smf::MidiError::NoTracks =>
                    "\n  help: the file is damaged; export it again from the program that made it",
                _ => "",
            }
        )
    })?;
    for w in &imported.warnings {
        eprintln!("warning: {}: {w}", path.display());
    }
    Ok(imported)
}

/// A MIDI file read as a score: the score text `import` would write (default options).
pub fn read_midi_source(path: &Path) -> Result<SourceFile> {
    let options = ImportOptions {
        reduce: smf::ReduceOptions {
            range: Some(otamatone_range()),
            ..smf::ReduceOptions::default()
        },
        file_name: display_name(path),
        ..ImportOptions::default()
    };
    let imported = import_file(path, options)?;
    Ok(SourceFile::new(
        format!("{} (as imported)", path.display()),
        imported.score,
    ))
}

fn display_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

pub fn import(args: ImportArgs) -> Result<ExitCode> {
    let options = ImportOptions {
        read: smf::ReadOptions {
            sequence: args.sequence,
            sustain: !args.no_sustain,
        },
        reduce: smf::ReduceOptions {
            track: args.track,
            channel: args.channel,
            include_drums: args.drums,
            priority: match args.priority {
                PriorityArg::Highest => smf::Priority::Highest,
                PriorityArg::Lowest => smf::Priority::Lowest,
                PriorityArg::Last => smf::Priority::Last,
            },
            transpose: args.transpose.unwrap_or_default(),
            range: Some(otamatone_range()),
        },
        file_name: display_name(&args.file),
    };
    let imported = import_file(&args.file, options)?;
    let m = &imported.melody;
    let parts: Vec<String> = m
        .chosen
        .iter()
        .map(|&(t, c)| format!("track {} channel {}", t + 1, c + 1))
        .collect();
    let summary = format!(
        "{} notes from {} ({} dropped, {} shortened by the skyline{})",
        imported.notes.len(),
        parts.join(", "),
        m.dropped,
        m.shortened,
        if m.transposed_by != 0 {
            format!("; transposed by {:+}", m.transposed_by)
        } else {
            String::new()
        }
    );
    match &args.output {
        Some(out) => {
            servoscore::files::write_atomic(out, imported.score.as_bytes())
                .with_context(|| format!("cannot write '{}'", out.display()))?;
            eprintln!(
                "imported {}: {summary}; wrote {}",
                args.file.display(),
                out.display()
            );
        }
        None => {
            use std::io::Write;
            eprintln!("imported {}: {summary}", args.file.display());
            match std::io::stdout()
                .lock()
                .write_all(imported.score.as_bytes())
            {
                Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
                    return Err(e).context("cannot write to standard output");
                }
                _ => {}
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

pub fn export(args: ExportArgs) -> Result<ExitCode> {
    let source = if is_midi(&args.file) {
        read_midi_source(&args.file)?
    } else {
        let bytes = std::fs::read(&args.file)
            .with_context(|| format!("cannot read '{}'", args.file.display()))?;
        let text = String::from_utf8(bytes).map_err(|e| {
            anyhow::anyhow!(
                "'{}' is not UTF-8 text (invalid byte at offset {}); save it as UTF-8",
                args.file.display(),
                e.utf8_error().valid_up_to()
            )
        })?;
        SourceFile::new(args.file.display().to_string(), text)
    };
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| args.file.with_extension("mid"));
    if out == args.file {
        anyhow::bail!(
            "'{}' would be overwritten by its own export; give another name with -o",
            out.display()
        );
    }
    let (exported, diags) = match midi::export(&source) {
        Ok(ok) => ok,
        Err(diags) => {
            for d in &diags {
                eprintln!("{}", source.render(d));
            }
            eprintln!("'{}' has errors; nothing was exported", args.file.display());
            return Ok(ExitCode::from(1));
        }
    };
    for d in &diags {
        eprintln!("{}", source.render(d));
    }
    servoscore::files::write_atomic(&out, &exported.bytes)
        .with_context(|| format!("cannot write '{}'", out.display()))?;
    eprintln!(
        "exported {} notes to {}{}",
        exported.notes,
        out.display(),
        if exported.slides_restruck > 0 {
            format!(
                " ({} slide(s) wider than ±24 semitones of pitch bend written as new notes)",
                exported.slides_restruck
            )
        } else {
            String::new()
        }
    );
    Ok(ExitCode::SUCCESS)
}
