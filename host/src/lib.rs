//! # rcm-host
//!
//! The host's side of the RCM controller's link, as a library a real host (a robot's
//! control PC, a test rig) depends on: the session with the device, the wires that reach
//! it, the link key, and the QEMU runner for the firmware binary. It has no plots, no
//! parallel sweeps, no progress bars, no command line and no scenario files: those are
//! the simulator's (`host-sim`), which is built on this crate.
//!
//! | module | what it holds |
//! |---|---|
//! | [`session`] | the session with the firmware: handshake, upload, pose/twist, retries, `Shutdown`; and the in-process firmware it can drive |
//! | [`keys`] | the link key (`--key-file`, `RCM_LINK_KEY`, or random) and the host's sealing and opening |
//! | [`link`] | in-memory serial pipe and CAN bus, and the host's end of each |
//! | [`remote`] | a device outside this process: a serial port, or QEMU's UART on a socket |
//! | [`device`] | the in-process firmware as a device on a TCP connection (`host-sim device`), for hosts in other languages |
//! | [`can_bus`] | a device on a CAN bus: any `embedded-can` controller, Linux SocketCAN |
//! | [`qemu`] | the firmware binary under QEMU: build or find the ELF, start QEMU, wait for it |
//! | [`faults`] | link faults as middleware: lost, damaged and duplicated messages in both directions |
//!
//! The in-process device is the real `firmware::Firmware` on memory links and a
//! simulated clock (smoltcp's loopback device, in spirit): the same session code drives
//! it, a board on a serial port, and QEMU.

#![deny(unsafe_code)]

pub mod can_bus;
pub mod device;
pub mod faults;
pub mod keys;
pub mod link;
pub mod qemu;
pub mod remote;
pub mod session;
