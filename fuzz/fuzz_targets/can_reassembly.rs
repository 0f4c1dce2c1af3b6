//! CAN reassembly: a sequence of frames (identifier, data, time step; the byte format
//! is `rcm_fuzz::can_input`) into
//! `protocol::can::Reassembler`s of both directions, on classic CAN (8-byte frames) or
//! CAN FD (64-byte frames), with `expire` calls in between.
//!
//! Checks, besides "never panics":
//! - a delivered message travels on its own identifier (`can_id`);
//! - a multi-frame message completes within `REASSEMBLY_TIMEOUT_US` of its first frame;
//! - a message delivered from one frame came in exactly the frame `segment` makes;
//! - round trip: `segment` of every delivered message, at every valid capacity the frame
//!   type holds, reassembles in a fresh reassembler to the same message bit for bit, with
//!   nothing delivered before the last frame;
//! - (finding 2, fixed) a message delivered from
//!   several frames came in exactly the frames `segment` makes at the first frame's
//!   length (one encoding per message on CAN, as on serial).
#![no_main]

use std::collections::HashMap;

use embedded_can::{Frame, Id, StandardId};
use libfuzzer_sys::fuzz_target;
use protocol::can::{CanMessage, ClassicFrame, FdFrame, REASSEMBLY_TIMEOUT_US, Reassembler, segment};
use protocol::{DeviceFrame, DeviceMessage, HostFrame, HostMessage};
use rcm_fuzz::can_input::{CanInput, parse};
use rcm_fuzz::same_bits;

const CAPACITIES: [usize; 8] = [8, 12, 16, 20, 24, 32, 48, 64];

/// The finding reported before (README.md) is fixed: its rule always holds now.
fn strict() -> bool {
    true
}

/// What one identifier's frames have been since its last first frame.
#[derive(Default, Clone)]
struct Track {
    frames: Vec<Vec<u8>>,
    started_us: u64,
}

struct Side<M, F> {
    reassembler: Reassembler<M>,
    tracks: HashMap<u16, Track>,
    _f: core::marker::PhantomData<F>,
}

impl<M: CanMessage + core::fmt::Debug, F: Frame + core::fmt::Debug> Side<M, F> {
    fn new() -> Self {
        Self { reassembler: Reassembler::new(), tracks: HashMap::new(), _f: core::marker::PhantomData }
    }

    fn push(&mut self, frame: &F, now_us: u64, max_capacity: usize) {
        let id = match frame.id() {
            Id::Standard(s) => s.as_raw(),
            Id::Extended(_) => unreachable!("the protocol's frames are standard"),
        };
        let data = frame.data().to_vec();
        let header = data.first().copied();
        match header.map(|h| h >> 6) {
            Some(1) => {
                self.tracks.insert(id, Track { frames: vec![data.clone()], started_us: now_us });
            }
            Some(2) => self.tracks.entry(id).or_default().frames.push(data.clone()),
            _ => {}
        }
        let result = self.reassembler.push(frame, now_us);
        let Some(Ok(m)) = result else { return };
        assert_eq!(m.can_id(), id, "{m:?} delivered on {id:#x}");
        match header.map(|h| h >> 6) {
            Some(0) => {
                // One frame: it must be the one `segment` makes (at any capacity that
                // holds it, the same single frame).
                let canonical = segment::<M, F>(&m, max_capacity).unwrap_or_else(|e| panic!("{m:?}: {e:?}"));
                assert_eq!(canonical.len(), 1, "{m:?} came in one frame but segments into {}", canonical.len());
                assert_eq!(canonical[0].data(), &data[..], "{m:?} came in a non-canonical single frame");
            }
            Some(2) => {
                let track = self.tracks.remove(&id).unwrap_or_default();
                assert!(
                    now_us.saturating_sub(track.started_us) <= REASSEMBLY_TIMEOUT_US,
                    "{m:?} completed {} µs after its first frame",
                    now_us - track.started_us
                );
                if strict() {
                    let cap = track.frames.first().map_or(8, Vec::len);
                    let canonical = segment::<M, F>(&m, cap).unwrap_or_else(|e| panic!("{m:?}: {e:?}"));
                    let canonical: Vec<Vec<u8>> = canonical.iter().map(|f| f.data().to_vec()).collect();
                    assert_eq!(
                        canonical, track.frames,
                        "{m:?} came in frames other than its canonical segmentation at capacity {cap}"
                    );
                }
            }
            _ => panic!("{m:?} delivered by a frame with header {header:?}"),
        }
        round_trip::<M, F>(&m, max_capacity, now_us);
    }
}

fn round_trip<M: CanMessage + core::fmt::Debug, F: Frame + core::fmt::Debug>(m: &M, max_capacity: usize, now_us: u64) {
    for cap in CAPACITIES.into_iter().filter(|&c| c <= max_capacity) {
        let frames = segment::<M, F>(m, cap).unwrap_or_else(|e| panic!("{m:?} at {cap}: {e:?}"));
        assert!(!frames.is_empty());
        let mut r = Reassembler::<M>::new();
        for (i, f) in frames.iter().enumerate() {
            assert!(f.dlc() <= cap, "a {}-byte frame at capacity {cap}", f.dlc());
            let got = r.push(f, now_us);
            if i + 1 < frames.len() {
                assert!(got.is_none(), "{m:?} at {cap}: frame {i} gave {got:?}");
            } else {
                match got {
                    Some(Ok(m2)) => assert!(same_bits(m, &m2), "{m:?} at {cap} came back as {m2:?}"),
                    other => panic!("{m:?} at {cap} did not reassemble: {other:?}"),
                }
            }
        }
    }
}

fn run<F: Frame + core::fmt::Debug>(input: &CanInput, max: usize) {
    let mut host = Side::<HostMessage, F>::new();
    let mut device = Side::<DeviceMessage, F>::new();
    let mut host_frames = Side::<HostFrame, F>::new();
    let mut device_frames = Side::<DeviceFrame, F>::new();
    let mut now = 0u64;
    for op in &input.frames {
        now = now.saturating_add(op.dt_us);
        if op.expire {
            host.reassembler.expire(now);
            device.reassembler.expire(now);
            host_frames.reassembler.expire(now);
            device_frames.reassembler.expire(now);
        }
        let Some(id) = StandardId::new(op.id) else { continue };
        let data = &op.data[..op.data.len().min(max)];
        let Some(frame) = F::new(id, data) else { panic!("a {}-byte frame did not build", data.len()) };
        host.push(&frame, now, max);
        device.push(&frame, now, max);
        host_frames.push(&frame, now, max);
        device_frames.push(&frame, now, max);
    }
}

fuzz_target!(|data: &[u8]| {
    let input = parse(data);
    if input.fd {
        run::<FdFrame>(&input, 64);
    } else {
        run::<ClassicFrame>(&input, 8);
    }
});
