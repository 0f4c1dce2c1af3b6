//! Reports: the readable summary of one run, and the grid of both methods over
//! periods and tissue speeds that the README quotes.

use std::fmt::Write as _;

use controller_core::Method;

use crate::closed_loop::metrics::Summary;
use crate::closed_loop::sim::{RunReport, SimError, run};
use crate::scenarios::scenario::Scenario;

/// The paper's reported standard deviation of the RCM error in insertion, mm.
pub const PAPER_RCM_STD_MM: f64 = 0.004;
/// The paper's reported standard deviation of the path error in insertion, mm.
pub const PAPER_PATH_STD_MM: f64 = 0.089;

fn row(out: &mut String, name: &str, s: &Summary, paper_std: Option<f64>) {
    let paper = paper_std.map_or_else(|| "-".to_string(), |p| format!("{p:.3}"));
    let _ =
        writeln!(out, "  {name:<34} {:>11.3e} {:>11.3e} {:>11.3e} {:>11.3e}   {paper:>9}", s.mean, s.std, s.rms, s.max);
}

/// A readable summary of one run, with the paper's reported values beside ours.
#[must_use]
pub fn table(r: &RunReport) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "RCM path following: scenario `{}`, method `{}`, link `{}`, Ts = {} s, v_tissue = {} mm/s",
        r.scenario,
        r.method,
        r.link,
        r.ts as f32,
        (r.v_tissue * 1e3) as f32
    );
    let _ = writeln!(
        out,
        "  approach: {} periods ({:.1} s)   insertion: {} periods ({:.1} s)   reached end: {}   saturated: {}",
        r.approach_steps,
        r.approach_steps as f64 * r.ts,
        r.insertion_steps,
        r.insertion_steps as f64 * r.ts,
        if r.reached_end { "yes" } else { "NO" },
        r.saturated_steps
    );
    if let Some(f) = &r.fault {
        let _ = writeln!(out, "  FAULT: {f}");
    }
    if let Some(s) = &r.stalled {
        let _ = writeln!(out, "  STALLED: {s}");
    }
    if let Some(x) = &r.retraction {
        let _ = writeln!(
            out,
            "  retraction: asked at {:.1} s, {} periods ({:.1} s)   retracted: {}   tip outside R: {:.3} mm",
            x.requested_at_s,
            x.steps,
            x.steps as f64 * r.ts,
            if x.retracted { "yes" } else { "NO" },
            x.tip_outside_m * 1e3
        );
    }
    for f in &r.failsafes {
        let _ = writeln!(out, "  failsafe: {f}");
    }
    let _ = writeln!(out, "  outcome: {}", r.outcome.name());
    let _ = writeln!(
        out,
        "\n  {:<34} {:>11} {:>11} {:>11} {:>11}   {:>9}",
        "error, mm", "mean", "std", "rms", "max", "paper std"
    );
    let _ = writeln!(out, "  insertion ({} samples: tip past R, before the end)", r.insertion_samples);
    row(&mut out, "RCM error (R to tool axis)", &r.rcm_error_mm, Some(PAPER_RCM_STD_MM));
    row(&mut out, "path error (followed path)", &r.path_error_mm, Some(PAPER_PATH_STD_MM));
    row(&mut out, "path error (continuous curve)", &r.path_error_true_mm, None);
    if let Some(x) = &r.retraction {
        let _ = writeln!(out, "  retraction ({} samples)", x.steps);
        row(&mut out, "RCM error (R to tool axis)", &x.rcm_error_mm, None);
    }
    let _ = writeln!(out, "  approach ({} samples)", r.approach_steps);
    row(&mut out, "RCM error (R to tool axis)", &r.approach_rcm_error_mm, None);
    row(&mut out, "tip to R", &r.approach_tip_to_incision_mm, None);
    let _ = writeln!(out, "  measured vs true (control instants, whole run)");
    row(&mut out, "position of E", &r.measured_vs_true_position_mm, None);
    let m = &r.measured_vs_true_rotation_mrad;
    let _ = writeln!(
        out,
        "  {:<34} {:>11.3e} {:>11.3e} {:>11.3e} {:>11.3e}   (mrad)",
        "orientation of E", m.mean, m.std, m.rms, m.max
    );
    let c = &r.twist_change_max;
    let _ = writeln!(
        out,
        "  twist change, insertion, max per period: linear {:.3e} m/s ({:.3e} m/s2), angular {:.3e} rad/s ({:.3e} rad/s2)",
        c.linear_m_s, c.linear_m_s2, c.angular_rad_s, c.angular_rad_s2
    );
    let _ = writeln!(
        out,
        "  tracker: {} samples lost to dropouts, {} outliers; seed {}; path `{}`",
        r.tracker_samples_lost, r.tracker_outliers, r.seed, r.path_kind
    );
    if r.link_faults.total() > 0 {
        let (h, d) = (&r.link_faults.host_to_device, &r.link_faults.device_to_host);
        let _ = writeln!(
            out,
            "  link: host -> device {} lost, {} damaged, {} duplicated; device -> host {} lost, {} damaged, {} duplicated (messages; each recovered by a re-send)",
            h.lost, h.damaged, h.duplicated, d.lost, d.damaged, d.duplicated
        );
    }
    let _ = writeln!(out, "\n  twist digest: {}", r.twist_digest);
    out
}

/// Periods of the README grid, s.
pub const GRID_PERIODS_S: [f32; 3] = [0.1, 0.01, 0.001];
/// Tissue speeds of the README grid, m/s.
pub const GRID_SPEEDS_M_S: [f32; 3] = [0.001, 0.005, 0.01];

/// Runs both methods on the paper scenario over [`GRID_PERIODS_S`] ×
/// [`GRID_SPEEDS_M_S`], two runs at a time.
///
/// # Errors
/// [`SimError`] if a grid point is an invalid configuration.
pub fn grid() -> Result<Vec<RunReport>, SimError> {
    let mut cases = Vec::new();
    for method in [Method::Paper, Method::Precise] {
        for ts in GRID_PERIODS_S {
            for v in GRID_SPEEDS_M_S {
                cases.push(Scenario::paper().with(Some(method), Some(ts), Some(v)));
            }
        }
    }
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).min(cases.len());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut results: Vec<Option<Result<RunReport, SimError>>> = vec![None; cases.len()];
    let slots = std::sync::Mutex::new(&mut results);
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(case) = cases.get(i) else { break };
                    let r = run(case);
                    if let Ok(mut slots) = slots.lock() {
                        slots[i] = Some(r);
                    }
                }
            });
        }
    });
    results.into_iter().flatten().collect()
}

/// The grid as a Markdown table, the paper's values in the first row.
#[must_use]
pub fn grid_markdown(rows: &[RunReport]) -> String {
    let mut out = String::new();
    out.push_str("| method | Ts (s) | v_tissue (mm/s) | approach steps | insertion steps | reached end | limited periods | RCM std (mm) | RCM max (mm) | path std (mm) | path rms (mm) | path max (mm) | curve rms (mm) | twist change max (rad/s) |\n");
    out.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    let _ = writeln!(
        out,
        "| paper's Fig. 4 (reported) | 0.1 | 1 | | | | | {PAPER_RCM_STD_MM} | | {PAPER_PATH_STD_MM} | | | | |"
    );
    for r in rows {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {:.2e} | {:.2e} | {:.2e} | {:.2e} | {:.2e} | {:.2e} | {:.2e} |",
            r.method,
            r.ts as f32,
            (r.v_tissue * 1e3) as f32,
            r.approach_steps,
            r.insertion_steps,
            if r.reached_end { "yes" } else { "**no**" },
            r.saturated_steps,
            r.rcm_error_mm.std,
            r.rcm_error_mm.max,
            r.path_error_mm.std,
            r.path_error_mm.rms,
            r.path_error_mm.max,
            r.path_error_true_mm.rms,
            r.twist_change_max.angular_rad_s,
        );
    }
    out
}
