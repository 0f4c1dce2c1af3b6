//! # host-sim
//!
//! The host side of the RCM path-following project: an exact robot plant in f64, the
//! built-in scenarios, ground-truth metrics, the closed-loop runner and its reports.
//! The controller under test is `controller-core`, in f32 exactly as on the target.
//!
//! | module | what it holds |
//! |---|---|
//! | [`robot`] | the emulated robot: exact SE(3) integration of the commanded twist |
//! | [`scenario`] | the built-in scenarios (the paper's) |
//! | [`metrics`] | RCM and path errors against the true pose, statistics |
//! | [`sim`] | the closed loop, in process or through the firmware over a link |
//! | [`session`] | the host's session with the firmware: handshake, upload, pose/twist |
//! | [`link`] | virtual serial pipe and CAN bus, and the host's end of each |
//! | [`report`] | the readable table, JSON, the README's grid |

pub mod hil;
pub mod link;
pub mod metrics;
pub mod remote;
pub mod report;
pub mod robot;
pub mod scenario;
pub mod session;
pub mod sim;
