//! The link key, from the board's key page: the last 4 KiB of code memory, kept out of
//! the program's `FLASH` region by `memory.x` (build.rs). Nothing in the image writes it:
//! the host puts the key there when it starts the board (QEMU's generic loader,
//! `-device loader,file=KEY.bin,addr=0x003FF000`), as a flasher writes a key page on a
//! real board. Unwritten, the page reads all zeros: no key, and the firmware takes only
//! `EStop`.

use protocol::LinkKey;
use protocol::auth::KEY_LEN;

/// Where the key's 32 bytes are.
pub const ADDRESS: usize = 0x003F_F000;

/// The key, or `None` for a blank page.
pub fn read() -> Option<LinkKey> {
    let mut bytes = [0u8; KEY_LEN];
    for (i, b) in bytes.iter_mut().enumerate() {
        // SAFETY: the key page is mapped memory (code SRAM) that nothing else uses; a
        // volatile read, so the compiler cannot assume it from the image's contents.
        *b = unsafe { core::ptr::read_volatile((ADDRESS + i) as *const u8) };
    }
    LinkKey::from_bytes(bytes).ok()
}
