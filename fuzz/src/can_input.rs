//! The input format of the `can_reassembly` target: a frame type, then frames, each
//! with its identifier, time step and data. Every byte string parses.

use crate::{Reader, Writer};

/// Every identifier the protocol uses, both directions.
pub const ALL_IDS: [u16; 8] = [0x010, 0x011, 0x020, 0x100, 0x101, 0x200, 0x201, 0x300];

/// Most frames one input feeds.
pub const MAX_FRAMES: usize = 256;

/// One received frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameIn {
    /// Call `expire` before it.
    pub expire: bool,
    /// µs since the previous frame.
    pub dt_us: u64,
    /// 11-bit identifier.
    pub id: u16,
    /// Data (cut to the frame type's 8 or 64 bytes).
    pub data: Vec<u8>,
}

/// A whole input.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct CanInput {
    /// CAN FD (64-byte frames) rather than classic CAN (8).
    pub fd: bool,
    /// The frames.
    pub frames: Vec<FrameIn>,
}

/// Parses an input; never fails.
#[must_use]
pub fn parse(data: &[u8]) -> CanInput {
    let mut r = Reader::new(data);
    let fd = r.u8() & 1 != 0;
    let mut frames = Vec::new();
    while !r.is_empty() && frames.len() < MAX_FRAMES {
        let ctl = r.u8();
        let id = if ctl & 0x08 != 0 { ALL_IDS[usize::from(r.u8()) % ALL_IDS.len()] } else { r.u16() & 0x7FF };
        let dt_us = match (ctl >> 1) & 3 {
            0 => u64::from(r.u8()),
            1 => u64::from(r.u16()),
            2 => u64::from(r.u32()) << 16,
            _ => 0,
        };
        let len = usize::from(r.u8());
        let data = r.bytes(len.min(if fd { 64 } else { 8 })).to_vec();
        frames.push(FrameIn { expire: ctl & 1 != 0, dt_us, id, data });
    }
    CanInput { fd, frames }
}

/// Writes an input in the format [`parse`] reads (identifiers as raw 11-bit values,
/// time steps as u16 µs, or u32 << 16 when larger).
#[must_use]
pub fn encode(input: &CanInput) -> Vec<u8> {
    let mut w = Writer::default();
    w.u8(u8::from(input.fd));
    for f in &input.frames {
        let big = f.dt_us > u64::from(u16::MAX);
        let ctl = u8::from(f.expire) | if big { 2 << 1 } else { 1 << 1 };
        w.u8(ctl).u16(f.id);
        if big {
            w.u32((f.dt_us >> 16) as u32);
        } else {
            w.u16(f.dt_us as u16);
        }
        w.u8(f.data.len() as u8).bytes(&f.data);
    }
    w.0
}
