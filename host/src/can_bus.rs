//! A device on a CAN bus outside this process: the [`Transport`] that carries the wire's
//! envelopes as CAN segments (the protocol's mapping: one identifier per kind of message,
//! single, first and consecutive frames; `docs/PROTOCOL.md`, "CAN").
//!
//! It works over any `embedded_can::nb::Can` controller whose frames implement
//! `embedded_can::Frame`: the same traits the firmware's `CanLink` uses on a board and
//! the in-memory bus uses in tests. On Linux, [`open_socketcan`] opens a SocketCAN
//! interface (`can0` behind a USB adapter, or a `vcan` for a loopback test) with the
//! `socketcan` crate, whose `CanSocket` implements those traits; nothing in here is
//! specific to it, so a host on another OS plugs its own adapter in the same way.
//!
//! Only classic CAN (8-byte frames) is wired to the command line: the Nucleo board's
//! bxCAN is classic. A CAN FD adapter would use `capacity` 64 and FD frames.

use std::time::{Duration, Instant};

use embedded_can::Frame;
use protocol::can::{ID_HOST_CONTROL, Reassembler, segment};
use protocol::{DeviceFrame, HostFrame};

use crate::remote::Transport;

/// How long to wait between two polls of a controller that has nothing: short against a
/// period (1 ms at the fastest), long enough not to spin a core.
const POLL: Duration = Duration::from_micros(100);

/// Envelopes over a CAN controller.
#[derive(Debug)]
pub struct CanBus<C> {
    bus: C,
    capacity: usize,
    reassembler: Reassembler<DeviceFrame>,
    start: Instant,
    /// Frames the controller refused to send (its queue full until the deadline, a
    /// bus-off), and frames it failed to receive.
    pub errors: u64,
}

impl<C> CanBus<C> {
    /// Wraps a controller; `capacity` is 8 for classic CAN, 64 for CAN FD.
    pub fn new(bus: C, capacity: usize) -> Self {
        Self { bus, capacity, reassembler: Reassembler::new(), start: Instant::now(), errors: 0 }
    }

    fn now_us(&self) -> u64 {
        u64::try_from(self.start.elapsed().as_micros()).unwrap_or(u64::MAX)
    }
}

impl<C: embedded_can::nb::Can> CanBus<C>
where
    C::Frame: Frame,
{
    /// Sends frames in order, each waiting at most a second for room in the
    /// controller's queue.
    fn send_all(&mut self, frames: impl IntoIterator<Item = C::Frame>) -> bool {
        for frame in frames {
            let deadline = Instant::now() + Duration::from_secs(1);
            loop {
                match self.bus.transmit(&frame) {
                    // A frame of lower priority it pushed out of its mailbox is lost: the
                    // host's own traffic is in order, so there is none to keep.
                    Ok(_) => break,
                    Err(nb::Error::WouldBlock) if Instant::now() < deadline => std::thread::sleep(POLL),
                    Err(_) => {
                        self.errors += 1;
                        return false;
                    }
                }
            }
        }
        true
    }
}

impl<C: embedded_can::nb::Can> Transport for CanBus<C>
where
    C::Frame: Frame,
{
    fn send_frame(&mut self, frame: &HostFrame) -> bool {
        match segment::<HostFrame, C::Frame>(frame, self.capacity) {
            Ok(frames) => self.send_all(frames),
            Err(_) => false,
        }
    }

    fn send_raw(&mut self, bytes: &[u8]) -> bool {
        let Some(id) = embedded_can::StandardId::new(ID_HOST_CONTROL) else { return false };
        let frames: Vec<C::Frame> = bytes.chunks(self.capacity).filter_map(|c| C::Frame::new(id, c)).collect();
        self.send_all(frames)
    }

    fn receive(&mut self, deadline: Instant) -> Option<DeviceFrame> {
        loop {
            match self.bus.receive() {
                Ok(frame) => {
                    let now = self.now_us();
                    if let Some(Ok(m)) = self.reassembler.push(&frame, now) {
                        return Some(m);
                    }
                }
                Err(nb::Error::WouldBlock) => {
                    if Instant::now() >= deadline {
                        return None;
                    }
                    std::thread::sleep(POLL);
                }
                Err(nb::Error::Other(_)) => {
                    // An error frame or a controller error: counted, and reception goes
                    // on (a message it cut short is dropped by the reassembler).
                    self.errors += 1;
                    if Instant::now() >= deadline {
                        return None;
                    }
                }
            }
        }
    }
}

/// Opens a Linux SocketCAN interface (`can0`, `vcan0`) for the wire, non-blocking.
///
/// # Errors
/// The interface does not exist, is down, or the socket cannot be made non-blocking.
#[cfg(target_os = "linux")]
pub fn open_socketcan(interface: &str) -> std::io::Result<CanBus<socketcan::CanSocket>> {
    use socketcan::Socket as _;
    let socket = socketcan::CanSocket::open(interface)?;
    socket.set_nonblocking(true)?;
    Ok(CanBus::new(socket, 8))
}

#[cfg(test)]
mod tests {
    use std::marker::PhantomData;

    use embedded_can::{ErrorKind, Id, StandardId};
    use firmware::lines::fixed::{Latch, Level, released};
    use firmware::{CanLink, Clock, Firmware};
    use nalgebra::Vector3;
    use protocol::can::{ClassicFrame, ID_POSE};
    use protocol::{HostMessage, PoseMsg};

    use super::*;
    use crate::keys::{HostAuth, random_key};
    use crate::link::{BusEnd, bus_pair};
    use crate::remote::RemoteWire;
    use crate::session::{LinkKind, Session, Supervision, configure_message};

    /// The frame types of two CAN stacks: the same identifier and data.
    fn convert<A: Frame, B: Frame>(a: &A) -> Option<B> {
        B::new(a.id(), a.data())
    }

    /// A SocketCAN frame carries the protocol's segments unchanged: a sealed `Pose`
    /// segmented into `socketcan::CanFrame`s (nine classic frames on the pose
    /// identifier) reassembles into the same envelope, and each frame converts to the
    /// protocol's own frame and back with its identifier and bytes.
    #[test]
    fn socketcan_frames_carry_the_protocol() {
        let mut auth = HostAuth::new(random_key());
        let pose = PoseMsg {
            seq: 7,
            t_us: 700_000,
            age_us: 15_000,
            position_m: [0.4, 0.1, 0.35],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            incision: None,
        };
        let sealed = auth.seal(&HostMessage::Pose(pose));
        let frames = segment::<HostFrame, socketcan::CanFrame>(&sealed, 8).unwrap();
        assert_eq!(frames.len(), 9);
        let mut device: Reassembler<HostFrame> = Reassembler::new();
        let mut got = None;
        for f in &frames {
            assert_eq!(f.id(), Id::Standard(StandardId::new(ID_POSE).unwrap()));
            assert!(f.dlc() <= 8 && !f.is_extended() && !f.is_remote_frame());
            let ours: ClassicFrame = convert(f).unwrap();
            assert_eq!((ours.id(), ours.data()), (f.id(), f.data()));
            let back: socketcan::CanFrame = convert(&ours).unwrap();
            assert_eq!((back.id(), back.data()), (f.id(), f.data()));
            got = device.push(&ours, 0).or(got);
        }
        assert_eq!(got, Some(Ok(sealed)));
    }

    /// The device's clock in this test: the wall clock, as a board's.
    struct WallClock(Instant);

    impl Clock for WallClock {
        fn now_us(&mut self) -> u64 {
            u64::try_from(self.0.elapsed().as_micros()).unwrap_or(u64::MAX)
        }
    }

    /// A CAN controller with the real firmware on the other end of its bus, in frames of
    /// type `F` (SocketCAN's here): what `hil --can` talks to, without a kernel interface.
    struct BoardOnBus<F> {
        board: Firmware<CanLink<BusEnd<ClassicFrame>>, WallClock, Level, Latch, Latch, { firmware::PATH_CAPACITY }>,
        host: BusEnd<ClassicFrame>,
        frames: PhantomData<F>,
    }

    impl<F: Frame> embedded_can::nb::Can for BoardOnBus<F> {
        type Frame = F;
        type Error = ErrorKind;

        fn transmit(&mut self, frame: &F) -> nb::Result<Option<F>, ErrorKind> {
            let ours: ClassicFrame = convert(frame).ok_or(nb::Error::Other(ErrorKind::Other))?;
            let _ = self.host.transmit(&ours); // an in-memory bus never refuses
            let Ok(()) = self.board.poll();
            Ok(None)
        }

        fn receive(&mut self) -> nb::Result<F, ErrorKind> {
            let Ok(()) = self.board.poll();
            match self.host.receive() {
                Ok(f) => convert(&f).ok_or(nb::Error::Other(ErrorKind::Other)),
                Err(_) => Err(nb::Error::WouldBlock),
            }
        }
    }

    /// The whole session over the CAN transport and SocketCAN's frame type: the board's
    /// `Ready`, the handshake, configuration, path upload and `Start`, then poses whose
    /// twists are bit for bit those of the in-process CAN link given the same poses, and
    /// `Shutdown`.
    #[test]
    fn a_session_over_the_can_transport() {
        let key = random_key();
        let (host, device) = bus_pair::<ClassicFrame>();
        let mut board =
            Firmware::new(CanLink::classic(device), WallClock(Instant::now()), released(), Some(key.clone()));
        let Ok(()) = board.boot();
        let bus = CanBus::new(BoardOnBus::<socketcan::CanFrame> { board, host, frames: PhantomData }, 8);
        let mut remote = Session::attach(Box::new(RemoteWire::over(bus, Duration::from_millis(500), key))).unwrap();
        let mut local = Session::connect(LinkKind::Can).unwrap();

        let config = controller_core::Config::default();
        let configure = configure_message(&config, &Supervision::default());
        let points: Vec<Vector3<f32>> = (0..40).map(|i| Vector3::new(0.0, 0.0005 * i as f32, 0.0)).collect();
        remote.open(&configure, &points).unwrap();
        local.open(&configure, &points).unwrap();
        for seq in 1..=20u32 {
            let pose = PoseMsg {
                seq,
                t_us: u64::from(seq) * 100_000,
                age_us: 0,
                position_m: [0.3 + 1e-4 * seq as f32, 0.05, 0.2],
                orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
                incision: None,
            };
            let (r, l) = (remote.pose(pose).unwrap().twist, local.pose(pose).unwrap().twist);
            assert_eq!(r.seq, seq);
            let bits = |t: &protocol::TwistMsg| t.v_ee.iter().chain(&t.w_ee).map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&r), bits(&l), "pose {seq}");
        }
        // `Shutdown` acknowledged (the `Report` after it is a board binary's, not the
        // library's).
        remote.request(&HostMessage::Shutdown, protocol::What::Shutdown).unwrap();
    }
}
