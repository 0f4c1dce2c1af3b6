//! USART2, interrupt-driven: RXNE moves each received byte into a lock-free queue, TXE
//! feeds the transmitter from another and is enabled only while bytes wait. The USART
//! has a single data register and no FIFO: a byte that arrives while the main context
//! is busy would be lost without the interrupt; an overrun (ORE) is counted.

use core::cell::RefCell;
use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::interrupt::{self as cs, Mutex};
use heapless::spsc::{Consumer, Producer, Queue};
use stm32f4xx_hal::gpio::{PA2, PA3};
use stm32f4xx_hal::pac::{self, interrupt};
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::rcc::Rcc;

const RX_CAPACITY: usize = 512;
const TX_CAPACITY: usize = 1024;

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
// SAFETY: a static initialiser keeping one end (see `split_queues`).
static RX_IN: Mutex<RefCell<Producer<'static, u8>>> = Mutex::new(RefCell::new(unsafe { split_queues() }.0.0));
// SAFETY: as for `RX_IN`.
static TX_OUT: Mutex<RefCell<Consumer<'static, u8>>> = Mutex::new(RefCell::new(unsafe { split_queues() }.1.1));

/// Bytes lost on reception: the queue was full, or the USART overran.
pub static RX_OVERRUNS: AtomicU32 = AtomicU32::new(0);

/// The main context's byte stream.
pub type Stream = firmware::QueuedSerial<'static, fn()>;

fn usart() -> &'static pac::usart1::RegisterBlock {
    // SAFETY: after `init`, USART2's registers are touched only by its interrupt (inside
    // a critical section) and by `kick`, whose read-modify-write of CR1 only sets TXEIE
    // (the interrupt only clears it when the queue is empty, so a lost race re-arms it
    // at the next kick).
    unsafe { &*pac::USART2::ptr() }
}

/// The main context's ends of the queues (RX consumer, TX producer).
///
/// # Safety
/// Only in the initialiser of the board's firmware static, once (see `split_queues`).
pub const unsafe fn stream() -> Stream {
    // SAFETY: the caller's.
    let ((_, rx_out), (tx_in, _)) = unsafe { split_queues() };
    firmware::QueuedSerial::new(rx_out, tx_in, kick as fn())
}

/// Configures USART2 at 115200 8N1 with its RX interrupt, once.
pub fn init(usart2: pac::USART2, tx: PA2, rx: PA3, rcc: &mut Rcc) {
    // The HAL sets the pins, the clock and the baud rate; the registers are ours after.
    // (`Serial` has no `Drop`: letting it go keeps the USART configured.)
    let Ok(_serial): Result<stm32f4xx_hal::serial::Serial<pac::USART2, u8>, _> =
        usart2.serial((tx, rx), 115_200.bps(), rcc)
    else {
        panic!("USART2 configuration");
    };
    usart().cr1().modify(|_, w| w.rxneie().set_bit());
}

/// Unmasks USART2's interrupt.
pub fn unmask() {
    // SAFETY: its handler is defined below and its state is set up.
    unsafe { cortex_m::peripheral::NVIC::unmask(pac::Interrupt::USART2) };
}

/// Bytes wait: let the TXE interrupt send them.
fn kick() {
    usart().cr1().modify(|_, w| w.txeie().set_bit());
}

#[interrupt]
fn USART2() {
    let u = usart();
    cs::free(|c| {
        let sr = u.sr().read();
        if sr.ore().bit_is_set() {
            RX_OVERRUNS.fetch_add(1, Ordering::Relaxed);
        }
        if sr.rxne().bit_is_set() || sr.ore().bit_is_set() {
            // Reading DR clears RXNE (and ORE after the SR read).
            let b = (u.dr().read().dr().bits() & 0xFF) as u8;
            if RX_IN.borrow(c).try_borrow_mut().map_or(true, |mut q| q.enqueue(b).is_err()) {
                RX_OVERRUNS.fetch_add(1, Ordering::Relaxed);
            }
        }
        if sr.txe().bit_is_set() && u.cr1().read().txeie().bit_is_set() {
            match TX_OUT.borrow(c).try_borrow_mut().ok().and_then(|mut q| q.dequeue()) {
                Some(b) => {
                    u.dr().write(|w| w.dr().set(u16::from(b)));
                }
                None => {
                    u.cr1().modify(|_, w| w.txeie().clear_bit());
                }
            }
        }
    });
}
