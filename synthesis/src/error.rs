//! Error type of the crate.

use crate::certify::Certificate;
use crate::spec::SpringCap;

/// Everything that can go wrong while building, solving or certifying a synthesis problem.
#[derive(Debug, thiserror::Error)]
pub enum SynthesisError {
    /// No design pose was given.
    #[error("no design pose given")]
    NoPoses,
    /// A matrix of a pose has the wrong shape.
    #[error("pose `{pose}`: {what} is {got_rows}x{got_cols}, expected {expected}")]
    BadDimensions {
        /// Pose name.
        pose: String,
        /// Which matrix (`m_e`, `j_c`, `j_d`, `w1`, ...).
        what: &'static str,
        /// Rows found.
        got_rows: usize,
        /// Columns found.
        got_cols: usize,
        /// Human-readable expected shape.
        expected: String,
    },
    /// A matrix of a pose contains NaN or infinity.
    #[error("pose `{pose}`: {what} contains a non-finite entry at ({row}, {col})")]
    NonFinite {
        /// Pose name.
        pose: String,
        /// Which matrix.
        what: &'static str,
        /// Row of the first bad entry.
        row: usize,
        /// Column of the first bad entry.
        col: usize,
    },
    /// `M_e` is not symmetric positive definite.
    #[error("pose `{pose}`: M_e is not symmetric positive definite ({detail})")]
    InertiaNotSpd {
        /// Pose name.
        pose: String,
        /// What failed (asymmetry or Cholesky).
        detail: String,
    },
    /// `J_c` is singular or too badly conditioned to linearise around.
    #[error("pose `{pose}`: J_c is singular (condition number {cond:.3e}, limit {limit:.1e})")]
    SingularJc {
        /// Pose name.
        pose: String,
        /// 2-norm condition number of `J_c` (infinite if exactly singular).
        cond: f64,
        /// Largest accepted condition number.
        limit: f64,
    },
    /// A field of the specification is out of range.
    #[error("invalid specification: {field} = {value} ({reason})")]
    InvalidSpec {
        /// Field name.
        field: &'static str,
        /// Offending value, printed.
        value: String,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// The gain vectors do not have one entry per spring-damper.
    #[error("gain vector `{what}` has {got} entries, expected {expected}")]
    GainLength {
        /// `k` or `c`.
        what: &'static str,
        /// Entries found.
        got: usize,
        /// Number of spring-dampers.
        expected: usize,
    },
    /// The conic solver could not be set up (bad problem data).
    #[error("solver setup failed: {0}")]
    SolverSetup(String),
    /// The solver did not return a solution (infeasible, numerical error, limits).
    #[error("LMI not solved: solver status {status} after {iterations} iterations")]
    Infeasible {
        /// Clarabel status, printed.
        status: String,
        /// Interior-point iterations.
        iterations: u32,
    },
    /// A dense linear-algebra step failed (singular system, non-converged Schur form).
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// The sampling-aware design found no certified gains at the control rate: the L2-gain
    /// LMI became infeasible under the per-spring caps the rate requires, or the caps
    /// could not be tightened further.
    #[error(
        "no certified gains at {rate_hz} Hz with {delay_samples} sample(s) of delay after {solves} LMI solve(s): {reason}"
    )]
    SamplingInfeasible {
        /// Control rate, Hz.
        rate_hz: f64,
        /// Delay model, samples.
        delay_samples: usize,
        /// LMI solves run.
        solves: u32,
        /// What failed, with the caps in force.
        reason: String,
        /// Per-spring caps of the last attempt (dim n).
        caps: Vec<SpringCap>,
    },
    /// The solver returned gains that fail the independent certification.
    #[error("synthesized gains failed certification: {}", .0.summary())]
    CertificationFailed(Box<Certificate>),
}
