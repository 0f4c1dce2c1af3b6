//! # controller-core
//!
//! The remote-center-of-motion (RCM) constrained 3D path-following controller of
//! Dahroug, Tamadazte and Andreff ("3D Path Following with Remote Center of Motion
//! Constraints"), with the errata of `ERRATA.md` fixed, plus a precise method of ours.
//!
//! `no_std`, no allocation, `f32` (the Cortex-M4F FPU is single precision), fixed-size
//! nalgebra types, capacity in the types (heapless). No I/O, no clock: time is an
//! argument. No panics: untrusted numbers are checked once ([`Pose::from_raw`],
//! [`Path::from_points`], [`Config::validate`]) and every later failure is a typed
//! error after which the caller commands [`Twist::ZERO`].
//!
//! | module | what it holds |
//! |---|---|
//! | [`geometry`] | skew, validated poses, twists, the exact twist of a pose increment |
//! | [`rcm`] | task 1 (alignment), its null-space projector, approach task 2, insertion twist |
//! | [`path`] | the validated polyline, windowed projection, tangent, curvature |
//! | [`generators`] | line, helix, the paper's line-then-helix |
//! | [`following`] | Algorithm 2 (tip velocity) and its exact discrete target |
//! | [`estimator`] | the pose estimator: prediction by the commanded twist, gated correction |
//! | [`config`] | gains, period, geometry, limits, and their validation |
//! | [`controller`] | Algorithm 1 as a state machine |
//! | [`compiled`] | the firmware capacity's control step (and path index), compiled (and optimised) here |
//! | [`math`] | square root (the FPU's on the target), comparisons without panic branches |
//! | [`trig`] | `f32` sine and cosine for the angles used (no software `f64`) |
//!
//! ```
//! use controller_core::{Config, Controller, PaperPath, Pose};
//! let path = PaperPath::default().build::<512>().unwrap();
//! let mut ctl = Controller::new(Config::default(), path).unwrap();
//! let pose = Pose::from_raw([0.37, 0.1, 0.35], [0.0, 1.0, 0.0, 0.0]);
//! # let _ = (&mut ctl, pose);
//! ```
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing))]

pub mod compiled;
pub mod config;
pub mod controller;
pub mod estimator;
pub mod following;
pub mod generators;
pub mod geometry;
pub mod incision;
pub mod math;
pub mod path;
pub mod rcm;
pub mod trig;

pub use config::{Config, ConfigError, Field, Method};
pub use controller::{Controller, ControllerError, Output, Phase, StepError, Telemetry};
pub use estimator::{EstimatorConfig, MeasurementUse};
pub use generators::{Helix, PaperPath};
pub use geometry::{Pose, PoseError, Twist};
pub use incision::{IncisionConfig, IncisionObservation};
pub use path::{Path, PathError, PathShape, Projection};

/// A deterministic generator for tests (xorshift32).
#[cfg(test)]
mod test_rng {
    /// Uniform numbers in [−1, 1] from `seed` (not 0).
    pub(crate) fn uniform(mut seed: u32) -> impl FnMut() -> f32 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            (seed as f32 / u32::MAX as f32) * 2.0 - 1.0
        }
    }
}
