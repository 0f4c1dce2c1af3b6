//! The closed loop: the plant, the controller (in process, or the firmware over a link,
//! in memory, under QEMU or on a board) and the ground-truth metrics it measures every
//! period. Built on [`crate::plant`] and [`crate::scenarios`]; the analysis is built on
//! it. The metrics are here, not in the analysis, because the loop computes them as it
//! runs (the stall check and the run's outcome depend on them).
//!
//! | module | what it holds |
//! |---|---|
//! | [`sim`] | the closed loop, in process or through the firmware over a link |
//! | [`realtime`] | the free-running closed loop in real time, against a device's own timer |
//! | [`hil`] | host-in-the-loop: a scenario against the firmware binary, under QEMU or on a board |
//! | [`metrics`] | RCM and path errors against the true pose, statistics |
//! | [`dice`] | the seeded chances of the link faults |
//! | [`progress`] | a long run's progress on the terminal |

pub mod dice;
pub mod hil;
pub mod metrics;
pub mod progress;
pub mod realtime;
pub mod sim;
