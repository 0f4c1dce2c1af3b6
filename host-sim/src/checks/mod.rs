//! The long checks that judge the link and the device, each a pass or a fail: the soak
//! and the fault campaign. Built on [`crate::closed_loop`] and `rcm-host`.
//!
//! | module | what it holds |
//! |---|---|
//! | [`soak`] | the soak: 10^6 periods over faulty links with resets, restarts and EStops, invariants every period |
//! | [`campaign`] | the fault campaign: loss and corruption per direction over many seeds, each run judged against the fault-free one |

pub mod campaign;
pub mod soak;
