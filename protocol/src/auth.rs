//! Authenticated frames: nobody without the key may configure, arm or move the robot;
//! anybody may stop it.
//!
//! On the wire every message travels in an envelope ([`HostFrame`], [`DeviceFrame`]):
//! - `Sealed { counter, message, tag }`: `tag` is the first [`TAG_LEN`] bytes of keyed
//!   BLAKE2s-256 over `direction ‖ counter (u64 LE) ‖ postcard(message)` host →
//!   device, and `direction ‖ session (u64 LE) ‖ counter (u64 LE) ‖ postcard(message)`
//!   device → host, with the 32-byte link key shared by host and device.
//!   `direction` is `b'H'` host → device and `b'D'` device → host, so a frame can never
//!   be reflected back as one of the other side's. Each side's `counter` strictly
//!   increases over the messages it sends; the receiver refuses a counter not above the
//!   last it accepted (a replay, a reordered frame, a duplicate). `session` binds the
//!   device's replies to the host's session: it is the counter of the last
//!   authenticated `Hello` the device took (0 before one, and always 0 in `Ready`), so a
//!   reply recorded in another session or another boot never
//!   opens on a host that said `Hello` since.
//! - `Plain(message)`: no tag. The device takes `EStop` in any envelope, plain, sealed,
//!   even with a bad tag or an old counter (anyone may stop the robot); everything else
//!   plain is refused. A device with no key sends `Plain` replies, which a host uses
//!   only to say that the device is not provisioned.
//!
//! Cost: 1 (envelope) + 1–10 (counter, a varint) + 8 (tag) bytes a message; one
//! BLAKE2s compression per 64 bytes of input (every message here takes one or two).
//! The tag is compared in constant time.

use crate::blake2s::Blake2sMac;
use postcard::experimental::max_size::MaxSize;
use postcard_schema::Schema;
use serde::{Deserialize, Serialize};

use crate::{DeviceMessage, HostMessage};

/// Bytes of a link key.
pub const KEY_LEN: usize = 32;
/// Bytes of a tag (a truncated BLAKE2s-256).
pub const TAG_LEN: usize = 8;

/// Domain of host → device tags.
const HOST_TO_DEVICE: u8 = b'H';
/// Domain of device → host tags.
const DEVICE_TO_HOST: u8 = b'D';

/// The 32-byte key shared by a host and a device. Its `Debug` does not print it.
#[derive(Clone, PartialEq, Eq)]
pub struct LinkKey([u8; KEY_LEN]);

impl core::fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("LinkKey(..)")
    }
}

/// Why a key was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyError {
    /// Not 64 hexadecimal characters (surrounding whitespace is ignored).
    NotHex,
    /// All zero bytes or all 0xFF bytes: an erased or never-written key page.
    Blank,
}

impl core::fmt::Display for KeyError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NotHex => f.write_str("a link key is 64 hexadecimal characters (32 bytes)"),
            Self::Blank => f.write_str("a link key of all 0x00 or all 0xFF bytes is an unwritten key page, not a key"),
        }
    }
}

impl LinkKey {
    /// A key from its bytes, refusing a blank page (all 0x00 or all 0xFF): a device
    /// whose key page was never written has no key, not a guessable one.
    ///
    /// # Errors
    /// [`KeyError::Blank`].
    pub fn from_bytes(bytes: [u8; KEY_LEN]) -> Result<Self, KeyError> {
        if bytes.iter().all(|b| *b == 0) || bytes.iter().all(|b| *b == 0xFF) {
            return Err(KeyError::Blank);
        }
        Ok(Self(bytes))
    }

    /// A key from 64 hexadecimal characters (either case; surrounding whitespace, such
    /// as a key file's newline, is ignored).
    ///
    /// # Errors
    /// [`KeyError`].
    pub fn from_hex(text: &str) -> Result<Self, KeyError> {
        let text = text.trim().as_bytes();
        if text.len() != 2 * KEY_LEN {
            return Err(KeyError::NotHex);
        }
        let nibble = |c: u8| match c {
            b'0'..=b'9' => Some(c - b'0'),
            b'a'..=b'f' => Some(c - b'a' + 10),
            b'A'..=b'F' => Some(c - b'A' + 10),
            _ => None,
        };
        let mut bytes = [0u8; KEY_LEN];
        for (byte, pair) in bytes.iter_mut().zip(text.chunks_exact(2)) {
            let (Some(hi), Some(lo)) = (pair.first().copied().and_then(nibble), pair.get(1).copied().and_then(nibble))
            else {
                return Err(KeyError::NotHex);
            };
            *byte = hi << 4 | lo;
        }
        Self::from_bytes(bytes)
    }

    /// The key's bytes (to write a key page).
    #[must_use]
    pub fn bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// `session`: only in device frames (host frames need no binding; leaving it out
    /// keeps a `Pose` in one data block of BLAKE2s).
    fn mac(&self, direction: u8, session: Option<u64>, counter: u64, message: &[u8]) -> Blake2sMac {
        let mut mac = Blake2sMac::new(&self.0);
        mac.update(&[direction]);
        if let Some(session) = session {
            mac.update(&session.to_le_bytes());
        }
        mac.update(&counter.to_le_bytes());
        mac.update(message);
        mac
    }

    // Not inlined: sealing and checking share it (inlined, the MAC's code was in a
    // firmware twice).
    #[inline(never)]
    fn tag(&self, direction: u8, session: Option<u64>, counter: u64, message: &[u8]) -> [u8; TAG_LEN] {
        let full = self.mac(direction, session, counter, message).finalize();
        let mut tag = [0u8; TAG_LEN];
        for (t, f) in tag.iter_mut().zip(full.iter()) {
            *t = *f;
        }
        tag
    }

    /// Whether `tag` is the tag, compared in constant time (as `digest`'s
    /// `verify_truncated_left` compares: every byte, whatever the first difference).
    fn verify(&self, direction: u8, session: Option<u64>, counter: u64, message: &[u8], tag: &[u8; TAG_LEN]) -> bool {
        let expected = self.tag(direction, session, counter, message);
        let diff = expected.iter().zip(tag).fold(0u8, |acc, (a, b)| acc | (a ^ b));
        core::hint::black_box(diff) == 0
    }
}

/// A sealed host → device message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct SealedHost {
    /// The host's message counter: above every one it sent before.
    pub counter: u64,
    /// The message.
    pub message: HostMessage,
    /// Truncated keyed BLAKE2s over `b'H' ‖ counter ‖ postcard(message)`.
    pub tag: [u8; TAG_LEN],
}

/// A sealed device → host message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub struct SealedDevice {
    /// The device's message counter: above every one it sent since boot.
    pub counter: u64,
    /// The message.
    pub message: DeviceMessage,
    /// Truncated keyed BLAKE2s over `b'D' ‖ session ‖ counter ‖ postcard(message)`.
    pub tag: [u8; TAG_LEN],
}

/// What travels host → device.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub enum HostFrame {
    /// Unauthenticated: the device takes only `EStop` so.
    Plain(HostMessage),
    /// Authenticated.
    Sealed(SealedHost),
}

/// What travels device → host.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub enum DeviceFrame {
    /// Unauthenticated: only from a device with no key, to say so.
    Plain(DeviceMessage),
    /// Authenticated.
    Sealed(SealedDevice),
}

impl HostFrame {
    /// The message inside, authenticated or not (to name it in a refusal).
    #[must_use]
    pub fn message(&self) -> &HostMessage {
        match self {
            Self::Plain(m) | Self::Sealed(SealedHost { message: m, .. }) => m,
        }
    }
}

impl DeviceFrame {
    /// The message inside, authenticated or not.
    #[must_use]
    pub fn message(&self) -> &DeviceMessage {
        match self {
            Self::Plain(m) | Self::Sealed(SealedDevice { message: m, .. }) => m,
        }
    }
}

/// Why a frame was not authenticated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AuthError {
    /// No tag (a `Plain` frame that is not an `EStop`), or a tag that does not match.
    Unauthenticated,
    /// A counter not above the last one accepted: a replay, a reordered frame or a
    /// duplicate.
    Replayed {
        /// The last counter accepted.
        last: u64,
    },
    /// The receiver has no key: it cannot authenticate anything.
    NoKey,
}

/// Bytes of postcard of the largest message of either direction.
const MESSAGE_MAX: usize = {
    let (h, d) = (HostMessage::POSTCARD_MAX_SIZE, DeviceMessage::POSTCARD_MAX_SIZE);
    if h > d { h } else { d }
};

fn with_bytes<M: Serialize, R>(message: &M, f: impl FnOnce(&[u8]) -> R) -> Option<R> {
    let mut buf = [0u8; MESSAGE_MAX];
    let n = crate::to_slice_len(message, &mut buf)?;
    buf.get(..n).map(f)
}

/// `postcard(message)` of a sealed host frame, taken out of `body`, the frame's own
/// canonical encoding (`postcard(frame)`): after the variant (one byte) and the
/// counter's varint, before the tag. The same bytes as [`with_bytes`] of the message,
/// because a canonical encoding is the one postcard writes; this way a device checks a
/// tag over the bytes it received and needs no serialiser of the host's messages.
fn sealed_message_bytes(body: &[u8], counter: u64) -> Option<&[u8]> {
    // A u64 varint: 7 bits a byte, at least one byte.
    let counter_len = (u64::BITS - (counter | 1).leading_zeros()).div_ceil(7) as usize;
    let end = body.len().checked_sub(TAG_LEN)?;
    body.get(1 + counter_len..end)
}

/// One side's end of an authenticated link: the key (if any), the counter of the next
/// message it sends, and the last counter it accepted from the other side.
#[derive(Debug, Clone)]
pub struct Authenticator {
    key: Option<LinkKey>,
    next_counter: u64,
    last_received: Option<u64>,
    /// The session device replies are bound to: the counter of the last authenticated
    /// `Hello` (the device: taken; the host: sent), 0 before one.
    session: u64,
}

impl Authenticator {
    /// With `key` (`None`: an unprovisioned device, which refuses everything but
    /// `EStop`). The first message sent carries `first_counter`: a host uses its clock
    /// (µs since the epoch), so a restarted host is above what it sent before; a device
    /// starts at 1 at boot.
    #[must_use]
    pub const fn new(key: Option<LinkKey>, first_counter: u64) -> Self {
        Self { key, next_counter: first_counter, last_received: None, session: 0 }
    }

    /// Whether there is a key.
    #[must_use]
    pub fn has_key(&self) -> bool {
        self.key.is_some()
    }

    /// The last counter accepted from the other side.
    #[must_use]
    pub fn last_received(&self) -> Option<u64> {
        self.last_received
    }

    /// Forgets the other side's counter (the host, when the device announces a reboot:
    /// its counter starts again).
    pub fn peer_restarted(&mut self) {
        self.last_received = None;
    }

    /// Sends from above `counter` on (the host, when the device says its last
    /// accepted counter is ahead of the host's: another holder of the key spoke).
    pub fn skip_past(&mut self, counter: u64) {
        self.next_counter = self.next_counter.max(counter.saturating_add(1));
    }

    fn next(&mut self) -> u64 {
        let c = self.next_counter;
        self.next_counter = self.next_counter.saturating_add(1);
        c
    }

    /// Seals a host message (plain without a key). Sealing a `Hello` starts a new
    /// session: the device's replies to it and after it are bound to its counter.
    pub fn seal_host(&mut self, message: HostMessage) -> HostFrame {
        let Some(key) = &self.key else { return HostFrame::Plain(message) };
        let counter = self.next_counter;
        match with_bytes(&message, |b| key.tag(HOST_TO_DEVICE, None, counter, b)) {
            Some(tag) => {
                self.next();
                if matches!(message, HostMessage::Hello(_)) {
                    self.session = counter;
                }
                HostFrame::Sealed(SealedHost { counter, message, tag })
            }
            None => HostFrame::Plain(message),
        }
    }

    /// Seals a device message (plain without a key).
    pub fn seal_device(&mut self, message: DeviceMessage) -> DeviceFrame {
        let Some(key) = &self.key else { return DeviceFrame::Plain(message) };
        let counter = self.next_counter;
        // `Ready` is sent at boot, before any session: always bound to 0.
        let session = if matches!(message, DeviceMessage::Ready(_)) { 0 } else { self.session };
        match with_bytes(&message, |b| key.tag(DEVICE_TO_HOST, Some(session), counter, b)) {
            Some(tag) => {
                self.next();
                DeviceFrame::Sealed(SealedDevice { counter, message, tag })
            }
            None => DeviceFrame::Plain(message),
        }
    }

    /// [`Authenticator::seal_device`], serialised: writes into `buf` the postcard
    /// encoding of the [`DeviceFrame`] that `seal_device(*message)` returns (the counter
    /// advances the same way) and returns it. The message is serialised once, in place,
    /// and the tag computed over those bytes; a firmware then needs no serialiser of
    /// the envelope types. `None` if `buf` is too small (size it
    /// `DeviceFrame::POSTCARD_MAX_SIZE`); nothing changes then.
    pub fn seal_device_into<'b>(&mut self, message: &DeviceMessage, buf: &'b mut [u8]) -> Option<&'b [u8]> {
        // `DeviceFrame`'s variant (its index, a one-byte varint), then for `Sealed` the
        // fields of `SealedDevice` in order: the counter (varint), the message, the tag
        // (an array: its bytes as they are).
        let (variant, rest) = buf.split_first_mut()?;
        let Some(key) = &self.key else {
            *variant = 0; // Plain
            let n = crate::to_slice_len(message, rest)?;
            return buf.get(..1 + n);
        };
        *variant = 1; // Sealed
        let counter = self.next_counter;
        let c = crate::to_slice_len(&counter, rest)?;
        let rest = rest.get_mut(c..)?;
        let m = crate::to_slice_len(message, rest)?;
        let (body, tail) = rest.split_at_mut_checked(m)?;
        let session = if matches!(message, DeviceMessage::Ready(_)) { 0 } else { self.session };
        let tag = key.tag(DEVICE_TO_HOST, Some(session), counter, body);
        tail.get_mut(..TAG_LEN)?.copy_from_slice(&tag);
        self.next();
        buf.get(..1 + c + m + TAG_LEN)
    }

    fn accept(
        &mut self,
        counter: u64,
        restarts: bool,
        tag_ok: impl FnOnce(&LinkKey) -> Option<bool>,
    ) -> Result<(), AuthError> {
        let key = self.key.as_ref().ok_or(AuthError::NoKey)?;
        if tag_ok(key) != Some(true) {
            return Err(AuthError::Unauthenticated);
        }
        // Checked after the tag: an unauthenticated frame learns nothing of the counter.
        if let Some(last) = self.last_received
            && counter <= last
            && !restarts
        {
            return Err(AuthError::Replayed { last });
        }
        self.last_received = Some(counter);
        Ok(())
    }

    /// Opens a host frame. `Plain(EStop)` is taken without a tag. The frame is
    /// encoded again to check its tag; a device, which has the bytes it received, uses
    /// [`Authenticator::open_host_received`] instead (the same result).
    ///
    /// # Errors
    /// [`AuthError`]; the counter is then unchanged.
    pub fn open_host(&mut self, frame: &HostFrame) -> Result<HostMessage, AuthError> {
        let mut buf = [0u8; HostFrame::POSTCARD_MAX_SIZE];
        // Cannot fail (the buffer is sized from MaxSize); if it did, no tag would match.
        let n = crate::to_slice_len(frame, &mut buf).unwrap_or(0);
        self.open_host_received(frame, buf.get(..n).unwrap_or(&[]))
    }

    /// Opens a host frame on the device: [`Authenticator::open_host`] of `frame`, with
    /// `body` the bytes it was decoded from by [`crate::frame::decode_canonical`] (as
    /// every link decodes). Those are `postcard(frame)`, since only a canonical
    /// encoding decodes: the tag is checked over the message's bytes in them, so nothing
    /// is encoded again. `Plain(EStop)` is taken without a tag.
    ///
    /// `body` must be the bytes `frame` came from: the tag is checked over `body`, and
    /// the message returned is `frame`'s. (A link hands both over together:
    /// [`crate::FrameDecoder::body`], [`crate::can::Reassembler::body`].)
    ///
    /// # Errors
    /// [`AuthError`]; the counter is then unchanged.
    pub fn open_host_received(&mut self, frame: &HostFrame, body: &[u8]) -> Result<HostMessage, AuthError> {
        match frame {
            HostFrame::Plain(HostMessage::EStop) => Ok(HostMessage::EStop),
            HostFrame::Plain(_) if self.key.is_none() => Err(AuthError::NoKey),
            HostFrame::Plain(_) => Err(AuthError::Unauthenticated),
            HostFrame::Sealed(s) => {
                let accepted = self.accept(s.counter, false, |key| {
                    sealed_message_bytes(body, s.counter)
                        .map(|b| key.verify(HOST_TO_DEVICE, None, s.counter, b, &s.tag))
                });
                match (accepted, s.message) {
                    // Anyone may stop the robot, whatever the envelope says.
                    (_, HostMessage::EStop) => Ok(HostMessage::EStop),
                    (Err(e), _) => Err(e),
                    (Ok(()), HostMessage::Hello(_)) => {
                        self.session = s.counter;
                        Ok(s.message)
                    }
                    (Ok(()), m) => Ok(m),
                }
            }
        }
    }

    /// Opens a device frame on the host. A sealed `Ready` is taken whatever its counter:
    /// the device rebooted and counts from 1 again (a replayed old `Ready` can only make
    /// the host end its session).
    ///
    /// # Errors
    /// [`AuthError`] (`Unauthenticated` for every plain frame); the counter is then
    /// unchanged.
    pub fn open_device(&mut self, frame: &DeviceFrame) -> Result<DeviceMessage, AuthError> {
        match frame {
            DeviceFrame::Plain(_) => Err(AuthError::Unauthenticated),
            DeviceFrame::Sealed(s) => {
                // A genuine `Ready` is a reboot: the device's counter starts again, and it
                // is bound to no session.
                let restarts = matches!(s.message, DeviceMessage::Ready(_));
                let session = if restarts { 0 } else { self.session };
                self.accept(s.counter, restarts, |key| {
                    with_bytes(&s.message, |b| key.verify(DEVICE_TO_HOST, Some(session), s.counter, b, &s.tag))
                })?;
                Ok(s.message)
            }
        }
    }
}
