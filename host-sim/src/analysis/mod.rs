//! What is made of runs: the reports, the time series, the figures and the parameter
//! sweeps. Built on [`crate::closed_loop`]; nothing below imports it.
//!
//! | module | what it holds |
//! |---|---|
//! | [`report`] | the readable table, JSON, the README's grid |
//! | [`output`] | `--out DIR`: the time series as CSV |
//! | [`plots`] | the figures (PNG and SVG): 3D tip and path, errors over time, heatmaps |
//! | [`sweep`] | parameter sweeps in parallel, as CSV and heatmaps |
//! | [`error`] | why an output was not written |

pub mod error;
pub mod output;
pub mod plots;
pub mod report;
pub mod sweep;
