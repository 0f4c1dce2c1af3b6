//! CAN mapping: classic CAN (8-byte frames) and CAN FD (64-byte frames), 11-bit
//! identifiers, over the `embedded-can` [`Frame`] trait.
//!
//! # Identifiers
//! Lower identifiers win arbitration, so the safety messages come first.
//!
//! | id | direction | messages |
//! |---|---|---|
//! | `0x010` | host → device | `EStop` |
//! | `0x011` | host → device | `Stop` |
//! | `0x020` | device → host | `Fault`, `EStopInput` |
//! | `0x100` | host → device | `Pose` |
//! | `0x101` | device → host | `Twist` |
//! | `0x200` | host → device | `Hello`, `Configure`, `PathBegin`, `PathPoints`, `PathCommit`, `Start`, `Reset`, `Heartbeat` |
//! | `0x201` | device → host | `Ready`, `HelloAck`, `Ack`, `Nack`, `Report` |
//! | `0x300` | device → host | `Telemetry` |
//!
//! # Segmentation
//! The message is postcard-encoded (no COBS: CAN frames are already delimited). The
//! first data byte of every frame is a header:
//!
//! - **single** `0x00`, then a length byte `n`, then `n` message bytes. Used when
//!   `n + 2` fits the frame: up to 6 bytes on classic CAN (`EStop`, `Stop`, `Start`, …),
//!   up to 62 on CAN FD (every message but `Configure` and `PathPoints`).
//! - **first** `0x40`, then the total length `t` (u16 little-endian) of the message
//!   *plus its CRC-32* (4 bytes, little-endian, the same CRC as serial frames), then
//!   the first bytes.
//! - **consecutive** `0x80 | seq` (`seq` = 1, 2, … modulo 64), then the next bytes.
//!
//! The receiver reassembles per identifier. A consecutive frame whose `seq` is not the
//! next one (lost, repeated or reordered), a message not complete within
//! [`REASSEMBLY_TIMEOUT_US`], a CRC that does not match, or a message whose kind does
//! not belong to its identifier is dropped and counted: a damaged message is rejected,
//! never delivered wrong. CAN FD frames are padded with zeros to the next valid FD
//! length (12, 16, 20, 24, 32, 48, 64).

use embedded_can::{Frame, Id, StandardId};
use postcard::experimental::max_size::MaxSize;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::auth::{DeviceFrame, HostFrame};

use crate::messages::{DeviceMessage, HostMessage};

/// `EStop`.
pub const ID_ESTOP: u16 = 0x010;
/// `Stop`.
pub const ID_STOP: u16 = 0x011;
/// `Fault` and `EStopInput`.
pub const ID_FAULT: u16 = 0x020;
/// `Pose`.
pub const ID_POSE: u16 = 0x100;
/// `Twist`.
pub const ID_TWIST: u16 = 0x101;
/// The other host → device messages.
pub const ID_HOST_CONTROL: u16 = 0x200;
/// `Ready`, `HelloAck`, `Ack`, `Nack`.
pub const ID_DEVICE_CONTROL: u16 = 0x201;
/// `Telemetry`.
pub const ID_TELEMETRY: u16 = 0x300;

/// A multi-frame message must complete within this after its first frame, µs.
pub const REASSEMBLY_TIMEOUT_US: u64 = 20_000;

/// Largest message of either direction plus its CRC, bytes.
pub const MESSAGE_BUF: usize = max(HostFrame::POSTCARD_MAX_SIZE, DeviceFrame::POSTCARD_MAX_SIZE) + 4;
/// Largest number of frames one message takes on classic CAN.
pub const MAX_SEGMENTS: usize = MESSAGE_BUF.div_ceil(7) + 1;

const fn max(a: usize, b: usize) -> usize {
    if a > b { a } else { b }
}

/// A message that knows its CAN identifier.
pub trait CanMessage: Serialize + DeserializeOwned {
    /// Every identifier messages of this direction travel on: a receiver ignores any
    /// other before it costs a reassembly slot.
    const IDS: &'static [u16];
    /// The identifier this message travels on.
    fn can_id(&self) -> u16;
}

impl CanMessage for HostMessage {
    const IDS: &'static [u16] = &[ID_ESTOP, ID_STOP, ID_POSE, ID_HOST_CONTROL];

    fn can_id(&self) -> u16 {
        match self {
            Self::EStop => ID_ESTOP,
            Self::Stop => ID_STOP,
            Self::Pose(_) => ID_POSE,
            _ => ID_HOST_CONTROL,
        }
    }
}

impl CanMessage for HostFrame {
    const IDS: &'static [u16] = HostMessage::IDS;

    fn can_id(&self) -> u16 {
        self.message().can_id()
    }
}

impl CanMessage for DeviceFrame {
    const IDS: &'static [u16] = DeviceMessage::IDS;

    fn can_id(&self) -> u16 {
        self.message().can_id()
    }
}

impl CanMessage for DeviceMessage {
    const IDS: &'static [u16] = &[ID_FAULT, ID_TWIST, ID_DEVICE_CONTROL, ID_TELEMETRY];

    fn can_id(&self) -> u16 {
        match self {
            Self::Fault { .. } | Self::EStopInput { .. } => ID_FAULT,
            Self::Twist(_) => ID_TWIST,
            Self::Telemetry(_) => ID_TELEMETRY,
            _ => ID_DEVICE_CONTROL,
        }
    }
}

/// A CAN data frame with an 11-bit identifier and up to `B` data bytes: 8 for classic
/// CAN, 64 for CAN FD. Implements [`embedded_can::Frame`]; extended identifiers and
/// remote frames are not used by the protocol and cannot be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanFrame<const B: usize> {
    id: StandardId,
    len: u8,
    data: [u8; B],
}

/// Classic CAN frame.
pub type ClassicFrame = CanFrame<8>;
/// CAN FD frame.
pub type FdFrame = CanFrame<64>;

impl<const B: usize> Frame for CanFrame<B> {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        let Id::Standard(id) = id.into() else {
            return None;
        };
        let mut buf = [0u8; B];
        buf.get_mut(..data.len())?.copy_from_slice(data);
        Some(Self { id, len: u8::try_from(data.len()).ok()?, data: buf })
    }

    fn new_remote(_id: impl Into<Id>, _dlc: usize) -> Option<Self> {
        None
    }

    fn is_extended(&self) -> bool {
        false
    }

    fn is_remote_frame(&self) -> bool {
        false
    }

    fn id(&self) -> Id {
        Id::Standard(self.id)
    }

    fn dlc(&self) -> usize {
        usize::from(self.len)
    }

    fn data(&self) -> &[u8] {
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }
}

/// Why a message could not be sent or was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CanError {
    /// The message did not serialise (cannot happen for protocol messages).
    Encode,
    /// The frame type cannot hold the data.
    FrameTooSmall,
    /// Not a standard identifier, or a remote frame.
    ForeignFrame,
    /// A header or length that the protocol never sends.
    Malformed,
    /// A consecutive frame out of sequence (lost, repeated or reordered).
    Sequence,
    /// A multi-frame message did not complete in time.
    Timeout,
    /// The reassembled message's CRC does not match.
    Crc,
    /// The bytes are not a message of this direction.
    Decode,
    /// The message's kind does not travel on the identifier it came on.
    IdMismatch,
    /// A frame capacity that is no CAN or CAN FD data length of at least 8 bytes.
    BadCapacity,
}

/// Error counts of a [`Reassembler`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CanStats {
    /// Messages delivered.
    pub messages: u32,
    /// Frames out of sequence.
    pub sequence_errors: u32,
    /// Reassemblies that timed out.
    pub timeouts: u32,
    /// CRC mismatches.
    pub crc_errors: u32,
    /// Other rejected frames (malformed, foreign, undecodable, wrong identifier).
    pub other_errors: u32,
}

const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

fn padded_len(n: usize, fd: bool) -> usize {
    if fd { FD_LENGTHS.iter().copied().find(|&l| l >= n).unwrap_or(n) } else { n }
}

/// Splits `message` into frames of type `F` that carry at most `capacity` data bytes:
/// 8 for classic CAN, 64 for CAN FD.
///
/// # Errors
/// [`CanError`] if the message does not serialise or `F` cannot hold `capacity` bytes.
pub fn segment<M: CanMessage, F: Frame>(
    message: &M,
    capacity: usize,
) -> Result<heapless::Vec<F, MAX_SEGMENTS>, CanError> {
    if !FD_LENGTHS.contains(&capacity) || capacity < 8 {
        return Err(CanError::BadCapacity);
    }
    let mut buf = [0u8; MESSAGE_BUF];
    let n = crate::to_slice_len(message, &mut buf).ok_or(CanError::Encode)?;
    segment_serialized(message.can_id(), buf.get(..n).ok_or(CanError::Encode)?, capacity)
}

/// [`segment`] of a message already serialised: `bytes` is its postcard encoding and
/// `id` its identifier ([`CanMessage::can_id`]); the frames are the same. (A firmware
/// serialises each message once, for its tag and its frames both.)
///
/// # Errors
/// [`CanError`]: `bytes` longer than a message can be, or `F` cannot hold `capacity`
/// bytes.
pub fn segment_serialized<F: Frame>(
    id: u16,
    bytes: &[u8],
    capacity: usize,
) -> Result<heapless::Vec<F, MAX_SEGMENTS>, CanError> {
    if !FD_LENGTHS.contains(&capacity) || capacity < 8 {
        return Err(CanError::BadCapacity);
    }
    let fd = capacity > 8;
    let id = StandardId::new(id).ok_or(CanError::Malformed)?;
    let n = bytes.len();
    let mut buf = [0u8; MESSAGE_BUF];
    buf.get_mut(..n).ok_or(CanError::Encode)?.copy_from_slice(bytes);
    let mut frames = heapless::Vec::new();
    let mut chunk = [0u8; 64];
    let push = |frames: &mut heapless::Vec<F, MAX_SEGMENTS>, data: &[u8]| -> Result<(), CanError> {
        let frame = F::new(id, data).ok_or(CanError::FrameTooSmall)?;
        frames.push(frame).map_err(|_| CanError::FrameTooSmall)
    };
    if n + 2 <= capacity {
        let header = [0x00, u8::try_from(n).map_err(|_| CanError::Encode)?];
        let len = padded_len(n + 2, fd);
        let out = chunk.get_mut(..len).ok_or(CanError::FrameTooSmall)?;
        out.fill(0);
        out.get_mut(..2).ok_or(CanError::FrameTooSmall)?.copy_from_slice(&header);
        out.get_mut(2..2 + n).ok_or(CanError::FrameTooSmall)?.copy_from_slice(buf.get(..n).ok_or(CanError::Encode)?);
        push(&mut frames, out)?;
        return Ok(frames);
    }
    let crc = crate::frame::crc32(buf.get(..n).ok_or(CanError::Encode)?);
    buf.get_mut(n..n + 4).ok_or(CanError::Encode)?.copy_from_slice(&crc.to_le_bytes());
    let total = n + 4;
    let total16 = u16::try_from(total).map_err(|_| CanError::Encode)?.to_le_bytes();
    let mut sent = 0usize;
    let mut seq = 0u8;
    while sent < total {
        let header: &[u8] = if seq == 0 { &[0x40, total16[0], total16[1]] } else { &[0x80 | (seq & 0x3F)] };
        let room = capacity.checked_sub(header.len()).ok_or(CanError::FrameTooSmall)?;
        let take = room.min(total - sent);
        let len = padded_len(header.len() + take, fd);
        let out = chunk.get_mut(..len).ok_or(CanError::FrameTooSmall)?;
        out.fill(0);
        out.get_mut(..header.len()).ok_or(CanError::FrameTooSmall)?.copy_from_slice(header);
        out.get_mut(header.len()..header.len() + take)
            .ok_or(CanError::FrameTooSmall)?
            .copy_from_slice(buf.get(sent..sent + take).ok_or(CanError::Encode)?);
        push(&mut frames, out)?;
        sent += take;
        seq = (seq + 1) % 64;
    }
    Ok(frames)
}

#[derive(Debug, Clone)]
struct Slot {
    id: u16,
    buf: [u8; MESSAGE_BUF],
    total: usize,
    received: usize,
    next_seq: u8,
    started_us: u64,
}

/// Reassembles messages of type `M` from frames, with `S` identifiers in flight at once.
#[derive(Debug, Clone)]
pub struct Reassembler<M, const S: usize = 4> {
    slots: heapless::Vec<Slot, S>,
    /// The body of the message last returned (its first `body_len` bytes; 0 once
    /// another frame is pushed): [`Reassembler::body`].
    body: [u8; MESSAGE_BUF],
    body_len: usize,
    stats: CanStats,
    _message: core::marker::PhantomData<fn() -> M>,
}

impl<M: CanMessage, const S: usize> Default for Reassembler<M, S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<M: CanMessage, const S: usize> Reassembler<M, S> {
    /// Empty.
    #[must_use]
    pub const fn new() -> Self {
        Self {
            slots: heapless::Vec::new(),
            body: [0; MESSAGE_BUF],
            body_len: 0,
            stats: CanStats { messages: 0, sequence_errors: 0, timeouts: 0, crc_errors: 0, other_errors: 0 },
            _message: core::marker::PhantomData,
        }
    }

    /// Error counts so far.
    #[must_use]
    pub fn stats(&self) -> CanStats {
        self.stats
    }

    /// Drops reassemblies older than [`REASSEMBLY_TIMEOUT_US`].
    pub fn expire(&mut self, now_us: u64) {
        let before = self.slots.len();
        self.slots.retain(|s| now_us.saturating_sub(s.started_us) <= REASSEMBLY_TIMEOUT_US);
        self.stats.timeouts += u32::try_from(before - self.slots.len()).unwrap_or(u32::MAX);
    }

    /// The bytes the message that the last [`Reassembler::push`] returned was decoded
    /// from: its canonical postcard encoding (the CRC taken off), empty when the last
    /// frame pushed completed no message. The tag of a sealed frame is checked over
    /// them ([`crate::Authenticator::open_host_received`]).
    #[must_use]
    pub fn body(&self) -> &[u8] {
        self.body.get(..self.body_len).unwrap_or(&[])
    }

    /// Takes one frame received at `now_us`; returns a message when one completes, or
    /// the reason a frame or a message was dropped.
    pub fn push<F: Frame>(&mut self, frame: &F, now_us: u64) -> Option<Result<M, CanError>> {
        self.body_len = 0;
        let result = self.push_inner(frame, now_us)?;
        match &result {
            Ok(_) => self.stats.messages += 1,
            Err(CanError::Sequence) => self.stats.sequence_errors += 1,
            Err(CanError::Timeout) => self.stats.timeouts += 1,
            Err(CanError::Crc) => self.stats.crc_errors += 1,
            Err(_) => self.stats.other_errors += 1,
        }
        Some(result)
    }

    /// The message in `bytes`, on identifier `id`; its bytes kept for [`Reassembler::body`].
    fn decode_checked(&mut self, bytes: &[u8], id: u16) -> Result<M, CanError> {
        let message: M = crate::frame::decode_canonical(bytes).ok_or(CanError::Decode)?;
        if message.can_id() != id {
            return Err(CanError::IdMismatch);
        }
        // Always fits: `bytes` is a frame's data or a slot's buffer, at most `MESSAGE_BUF`.
        if let Some(kept) = self.body.get_mut(..bytes.len()) {
            kept.copy_from_slice(bytes);
            self.body_len = bytes.len();
        }
        Ok(message)
    }

    /// `swap_remove` of the slot for `id`, by a swap of two distinct slots and a pop
    /// (heapless's `swap_remove` moves with `ptr::copy`: a `memmove`, 1.6 KB of a
    /// firmware that has no other).
    fn take_slot(&mut self, id: u16) -> Option<Slot> {
        let i = self.slots.iter().position(|s| s.id == id)?;
        let last = self.slots.len().checked_sub(1)?;
        if let Some((before, from)) = self.slots.split_at_mut_checked(last)
            && let (Some(a), Some(b)) = (before.get_mut(i), from.first_mut())
        {
            core::mem::swap(a, b);
        }
        self.slots.pop()
    }

    fn push_inner<F: Frame>(&mut self, frame: &F, now_us: u64) -> Option<Result<M, CanError>> {
        let (Id::Standard(sid), false) = (frame.id(), frame.is_remote_frame()) else {
            return Some(Err(CanError::ForeignFrame));
        };
        let id = sid.as_raw();
        if !M::IDS.contains(&id) {
            return Some(Err(CanError::ForeignFrame));
        }
        let data = frame.data();
        let Some(&header) = data.first() else {
            return Some(Err(CanError::Malformed));
        };
        match header >> 6 {
            0 => {
                // A single frame ends any reassembly in progress on this identifier.
                let aborted = self.take_slot(id).is_some();
                let n = usize::from(*data.get(1)?);
                let Some(bytes) = data.get(2..2 + n) else {
                    return Some(Err(CanError::Malformed));
                };
                if header != 0x00 || !exactly_filled(data, 2 + n) {
                    return Some(Err(CanError::Malformed));
                }
                if aborted {
                    self.stats.sequence_errors += 1;
                }
                Some(self.decode_checked(bytes, id))
            }
            1 => {
                let aborted = self.take_slot(id).is_some();
                if aborted {
                    self.stats.sequence_errors += 1;
                }
                let total = usize::from(u16::from_le_bytes([*data.get(1)?, *data.get(2)?]));
                // A first frame is full, and the message could not have gone as one
                // frame of this size (a message of n bytes goes single when n + 2 fits):
                // one encoding of each message, as on the serial link.
                let full = data.len() == 8 || (data.len() > 8 && FD_LENGTHS.contains(&data.len()));
                let single_would_fit = total.saturating_sub(4) + 2 <= data.len();
                if !(5..=MESSAGE_BUF).contains(&total) || header != 0x40 || !full || single_would_fit {
                    return Some(Err(CanError::Malformed));
                }
                let mut slot = Slot { id, buf: [0; MESSAGE_BUF], total, received: 0, next_seq: 1, started_us: now_us };
                let rest = data.get(3..).unwrap_or(&[]);
                let take = rest.len().min(total);
                slot.buf.get_mut(..take)?.copy_from_slice(rest.get(..take)?);
                slot.received = take;
                if self.slots.push(slot).is_err() {
                    return Some(Err(CanError::Malformed));
                }
                None
            }
            2 => {
                let Some(mut slot) = self.take_slot(id) else {
                    return Some(Err(CanError::Sequence));
                };
                if now_us.saturating_sub(slot.started_us) > REASSEMBLY_TIMEOUT_US {
                    return Some(Err(CanError::Timeout));
                }
                if header & 0x3F != slot.next_seq {
                    return Some(Err(CanError::Sequence));
                }
                let rest = data.get(1..).unwrap_or(&[]);
                let take = rest.len().min(slot.total - slot.received);
                // Every frame but the last is full; the last carries what is left, with
                // only the zero padding a CAN FD length needs.
                let last = slot.received + take == slot.total;
                let exact = if last { exactly_filled(data, 1 + take) } else { take == rest.len() };
                if !exact {
                    return Some(Err(CanError::Malformed));
                }
                slot.buf.get_mut(slot.received..slot.received + take)?.copy_from_slice(rest.get(..take)?);
                slot.received += take;
                slot.next_seq = (slot.next_seq + 1) % 64;
                if slot.received < slot.total {
                    // Cannot fail: the slot was just taken out.
                    let _ = self.slots.push(slot);
                    return None;
                }
                let (body, crc) = slot.buf.get(..slot.total)?.split_at_checked(slot.total.checked_sub(4)?)?;
                let crc = u32::from_le_bytes([*crc.first()?, *crc.get(1)?, *crc.get(2)?, *crc.get(3)?]);
                if crate::frame::crc32(body) != crc {
                    return Some(Err(CanError::Crc));
                }
                Some(self.decode_checked(body, id))
            }
            _ => Some(Err(CanError::Malformed)),
        }
    }
}

/// Whether a frame's `data` holds `used` bytes and nothing else: its length is `used`
/// (classic) or the smallest CAN FD length that holds them, padded with zeros.
fn exactly_filled(data: &[u8], used: usize) -> bool {
    data.len() == padded_len(used, data.len() > 8) && data.get(used..).is_some_and(|pad| pad.iter().all(|b| *b == 0))
}
