//! Whether the tip was past the incision point, kept across a reset the firmware did not
//! ask for (its watchdog, a fault): a word in `.uninit` RAM, which no startup code
//! initialises. After such a reset the firmware must not forget that the tool may be in
//! the tissue, or the next `Start` would begin a new approach from inside.
//!
//! One file for both boards (each binary includes it with `#[path]`). The word holds
//! [`MAGIC`] once the tip has gone in. Power-on RAM holds anything (QEMU starts it
//! zeroed); a chance match with the magic only makes the board refuse an
//! approach, never allow one. Nothing clears it but a power cycle: the firmware cannot
//! tell that the tool was withdrawn.

use core::mem::MaybeUninit;

/// "TIPI": the tip is (or may be) inside.
const MAGIC: u32 = 0x5449_5049;

#[unsafe(link_section = ".uninit.rcm_tip_record")]
static mut RECORD: MaybeUninit<u32> = MaybeUninit::uninit();

/// Whether the record says the tip went in before this boot.
pub fn tip_was_inside() -> bool {
    // SAFETY: a word of RAM the linker reserved for this module alone; read volatile,
    // every bit pattern is a valid u32, and nothing else runs before `main` reads it.
    unsafe { core::ptr::read_volatile(core::ptr::addr_of!(RECORD).cast::<u32>()) == MAGIC }
}

/// Records that the tip went in.
pub fn record_tip_inside() {
    // SAFETY: as above; written only from the main loop.
    unsafe { core::ptr::write_volatile(core::ptr::addr_of_mut!(RECORD).cast::<u32>(), MAGIC) }
}
