//! # host-sim
//!
//! The host side of the RCM path-following project: an exact robot plant in f64, the
//! built-in scenarios, ground-truth metrics, the closed-loop runner and its reports.
//! The controller under test is `controller-core`, in f32 exactly as on the target.
//!
//! | module | what it holds |
//! |---|---|
//! | [`robot`] | the emulated robot: exact SE(3) integration, latency, lag, limits |
//! | [`tracker`] | the emulated tracker: rate, noise, latency, dropouts, outliers |
//! | [`paths`] | line-helix, CSV polyline, smooth curve through waypoints |
//! | [`scenario`] | the scenario type and the built-in scenarios |
//! | [`scenario_file`] | scenario files (TOML): parse with named errors, print |
//! | [`output`] | `--out DIR`: the time series as CSV |
//! | [`plots`] | the figures (PNG and SVG): 3D tip and path, errors over time, heatmaps |
//! | [`sweep`] | parameter sweeps in parallel, as CSV and heatmaps |
//! | [`metrics`] | RCM and path errors against the true pose, statistics |
//! | [`sim`] | the closed loop, in process or through the firmware over a link |
//! | [`realtime`] | the free-running closed loop in real time, against a device's own timer |
//! | [`session`] | the host's session with the firmware: handshake, upload, pose/twist |
//! | [`keys`] | the link key (`--key-file`, `RCM_LINK_KEY`, or random) and the host's sealing and opening |
//! | [`link`] | virtual serial pipe and CAN bus, and the host's end of each |
//! | [`faults`] | link faults as middleware: lost, damaged and duplicated messages in both directions |
//! | [`soak`] | the soak: 10^6 periods over faulty links with resets, restarts and EStops, invariants every period |
//! | [`campaign`] | the fault campaign: loss and corruption per direction over many seeds, each run judged against the fault-free one |
//! | [`report`] | the readable table, JSON, the README's grid |

pub mod campaign;
pub mod faults;
pub mod hil;
pub mod incision_motion;
pub mod keys;
pub mod link;
pub mod metrics;
pub mod output;
pub mod paths;
pub mod plots;
pub mod realtime;
pub mod remote;
pub mod report;
pub mod robot;
pub mod scenario;
pub mod scenario_file;
pub mod session;
pub mod sim;
pub mod soak;
pub mod sweep;
pub mod tracker;
