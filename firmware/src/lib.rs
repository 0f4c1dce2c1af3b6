//! # firmware
//!
//! The RCM controller firmware as a library: [`App`] is the supervisor around
//! `controller-core`'s controller, [`Firmware`] drives it over a [`Link`] (serial or
//! CAN) with a [`Clock`]. Nothing here touches hardware, so the very same code runs in
//! host tests and in the host simulator's closed loop, and on a board behind a thin
//! board layer.
//!
//! | module | what it holds |
//! |---|---|
//! | [`app`] | the supervisor: handshake, configuration, path upload, lockstep and free-running control, Hold, Fault, EStop |
//! | [`link`] | the [`Link`] trait, [`SerialLink`] (embedded-io) and [`CanLink`] (embedded-can) |
//! | [`wire`] | wire ↔ controller types, with the `Nack` reasons |
//! | [`clock`] | the [`Clock`] trait |
//!
//! Memory: an `App<N>` holds one path of `N` points (32 bytes a point) and an upload
//! buffer of `N` points (12 bytes a point): about 22 KiB for `N = 512`. Keep it in static
//! memory (the boards use `cortex_m::singleton!`): it never moves afterwards, and a path
//! commit loads the points into it in place, so the stack stays small (about 1.5 KB
//! measured under QEMU).
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing))]

pub mod app;
pub mod clock;
pub mod link;
pub mod wire;

pub use app::{App, Outbox};
pub use clock::Clock;
pub use link::{CanLink, Link, SerialLink};

/// Path capacity of the firmware build, points.
pub const PATH_CAPACITY: usize = 512;

/// The application on a link, with a clock.
#[derive(Debug)]
pub struct Firmware<L, C, const N: usize = PATH_CAPACITY> {
    app: App<N>,
    link: L,
    clock: C,
}

impl<L: Link, C: Clock, const N: usize> Firmware<L, C, N> {
    /// A booted firmware; call [`Firmware::boot`] to announce it.
    pub fn new(link: L, clock: C) -> Self {
        Self { app: App::new(), link, clock }
    }

    /// Sends `Ready`.
    ///
    /// # Errors
    /// The link's error.
    pub fn boot(&mut self) -> Result<(), L::Error> {
        self.link.send(&App::<N>::ready())
    }

    /// Handles every message that has arrived.
    ///
    /// # Errors
    /// The link's error.
    pub fn poll(&mut self) -> Result<(), L::Error> {
        loop {
            let now = self.clock.now_us();
            let Some(message) = self.link.receive(now)? else {
                return Ok(());
            };
            let mut out = Outbox::new();
            self.app.handle(&message, now, &mut self.clock, &mut out);
            for m in &out {
                self.link.send(m)?;
            }
        }
    }

    /// The periodic tick (watchdog; control in free-running mode).
    ///
    /// # Errors
    /// The link's error.
    pub fn tick(&mut self) -> Result<(), L::Error> {
        let now = self.clock.now_us();
        let mut out = Outbox::new();
        self.app.tick(now, &mut self.clock, &mut out);
        for m in &out {
            self.link.send(m)?;
        }
        Ok(())
    }

    /// The application.
    pub fn app(&self) -> &App<N> {
        &self.app
    }

    /// The link.
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// The clock.
    pub fn clock_mut(&mut self) -> &mut C {
        &mut self.clock
    }
}
