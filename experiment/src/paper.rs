//! The paper's four simulation cases (§6) and the comparison table of a `--paper` run.

use serde::Serialize;

use crate::metrics::RunSummary;
use crate::stability::{RateBracket, RateCheck};

/// One case: a mechanism preset with a gain preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct PaperCase {
    /// Short key (output sub-directory name).
    pub key: &'static str,
    /// Figure title.
    pub label: &'static str,
    /// Mechanism preset.
    pub mechanism: &'static str,
    /// Gain preset.
    pub gains: &'static str,
}

/// Prismatic Extension with Table 1 (W1 = 20), Virtual Instrument with Table 2 (W1 = 20 and
/// 100), and the relaxed-RCM Prismatic Extension (±30 mm slack, RCM x/y dampers at 5 %).
pub const PAPER_CASES: [PaperCase; 4] = [
    PaperCase {
        key: "pe_w20",
        label: "PE, W1 = 20",
        mechanism: "prismatic_extension",
        gains: "paper_pe_w20",
    },
    PaperCase {
        key: "vi_w20",
        label: "VI, W1 = 20",
        mechanism: "virtual_instrument",
        gains: "paper_vi_w20",
    },
    PaperCase {
        key: "vi_w100",
        label: "VI, W1 = 100",
        mechanism: "virtual_instrument",
        gains: "paper_vi_w100",
    },
    PaperCase {
        key: "relaxed_pe",
        label: "PE, relaxed RCM",
        mechanism: "relaxed_rcm",
        gains: "paper_relaxed_rcm",
    },
];

/// Linearised sampled-data statement for one case (computed by the caller, e.g. with
/// `trocar_synthesis::sampled_spectral_radius` and `lowest_stable_rate`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinearStability {
    /// Poses linearised (along the reference).
    pub poses: usize,
    /// Rate checked, Hz.
    pub rate_hz: f64,
    /// Delay model, samples.
    pub delay_samples: usize,
    /// Largest spectral radius of the sampled closed loop over the poses at `rate_hz`.
    pub worst_spectral_radius: f64,
    /// `worst_spectral_radius < 1`.
    pub stable: bool,
    /// Lowest rate (Hz) from which every pose is stable, `None` if none up to the search limit.
    pub lowest_stable_rate_hz: Option<f64>,
    /// Modelling note (e.g. which stiffness a piecewise spring was linearised with).
    pub note: Option<String>,
}

/// One row of the comparison (lengths in mm, torques in N·m).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseComparison {
    /// Case key.
    pub key: String,
    /// Case label.
    pub label: String,
    /// Mechanism name.
    pub mechanism: String,
    /// Gain source.
    pub gains: String,
    /// Controller timing of the figure run.
    pub control: String,
    /// The figure run did not diverge.
    pub stable: bool,
    /// RMS tip error over the run, mm.
    pub tip_error_rms_mm: f64,
    /// RMS tip error for `t >= settle`, mm.
    pub tip_error_rms_settled_mm: f64,
    /// Largest tip error, mm.
    pub tip_error_max_mm: f64,
    /// Largest tip error for `t >= settle`, mm.
    pub tip_error_max_settled_mm: f64,
    /// Largest distance from the shaft axis to the RCM, mm.
    pub rcm_distance_max_mm: f64,
    /// Same for `t >= settle`, mm.
    pub rcm_distance_max_settled_mm: f64,
    /// Largest joint torque without gravity, N·m.
    pub max_torque_nm: f64,
    /// Same for `t >= settle`, N·m.
    pub max_torque_settled_nm: f64,
    /// Largest sampled `cond(J_c)`.
    pub cond_jc_max: f64,
    /// Simulated check at the daemon's rate.
    pub simulated_at_rate: Option<RateCheck>,
    /// Simulated lowest stable rate.
    pub simulated_lowest_rate: Option<RateBracket>,
    /// Linearised check.
    pub linear: Option<LinearStability>,
}

impl CaseComparison {
    /// Row for `case` from its figure run's summary; stability statements added by the caller.
    pub fn from_summary(case: &PaperCase, s: &RunSummary) -> Self {
        Self::from_run(case.key, case.label, s)
    }

    /// Row keyed `key`, titled `label`, from a figure run's summary.
    pub fn from_run(key: &str, label: &str, s: &RunSummary) -> Self {
        CaseComparison {
            key: key.to_string(),
            label: label.to_string(),
            mechanism: s.mechanism.clone(),
            gains: s.gains.clone(),
            control: s.control.clone(),
            stable: s.stable,
            tip_error_rms_mm: 1e3 * s.tip_error.rms,
            tip_error_rms_settled_mm: 1e3 * s.tip_error.rms_settled,
            tip_error_max_mm: 1e3 * s.tip_error.max,
            tip_error_max_settled_mm: 1e3 * s.tip_error.max_settled,
            rcm_distance_max_mm: 1e3 * s.rcm_distance.max,
            rcm_distance_max_settled_mm: 1e3 * s.rcm_distance.max_settled,
            max_torque_nm: s.max_torque[0],
            max_torque_settled_nm: s.max_torque[1],
            cond_jc_max: s.condition.max,
            simulated_at_rate: None,
            simulated_lowest_rate: None,
            linear: None,
        }
    }
}

/// The whole comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Simulated duration of the figure runs, s.
    pub duration: f64,
    /// Settling window start, s.
    pub settle_time: f64,
    /// Plant sub-step, s.
    pub plant_substep: f64,
    /// Rate of the sampled check, Hz.
    pub check_rate_hz: f64,
    /// Duration of each sampled simulation, s.
    pub check_duration: f64,
    /// One row per case.
    pub cases: Vec<CaseComparison>,
}

fn f(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "–".into()
    }
}

fn sim_cell(c: &Option<RateCheck>) -> String {
    match c {
        Some(c) if c.stable => format!("stable ({} s)", c.duration),
        Some(c) => match &c.instability {
            Some(i) => format!("**unstable** (t = {:.3} s)", i.t),
            None => "**unstable**".into(),
        },
        None => "–".into(),
    }
}

fn bracket_cell(b: &Option<RateBracket>) -> String {
    match b {
        Some(b) => match b.highest_unstable_hz {
            Some(lo) => format!("{:.0} Hz (unstable at {lo:.0})", b.lowest_stable_hz),
            None => format!("≤ {:.0} Hz", b.lowest_stable_hz),
        },
        None => "not found".into(),
    }
}

fn linear_cells(l: &Option<LinearStability>) -> (String, String) {
    match l {
        Some(l) => (
            format!(
                "{} (ρ = {})",
                if l.stable { "stable" } else { "**unstable**" },
                f(l.worst_spectral_radius, 3)
            ),
            match l.lowest_stable_rate_hz {
                Some(r) => format!("{r:.0} Hz"),
                None => "not found".into(),
            },
        ),
        None => ("–".into(), "–".into()),
    }
}

impl Comparison {
    /// Markdown table (one row per case) followed by notes on the columns.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let r = self.check_rate_hz;
        s.push_str(&format!(
            "| case | RMS tip error, t ≥ {st} s [mm] | max tip error, all / t ≥ {st} s [mm] | \
             max RCM distance, all / t ≥ {st} s [mm] | max torque w/o gravity, all / t ≥ {st} s [N·m] | \
             max cond(J_c) | {r:.0} Hz, simulated | {r:.0} Hz, linearised | lowest stable rate, simulated | \
             lowest stable rate, linearised |\n",
            st = self.settle_time,
        ));
        s.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
        for c in &self.cases {
            let (lin_at, lin_low) = linear_cells(&c.linear);
            s.push_str(&format!(
                "| {} | {} | {} / {} | {} / {} | {} / {} | {} | {} | {} | {} | {} |\n",
                c.label,
                f(c.tip_error_rms_settled_mm, 3),
                f(c.tip_error_max_mm, 3),
                f(c.tip_error_max_settled_mm, 3),
                f(c.rcm_distance_max_mm, 3),
                f(c.rcm_distance_max_settled_mm, 3),
                f(c.max_torque_nm, 2),
                f(c.max_torque_settled_nm, 3),
                f(c.cond_jc_max, 1),
                sim_cell(&c.simulated_at_rate),
                lin_at,
                bracket_cell(&c.simulated_lowest_rate),
                lin_low,
            ));
        }
        let sampled: Vec<&str> = self
            .cases
            .iter()
            .filter(|c| !c.control.starts_with("continuous"))
            .map(|c| c.label.as_str())
            .collect();
        let timing = if sampled.is_empty() {
            "continuous controller".to_string()
        } else {
            format!(
                "continuous controller except {} (sampled: {})",
                sampled.join(", "),
                self.cases
                    .iter()
                    .find(|c| !c.control.starts_with("continuous"))
                    .map_or("", |c| c.control.as_str())
            )
        };
        s.push_str(&format!(
            "\nFigure runs: {timing}; continuous = called every {:.0} µs plant sub-step; {} s of the \
             eight curve, start at rest on the centre pose; \"–\" = the run diverged. Stability columns: controller sampled \
             with zero-order hold and one sample of state-to-torque delay; \"simulated\" = \
             {} s closed-loop runs on the nonlinear plant, \"linearised\" = spectral radius of \
             the sampled linearisation along the eight (ρ < 1 stable).\n",
            self.plant_substep * 1e6,
            self.duration,
            self.check_duration
        ));
        for c in &self.cases {
            if let Some(note) = c.linear.as_ref().and_then(|l| l.note.as_ref()) {
                s.push_str(&format!("\n{}: {note}\n", c.label));
            }
        }
        s
    }
}
