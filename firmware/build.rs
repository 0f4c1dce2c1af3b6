//! Puts the board's `memory.x` where cortex-m-rt's `link.x` finds it. Host builds (no
//! board feature) need nothing.

use std::env;
use std::fs;
use std::path::PathBuf;

const MPS2_AN386: &str = "/* QEMU mps2-an386: code SRAM at 0, data SRAM at 0x2000_0000 (4 MiB each; 256 KiB used).
   The last 4 KiB of code SRAM (0x003FF000) is the link key page: not the program's. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4092K
  RAM   : ORIGIN = 0x20000000, LENGTH = 256K
}
";

const STM32F446RE: &str = "/* Nucleo-F446RE: STM32F446RE, 512 KiB flash, 128 KiB SRAM.
   Flash sector 7 (0x08060000, 128 KiB) is the link key page: not the program's. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 384K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}
";

fn main() {
    let mps2 = env::var_os("CARGO_FEATURE_BOARD_MPS2_AN386").is_some();
    let stm32 = env::var_os("CARGO_FEATURE_BOARD_STM32F4").is_some();
    let memory = match (mps2, stm32) {
        (true, true) => panic!("enable one board feature at a time"),
        (true, false) => MPS2_AN386,
        (false, true) => STM32F446RE,
        (false, false) => return,
    };
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    fs::write(out.join("memory.x"), memory).expect("OUT_DIR is writable");
    if mps2 {
        // cortex-m-rt's `device` feature includes `device.x`; the board binary defines
        // its own `__INTERRUPTS`, naming every handler, so nothing needs providing.
        fs::write(out.join("device.x"), "/* mps2-an386: __INTERRUPTS is in the board binary */\n")
            .expect("OUT_DIR is writable");
    }
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=build.rs");
}
