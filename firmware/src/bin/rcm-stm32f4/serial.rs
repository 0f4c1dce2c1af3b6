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
static RX_IN: Mutex<RefCell<Option<Producer<'static, u8>>>> = Mutex::new(RefCell::new(None));
static TX_OUT: Mutex<RefCell<Option<Consumer<'static, u8>>>> = Mutex::new(RefCell::new(None));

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

/// Configures USART2 at 115200 8N1 with its RX interrupt, once.
pub fn init(usart2: pac::USART2, tx: PA2, rx: PA3, rcc: &mut Rcc) -> Stream {
    // The HAL sets the pins, the clock and the baud rate; the registers are ours after.
    // (`Serial` has no `Drop`: letting it go keeps the USART configured.)
    let Ok(_serial): Result<stm32f4xx_hal::serial::Serial<pac::USART2, u8>, _> =
        usart2.serial((tx, rx), 115_200.bps(), rcc)
    else {
        panic!("USART2 configuration");
    };
    // SAFETY: called once, before the interrupt is unmasked.
    #[allow(static_mut_refs)]
    let ((rx_in, rx_out), (tx_in, tx_out)) = unsafe { (RX_QUEUE.split(), TX_QUEUE.split()) };
    cs::free(|c| {
        RX_IN.borrow(c).replace(Some(rx_in));
        TX_OUT.borrow(c).replace(Some(tx_out));
    });
    usart().cr1().modify(|_, w| w.rxneie().set_bit());
    firmware::QueuedSerial::new(rx_out, tx_in, kick as fn())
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
            if RX_IN.borrow(c).borrow_mut().as_mut().is_none_or(|q| q.enqueue(b).is_err()) {
                RX_OVERRUNS.fetch_add(1, Ordering::Relaxed);
            }
        }
        if sr.txe().bit_is_set() && u.cr1().read().txeie().bit_is_set() {
            match TX_OUT.borrow(c).borrow_mut().as_mut().and_then(Consumer::dequeue) {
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
