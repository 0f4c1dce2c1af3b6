//! The fault campaign: the closed loop through the firmware over a faulty link, over a
//! grid of loss and corruption rates per direction and many seeds, each run judged
//! against the same run on a perfect link.
//!
//! In lockstep simulation a run that recovers from every fault commands the very same
//! twists as the fault-free run, step for step. So each run is one of:
//! - **fault-free digest**: it reached the end with the fault-free run's `twist_digest`;
//! - **stopped safely**: it stopped early (the session could not open, or a request
//!   stayed unanswered after every retry), and every twist it commanded until then was
//!   the fault-free run's (a zero twist in place of another is safe too);
//! - **motion on bad data**: some nonzero twist it commanded differs from the fault-free
//!   run's at that step: motion computed from something the link damaged. Must be 0.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::Serialize;

use crate::closed_loop::sim::{RunReport, SimError, run_with};
use crate::scenarios::scenario::Scenario;
use rcm_host::faults::{DirectionFaults, LinkFaults};
use rcm_host::session::{LinkKind, SessionError};

/// What a campaign runs.
#[derive(Debug, Clone)]
pub struct Campaign {
    /// The scenario (its own link faults are replaced).
    pub scenario: Scenario,
    /// The links to run over.
    pub links: Vec<LinkKind>,
    /// Loss and corruption probability levels, each used for both, per direction.
    pub levels: Vec<f64>,
    /// Duplication probability, each direction, every cell.
    pub duplicate_probability: f64,
    /// Host retries.
    pub retries: u32,
    /// Seeds `1..=seeds`.
    pub seeds: u64,
}

/// One cell of the grid: a link and a fault level per direction.
#[derive(Debug, Clone, Serialize)]
pub struct Cell {
    /// `serial`, `can` or `canfd`.
    pub link: &'static str,
    /// Host → device loss probability, and also its corruption probability.
    pub host_to_device: f64,
    /// Device → host loss probability, and also its corruption probability.
    pub device_to_host: f64,
    /// Runs (seeds).
    pub runs: u64,
    /// Runs that reached the end with the fault-free digest.
    pub fault_free_digest: u64,
    /// Runs that stopped safely, by reason.
    pub stopped_safely: BTreeMap<String, u64>,
    /// Runs that commanded a nonzero twist the fault-free run did not.
    pub motion_on_bad_data: u64,
    /// Damaged frames that a decoder accepted (must be 0).
    pub crc_escapes: u64,
    /// Messages lost, damaged or duplicated, all runs, both directions.
    pub messages_faulted: u64,
}

impl Cell {
    /// Runs that stopped safely, whatever the reason.
    #[must_use]
    pub fn stopped(&self) -> u64 {
        self.stopped_safely.values().sum()
    }
}

/// How one run ended.
enum Verdict {
    Identical,
    Stopped(String),
    MotionOnBadData,
}

fn is_zero(bits: &[u32; 6]) -> bool {
    bits.iter().all(|b| f32::from_bits(*b) == 0.0)
}

fn judge(run: &RunReport, reference: &RunReport) -> Verdict {
    let bad = run
        .twist_bits
        .iter()
        .enumerate()
        .any(|(i, bits)| !is_zero(bits) && reference.twist_bits.get(i).is_none_or(|expected| expected != bits));
    if bad {
        return Verdict::MotionOnBadData;
    }
    if run.reached_end && run.fault.is_none() && run.twist_digest == reference.twist_digest {
        return Verdict::Identical;
    }
    let fault = run.fault.as_deref().unwrap_or("ended early without a reason");
    let reason = match fault.find(": no answer to ") {
        Some(i) => {
            let what = fault[i + ": no answer to ".len()..].split_whitespace().next().unwrap_or("?");
            format!("{what} unanswered after every retry")
        }
        None => fault.to_owned(),
    };
    Verdict::Stopped(reason)
}

/// Why the campaign could not judge: its fault-free reference run failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// The reference run was refused before it started.
    #[error("{link} seed {seed} without faults: {error}")]
    Refused {
        /// The link.
        link: &'static str,
        /// The tracker's seed.
        seed: u64,
        /// Why.
        error: SimError,
    },
    /// The reference run stopped on a fault.
    #[error("{link} seed {seed} without faults stopped: {fault}")]
    Stopped {
        /// The link.
        link: &'static str,
        /// The tracker's seed.
        seed: u64,
        /// The fault.
        fault: String,
    },
}

/// Runs the campaign (cells in parallel). Returns every cell, or the reason the
/// fault-free reference run itself failed.
///
/// # Errors
/// [`ReferenceError`]: a scenario that fails without faults says nothing.
pub fn run(c: &Campaign) -> Result<Vec<Cell>, ReferenceError> {
    let mut jobs = Vec::new();
    for &link in &c.links {
        for &h in &c.levels {
            for &d in &c.levels {
                jobs.push((link, h, d));
            }
        }
    }
    // The references: one per link and seed, on a perfect link.
    let references: BTreeMap<(&'static str, u64), RunReport> = c
        .links
        .par_iter()
        .flat_map(|&link| (1..=c.seeds).into_par_iter().map(move |seed| (link, seed)))
        .map(|(link, seed)| {
            let s = Scenario { seed, link_faults: LinkFaults::NONE, ..c.scenario.clone() };
            let r = run_with(&s, link).map_err(|e| ReferenceError::Refused { link: link.name(), seed, error: e })?;
            match &r.fault {
                Some(f) => Err(ReferenceError::Stopped { link: link.name(), seed, fault: f.clone() }),
                None => Ok(((link.name(), seed), r)),
            }
        })
        .collect::<Result<_, ReferenceError>>()?;
    Ok(jobs
        .par_iter()
        .map(|&(link, h, d)| {
            let mut cell = Cell {
                link: link.name(),
                host_to_device: h,
                device_to_host: d,
                runs: 0,
                fault_free_digest: 0,
                stopped_safely: BTreeMap::new(),
                motion_on_bad_data: 0,
                crc_escapes: 0,
                messages_faulted: 0,
            };
            let direction = |p: f64| DirectionFaults {
                loss_probability: p,
                corrupt_probability: p,
                duplicate_probability: c.duplicate_probability,
            };
            let faults = LinkFaults { host_to_device: direction(h), device_to_host: direction(d), retries: c.retries };
            for seed in 1..=c.seeds {
                cell.runs += 1;
                let s = Scenario { seed, link_faults: faults, ..c.scenario.clone() };
                let verdict = match run_with(&s, link) {
                    Ok(r) => {
                        let counts = r.link_faults;
                        cell.crc_escapes += counts.host_to_device.escaped + counts.device_to_host.escaped;
                        cell.messages_faulted += counts.total();
                        match references.get(&(link.name(), seed)) {
                            Some(reference) => judge(&r, reference),
                            None => Verdict::Stopped("no reference".into()),
                        }
                    }
                    Err(SimError::Open { error, link_faults }) => {
                        cell.crc_escapes += link_faults.host_to_device.escaped + link_faults.device_to_host.escaped;
                        cell.messages_faulted += link_faults.total();
                        Verdict::Stopped(match error {
                            SessionError::RetriesExhausted { what, .. } | SessionError::NoAnswer { what } => {
                                format!("{what:?} unanswered after every retry (opening)")
                            }
                            other => format!("opening: {other}"),
                        })
                    }
                    Err(e) => Verdict::Stopped(format!("refused: {e}")),
                };
                match verdict {
                    Verdict::Identical => cell.fault_free_digest += 1,
                    Verdict::Stopped(reason) => *cell.stopped_safely.entry(reason).or_default() += 1,
                    Verdict::MotionOnBadData => cell.motion_on_bad_data += 1,
                }
            }
            cell
        })
        .collect())
}

/// The cells as a Markdown table.
#[must_use]
pub fn markdown(cells: &[Cell]) -> String {
    use std::fmt::Write as _;
    let mut out = String::from(
        "| link | host → device loss = corruption | device → host loss = corruption | runs | fault-free digest | stopped safely (why) | motion on bad data |\n|---|---|---|---|---|---|---|\n",
    );
    for c in cells {
        let why: Vec<String> = c.stopped_safely.iter().map(|(reason, n)| format!("{n}: {reason}")).collect();
        let why = if why.is_empty() { String::new() } else { format!(" ({})", why.join("; ")) };
        let _ = writeln!(
            out,
            "| {} | {:.0} % | {:.0} % | {} | {} | {}{} | {} |",
            c.link,
            c.host_to_device * 100.0,
            c.device_to_host * 100.0,
            c.runs,
            c.fault_free_digest,
            c.stopped(),
            why,
            c.motion_on_bad_data
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(bits: Vec<[u32; 6]>, fault: Option<&str>) -> RunReport {
        let mut r = run_with(&Scenario::paper(), LinkKind::Serial).unwrap();
        r.twist_bits = bits;
        r.fault = fault.map(str::to_owned);
        r.reached_end = fault.is_none();
        r
    }

    /// The judge sees a changed nonzero twist, and lets a zero one and an early stop pass.
    #[test]
    fn motion_on_bad_data_is_seen() {
        let reference = run_with(&Scenario::paper(), LinkKind::Serial).unwrap();
        let mut bits = reference.twist_bits.clone();
        assert!(matches!(judge(&report(bits.clone(), None), &reference), Verdict::Identical));
        bits[10][0] ^= 1;
        assert!(matches!(judge(&report(bits.clone(), None), &reference), Verdict::MotionOnBadData));
        bits[10] = [0; 6];
        bits.truncate(20);
        let stopped = report(bits, Some("step 21: no answer to Pose after sending it 3 times: …"));
        assert!(matches!(judge(&stopped, &reference), Verdict::Stopped(r) if r == "Pose unanswered after every retry"));
    }

    /// A small campaign: no motion on bad data; a perfect link always gives the digest,
    /// and 30 % each way stops (the session or the run) without moving wrongly.
    #[test]
    fn a_small_campaign_never_moves_on_bad_data() {
        let c = Campaign {
            scenario: Scenario::paper(),
            links: vec![LinkKind::Serial, LinkKind::Can],
            levels: vec![0.0, 0.3],
            duplicate_probability: 0.05,
            retries: 5,
            seeds: 3,
        };
        let cells = run(&c).unwrap();
        assert_eq!(cells.len(), 8);
        for cell in &cells {
            assert_eq!((cell.motion_on_bad_data, cell.crc_escapes), (0, 0), "{cell:?}");
            assert_eq!(cell.fault_free_digest + cell.stopped(), cell.runs);
            if cell.host_to_device == 0.0 && cell.device_to_host == 0.0 {
                assert_eq!(cell.fault_free_digest, 3, "{cell:?}");
            }
            if cell.host_to_device == 0.3 && cell.device_to_host == 0.3 {
                assert_eq!(cell.stopped(), 3, "{cell:?}");
                assert!(cell.messages_faulted > 0);
            }
        }
    }
}
