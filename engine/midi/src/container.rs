//! The outer layer of a MIDI file: the RIFF `RMID` wrapper, the `MThd` header and the chunks.
//!
//! Chunk lengths in the wild lie (the research notes measured files whose `MTrk` length is 10
//! bytes short, 50 bytes long, or runs past the end of the file). midly trusts them and loses
//! data without a word, so the chunks are walked here, with their byte offsets, and each
//! length is checked against the file:
//!
//! * a length that runs past the end of the file: the track is what is left of the file;
//! * a length that ends inside the track (the data does not end with End of Track and what
//!   follows is not a chunk id): the track runs on to the next `MTrk` (or the end of the file);
//! * a length that swallows the next chunk (an End of Track followed by `MTrk` inside the
//!   data): the track ends after its End of Track and the next chunk starts there.
//!
//! Each repair is a [`Warning`] naming the track and the byte offset.

use crate::timing::{Division, Fps};
use crate::{MidiError, Warning, WarningKind};

/// What the `MThd` chunk says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// 0 (one track), 1 (simultaneous tracks) or 2 (independent sequences).
    pub format: u16,
    /// The number of tracks the header announces (the file may hold another number).
    pub declared_tracks: u16,
    pub division: Division,
}

/// One track chunk, as found.
#[derive(Debug, Clone, Copy)]
pub struct TrackChunk<'a> {
    /// Offset of the chunk's `MTrk` in the file.
    pub offset: usize,
    /// Offset of the first event byte in the file.
    pub data_offset: usize,
    /// The event bytes (after any repair of the length).
    pub data: &'a [u8],
}

/// The header and track chunks of a file.
#[derive(Debug, Clone)]
pub struct Container<'a> {
    pub header: Header,
    pub tracks: Vec<TrackChunk<'a>>,
    /// True when the file was wrapped in RIFF `RMID`.
    pub rmid: bool,
    pub warnings: Vec<Warning>,
}

const END_OF_TRACK_THEN_CHUNK: &[u8] = b"\xFF\x2F\x00MTrk";

/// Reads the container of `bytes`.
pub fn read(bytes: &[u8]) -> Result<Container<'_>, MidiError> {
    let (smf, base, rmid) = match bytes.get(..4) {
        Some(b"RIFF") => {
            let (smf, base) = unwrap_riff(bytes)?;
            (smf, base, true)
        }
        Some(b"MThd") => (bytes, 0, false),
        _ => {
            return Err(MidiError::NotMidi {
                found: describe_start(bytes),
            });
        }
    };
    if smf.get(..4) != Some(b"MThd".as_slice()) {
        return Err(MidiError::NotMidi {
            found: describe_start(smf),
        });
    }
    let header_len = be_u32(smf, 4).unwrap_or(0) as usize;
    let header_bytes = smf.get(8..).unwrap_or(&[]);
    let header_bytes = &header_bytes[..header_len.min(header_bytes.len())];
    if header_bytes.len() < 6 {
        return Err(MidiError::ShortHeader {
            len: header_bytes.len(),
        });
    }
    let format = u16::from_be_bytes([header_bytes[0], header_bytes[1]]);
    if format > 2 {
        return Err(MidiError::BadFormat { format });
    }
    let declared_tracks = u16::from_be_bytes([header_bytes[2], header_bytes[3]]);
    let division = division(header_bytes[4], header_bytes[5])?;
    let header = Header {
        format,
        declared_tracks,
        division,
    };

    let mut warnings = Vec::new();
    let mut tracks = Vec::new();
    let mut pos = 8 + header_len.min(smf.len() - 8);
    while pos < smf.len() {
        let rest = &smf[pos..];
        if rest.len() < 8 {
            // Trailing CR LF or padding after the last chunk is common and harmless.
            if rest.iter().any(|b| !b.is_ascii_whitespace() && *b != 0) {
                warnings.push(
                    Warning::new(
                        WarningKind::StrayBytes,
                        format!(
                            "{} byte(s) after the last chunk are not a chunk; ignored",
                            rest.len()
                        ),
                    )
                    .offset(base + pos),
                );
            }
            break;
        }
        let id = &rest[..4];
        let len = be_u32(rest, 4).unwrap_or(0) as usize;
        if id == b"MTrk" {
            let index = tracks.len();
            let data_start = pos + 8;
            let declared_end = data_start.saturating_add(len);
            let mut end = declared_end.min(smf.len());
            if declared_end > smf.len()
                && let Some(inner) = find(&smf[data_start..], END_OF_TRACK_THEN_CHUNK)
            {
                // The length runs past the end of the file, but the file goes on with the
                // next track: the length is wrong, not the file. End after the End of Track.
                end = data_start + inner + 3;
                warnings.push(
                    Warning::new(
                        WarningKind::TrackLength,
                        format!(
                            "the track chunk declares {len} bytes, past the end of the file (which ends {} bytes after the chunk header), but its End of Track is followed by the next chunk at byte {:#x}; the track ends there",
                            smf.len() - data_start,
                            base + end
                        ),
                    )
                    .track(index)
                    .offset(base + pos),
                );
            } else if declared_end > smf.len() {
                warnings.push(
                    Warning::new(
                        WarningKind::TrackLength,
                        format!(
                            "the track chunk declares {len} bytes but the file ends after {}: the file is cut short at byte {:#x} ({}); reading what is there",
                            smf.len() - data_start,
                            base + smf.len(),
                            base + smf.len()
                        ),
                    )
                    .track(index)
                    .offset(base + pos),
                );
            } else if let Some(inner) = find(&smf[data_start..end], END_OF_TRACK_THEN_CHUNK) {
                // The length swallows the next chunk: end after the End of Track.
                end = data_start + inner + 3;
                warnings.push(
                    Warning::new(
                        WarningKind::TrackLength,
                        format!(
                            "the track chunk declares {len} bytes but its End of Track is followed by the next chunk at byte {:#x}; the track ends there",
                            base + end
                        ),
                    )
                    .track(index)
                    .offset(base + pos),
                );
            } else if end < smf.len()
                && !looks_like_chunk(&smf[end..])
                && !smf[data_start..end].ends_with(&END_OF_TRACK_THEN_CHUNK[..3])
            {
                // The length ends inside the track: read on to the next chunk.
                let next = find(&smf[end..], b"MTrk").map_or(smf.len(), |i| end + i);
                warnings.push(
                    Warning::new(
                        WarningKind::TrackLength,
                        format!(
                            "the track chunk declares {len} bytes but no chunk starts where it ends (byte {:#x}); the track is read on to byte {:#x}",
                            base + end,
                            base + next
                        ),
                    )
                    .track(index)
                    .offset(base + pos),
                );
                end = next;
            }
            tracks.push(TrackChunk {
                offset: base + pos,
                data_offset: base + data_start,
                data: &smf[data_start..end],
            });
            pos = end;
        } else if id.iter().all(|b| b.is_ascii_alphanumeric()) {
            // An unknown chunk (allowed by the standard): skip it.
            pos = pos.saturating_add(8).saturating_add(len).min(smf.len());
        } else {
            let next = find(&smf[pos..], b"MTrk").map_or(smf.len(), |i| pos + i);
            let trailing_blank = next == smf.len()
                && smf[pos..]
                    .iter()
                    .all(|b| b.is_ascii_whitespace() || *b == 0);
            if !trailing_blank {
                warnings.push(
                    Warning::new(
                        WarningKind::StrayBytes,
                        format!(
                            "{} byte(s) here belong to no chunk; skipped to {}",
                            next - pos,
                            if next == smf.len() {
                                "the end of the file".to_string()
                            } else {
                                format!("the next track at byte {:#x}", base + next)
                            }
                        ),
                    )
                    .offset(base + pos),
                );
            }
            pos = next;
        }
    }
    if tracks.is_empty() {
        return Err(MidiError::NoTracks);
    }
    if tracks.len() != declared_tracks as usize {
        warnings.push(Warning::new(
            WarningKind::TrackCount,
            format!(
                "the header announces {declared_tracks} track(s) but the file holds {}; reading the {} there are",
                tracks.len(),
                tracks.len()
            ),
        ));
    }
    Ok(Container {
        header,
        tracks,
        rmid,
        warnings,
    })
}

/// The time division from the header's last two bytes.
fn division(hi: u8, lo: u8) -> Result<Division, MidiError> {
    if hi & 0x80 != 0 {
        let fps = match hi as i8 {
            -24 => Fps::Fps24,
            -25 => Fps::Fps25,
            -29 => Fps::Fps29_97,
            -30 => Fps::Fps30,
            other => return Err(MidiError::BadFps { fps: other }),
        };
        if lo == 0 {
            return Err(MidiError::ZeroTicksPerFrame {
                fps: match fps {
                    Fps::Fps24 => "24",
                    Fps::Fps25 => "25",
                    Fps::Fps29_97 => "29.97",
                    Fps::Fps30 => "30",
                },
            });
        }
        Ok(Division::Smpte { fps, subframes: lo })
    } else {
        match u16::from_be_bytes([hi, lo]) {
            0 => Err(MidiError::ZeroDivision),
            ppq => Ok(Division::Ppq(ppq)),
        }
    }
}

/// The SMF inside a RIFF `RMID` file, and its offset in the file.
fn unwrap_riff(bytes: &[u8]) -> Result<(&[u8], usize), MidiError> {
    if bytes.get(8..12) != Some(b"RMID".as_slice()) {
        return Err(MidiError::BadRiff {
            reason: "the RIFF form type is not 'RMID'",
        });
    }
    let mut pos = 12;
    while pos + 8 <= bytes.len() {
        let id = &bytes[pos..pos + 4];
        let len = u32::from_le_bytes([
            bytes[pos + 4],
            bytes[pos + 5],
            bytes[pos + 6],
            bytes[pos + 7],
        ]) as usize;
        let start = pos + 8;
        let end = start.saturating_add(len).min(bytes.len());
        if id == b"data" {
            return Ok((&bytes[start..end], start));
        }
        // RIFF chunks are padded to an even length.
        pos = end + (len & 1);
    }
    Err(MidiError::BadRiff {
        reason: "no 'data' chunk",
    })
}

/// True when `rest` starts with something shaped like a chunk header (4 ASCII letters or
/// digits).
fn looks_like_chunk(rest: &[u8]) -> bool {
    rest.len() >= 8 && rest[..4].iter().all(|b| b.is_ascii_alphanumeric())
        || rest.iter().all(|b| b.is_ascii_whitespace() || *b == 0)
}

fn be_u32(bytes: &[u8], at: usize) -> Option<u32> {
    let b = bytes.get(at..at + 4)?;
    Some(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
}

/// The first position of `needle` in `haystack` (SIMD: every track's bytes are searched for
/// an End of Track followed by the next chunk).
pub(crate) fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    if needle.is_empty() {
        return None;
    }
    memchr::memmem::find(haystack, needle)
}

fn describe_start(bytes: &[u8]) -> String {
    let start = &bytes[..bytes.len().min(4)];
    if start.is_empty() {
        "nothing (the file is empty)".to_string()
    } else if start.iter().all(|b| b.is_ascii_graphic()) {
        format!("'{}'", String::from_utf8_lossy(start))
    } else {
        let hex: Vec<String> = start.iter().map(|b| format!("{b:02x}")).collect();
        format!("the bytes {}", hex.join(" "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn find_locates_needles() {
        assert_eq!(find(b"abcMTrk", b"MTrk"), Some(3));
        assert_eq!(find(b"MTr", b"MTrk"), None);
        assert_eq!(find(b"MMTrk", b"MTrk"), Some(1));
    }

    #[test]
    fn division_zero_is_refused() {
        assert_eq!(division(0, 0), Err(MidiError::ZeroDivision));
        assert_eq!(
            division(0xE7, 0),
            Err(MidiError::ZeroTicksPerFrame { fps: "25" })
        );
        assert_eq!(division(0, 96), Ok(Division::Ppq(96)));
        assert_eq!(
            division(0xE3, 4),
            Ok(Division::Smpte {
                fps: Fps::Fps29_97,
                subframes: 4
            })
        );
    }
}
