//! Message decoding: raw bytes as postcard `HostMessage` and `DeviceMessage`, through
//! `protocol::frame::decode_canonical` (the strict decoder every link uses) and through
//! postcard itself.
//!
//! Checks, besides "never panics":
//! - a message `decode_canonical` accepts uses every byte, and its postcard encoding is
//!   exactly the input; postcard reads the same message (bit for bit) from it;
//! - conversely, an input postcard reads whole and whose re-encoding is the input is
//!   accepted by `decode_canonical` (it is not stricter than canonical);
//! - any message postcard reads (even from a non-canonical or longer input) re-encodes
//!   within its `POSTCARD_MAX_SIZE`, that encoding is accepted by `decode_canonical` and
//!   gives the same message bit for bit, and `PartialEq` agrees except for NaN;
//! - every message that decodes fits a serial frame and a CAN reassembly buffer.
#![no_main]

use libfuzzer_sys::fuzz_target;
use postcard::experimental::max_size::MaxSize;
use protocol::can::MESSAGE_BUF;
use protocol::frame::{decode_canonical, max_frame_len};
use protocol::{Authenticator, DeviceFrame, DeviceMessage, HostFrame, HostMessage, LinkKey, encode};
use rcm_fuzz::{bytes_of, same_bits};
use serde::Serialize;
use serde::de::DeserializeOwned;

fn check<T: DeserializeOwned + Serialize + MaxSize + PartialEq + core::fmt::Debug>(data: &[u8]) {
    let canonical = decode_canonical::<T>(data);
    let lenient = postcard::take_from_bytes::<T>(data);
    if let Some(m) = &canonical {
        assert_eq!(bytes_of(m), data, "decode_canonical accepted a non-canonical encoding of {m:?}");
        match &lenient {
            Ok((m2, [])) => assert!(same_bits(m, m2), "{m:?} != {m2:?}"),
            other => panic!("decode_canonical gave {m:?}, postcard {other:?}"),
        }
    }
    if let Ok((m, rest)) = &lenient {
        let bytes = bytes_of(m);
        assert!(bytes.len() <= T::POSTCARD_MAX_SIZE, "{m:?} encodes to {} > POSTCARD_MAX_SIZE", bytes.len());
        assert!(bytes.len() + 4 <= MESSAGE_BUF, "{m:?} does not fit MESSAGE_BUF");
        if rest.is_empty() && bytes == data {
            assert!(canonical.is_some(), "a canonical encoding of {m:?} was refused");
        }
        match decode_canonical::<T>(&bytes) {
            Some(m2) => {
                assert!(same_bits(m, &m2), "{m:?} re-decoded as {m2:?}");
                // PartialEq differs from the bits only through NaN (never equal) and
                // ±0 (equal): a message unequal to its own copy must hold a NaN.
                if *m != m2 {
                    assert!(*m != *m, "{m:?} is unequal to its bit-identical copy without NaN");
                }
            }
            None => panic!("the encoding of {m:?} was refused by decode_canonical"),
        }
        let mut frame = [0u8; 512];
        let n = encode(m, &mut frame).unwrap_or_else(|e| panic!("{m:?} does not frame: {e:?}"));
        assert!(n <= max_frame_len(T::POSTCARD_MAX_SIZE), "{m:?} frames to {n} bytes");
    }
}

/// Nothing the fuzzer writes opens with a key it does not know, but an `EStop` (taken in
/// any envelope); nothing panics on the way. The device's way, the tag checked over the
/// bytes received (`open_host_received`), opens exactly what `open_host` (the frame
/// encoded again) opens, with the key the seed corpus is sealed with too.
fn check_auth(data: &[u8]) {
    let Some(frame) = protocol::frame::decode_canonical::<HostFrame>(data) else { return };
    // Not the key the seed corpus is sealed with (0x5a…): the fuzzer does not know it.
    let Ok(key) = LinkKey::from_bytes([0xa5; 32]) else { return };
    let mut device = Authenticator::new(Some(key.clone()), 1);
    let opened = device.open_host_received(&frame, data);
    if let Ok(m) = opened {
        assert_eq!(m, HostMessage::EStop, "{frame:?} opened without the key");
    }
    assert_eq!(
        opened.map(|m| bytes_of(&m)),
        Authenticator::new(Some(key.clone()), 1).open_host(&frame).map(|m| bytes_of(&m))
    );
    let mut unkeyed = Authenticator::new(None, 1);
    let opened = unkeyed.open_host_received(&frame, data);
    if let Ok(m) = opened {
        assert_eq!(m, HostMessage::EStop, "{frame:?} opened on a device with no key");
    }
    assert_eq!(opened.map(|m| bytes_of(&m)), Authenticator::new(None, 1).open_host(&frame).map(|m| bytes_of(&m)));
    if let Ok(seed_key) = LinkKey::from_bytes([0x5a; 32]) {
        let received = Authenticator::new(Some(seed_key.clone()), 1).open_host_received(&frame, data);
        let encoded = Authenticator::new(Some(seed_key), 1).open_host(&frame);
        assert_eq!(received.map(|m| bytes_of(&m)), encoded.map(|m| bytes_of(&m)), "{frame:?}");
    }
    if let Some(d) = protocol::frame::decode_canonical::<DeviceFrame>(data) {
        let mut host = Authenticator::new(Some(key), 1);
        assert!(host.open_device(&d).is_err(), "{d:?} opened on the host without the key");
    }
}

fuzz_target!(|data: &[u8]| {
    check::<HostFrame>(data);
    check::<DeviceFrame>(data);
    check::<HostMessage>(data);
    check::<DeviceMessage>(data);
    check_auth(data);
});
