//! What the controller acts on and sees: the emulated robot and tracker, and the
//! moving incision point. The bottom layer: it imports nothing else of this crate.
//!
//! | module | what it holds |
//! |---|---|
//! | [`robot`] | the emulated robot: exact SE(3) integration, latency, lag, limits |
//! | [`tracker`] | the emulated tracker: rate, noise, latency, dropouts, outliers |
//! | [`incision_motion`] | the incision point's motion (breathing, a recorded trajectory) |

pub mod incision_motion;
pub mod robot;
pub mod tracker;
