//! Files written for a run: `timeseries.csv`, `summary.json`, `figure.png` and, for a
//! mechanism with a relaxed (deadzone) RCM, `relaxed_rcm.png`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;
use trocar_mechanism::{Mechanism, Spring};

use crate::error::ExperimentError;
use crate::plot;
use crate::run::RunResult;

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> ExperimentError + '_ {
    move |source| ExperimentError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Create `dir` (and parents).
pub fn create_dir(dir: &Path) -> Result<(), ExperimentError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))
}

/// Write `value` as pretty JSON to `path`.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ExperimentError> {
    let file = File::create(path).map_err(io_err(path))?;
    let mut w = BufWriter::new(file);
    serde_json::to_writer_pretty(&mut w, value).map_err(|source| ExperimentError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    writeln!(w).map_err(io_err(path))?;
    w.flush().map_err(io_err(path))
}

/// Write `text` to `path`.
pub fn write_text(path: &Path, text: &str) -> Result<(), ExperimentError> {
    std::fs::write(path, text).map_err(io_err(path))
}

/// Half-widths (m) of the slack regions of the springs named `rcm_x` and `rcm_y` when both
/// are deadzone springs (the relaxed RCM), else `None`.
pub fn relaxed_rcm_half_widths(mech: &Mechanism) -> Option<[f64; 2]> {
    let width = |name: &str| match mech.spring_index(name).map(|i| mech.spring(i)) {
        Some(Spring::Deadzone { width, .. }) => Some(width),
        _ => None,
    };
    Some([width("rcm_x")?, width("rcm_y")?])
}

/// Write the CSV, the JSON summary and the figures of `result` into `dir` (created if
/// missing); `title` labels the figures, `plots` = false skips the PNGs. Returns the paths.
pub fn write_run(
    dir: &Path,
    mech: &Mechanism,
    result: &RunResult,
    title: &str,
    plots: bool,
) -> Result<Vec<PathBuf>, ExperimentError> {
    create_dir(dir)?;
    let mut written = Vec::new();
    let csv = dir.join("timeseries.csv");
    {
        let file = File::create(&csv).map_err(io_err(&csv))?;
        let mut w = BufWriter::new(file);
        result.series.write_csv(&mut w).map_err(io_err(&csv))?;
        w.flush().map_err(io_err(&csv))?;
    }
    written.push(csv);
    let json = dir.join("summary.json");
    write_json(&json, &result.summary)?;
    written.push(json);
    if plots && !result.series.rows.is_empty() {
        let fig = dir.join("figure.png");
        plot::case_figure(&fig, &[(title, &result.series)], result.summary.settle_time)?;
        written.push(fig);
        if let Some(hw) = relaxed_rcm_half_widths(mech) {
            let fig = dir.join("relaxed_rcm.png");
            plot::relaxed_figure(&fig, title, &result.series, hw, None)?;
            written.push(fig);
        }
    }
    Ok(written)
}
