//! The input format of the `app_session` target: a sequence of operations on a host
//! session and the device's inputs, in a small hand-written byte format (so that the
//! corpus generator can write valid sessions as seeds). Every byte string parses.

use crate::{Reader, Writer};

/// Most operations one input runs.
pub const MAX_OPS: usize = 400;

/// A time step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dt {
    /// No time passes.
    Zero,
    /// One control period of the configuration in force.
    Period,
    /// Up to 65 ms, µs.
    Micros(u16),
    /// Up to 65 s, ms.
    Millis(u16),
    /// Anything, µs.
    Big(u32),
}

/// Changes to the default configuration (`Config::default()`, `Supervision::default()`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CfgOp {
    /// Free-running rather than lockstep.
    pub free_running: bool,
    /// The paper's method rather than the precise one.
    pub paper: bool,
    /// The optical-tracker estimator.
    pub estimator: bool,
    /// Telemetry every this many steps.
    pub telemetry_every: u8,
    /// (field index mod 13, k): the field's default times 2^(k/8).
    pub tweaks: Vec<(u8, i8)>,
    /// (field index mod 13, value): the field set to any number.
    pub raw: Option<(u8, f32)>,
    /// `pose_timeout_us`.
    pub pose_timeout_us: Option<u32>,
    /// `link_timeout_us`.
    pub link_timeout_us: Option<u32>,
    /// `rcm_fault_limit_m` = 1 mm · 2^(k/8).
    pub rcm: Option<i8>,
}

/// A whole path upload (PathBegin, chunks, PathCommit), each message checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UploadOp {
    /// Points: 2 + n % 17 (up to one past the device's 16).
    pub n: u8,
    /// Spacing (s + 1) · 0.1 mm.
    pub spacing: u8,
    /// Sideways bend, b µm times the index squared.
    pub bend: i8,
    /// Points per chunk, 1 + c % 4.
    pub chunk: u8,
    /// Stop after this many chunks (0: send them all).
    pub stop_after: u8,
    /// Commit with a wrong CRC.
    pub bad_crc: bool,
}

/// Where a pose comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseSrc {
    /// The simulated robot, moved by every twist the device sent.
    Robot,
    /// The paper's initial pose (the robot is put there).
    Initial,
    /// Axis through R, tip `depth`·10 µm past R, tilted by `tilt` mrad (the robot is put there).
    Aligned {
        /// 10 µm units.
        depth: i16,
        /// mrad.
        tilt: i8,
    },
    /// Any numbers.
    Raw {
        /// Position, m.
        position: [f32; 3],
        /// `[w, x, y, z]`.
        q: [f32; 4],
    },
    /// The last pose sent, exactly (a retry).
    Repeat,
}

/// The pose's `seq`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqOp {
    /// Last + 1.
    Next,
    /// Last + k.
    Step(u16),
    /// The last one again.
    Same,
    /// Any.
    Raw(u32),
}

/// The pose's `t_us` (host clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeOp {
    /// Last + one period.
    Period,
    /// Last + this many µs.
    Dt(u32),
    /// The last one again.
    Same,
    /// Any.
    Raw(u64),
}

/// One pose message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseOp {
    /// Its numbers.
    pub src: PoseSrc,
    /// Its `seq`.
    pub seq: SeqOp,
    /// Its `t_us`.
    pub t: TimeOp,
    /// Its `age_us` (0 without).
    pub age_us: Option<u32>,
    /// Offsets: position 10 µm each, quaternion 1e-3 each (renormalised).
    pub jitter: Option<[i8; 7]>,
    /// Device time that passes before it arrives.
    pub device_dt: Dt,
}

/// One operation.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// `Hello(HELLO)`.
    Hello,
    /// A `Hello` with another version or hash.
    BadHello {
        /// Added to the version.
        version_delta: u16,
        /// XORed into the hash.
        hash_xor: u64,
    },
    /// `Configure` of the default configuration changed by this.
    Configure(CfgOp),
    /// A whole upload.
    Upload(UploadOp),
    /// `PathBegin`.
    PathBegin(u16),
    /// `PathPoints`, any numbers.
    PathPoints {
        /// Offset.
        offset: u16,
        /// Count.
        count: u8,
        /// Points.
        points: [[f32; 3]; 4],
    },
    /// `PathCommit`: `None` for the CRC of the points sent since the last `PathBegin`.
    PathCommit(Option<u32>),
    /// `Start`.
    Start,
    /// `Stop`.
    Stop,
    /// `EStop`.
    EStop,
    /// `Reset`.
    Reset,
    /// `Heartbeat`.
    Heartbeat,
    /// `Shutdown`.
    Shutdown,
    /// A `Pose`.
    Pose(PoseOp),
    /// This many closed-loop periods: the robot's pose (next seq, one period later),
    /// and in free-running mode the tick.
    Run(u8),
    /// The periodic tick after this.
    Tick(Dt),
    /// The hardware E-stop input's level.
    EStopInput(bool),
    /// Time passes.
    Wait(Dt),
    /// Any host message postcard reads from these bytes.
    Raw(Vec<u8>),
}

const OPS: u8 = 19;

fn dt(r: &mut Reader<'_>) -> Dt {
    match r.u8() % 5 {
        0 => Dt::Zero,
        1 => Dt::Period,
        2 => Dt::Micros(r.u16()),
        3 => Dt::Millis(r.u16()),
        _ => Dt::Big(r.u32()),
    }
}

fn write_dt(w: &mut Writer, d: Dt) {
    match d {
        Dt::Zero => {
            w.u8(0);
        }
        Dt::Period => {
            w.u8(1);
        }
        Dt::Micros(x) => {
            w.u8(2).u16(x);
        }
        Dt::Millis(x) => {
            w.u8(3).u16(x);
        }
        Dt::Big(x) => {
            w.u8(4).u32(x);
        }
    }
}

/// Parses an input; never fails.
#[must_use]
pub fn parse(data: &[u8]) -> Vec<Op> {
    let mut r = Reader::new(data);
    let mut ops = Vec::new();
    while !r.is_empty() && ops.len() < MAX_OPS {
        let op = match r.u8() % OPS {
            0 => Op::Hello,
            1 => Op::BadHello { version_delta: r.u16(), hash_xor: r.u64() },
            2 => {
                let flags = r.u8();
                let telemetry_every = r.u8();
                let n = r.u8() % 4;
                let tweaks = (0..n).map(|_| (r.u8(), r.i8())).collect();
                let raw = (flags & 0x20 != 0).then(|| (r.u8(), r.f32()));
                let pose_timeout_us = (flags & 0x08 != 0).then(|| r.u32());
                let link_timeout_us = (flags & 0x10 != 0).then(|| r.u32());
                let rcm = (flags & 0x40 != 0).then(|| r.i8());
                Op::Configure(CfgOp {
                    free_running: flags & 1 != 0,
                    paper: flags & 2 != 0,
                    estimator: flags & 4 != 0,
                    telemetry_every,
                    tweaks,
                    raw,
                    pose_timeout_us,
                    link_timeout_us,
                    rcm,
                })
            }
            3 => Op::Upload(UploadOp {
                n: r.u8(),
                spacing: r.u8(),
                bend: r.i8(),
                chunk: r.u8(),
                stop_after: r.u8(),
                bad_crc: r.u8() & 1 != 0,
            }),
            4 => Op::PathBegin(r.u16()),
            5 => {
                let offset = r.u16();
                let count = r.u8();
                let mut points = [[0.0; 3]; 4];
                for p in &mut points {
                    for c in p.iter_mut() {
                        *c = r.f32();
                    }
                }
                Op::PathPoints { offset, count, points }
            }
            6 => {
                let good = r.u8() & 1 == 0;
                if good { Op::PathCommit(None) } else { Op::PathCommit(Some(r.u32())) }
            }
            7 => Op::Start,
            8 => Op::Stop,
            9 => Op::EStop,
            10 => Op::Reset,
            11 => Op::Heartbeat,
            12 => Op::Shutdown,
            13 => {
                let src = match r.u8() % 5 {
                    0 => PoseSrc::Robot,
                    1 => PoseSrc::Initial,
                    2 => PoseSrc::Aligned { depth: r.i16(), tilt: r.i8() },
                    3 => {
                        PoseSrc::Raw { position: [r.f32(), r.f32(), r.f32()], q: [r.f32(), r.f32(), r.f32(), r.f32()] }
                    }
                    _ => PoseSrc::Repeat,
                };
                let seq = match r.u8() % 4 {
                    0 => SeqOp::Next,
                    1 => SeqOp::Step(r.u16()),
                    2 => SeqOp::Same,
                    _ => SeqOp::Raw(r.u32()),
                };
                let t = match r.u8() % 4 {
                    0 => TimeOp::Period,
                    1 => TimeOp::Dt(r.u32()),
                    2 => TimeOp::Same,
                    _ => TimeOp::Raw(r.u64()),
                };
                let flags = r.u8();
                let age_us = (flags & 1 != 0).then(|| r.u32());
                let jitter = (flags & 2 != 0).then(|| core::array::from_fn(|_| r.i8()));
                let device_dt = dt(&mut r);
                Op::Pose(PoseOp { src, seq, t, age_us, jitter, device_dt })
            }
            14 => Op::Run(r.u8()),
            15 => Op::Tick(dt(&mut r)),
            16 => Op::EStopInput(r.u8() & 1 != 0),
            17 => Op::Wait(dt(&mut r)),
            _ => {
                let n = usize::from(r.u8());
                Op::Raw(r.bytes(n).to_vec())
            }
        };
        ops.push(op);
    }
    ops
}

/// Writes operations in the format [`parse`] reads.
#[must_use]
pub fn encode(ops: &[Op]) -> Vec<u8> {
    let mut w = Writer::default();
    for op in ops {
        match op {
            Op::Hello => {
                w.u8(0);
            }
            Op::BadHello { version_delta, hash_xor } => {
                w.u8(1).u16(*version_delta).u64(*hash_xor);
            }
            Op::Configure(c) => {
                let flags = u8::from(c.free_running)
                    | u8::from(c.paper) << 1
                    | u8::from(c.estimator) << 2
                    | u8::from(c.pose_timeout_us.is_some()) << 3
                    | u8::from(c.link_timeout_us.is_some()) << 4
                    | u8::from(c.raw.is_some()) << 5
                    | u8::from(c.rcm.is_some()) << 6;
                w.u8(2).u8(flags).u8(c.telemetry_every).u8(c.tweaks.len().min(3) as u8);
                for (i, k) in c.tweaks.iter().take(3) {
                    w.u8(*i).i8(*k);
                }
                if let Some((i, x)) = c.raw {
                    w.u8(i).f32(x);
                }
                if let Some(x) = c.pose_timeout_us {
                    w.u32(x);
                }
                if let Some(x) = c.link_timeout_us {
                    w.u32(x);
                }
                if let Some(x) = c.rcm {
                    w.i8(x);
                }
            }
            Op::Upload(u) => {
                w.u8(3).u8(u.n).u8(u.spacing).i8(u.bend).u8(u.chunk).u8(u.stop_after).u8(u8::from(u.bad_crc));
            }
            Op::PathBegin(n) => {
                w.u8(4).u16(*n);
            }
            Op::PathPoints { offset, count, points } => {
                w.u8(5).u16(*offset).u8(*count);
                for p in points {
                    for c in p {
                        w.f32(*c);
                    }
                }
            }
            Op::PathCommit(None) => {
                w.u8(6).u8(0);
            }
            Op::PathCommit(Some(crc)) => {
                w.u8(6).u8(1).u32(*crc);
            }
            Op::Start => {
                w.u8(7);
            }
            Op::Stop => {
                w.u8(8);
            }
            Op::EStop => {
                w.u8(9);
            }
            Op::Reset => {
                w.u8(10);
            }
            Op::Heartbeat => {
                w.u8(11);
            }
            Op::Shutdown => {
                w.u8(12);
            }
            Op::Pose(p) => {
                w.u8(13);
                match p.src {
                    PoseSrc::Robot => {
                        w.u8(0);
                    }
                    PoseSrc::Initial => {
                        w.u8(1);
                    }
                    PoseSrc::Aligned { depth, tilt } => {
                        w.u8(2).i16(depth).i8(tilt);
                    }
                    PoseSrc::Raw { position, q } => {
                        w.u8(3);
                        for c in position.iter().chain(&q) {
                            w.f32(*c);
                        }
                    }
                    PoseSrc::Repeat => {
                        w.u8(4);
                    }
                }
                match p.seq {
                    SeqOp::Next => w.u8(0),
                    SeqOp::Step(k) => w.u8(1).u16(k),
                    SeqOp::Same => w.u8(2),
                    SeqOp::Raw(x) => w.u8(3).u32(x),
                };
                match p.t {
                    TimeOp::Period => w.u8(0),
                    TimeOp::Dt(d) => w.u8(1).u32(d),
                    TimeOp::Same => w.u8(2),
                    TimeOp::Raw(x) => w.u8(3).u64(x),
                };
                w.u8(u8::from(p.age_us.is_some()) | u8::from(p.jitter.is_some()) << 1);
                if let Some(a) = p.age_us {
                    w.u32(a);
                }
                if let Some(j) = p.jitter {
                    for x in j {
                        w.i8(x);
                    }
                }
                write_dt(&mut w, p.device_dt);
            }
            Op::Run(n) => {
                w.u8(14).u8(*n);
            }
            Op::Tick(d) => {
                w.u8(15);
                write_dt(&mut w, *d);
            }
            Op::EStopInput(level) => {
                w.u8(16).u8(u8::from(*level));
            }
            Op::Wait(d) => {
                w.u8(17);
                write_dt(&mut w, *d);
            }
            Op::Raw(b) => {
                let n = b.len().min(255);
                w.u8(18).u8(n as u8).bytes(&b[..n]);
            }
        }
    }
    w.0
}
