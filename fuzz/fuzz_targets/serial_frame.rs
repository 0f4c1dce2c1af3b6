//! Serial frames: arbitrary bytes into both `FrameDecoder`s, byte by byte.
//!
//! Checks, besides "never panics":
//! - a byte other than `0x00` never completes anything; a `0x00` after an empty frame
//!   returns nothing;
//! - a frame that decodes is *exactly* the canonical encoding of its message (what
//!   `protocol::encode` makes of it), so there is one frame per message;
//! - that frame fits the decoder (`HOST_FRAME_MAX`/`DEVICE_FRAME_MAX`) and decodes again,
//!   in a fresh decoder, to the same message bit for bit;
//! - `Oversize` iff the frame was longer than the buffer; the error counters add up;
//! - `decode_canonical` of the raw input: if it returns a message, its postcard bytes
//!   are the input;
//! - resynchronisation: any message postcard reads leniently from the input, framed
//!   after the whole input as garbage, is received.
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocol::frame::decode_canonical;
use protocol::{
    DEVICE_FRAME_MAX, DeviceFrame, DeviceMessage, FrameDecoder, FrameError, HOST_FRAME_MAX, HostFrame, HostMessage,
    encode,
};
use rcm_fuzz::{bytes_of, same_bits};
use serde::Serialize;
use serde::de::DeserializeOwned;

fn frame_of<T: Serialize, const B: usize>(m: &T) -> Vec<u8> {
    let mut buf = [0u8; 512];
    let n = match encode(m, &mut buf) {
        Ok(n) => n,
        Err(e) => panic!("a decoded message did not encode: {e:?}"),
    };
    assert!(n <= B, "a frame of {n} bytes exceeds the decoder's {B}");
    buf[..n].to_vec()
}

/// Feeds `frame` to a fresh decoder; the message it completes.
fn decode_fresh<T: DeserializeOwned + Serialize, const B: usize>(frame: &[u8]) -> Option<Result<T, FrameError>> {
    let mut d = FrameDecoder::<T, B>::new();
    let mut last = None;
    for &b in frame {
        if let Some(r) = d.feed(b) {
            assert!(last.is_none(), "one frame gave two results");
            last = Some(r);
        }
    }
    last
}

fn check_stream<T: DeserializeOwned + Serialize + core::fmt::Debug, const B: usize>(data: &[u8]) {
    let mut dec = FrameDecoder::<T, B>::new();
    let mut current: Vec<u8> = Vec::new();
    let mut results = 0u32;
    for &b in data {
        let r = dec.feed(b);
        if b != 0 {
            current.push(b);
            assert!(r.is_none(), "a non-delimiter byte completed a frame");
            continue;
        }
        let frame = core::mem::take(&mut current);
        match r {
            None => assert!(frame.is_empty(), "a {}-byte frame gave no result", frame.len()),
            Some(result) => {
                results += 1;
                assert!(!frame.is_empty(), "an empty frame gave a result");
                match result {
                    Ok(m) => {
                        let canonical = frame_of::<T, B>(&m);
                        assert_eq!(
                            &canonical[1..canonical.len() - 1],
                            &frame[..],
                            "an accepted frame is not the canonical encoding of {m:?}"
                        );
                        let again = decode_fresh::<T, B>(&canonical);
                        match again {
                            Some(Ok(m2)) => assert!(same_bits(&m, &m2), "re-encoded {m:?} decoded to {m2:?}"),
                            other => panic!("re-encoded {m:?} did not decode: {other:?}"),
                        }
                    }
                    Err(FrameError::Oversize) => assert!(frame.len() > B, "Oversize for {} bytes", frame.len()),
                    Err(_) => assert!(frame.len() <= B, "a {}-byte frame was not Oversize", frame.len()),
                }
            }
        }
    }
    let s = dec.stats();
    assert_eq!(s.frames + s.cobs_errors + s.crc_errors + s.decode_errors + s.oversize, results, "{s:?}");
}

fn check_lenient<T: DeserializeOwned + Serialize + core::fmt::Debug, const B: usize>(data: &[u8]) {
    if let Some(m) = decode_canonical::<T>(data) {
        assert_eq!(bytes_of(&m), data, "decode_canonical accepted a non-canonical encoding of {m:?}");
    }
    // Any message postcard can read from these bytes, sent after them as garbage.
    if let Ok((m, _)) = postcard::take_from_bytes::<T>(data) {
        let frame = frame_of::<T, B>(&m);
        let mut d = FrameDecoder::<T, B>::new();
        for &b in data {
            let _ = d.feed(b);
        }
        let mut got = None;
        for &b in &frame {
            if let Some(r) = d.feed(b) {
                got = Some(r);
            }
        }
        match got {
            Some(Ok(m2)) => assert!(same_bits(&m, &m2), "{m:?} after garbage decoded as {m2:?}"),
            other => panic!("{m:?} after garbage was not received: {other:?}"),
        }
    }
}

fuzz_target!(|data: &[u8]| {
    // The envelopes the links carry, and the bare messages inside them.
    check_stream::<HostFrame, HOST_FRAME_MAX>(data);
    check_stream::<DeviceFrame, DEVICE_FRAME_MAX>(data);
    check_lenient::<HostFrame, HOST_FRAME_MAX>(data);
    check_lenient::<DeviceFrame, DEVICE_FRAME_MAX>(data);
    check_stream::<HostMessage, HOST_FRAME_MAX>(data);
    check_stream::<DeviceMessage, DEVICE_FRAME_MAX>(data);
    check_lenient::<HostMessage, HOST_FRAME_MAX>(data);
    check_lenient::<DeviceMessage, DEVICE_FRAME_MAX>(data);
});
