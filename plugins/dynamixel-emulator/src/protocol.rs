//! Dynamixel Protocol 2.0 packets, as a servo sees them: the CRC, byte stuffing, a decoder for
//! the instruction packets arriving on the bus and an encoder for status packets (and, for
//! tests and tools, instruction packets).
//!
//! ```text
//! instruction  FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAM… | CRC_L CRC_H
//! status       FF FF FD 00 | ID | LEN_L LEN_H | 55 | ERR | PARAM… | CRC_L CRC_H
//! ```
//!
//! LEN counts the bytes after it (instruction, parameters, CRC) *after* stuffing; the CRC
//! (CRC-16/BUYPASS: polynomial 0x8005, initial 0, no reflection, no final XOR) covers every byte
//! from the header to the last parameter, stuffed. Stuffing: in the instruction and parameters,
//! every `FF FF FD` gets an extra `FD` so that no header appears inside a packet.
//! Source: the ROBOTIS e-Manual's Protocol 2.0 page; the golden packets in the tests are its
//! worked examples.

/// The header every packet starts with.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The broadcast id: every servo executes it; only Ping, Sync Read and Bulk Read answer it.
pub const BROADCAST: u8 = 0xFE;
/// The longest packet body (LEN) the decoder accepts, bytes. A real X servo's receive buffer is
/// smaller; anything longer is noise, not a packet.
pub const MAX_LENGTH: usize = 1024;

/// Instruction codes.
pub mod instruction {
    pub const PING: u8 = 0x01;
    pub const READ: u8 = 0x02;
    pub const WRITE: u8 = 0x03;
    pub const REG_WRITE: u8 = 0x04;
    pub const ACTION: u8 = 0x05;
    pub const FACTORY_RESET: u8 = 0x06;
    pub const REBOOT: u8 = 0x08;
    pub const CLEAR: u8 = 0x10;
    pub const STATUS: u8 = 0x55;
    pub const SYNC_READ: u8 = 0x82;
    pub const SYNC_WRITE: u8 = 0x83;
    pub const BULK_READ: u8 = 0x92;
    pub const BULK_WRITE: u8 = 0x93;
}

/// The error byte of a status packet: an error number in bits 0–6, the alert bit on top.
pub mod error {
    pub const NONE: u8 = 0;
    /// The instruction could not be processed.
    pub const RESULT_FAIL: u8 = 1;
    /// An undefined instruction, or Action without Reg Write.
    pub const INSTRUCTION: u8 = 2;
    /// The packet's CRC does not match.
    pub const CRC: u8 = 3;
    /// The data is outside the range the item supports.
    pub const DATA_RANGE: u8 = 4;
    /// The data is shorter or longer than the item.
    pub const DATA_LENGTH: u8 = 5;
    /// The data is outside the limit set in the control table (Goal Position beyond a
    /// position limit).
    pub const DATA_LIMIT: u8 = 6;
    /// A read-only item written, or an EEPROM item written while the torque is on.
    pub const ACCESS: u8 = 7;
    /// Bit 7: the servo has a hardware error (read Hardware Error Status, address 70).
    pub const ALERT: u8 = 0x80;
}

const fn crc_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

static CRC_TABLE: [u16; 256] = crc_table();

/// The packet CRC of `bytes` (CRC-16, polynomial 0x8005, MSB first, initial value 0).
pub fn crc16(bytes: &[u8]) -> u16 {
    bytes.iter().fold(0u16, |crc, &b| {
        (crc << 8) ^ CRC_TABLE[usize::from((crc >> 8) as u8 ^ b)]
    })
}

/// Appends `body` to `out` with byte stuffing: `FF FF FD` → `FF FF FD FD`.
pub fn stuff_into(body: &[u8], out: &mut Vec<u8>) {
    let mut run = 0u8; // how many bytes of FF FF the output ends with
    for &b in body {
        out.push(b);
        if run >= 2 && b == 0xFD {
            out.push(0xFD);
            run = 0;
        } else if b == 0xFF {
            run = (run + 1).min(2);
        } else {
            run = 0;
        }
    }
}

/// Removes byte stuffing: `FF FF FD FD` → `FF FF FD`.
pub fn unstuff(stuffed: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(stuffed.len());
    let mut i = 0;
    while i < stuffed.len() {
        out.push(stuffed[i]);
        if i + 3 < stuffed.len() && stuffed[i..i + 4] == [0xFF, 0xFF, 0xFD, 0xFD] {
            out.extend_from_slice(&[0xFF, 0xFD]);
            i += 4;
            continue;
        }
        i += 1;
    }
    out
}

/// A packet with its CRC and stuffing undone.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    pub id: u8,
    /// The instruction (`STATUS` for a status packet).
    pub instruction: u8,
    /// The parameters; for a status packet the error byte comes first.
    pub params: Vec<u8>,
}

impl Packet {
    /// A status packet's error byte.
    pub fn error(&self) -> Option<u8> {
        (self.instruction == instruction::STATUS)
            .then(|| self.params.first().copied())
            .flatten()
    }

    /// A status packet's parameters after the error byte.
    pub fn status_params(&self) -> &[u8] {
        if self.instruction == instruction::STATUS && !self.params.is_empty() {
            &self.params[1..]
        } else {
            &self.params
        }
    }
}

/// Encodes a packet: header, id, length, stuffed instruction and parameters, CRC.
pub fn encode(id: u8, instruction: u8, params: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(params.len() + 1);
    body.push(instruction);
    body.extend_from_slice(params);
    let mut out = Vec::with_capacity(HEADER.len() + 5 + body.len() + body.len() / 3);
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&[0, 0]);
    stuff_into(&body, &mut out);
    let length = (out.len() - 7 + 2) as u16;
    out[5..7].copy_from_slice(&length.to_le_bytes());
    let crc = crc16(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Encodes a status packet of servo `id` with `error` and `params`.
pub fn encode_status(id: u8, error: u8, params: &[u8]) -> Vec<u8> {
    let mut all = Vec::with_capacity(params.len() + 1);
    all.push(error);
    all.extend_from_slice(params);
    encode(id, instruction::STATUS, &all)
}

/// What the decoder found on the bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Decoded {
    Packet(Packet),
    /// A complete packet whose CRC does not match (its header's id and instruction, as
    /// received).
    BadCrc {
        id: u8,
        instruction: u8,
    },
}

/// Splits a byte stream into packets. Bytes before a header are skipped; a packet whose CRC
/// fails gives [`Decoded::BadCrc`] and the search resumes one byte after its header, so that a
/// corrupted or cut packet costs only itself.
#[derive(Debug, Default)]
pub struct Decoder {
    buffer: Vec<u8>,
}

impl Decoder {
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// Adds bytes read from the bus.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buffer.extend_from_slice(bytes);
    }

    /// Drops everything buffered (a packet cut off by a silence on the bus).
    pub fn clear(&mut self) {
        self.buffer.clear();
    }

    /// Whether part of a packet is waiting for its rest.
    pub fn is_empty(&self) -> bool {
        self.buffer.is_empty()
    }

    /// The next complete packet, if one has arrived.
    pub fn next_packet(&mut self) -> Option<Decoded> {
        loop {
            let start = self.buffer.windows(HEADER.len()).position(|w| w == HEADER);
            let Some(start) = start else {
                // Keep a tail that may be the start of a header.
                let keep = self.buffer.len().min(HEADER.len() - 1);
                self.buffer.drain(..self.buffer.len() - keep);
                return None;
            };
            self.buffer.drain(..start);
            if self.buffer.len() < 7 {
                return None;
            }
            let length = usize::from(u16::from_le_bytes([self.buffer[5], self.buffer[6]]));
            if !(3..=MAX_LENGTH).contains(&length) {
                self.buffer.drain(..1);
                continue;
            }
            let total = 7 + length;
            if self.buffer.len() < total {
                return None;
            }
            let packet: Vec<u8> = self.buffer.drain(..total).collect();
            let (id, instruction) = (packet[4], packet[7]);
            let crc = u16::from_le_bytes([packet[total - 2], packet[total - 1]]);
            if crc != crc16(&packet[..total - 2]) {
                // Resume after this header: the real next packet may start inside it.
                let mut rest = packet[1..].to_vec();
                rest.extend_from_slice(&self.buffer);
                self.buffer = rest;
                return Some(Decoded::BadCrc { id, instruction });
            }
            let body = unstuff(&packet[7..total - 2]);
            return Some(Decoded::Packet(Packet {
                id,
                instruction,
                params: body[1..].to_vec(),
            }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(text: &str) -> Vec<u8> {
        text.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    #[test]
    fn golden_ping_of_id_1() {
        let golden = hex("FF FF FD 00 01 03 00 01 19 4E");
        assert_eq!(encode(1, instruction::PING, &[]), golden);
        assert_eq!(crc16(&golden[..8]), 0x4E19);
        let mut d = Decoder::new();
        d.push(&golden);
        assert_eq!(
            d.next_packet(),
            Some(Decoded::Packet(Packet {
                id: 1,
                instruction: instruction::PING,
                params: vec![],
            }))
        );
        // Its answer in the manual: model 1030 (0x0406), firmware 38.
        assert_eq!(
            encode_status(1, 0, &[0x06, 0x04, 0x26]),
            hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")
        );
    }

    #[test]
    fn golden_write_512_to_goal_position_of_id_1() {
        let golden = hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89");
        let params = [116u16.to_le_bytes().as_slice(), &512u32.to_le_bytes()].concat();
        assert_eq!(encode(1, instruction::WRITE, &params), golden);
    }

    #[test]
    fn golden_sync_read_of_present_position_of_ids_1_and_2() {
        let golden = hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA");
        assert_eq!(
            encode(BROADCAST, instruction::SYNC_READ, &[0x84, 0, 4, 0, 1, 2]),
            golden
        );
        let mut d = Decoder::new();
        d.push(&golden);
        let Some(Decoded::Packet(p)) = d.next_packet() else {
            panic!("decodes")
        };
        assert_eq!((p.id, p.instruction), (BROADCAST, instruction::SYNC_READ));
        assert_eq!(p.params, vec![0x84, 0, 4, 0, 1, 2]);
    }

    #[test]
    fn golden_sync_write_and_bulk_read_and_read() {
        assert_eq!(
            encode(
                BROADCAST,
                instruction::SYNC_WRITE,
                &hex("74 00 04 00 01 96 00 00 00 02 AA 00 00 00")
            ),
            hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87")
        );
        assert_eq!(
            encode(
                BROADCAST,
                instruction::BULK_READ,
                &hex("01 90 00 02 00 02 92 00 01 00")
            ),
            hex("FF FF FD 00 FE 0D 00 92 01 90 00 02 00 02 92 00 01 00 1A 05")
        );
        assert_eq!(
            encode(1, instruction::READ, &hex("84 00 04 00")),
            hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15")
        );
    }

    #[test]
    fn stuffing_round_trips_and_counts_in_the_length() {
        let params = [0xFF, 0xFF, 0xFD, 0x01, 0xFF, 0xFF, 0xFD];
        let packet = encode(3, instruction::WRITE, &params);
        // Two extra FD bytes, counted by LEN.
        assert_eq!(packet.len(), 4 + 3 + 1 + params.len() + 2 + 2);
        assert_eq!(u16::from_le_bytes([packet[5], packet[6]]), 1 + 7 + 2 + 2);
        assert_eq!(&packet[8..12], &[0xFF, 0xFF, 0xFD, 0xFD]);
        let mut d = Decoder::new();
        d.push(&packet);
        let Some(Decoded::Packet(p)) = d.next_packet() else {
            panic!("decodes")
        };
        assert_eq!(p.params, params);
        assert_eq!(
            unstuff(&[0xFF, 0xFF, 0xFD, 0xFD, 0xFD]),
            vec![0xFF, 0xFF, 0xFD, 0xFD]
        );
    }

    #[test]
    fn the_decoder_skips_garbage_and_reports_a_bad_crc_then_recovers() {
        let ping = encode(1, instruction::PING, &[]);
        let mut bad = ping.clone();
        *bad.last_mut().unwrap() ^= 0x55;
        let mut d = Decoder::new();
        d.push(&[0x00, 0xFF, 0x12]);
        d.push(&bad);
        d.push(&ping[..5]);
        assert_eq!(
            d.next_packet(),
            Some(Decoded::BadCrc {
                id: 1,
                instruction: instruction::PING
            })
        );
        assert_eq!(d.next_packet(), None);
        d.push(&ping[5..]);
        assert!(matches!(d.next_packet(), Some(Decoded::Packet(p)) if p.id == 1));
        assert_eq!(d.next_packet(), None);
    }
}
