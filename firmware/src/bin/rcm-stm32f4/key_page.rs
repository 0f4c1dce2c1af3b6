//! The link key, from a flash sector of its own: sector 7 (0x0806_0000, 128 KiB, the
//! last of the STM32F446RE's 512 KiB), kept out of the program's `FLASH` region by
//! `memory.x` (build.rs), so flashing the firmware never erases it. It is written once,
//! at provisioning, with the key's 32 bytes as a raw binary (see the README):
//!
//! ```text
//! host-sim key bin --key-file link.key --out key.bin
//! probe-rs download --chip STM32F446RETx --binary-format bin --base-address 0x08060000 key.bin
//! ```
//!
//! Erased flash reads all 0xFF: no key, and the firmware takes only `EStop`.

use protocol::LinkKey;
use protocol::auth::KEY_LEN;

/// Where the key's 32 bytes are.
pub const ADDRESS: usize = 0x0806_0000;

/// The key, or `None` for an erased (or zeroed) sector.
pub fn read() -> Option<LinkKey> {
    let mut bytes = [0u8; KEY_LEN];
    for (i, b) in bytes.iter_mut().enumerate() {
        // SAFETY: internal flash, always mapped and readable; nothing writes it at run
        // time.
        *b = unsafe { core::ptr::read_volatile((ADDRESS + i) as *const u8) };
    }
    LinkKey::from_bytes(bytes).ok()
}
