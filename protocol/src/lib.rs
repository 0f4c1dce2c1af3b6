//! # protocol
//!
//! The wire protocol between the RCM controller firmware and its host: messages,
//! serial frames, CAN mapping, and the handshake. `no_std`, no allocation, shared by
//! the firmware and the host so that both are built from one definition.
//!
//! | module | what it holds |
//! |---|---|
//! | [`messages`] | [`HostMessage`] and [`DeviceMessage`], SI units, fixed sizes |
//! | [`frame`] | postcard + CRC-32 + COBS frames, the streaming [`FrameDecoder`] |
//! | [`can`] | classic CAN and CAN FD: identifiers, segmentation, reassembly |
//! | [`auth`] | the envelopes on the wire: keyed BLAKE2s tags, counters, plain `EStop` |
//!
//! postcard's format is read by the protocol's own strict deserialiser (`strict.rs`:
//! only a message's canonical encoding, no overlong varint, every byte used) and
//! written by its own writer (`writer.rs`: postcard's bytes, no panic path), so a
//! firmware links no serialiser of the messages it receives and no `core::fmt`.
//!
//! The handshake: the host sends `Hello { protocol_version, schema_hash }`; a device
//! whose [`PROTOCOL_VERSION`] or [`SCHEMA_HASH`] differs answers `Nack` with
//! `ProtocolVersionMismatch` or `SchemaMismatch` and refuses everything else, so a
//! host and a device built from different definitions never misread a field. The
//! schema hash is derived at compile time from the message definitions themselves
//! (postcard-schema), so any change to a field, a type or a name changes it.
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing))]

pub mod auth;
mod blake2s;
pub mod can;
pub mod frame;
pub mod messages;
mod strict;
mod writer;

pub use auth::{AuthError, Authenticator, DeviceFrame, HostFrame, KeyError, LinkKey};
pub use frame::{DecoderStats, FrameDecoder, FrameError, encode, encode_serialized, path_crc};
pub use messages::*;

use postcard::experimental::max_size::MaxSize;
use postcard_schema::key::Key;

/// Protocol version: bump it for a change of meaning that keeps the same schema.
pub const PROTOCOL_VERSION: u16 = 8;

/// The largest step of `Pose.seq` over the last accepted one that the device takes.
pub const MAX_SEQ_STEP: u32 = 1_000;
/// The largest `Pose.t_us` the first pose of a lockstep run may carry, µs (2^53: 285
/// years; any real clock's µs since its epoch): a first pose near `u64::MAX` would
/// otherwise make every later one "not after" it.
pub const MAX_FIRST_T_US: u64 = 1 << 53;

/// `postcard::to_slice`, returning the length, written by [`writer`] (the same bytes,
/// no panic path); never inlined, so that each message type's serialiser is in a
/// firmware once, however many places serialise it (inlined, each of them carried a
/// copy of the whole serialiser: kilobytes).
#[inline(never)]
pub(crate) fn to_slice_len<T: serde::Serialize + ?Sized>(value: &T, buf: &mut [u8]) -> Option<usize> {
    writer::to_slice_len(value, buf)
}

/// Hash of the wire's definitions (both directions, envelopes and messages), computed
/// at compile time.
pub const SCHEMA_HASH: u64 = {
    let host = u64::from_le_bytes(Key::for_path::<HostFrame>("rcm/host").to_bytes());
    let device = u64::from_le_bytes(Key::for_path::<DeviceFrame>("rcm/device").to_bytes());
    host ^ device.rotate_left(1)
};

/// This build's `Hello`.
pub const HELLO: Hello = Hello { protocol_version: PROTOCOL_VERSION, schema_hash: SCHEMA_HASH };

/// Largest postcard encoding of a [`DeviceFrame`] (an envelope, before it is framed):
/// the buffer [`Authenticator::seal_device_into`] needs.
pub const DEVICE_ENVELOPE_MAX: usize = DeviceFrame::POSTCARD_MAX_SIZE;

/// Largest serial frame carrying a [`HostFrame`], delimiters included.
pub const HOST_FRAME_MAX: usize = frame::max_frame_len(HostFrame::POSTCARD_MAX_SIZE);
/// Largest serial frame carrying a [`DeviceFrame`], delimiters included.
pub const DEVICE_FRAME_MAX: usize = frame::max_frame_len(DeviceFrame::POSTCARD_MAX_SIZE);
