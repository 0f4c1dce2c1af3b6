//! `--out DIR`: what a run writes for a researcher to look at and post-process.
//!
//! - `timeseries.csv`: one row per control period (header names every column with its
//!   unit; world frame; the twist in the E frame).
//! - `report.json`: the summary, as `--json` prints it.
//! - `path.csv`: the controller's path points in the world frame.
//! - the figures of [`crate::analysis::plots`].

use std::path::Path;

use crate::analysis::error::WriteError;
use crate::closed_loop::sim::{Row, RunOutput};

/// Columns of `timeseries.csv`.
pub const TIMESERIES_HEADER: [&str; 29] = [
    "t_s",
    "phase",
    "true_x_m",
    "true_y_m",
    "true_z_m",
    "true_qw",
    "true_qx",
    "true_qy",
    "true_qz",
    "measured_x_m",
    "measured_y_m",
    "measured_z_m",
    "measured_qw",
    "measured_qx",
    "measured_qy",
    "measured_qz",
    "measured_age_s",
    "tip_x_m",
    "tip_y_m",
    "tip_z_m",
    "rcm_error_m",
    "path_error_m",
    "tip_to_incision_m",
    "v_x_m_s",
    "v_y_m_s",
    "v_z_m_s",
    "w_x_rad_s",
    "w_y_rad_s",
    "w_z_rad_s",
];

fn row_fields(r: &Row) -> Vec<String> {
    let mut f = vec![format!("{:?}", r.t_s), r.phase.to_string()];
    let nums = r
        .true_position_m
        .iter()
        .chain(&r.true_orientation_wxyz)
        .chain(&r.measured_position_m)
        .chain(&r.measured_orientation_wxyz)
        .chain(std::iter::once(&r.measured_age_s))
        .chain(&r.tip_m)
        .chain([&r.rcm_error_m, &r.path_error_m, &r.tip_to_incision_m])
        .chain(&r.twist_ee);
    // NaN (no path error in the approach) as an empty field.
    f.extend(nums.map(|x| if x.is_nan() { String::new() } else { format!("{x:e}") }));
    f
}

/// Writes the time series to `path`.
///
/// # Errors
/// I/O errors.
pub fn write_timeseries(path: &Path, rows: &[Row]) -> std::io::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    w.write_record(TIMESERIES_HEADER)?;
    for r in rows {
        w.write_record(row_fields(r))?;
    }
    w.flush()
}

/// The columns of `poses.csv`: every pose the controller was given, as sent. Each `f32`
/// is written as the shortest decimal of its `f64` value, which reads back (as an
/// `f64`, then to `f32`) to the very bits; the incision columns are empty when the pose
/// carried no observation of R.
pub const POSES_HEADER: [&str; 14] = [
    "seq",
    "t_us",
    "age_us",
    "position_x_m",
    "position_y_m",
    "position_z_m",
    "orientation_w",
    "orientation_x",
    "orientation_y",
    "orientation_z",
    "incision_x_m",
    "incision_y_m",
    "incision_z_m",
    "incision_age_us",
];

/// Writes the poses a run sent (see [`POSES_HEADER`]) as CSV.
///
/// # Errors
/// I/O errors.
pub fn write_poses(path: &Path, poses: &[protocol::PoseMsg]) -> std::io::Result<()> {
    let exact = |x: f32| format!("{}", f64::from(x));
    let mut w = csv::Writer::from_path(path)?;
    w.write_record(POSES_HEADER)?;
    for p in poses {
        let mut fields = vec![p.seq.to_string(), p.t_us.to_string(), p.age_us.to_string()];
        fields.extend(p.position_m.iter().chain(&p.orientation_wxyz).map(|c| exact(*c)));
        match &p.incision {
            Some(i) => {
                fields.extend(i.position_m.iter().map(|c| exact(*c)));
                fields.push(i.age_us.to_string());
            }
            None => fields.extend(std::iter::repeat_n(String::new(), 4)),
        }
        w.write_record(&fields)?;
    }
    w.flush()
}

/// Writes everything of a run into `dir` (created if missing); returns the files.
///
/// # Errors
/// I/O or plotting errors.
pub fn write_run(dir: &Path, out: &RunOutput) -> Result<Vec<std::path::PathBuf>, WriteError> {
    std::fs::create_dir_all(dir).map_err(|source| WriteError::Directory { path: dir.to_path_buf(), source })?;
    let mut files = Vec::new();
    let ts = dir.join("timeseries.csv");
    write_timeseries(&ts, &out.rows).map_err(|e| WriteError::file(&ts, e))?;
    files.push(ts);
    let path_csv = dir.join("path.csv");
    let mut w = csv::Writer::from_path(&path_csv).map_err(|e| WriteError::file(&path_csv, e))?;
    let mut write = || -> Result<(), csv::Error> {
        w.write_record(["x_m", "y_m", "z_m"])?;
        for p in &out.path_world_m {
            w.write_record([format!("{:e}", p.x), format!("{:e}", p.y), format!("{:e}", p.z)])?;
        }
        w.flush()?;
        Ok(())
    };
    write().map_err(|e| WriteError::file(&path_csv, e))?;
    files.push(path_csv);
    let poses = dir.join("poses.csv");
    write_poses(&poses, &out.poses).map_err(|e| WriteError::file(&poses, e))?;
    files.push(poses);
    let json = dir.join("report.json");
    let text = serde_json::to_string_pretty(&out.report).map_err(|e| WriteError::file(&json, e))?;
    std::fs::write(&json, text + "\n").map_err(|e| WriteError::file(&json, e))?;
    files.push(json);
    files.extend(crate::analysis::plots::run_figures(dir, out)?);
    Ok(files)
}
