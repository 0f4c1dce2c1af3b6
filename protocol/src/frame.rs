//! Serial frames: `0x00 ‖ COBS(postcard(message) ‖ CRC-32) ‖ 0x00`.
//!
//! The leading delimiter ends whatever garbage came before, so a valid frame is received
//! even right after noise; the empty frame it may create is ignored.
//!
//! Encoding uses postcard's flavours: the CRC flavour wraps the COBS flavour, so the
//! CRC bytes are COBS-encoded too. Decoding reverses it: bytes accumulate until a
//! `0x00`, the frame is COBS-decoded in place, then the CRC is checked and the message
//! deserialised, strictly: only its canonical encoding ([`decode_canonical`]); its
//! bytes stay readable ([`FrameDecoder::body`]) for the tag check. The CRC is
//! CRC-32/ISO-HDLC (the common "CRC-32": reflected polynomial 0xEDB88320, check value
//! 0xCBF43926).
//!
//! [`FrameDecoder`] is the untrusted-input boundary: it takes bytes in any chunking,
//! returns whole messages, resynchronises at the next delimiter after garbage, a bad
//! CRC or an oversize frame, counts each kind of error, never panics and never
//! allocates: its buffer is sized from `MaxSize`, not guessed.

use core::marker::PhantomData;

use postcard::ser_flavors::crc::CrcModifier;
use postcard::ser_flavors::{Cobs, Slice};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// The CRC used in frames and for the path upload.
pub const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// `CRC32.checksum(bytes)`, not inlined: one copy of the CRC's loop in a firmware, not
/// one per place a frame is checked or made.
#[must_use]
#[inline(never)]
pub fn crc32(bytes: &[u8]) -> u32 {
    CRC32.checksum(bytes)
}

/// Bytes of a frame (both delimiters included) for a message of at most `max_message` bytes.
#[must_use]
pub const fn max_frame_len(max_message: usize) -> usize {
    cobs::max_encoding_length(max_message + 4) + 2
}

// The canonical-COBS check in `FrameDecoder` needs every frame under 254 bytes.
const _: () = assert!(crate::HOST_FRAME_MAX < 254 && crate::DEVICE_FRAME_MAX < 254);

/// Why a frame was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// Not valid COBS.
    Cobs,
    /// The CRC does not match (or the frame is too short to hold one).
    Crc,
    /// The CRC matched but the bytes are not a message of this type.
    Decode,
    /// Longer than the largest valid frame; dropped up to the next delimiter.
    Oversize,
}

/// Error counts of a [`FrameDecoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Messages delivered.
    pub frames: u32,
    /// Frames that were not valid COBS.
    pub cobs_errors: u32,
    /// Frames whose CRC did not match.
    pub crc_errors: u32,
    /// Frames with a valid CRC that did not decode.
    pub decode_errors: u32,
    /// Frames longer than the buffer.
    pub oversize: u32,
}

/// Encodes `message` as one frame into `buf`; returns the number of bytes of the frame
/// (both delimiters included) at the start of `buf`.
///
/// # Errors
/// `postcard::Error::SerializeBufferFull` when `buf` is too small (use
/// [`max_frame_len`] of the message type's `POSTCARD_MAX_SIZE`).
pub fn encode<T: Serialize + ?Sized>(message: &T, buf: &mut [u8]) -> Result<usize, postcard::Error> {
    let (first, rest) = buf.split_first_mut().ok_or(postcard::Error::SerializeBufferFull)?;
    *first = 0;
    let cobs = Cobs::try_new(Slice::new(rest))?;
    let body = postcard::serialize_with_flavor(message, CrcModifier::new(cobs, CRC32.digest()))?;
    Ok(body.len() + 1)
}

/// [`encode`] of a message already serialised: `body` is its postcard encoding; the
/// frame is the same, `0x00 ‖ COBS(body ‖ CRC-32(body)) ‖ 0x00`. Returns the frame's
/// length at the start of `buf`. (A firmware serialises each message once, for its tag
/// and its frame both, and needs no serialiser for the COBS and CRC flavours.)
///
/// # Errors
/// `postcard::Error::SerializeBufferFull` when `buf` is too small, or when `body` is
/// longer than 249 bytes (every frame of the protocol is under 254: one COBS block).
pub fn encode_serialized(body: &[u8], buf: &mut [u8]) -> Result<usize, postcard::Error> {
    const FULL: postcard::Error = postcard::Error::SerializeBufferFull;
    // One COBS block holds up to 254 bytes: body and CRC in one, so no 0xFF code.
    if body.len() + 4 > 253 {
        return Err(FULL);
    }
    let crc = crc32(body).to_le_bytes();
    *buf.first_mut().ok_or(FULL)? = 0;
    // The code byte of the block being written, and where the next byte goes.
    let mut code_at = 1;
    let mut at = 2;
    for &b in body.iter().chain(crc.iter()) {
        if b == 0 {
            *buf.get_mut(code_at).ok_or(FULL)? = u8::try_from(at - code_at).map_err(|_| FULL)?;
            code_at = at;
        } else {
            *buf.get_mut(at).ok_or(FULL)? = b;
        }
        at += 1;
    }
    *buf.get_mut(code_at).ok_or(FULL)? = u8::try_from(at - code_at).map_err(|_| FULL)?;
    *buf.get_mut(at).ok_or(FULL)? = 0;
    Ok(at + 1)
}

/// Streaming decoder of frames carrying `T`, with a `B`-byte buffer.
#[derive(Debug)]
pub struct FrameDecoder<T, const B: usize> {
    buf: [u8; B],
    len: usize,
    overflow: bool,
    /// Bytes at the start of `buf` of the body of the message last returned; 0 once
    /// another byte is fed.
    body_len: usize,
    stats: DecoderStats,
    _message: PhantomData<fn() -> T>,
}

impl<T: DeserializeOwned, const B: usize> Default for FrameDecoder<T, B> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: DeserializeOwned, const B: usize> FrameDecoder<T, B> {
    /// An empty decoder.
    #[must_use]
    pub const fn new() -> Self {
        Self {
            buf: [0; B],
            len: 0,
            overflow: false,
            body_len: 0,
            stats: DecoderStats { frames: 0, cobs_errors: 0, crc_errors: 0, decode_errors: 0, oversize: 0 },
            _message: PhantomData,
        }
    }

    /// Error counts so far.
    #[must_use]
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// The bytes the message that the last [`FrameDecoder::feed`] returned was decoded
    /// from: its canonical postcard encoding (the frame's CRC and COBS taken off),
    /// empty when the last byte fed returned no message. The tag of a sealed frame is
    /// checked over them ([`crate::Authenticator::open_host_received`]).
    #[must_use]
    pub fn body(&self) -> &[u8] {
        self.buf.get(..self.body_len).unwrap_or(&[])
    }

    /// Feeds one byte; returns a message or a dropped frame's error when `byte` ends a
    /// frame. An empty frame (two delimiters in a row) returns nothing.
    pub fn feed(&mut self, byte: u8) -> Option<Result<T, FrameError>> {
        self.body_len = 0;
        if byte != 0 {
            match self.buf.get_mut(self.len) {
                Some(slot) if !self.overflow => {
                    *slot = byte;
                    self.len += 1;
                }
                _ => self.overflow = true,
            }
            return None;
        }
        let len = core::mem::take(&mut self.len);
        if core::mem::take(&mut self.overflow) {
            self.stats.oversize += 1;
            return Some(Err(FrameError::Oversize));
        }
        if len == 0 {
            return None;
        }
        let result = self.decode(len);
        match result {
            Ok(_) => self.stats.frames += 1,
            Err(FrameError::Cobs) => self.stats.cobs_errors += 1,
            Err(FrameError::Crc) => self.stats.crc_errors += 1,
            Err(FrameError::Decode) => self.stats.decode_errors += 1,
            Err(FrameError::Oversize) => self.stats.oversize += 1,
        }
        Some(result)
    }

    fn decode(&mut self, len: usize) -> Result<T, FrameError> {
        let frame = self.buf.get_mut(..len).ok_or(FrameError::Oversize)?;
        let n = cobs_decode_in_place(frame).ok_or(FrameError::Cobs)?;
        // Canonical COBS only: for frames under 254 bytes the encoding is exactly one
        // byte longer than the data, so a damaged code byte cannot slip through.
        if n + 1 != len {
            return Err(FrameError::Cobs);
        }
        let raw = frame.get(..n).ok_or(FrameError::Cobs)?;
        let Some(body_len) = n.checked_sub(4).filter(|&b| b > 0) else {
            return Err(FrameError::Crc);
        };
        let (body, crc) = raw.split_at_checked(body_len).ok_or(FrameError::Crc)?;
        let mut crc_bytes = [0u8; 4];
        crc_bytes.copy_from_slice(crc);
        if crc32(body) != u32::from_le_bytes(crc_bytes) {
            return Err(FrameError::Crc);
        }
        let message = decode_canonical(body).ok_or(FrameError::Decode)?;
        self.body_len = body_len;
        Ok(message)
    }
}

/// `cobs::decode_in_place` of a frame with no zero byte (the decoder's buffer never
/// holds one), without its indexing (and so without a panic path): the same result on
/// every input, `None` where it returns an error (tested against it).
fn cobs_decode_in_place(buf: &mut [u8]) -> Option<usize> {
    let end = buf.len();
    if end == 0 {
        return None;
    }
    let (mut src, mut dst) = (0, 0);
    while src < end {
        let code = usize::from(*buf.get(src)?);
        if src + code > end && code != 1 {
            return None;
        }
        src += 1;
        for _ in 1..code {
            // `dst <= src` always: the copy moves bytes towards the start.
            *buf.get_mut(dst)? = *buf.get(src)?;
            src += 1;
            dst += 1;
        }
        if code != 0xFF && src < end {
            *buf.get_mut(dst)? = 0;
            dst += 1;
        }
    }
    Some(dst)
}

/// A message from exactly `bytes` in its canonical encoding: every byte used, and
/// encoding the message again would give the same bytes (so an overlong varint, which
/// postcard would read, is refused). One strictness for every link, serial and CAN,
/// host and device. Read by the protocol's own deserialiser (`strict.rs`), which
/// refuses what is not canonical as it reads, so a device needs no serialiser of the
/// messages it receives.
pub fn decode_canonical<T: DeserializeOwned>(bytes: &[u8]) -> Option<T> {
    crate::strict::decode(bytes)
}

/// CRC-32 of path points, each coordinate as its little-endian f32 bytes, in order:
/// what `PathCommit { crc }` carries.
pub fn path_crc(points: impl IntoIterator<Item = [f32; 3]>) -> u32 {
    let mut digest = CRC32.digest();
    for p in points {
        let mut bytes = [0u8; 12];
        for (b, c) in bytes.chunks_exact_mut(4).zip(p) {
            b.copy_from_slice(&c.to_le_bytes());
        }
        digest.update(&bytes);
    }
    digest.finalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same as the `cobs` crate's decoder on every zero-free input: all of them up
    /// to 3 bytes, and pseudo-random ones up to 300 bytes (codes mostly small, so that
    /// valid frames are common).
    #[test]
    fn cobs_decoding_is_the_cobs_crate() {
        let check = |input: &[u8]| {
            let (mut a, mut b) = (input.to_vec(), input.to_vec());
            let ours = cobs_decode_in_place(&mut a);
            let theirs = cobs::decode_in_place(&mut b).ok();
            assert_eq!(ours, theirs, "{input:?}");
            if let Some(n) = ours {
                assert_eq!(a[..n], b[..n], "{input:?}");
            }
        };
        check(&[]);
        for x in 1..=255u8 {
            check(&[x]);
            for y in 1..=255u8 {
                check(&[x, y]);
                for z in [1, 2, 3, 254, 255] {
                    check(&[x, y, z]);
                }
            }
        }
        let mut s = 0x2545_F491_4F6C_DD1Du64;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        for _ in 0..20_000 {
            let len = (next() % 300) as usize;
            let small = next() % 2 == 0;
            let input: Vec<u8> = (0..len)
                .map(|_| {
                    let r = next();
                    let b = if small { (r % 12) as u8 } else { r as u8 };
                    b.max(1)
                })
                .collect();
            check(&input);
        }
    }
}
