//! CMSDK APB UART0 of QEMU's mps2-an386 (0x4000_4000), interrupt-driven: the RX
//! interrupt (IRQ 0) moves each received byte into a lock-free queue, the TX interrupt
//! (IRQ 1) feeds the transmitter from another, so no byte is lost while the main context
//! sends or computes a control step (a real single-register UART overruns otherwise).
//!
//! Registers: DATA 0x00, STATE 0x04 (bit 0 TX full, bit 1 RX full, bit 3 RX overrun),
//! CTRL 0x08 (bit 0 TX enable, bit 1 RX enable, bit 2 TX interrupt, bit 3 RX interrupt),
//! INTSTATUS/INTCLEAR 0x0C (bit 0 TX, bit 1 RX), BAUDDIV 0x10 (QEMU needs ≥ 16).
//!
//! Also timestamps, on the raw clock timer, the last byte received and the first byte of
//! the last frame sent, for the pose → twist latency (lockstep: nothing else is on the
//! wire between a pose and its twist).

use core::cell::RefCell;
use core::sync::atomic::{AtomicBool, AtomicU32, Ordering};

use cortex_m::interrupt::{self, Mutex};
use heapless::spsc::{Consumer, Producer, Queue};

const BASE: usize = 0x4000_4000;
const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const INTCLEAR: usize = 0x0C;
const BAUDDIV: usize = 0x10;
const TX_FULL: u32 = 1 << 0;
const RX_FULL: u32 = 1 << 1;
const RX_OVERRUN: u32 = 1 << 3;
const INT_TX: u32 = 1 << 0;
const INT_RX: u32 = 1 << 1;
/// TX and RX enabled, TX and RX interrupts enabled.
const CTRL_ON: u32 = 0b1111;

/// NVIC numbers of UART0's receive and transmit interrupts on mps2-an386.
pub const IRQ_RX: u16 = 0;
/// See [`IRQ_RX`].
pub const IRQ_TX: u16 = 1;

/// Bytes the RX queue holds: two of the largest host frames and more.
pub const RX_CAPACITY: usize = 512;
/// Bytes the TX queue holds: a whole reply (telemetry and twist) many times over.
pub const TX_CAPACITY: usize = 1024;

static mut RX_QUEUE: Queue<u8, RX_CAPACITY> = Queue::new();
static mut TX_QUEUE: Queue<u8, TX_CAPACITY> = Queue::new();

/// Both queues split: `(RX producer, RX consumer), (TX producer, TX consumer)`.
///
/// # Safety
/// Only in a static initialiser (evaluated at compile time), keeping one end: [`RX_IN`]
/// keeps the RX producer, [`TX_OUT`] the TX consumer, [`stream`] (the board's firmware
/// static) the other two. So one producer and one consumer of each queue exist at run
/// time.
#[allow(clippy::type_complexity)]
const unsafe fn split_queues()
-> ((Producer<'static, u8>, Consumer<'static, u8>), (Producer<'static, u8>, Consumer<'static, u8>)) {
    let (rx, tx) = (&raw mut RX_QUEUE, &raw mut TX_QUEUE);
    // SAFETY: the caller's (see above): at compile time, nothing else uses the queues.
    unsafe { ((*rx).split_const(), (*tx).split_const()) }
}

// The `RefCell`s are only borrowed inside critical sections, which never nest here, so
// a borrow never fails; `try_borrow*` all the same, so that no panic path (and no
// `core::fmt` code to format its message) is linked in.
/// The RX queue's producer, used by the RX interrupt only.
// SAFETY: a static initialiser keeping one end (see `split_queues`).
static RX_IN: Mutex<RefCell<Producer<'static, u8>>> = Mutex::new(RefCell::new(unsafe { split_queues() }.0.0));
/// The TX queue's consumer, used by the TX interrupt and the main context's kick, each
/// inside a critical section.
// SAFETY: as for `RX_IN`.
static TX_OUT: Mutex<RefCell<Consumer<'static, u8>>> = Mutex::new(RefCell::new(unsafe { split_queues() }.1.1));

/// Bytes lost on reception: the RX queue was full, or the UART overran.
pub static RX_OVERRUNS: AtomicU32 = AtomicU32::new(0);
/// Raw clock-timer value when the last byte arrived.
pub static RX_LAST_BYTE_RAW: AtomicU32 = AtomicU32::new(0);
/// [`RX_LAST_BYTE_RAW`] when the last frame was queued for sending: for the frame that
/// answers a pose, the pose's last byte (read then, before the host can send more).
pub static RX_AT_LAST_QUEUED: AtomicU32 = AtomicU32::new(0);
/// Frames queued for sending since boot (one `kick` each).
pub static TX_FRAMES_QUEUED: AtomicU32 = AtomicU32::new(0);
/// Frames whose first byte went to the transmitter since boot.
pub static TX_FRAMES_STARTED: AtomicU32 = AtomicU32::new(0);
/// Raw clock-timer value when frame `n`'s first byte went to the transmitter, at
/// `n % 8`: the main loop reads its twist's start even after later frames started.
static TX_STARTS_RAW: [AtomicU32; 8] = [const { AtomicU32::new(0) }; 8];

/// When frame `n` (by [`TX_FRAMES_QUEUED`] number) started, once it has.
pub fn frame_start_raw(n: u32) -> Option<u32> {
    let started = TX_FRAMES_STARTED.load(Ordering::Acquire);
    // Started, and not so long ago that its slot was reused.
    let ago = started.wrapping_sub(n);
    (ago < 8).then(|| TX_STARTS_RAW.get(n as usize % 8).map_or(0, |a| a.load(Ordering::Relaxed)))
}
/// Whether the byte last written was a delimiter. A frame is `0 ‖ COBS ‖ 0` and COBS has
/// no zero, so a frame starts with a zero written after a zero (or first of all).
static TX_LAST_WAS_ZERO: AtomicBool = AtomicBool::new(true);

fn read_reg(offset: usize) -> u32 {
    crate::mmio::read(BASE + offset)
}

fn write_reg(offset: usize, value: u32) {
    crate::mmio::write(BASE + offset, value);
}

fn now_raw() -> u32 {
    crate::clock::raw()
}

/// The main context's byte stream over the queues.
pub type Stream = firmware::QueuedSerial<'static, fn()>;

/// The main context's ends of the queues (RX consumer, TX producer).
///
/// # Safety
/// Only in the initialiser of the board's firmware static, once (see `split_queues`).
pub const unsafe fn stream() -> Stream {
    // SAFETY: the caller's.
    let ((_, rx_out), (tx_in, _)) = unsafe { split_queues() };
    firmware::QueuedSerial::new(rx_out, tx_in, kick as fn())
}

/// Sets UART0 up, once (`main` calls it before it unmasks the interrupts).
pub fn init() {
    write_reg(BAUDDIV, 16);
    write_reg(CTRL, CTRL_ON);
}

/// Writes the next queued byte if the transmitter has room; inside a critical section.
fn send_next(tx: &mut Consumer<'static, u8>) {
    if read_reg(STATE) & TX_FULL != 0 {
        return;
    }
    if let Some(b) = tx.dequeue() {
        if b == 0 && TX_LAST_WAS_ZERO.load(Ordering::Relaxed) {
            let started = TX_FRAMES_STARTED.load(Ordering::Relaxed).wrapping_add(1);
            if let Some(slot) = TX_STARTS_RAW.get(started as usize % 8) {
                slot.store(now_raw(), Ordering::Relaxed);
            }
            TX_FRAMES_STARTED.store(started, Ordering::Release);
        }
        TX_LAST_WAS_ZERO.store(b == 0, Ordering::Relaxed);
        write_reg(DATA, u32::from(b));
    }
}

/// Starts the transmitter if it is idle (the TX interrupt keeps it going); called after
/// each frame is queued.
fn kick() {
    RX_AT_LAST_QUEUED.store(RX_LAST_BYTE_RAW.load(Ordering::Relaxed), Ordering::Relaxed);
    TX_FRAMES_QUEUED.store(TX_FRAMES_QUEUED.load(Ordering::Relaxed).wrapping_add(1), Ordering::Relaxed);
    interrupt::free(|cs| {
        if let Ok(mut tx) = TX_OUT.borrow(cs).try_borrow_mut() {
            send_next(&mut tx);
        }
    });
}

/// Whether every queued byte has left: the queue is empty and the transmitter too.
pub fn tx_done() -> bool {
    tx_idle() && read_reg(STATE) & TX_FULL == 0
}

/// Whether every queued byte has gone to the transmitter.
pub fn tx_idle() -> bool {
    interrupt::free(|cs| TX_OUT.borrow(cs).try_borrow().is_ok_and(|tx| !tx.ready()))
}

/// UART0 RX interrupt: every received byte into the RX queue.
pub extern "C" fn on_rx() {
    // Clear first, then drain: a byte that arrives while draining raises it again.
    write_reg(INTCLEAR, INT_RX);
    interrupt::free(|cs| {
        let Ok(mut rx_in) = RX_IN.borrow(cs).try_borrow_mut() else { return };
        while read_reg(STATE) & RX_FULL != 0 {
            let b = (read_reg(DATA) & 0xFF) as u8;
            RX_LAST_BYTE_RAW.store(now_raw(), Ordering::Relaxed);
            if rx_in.enqueue(b).is_err() {
                RX_OVERRUNS.fetch_add(1, Ordering::Relaxed);
            }
        }
        if read_reg(STATE) & RX_OVERRUN != 0 {
            write_reg(STATE, RX_OVERRUN);
            RX_OVERRUNS.fetch_add(1, Ordering::Relaxed);
        }
    });
}

/// UART0 TX interrupt: the transmitter has room for the next byte.
pub extern "C" fn on_tx() {
    write_reg(INTCLEAR, INT_TX);
    interrupt::free(|cs| {
        if let Ok(mut tx) = TX_OUT.borrow(cs).try_borrow_mut() {
            send_next(&mut tx);
        }
    });
}
