//! bxCAN1, interrupt-driven: the FIFO 0 interrupt moves received frames into a lock-free
//! queue, the TX-mailbox-empty interrupt feeds the mailboxes from another. A FIFO
//! overrun is counted.

use core::cell::RefCell;
use core::sync::atomic::{AtomicU32, Ordering};

use bxcan::filter::ListEntry16;
use bxcan::{Frame, Interrupt};
use cortex_m::interrupt::{self as cs, Mutex};
use heapless::spsc::{Consumer, Producer, Queue};
use stm32f4xx_hal::gpio::{PB8, PB9};
use stm32f4xx_hal::pac::{self, interrupt};
use stm32f4xx_hal::rcc::Rcc;

type Can = bxcan::Can<stm32f4xx_hal::can::Can<pac::CAN1>>;

static mut RX_QUEUE: Queue<Frame, 64> = Queue::new();
static mut TX_QUEUE: Queue<Frame, 64> = Queue::new();

/// Both queues split: `(RX producer, RX consumer), (TX producer, TX consumer)`.
///
/// # Safety
/// Only in a static initialiser (evaluated at compile time), keeping one end: [`RX_IN`]
/// keeps the RX producer, [`TX_OUT`] the TX consumer, [`stream`] (the board's firmware
/// static) the other two. So one producer and one consumer of each queue exist at run
/// time.
#[allow(clippy::type_complexity)]
const unsafe fn split_queues()
-> ((Producer<'static, Frame>, Consumer<'static, Frame>), (Producer<'static, Frame>, Consumer<'static, Frame>)) {
    let (rx, tx) = (&raw mut RX_QUEUE, &raw mut TX_QUEUE);
    // SAFETY: the caller's (see above): at compile time, nothing else uses the queues.
    unsafe { ((*rx).split_const(), (*tx).split_const()) }
}

// The `RefCell`s are only borrowed inside critical sections, which never nest here, so
// a borrow never fails; `try_borrow*` all the same, so that no panic path (and no
// `core::fmt` code to format its message) is linked in.
// SAFETY: a static initialiser keeping one end (see `split_queues`).
static RX_IN: Mutex<RefCell<Producer<'static, Frame>>> = Mutex::new(RefCell::new(unsafe { split_queues() }.0.0));
// SAFETY: as for `RX_IN`.
static TX_OUT: Mutex<RefCell<Consumer<'static, Frame>>> = Mutex::new(RefCell::new(unsafe { split_queues() }.1.1));
static CAN: Mutex<RefCell<Option<Can>>> = Mutex::new(RefCell::new(None));
/// A frame to send before the queue's next: one a mailbox handed back (displaced by a
/// higher-priority frame), or one that found every mailbox busy.
static PENDING: Mutex<RefCell<Option<Frame>>> = Mutex::new(RefCell::new(None));

/// Frames lost on reception: the queue was full, or the FIFO overran.
pub static RX_OVERRUNS: AtomicU32 = AtomicU32::new(0);

/// The main context's CAN controller.
pub type Stream = firmware::QueuedCan<'static, Frame, fn()>;

/// The main context's ends of the queues (RX consumer, TX producer).
///
/// # Safety
/// Only in the initialiser of the board's firmware static, once (see `split_queues`).
pub const unsafe fn stream() -> Stream {
    // SAFETY: the caller's.
    let ((_, rx_out), (tx_in, _)) = unsafe { split_queues() };
    firmware::QueuedCan::new(rx_out, tx_in, kick as fn())
}

/// Configures bxCAN1 at 500 kbit/s with its interrupts, once.
pub fn init(can1: pac::CAN1, tx: PB9, rx: PB8, rcc: &mut Rcc) {
    use stm32f4xx_hal::can::CanExt;
    let can = can1.can((tx, rx), rcc);
    // APB1 = 42 MHz: prescaler 6 → 7 MHz, 14 quanta (1 + 11 + 2): 500 kbit/s, 85.7 %.
    let mut can = bxcan::Can::builder(can).set_bit_timing(0x001a_0005).enable();
    // Only the protocol's host → device identifiers reach FIFO 0: anything else on the
    // bus is filtered in hardware before it costs an interrupt or a reassembly slot.
    let ids = <protocol::HostMessage as protocol::can::CanMessage>::IDS;
    let entry = |i: usize| {
        let id = ids.get(i).and_then(|raw| bxcan::StandardId::new(*raw)).unwrap_or(bxcan::StandardId::ZERO);
        ListEntry16::data_frames_with_id(id)
    };
    can.modify_filters().enable_bank(0, bxcan::Fifo::Fifo0, [entry(0), entry(1), entry(2), entry(3)]);
    can.enable_interrupt(Interrupt::Fifo0MessagePending);
    can.enable_interrupt(Interrupt::TransmitMailboxEmpty);
    cs::free(|c| {
        if let Ok(mut slot) = CAN.borrow(c).try_borrow_mut() {
            *slot = Some(can);
        }
    });
}

/// Unmasks the FIFO 0 and TX interrupts.
pub fn unmask() {
    // SAFETY: their handlers are defined below and their state is set up.
    unsafe {
        cortex_m::peripheral::NVIC::unmask(pac::Interrupt::CAN1_RX0);
        cortex_m::peripheral::NVIC::unmask(pac::Interrupt::CAN1_TX);
    }
}

/// Fills the TX mailboxes from the queue; inside a critical section. A frame the
/// controller displaces (a lower-priority one, for ours) waits in `PENDING` and goes
/// next; a frame that finds every mailbox busy waits there too.
fn send_queued(c: &cs::CriticalSection) {
    let (Ok(mut can), Ok(mut tx), Ok(mut pending)) =
        (CAN.borrow(c).try_borrow_mut(), TX_OUT.borrow(c).try_borrow_mut(), PENDING.borrow(c).try_borrow_mut())
    else {
        return;
    };
    let Some(can) = can.as_mut() else { return };
    while let Some(frame) = pending.take().or_else(|| tx.dequeue()) {
        match can.transmit(&frame) {
            Ok(status) => {
                if let Some(displaced) = status.dequeued_frame() {
                    *pending = Some(displaced.clone());
                    // It cannot displace anything in turn: wait for a mailbox.
                    break;
                }
            }
            Err(_) => {
                *pending = Some(frame);
                break;
            }
        }
    }
}

fn kick() {
    cs::free(send_queued);
}

#[interrupt]
fn CAN1_RX0() {
    cs::free(|c| {
        let (Ok(mut can), Ok(mut rx)) = (CAN.borrow(c).try_borrow_mut(), RX_IN.borrow(c).try_borrow_mut()) else {
            return;
        };
        let Some(can) = can.as_mut() else { return };
        loop {
            match can.receive() {
                Ok(frame) => {
                    if rx.enqueue(frame).is_err() {
                        RX_OVERRUNS.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Err(nb::Error::Other(_overrun)) => {
                    RX_OVERRUNS.fetch_add(1, Ordering::Relaxed);
                }
                Err(nb::Error::WouldBlock) => break,
            }
        }
    });
}

#[interrupt]
fn CAN1_TX() {
    cs::free(|c| {
        if let Ok(mut can) = CAN.borrow(c).try_borrow_mut()
            && let Some(can) = can.as_mut()
        {
            can.clear_tx_interrupt();
        }
        send_queued(c);
    });
}
