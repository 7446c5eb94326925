//! What the daemon ran, and when, in plant time: a [`Schedule`] of mechanism segments (read
//! from `trocarctl watch --json`'s report or from a schedule file), the aligned figure
//! windows of its segments, and the per-window figures of a run ([`WindowBook`]), computed
//! the same way for the daemon's telemetry and for an in-process replay.
//!
//! Schedule file (TOML), times in s of plant time:
//!
//! ```toml
//! end_s = 24.0
//! [[segment]]
//! mechanism = "prismatic_extension"    # preset name, or a mechanism file (*.toml)
//! gains = "paper_pe_w20"               # gain preset name, or a gain file (*.toml)
//! start_s = 0.01                       # the first running tick of the segment
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use trocar_dynamics::{Data, FrameId, Model};
use trocar_mechanism::{BlendedReference, GainSet, Mechanism, ReferencePath, task};

use crate::metrics::Stat;

/// A schedule that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ScheduleError {
    /// The text is not a schedule.
    #[error("schedule {source_name}: {message}")]
    Parse {
        /// File or description of the text.
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// A segment's mechanism or gain set cannot be built.
    #[error("schedule segment {index} ({what}): {message}")]
    Segment {
        /// Index of the segment, from 0.
        index: usize,
        /// `mechanism 'NAME'` or `gains 'NAME'`.
        what: String,
        /// Why.
        message: String,
    },
}

/// One mechanism segment: from `start_s` the mechanism runs with the gain set, until the
/// next segment starts (or the schedule ends).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledSegment {
    /// Mechanism preset name or mechanism file.
    pub mechanism: String,
    /// Gain preset name or gain file.
    pub gains: String,
    /// Plant time of the segment's first running tick, s.
    pub start_s: f64,
}

/// Mechanism segments in plant time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schedule {
    /// End of the last segment (plant time of the last running tick), s.
    pub end_s: f64,
    /// Segments, in order of their start.
    #[serde(rename = "segment")]
    pub segments: Vec<ScheduledSegment>,
}

fn parse_error(source_name: &str, message: impl Into<String>) -> ScheduleError {
    ScheduleError::Parse {
        source_name: source_name.to_string(),
        message: message.into(),
    }
}

impl Schedule {
    /// Checks the times: finite, `>= 0`, segments starting in increasing order before
    /// `end_s`, at least one segment, names not empty.
    pub fn validate(&self, source_name: &str) -> Result<(), ScheduleError> {
        if self.segments.is_empty() {
            return Err(parse_error(source_name, "no segment"));
        }
        if !(self.end_s.is_finite() && self.end_s >= 0.0) {
            return Err(parse_error(
                source_name,
                format!("end_s = {} must be finite and >= 0", self.end_s),
            ));
        }
        let mut last = f64::NEG_INFINITY;
        for (i, s) in self.segments.iter().enumerate() {
            if !(s.start_s.is_finite() && s.start_s >= 0.0) {
                return Err(parse_error(
                    source_name,
                    format!(
                        "segment {i}: start_s = {} must be finite and >= 0",
                        s.start_s
                    ),
                ));
            }
            if s.start_s <= last {
                return Err(parse_error(
                    source_name,
                    format!(
                        "segment {i}: start_s = {} s is not after the previous segment's {last} s",
                        s.start_s
                    ),
                ));
            }
            if s.start_s >= self.end_s {
                return Err(parse_error(
                    source_name,
                    format!(
                        "segment {i}: start_s = {} s is not before end_s = {} s",
                        s.start_s, self.end_s
                    ),
                ));
            }
            if s.mechanism.is_empty() || s.gains.is_empty() {
                return Err(parse_error(
                    source_name,
                    format!("segment {i}: the mechanism and the gains must be named"),
                ));
            }
            last = s.start_s;
        }
        Ok(())
    }

    /// Parses and checks a schedule file's text (format in the module docs).
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, ScheduleError> {
        let s: Schedule =
            toml::from_str(text).map_err(|e| parse_error(source_name, e.to_string()))?;
        s.validate(source_name)?;
        Ok(s)
    }

    /// The schedule of `trocarctl watch --json`'s report: every segment with running
    /// ticks, from its first running tick (`first_running_sim_t_s`), the end at the last
    /// running tick of the last one (`last_running_sim_t_s`). Segments without a name
    /// (ticks before a controller was known) are skipped.
    pub fn from_report_json(text: &str, source_name: &str) -> Result<Self, ScheduleError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| parse_error(source_name, e.to_string()))?;
        let segs = v
            .get("segments")
            .and_then(|s| s.as_array())
            .ok_or_else(|| parse_error(source_name, "no `segments` array"))?;
        let mut out = Vec::new();
        let mut end = None;
        for (i, s) in segs.iter().enumerate() {
            let running = s
                .get("running_samples")
                .and_then(|x| x.as_u64())
                .unwrap_or(0);
            let name = |key: &str| s.get(key).and_then(|x| x.as_str()).unwrap_or("");
            if running == 0 || name("mechanism").is_empty() {
                continue;
            }
            let time = |key: &str| {
                s.get(key).and_then(|x| x.as_f64()).ok_or_else(|| {
                    parse_error(
                        source_name,
                        format!("segment {i} has running ticks but no `{key}`"),
                    )
                })
            };
            out.push(ScheduledSegment {
                mechanism: name("mechanism").to_string(),
                gains: name("gain_set").to_string(),
                start_s: time("first_running_sim_t_s")?,
            });
            end = Some(time("last_running_sim_t_s")?);
        }
        let s = Schedule {
            end_s: end.unwrap_or(f64::NAN),
            segments: out,
        };
        s.validate(source_name)?;
        Ok(s)
    }

    /// Reads a schedule file: a watch report (`.json`) or a schedule (`.toml`).
    pub fn from_file(path: &Path) -> Result<Self, ScheduleError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| parse_error(&name, e.to_string()))?;
        if path.extension().is_some_and(|e| e == "json") {
            Self::from_report_json(&text, &name)
        } else {
            Self::from_toml_str(&text, &name)
        }
    }

    /// The aligned windows: per segment from its start plus `blend_s` (the swap blend,
    /// `[limits] ramp_s` of the daemon) to the next segment's start (the last one to
    /// `end_s`, included). A segment shorter than its blend gets an empty window.
    pub fn windows(&self, blend_s: f64) -> Vec<Window> {
        let blend_s = if blend_s.is_finite() {
            blend_s.max(0.0)
        } else {
            0.0
        };
        let n = self.segments.len();
        (0..n)
            .map(|i| {
                let from = self.segments[i].start_s + blend_s;
                let (to, last) = if i + 1 < n {
                    (self.segments[i + 1].start_s, false)
                } else {
                    (self.end_s, true)
                };
                Window {
                    segment: i,
                    from,
                    to: to.max(from),
                    includes_end: last && to >= from,
                }
            })
            .collect()
    }
}

/// Resolves a schedule name against `dir`: a preset name, or a file (ending in `.toml`).
fn file_or_preset(name: &str, dir: &Path) -> Option<PathBuf> {
    name.ends_with(".toml").then(|| {
        let p = Path::new(name);
        if p.is_relative() {
            dir.join(p)
        } else {
            p.to_path_buf()
        }
    })
}

/// Builds a segment's mechanism and gain set (files relative to `dir`).
pub fn build_segment(
    seg: &ScheduledSegment,
    index: usize,
    robot: &Arc<Model>,
    dir: &Path,
) -> Result<(Arc<Mechanism>, GainSet), ScheduleError> {
    let err = |what: String, e: &dyn std::fmt::Display| ScheduleError::Segment {
        index,
        what,
        message: e.to_string(),
    };
    let mech = match file_or_preset(&seg.mechanism, dir) {
        Some(p) => Mechanism::from_file(&p, robot.clone()),
        None => Mechanism::preset(&seg.mechanism, robot.clone()),
    }
    .map_err(|e| err(format!("mechanism '{}'", seg.mechanism), &e))?;
    let gains = match file_or_preset(&seg.gains, dir) {
        Some(p) => GainSet::from_file(&mech, &p),
        None => GainSet::preset(&mech, &seg.gains),
    }
    .map_err(|e| err(format!("gains '{}'", seg.gains), &e))?;
    Ok((Arc::new(mech), gains))
}

/// A figure window of one segment, plant time, s: `[from, to)`, or `[from, to]` for the
/// last segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Window {
    /// Index of the segment.
    pub segment: usize,
    /// Start, s.
    pub from: f64,
    /// End, s.
    pub to: f64,
    /// The end belongs to the window (the schedule's last tick).
    pub includes_end: bool,
}

impl Window {
    /// True if plant time `t` (s) is in the window (to within a nanosecond, the grid of
    /// plant time stamps).
    pub fn contains(&self, t: f64) -> bool {
        const EPS: f64 = 1e-9;
        t >= self.from - EPS
            && if self.includes_end {
                t <= self.to + EPS
            } else {
                t < self.to - EPS
            }
    }
}

/// Figures of one window, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindowFigures {
    /// The window.
    pub window: Window,
    /// Samples in it.
    pub samples: usize,
    /// RMS of `|tip − r(t)|`, m.
    pub tip_rms: f64,
    /// Largest `|tip − r(t)|`, m.
    pub tip_max: f64,
    /// RMS of the shaft's distance from the segment mechanism's RCM, m.
    pub rcm_rms: f64,
    /// Largest distance of the shaft from the RCM, m.
    pub rcm_max: f64,
}

/// Per-window tip error and RCM distance of a run, from its joint positions: the tip
/// error against the daemon's reference (the eight started at the first segment's start,
/// blended in from the tip there over `transition_s`), the RCM distance from the shaft
/// (instrument base to tip) to the RCM of the segment's mechanism. The same code scores
/// the daemon's telemetry and an in-process replay.
#[derive(Debug)]
pub struct WindowBook {
    model: Model,
    data: Data,
    tip: FrameId,
    base: FrameId,
    windows: Vec<Window>,
    rcm: Vec<Vector3<f64>>,
    transition_s: f64,
    max_speed: f64,
    reference: Option<BlendedReference>,
    t0: f64,
    tip_stats: Vec<Stat>,
    rcm_stats: Vec<Stat>,
}

impl WindowBook {
    /// A book for `windows` of `schedule`; `rcm`: the RCM point of each segment's
    /// mechanism (world, m); `transition_s`, `max_speed`: the daemon's `[reference]`.
    pub fn new(
        model: &Model,
        schedule: &Schedule,
        windows: Vec<Window>,
        rcm: Vec<Vector3<f64>>,
        transition_s: f64,
        max_speed: f64,
    ) -> Result<Self, ScheduleError> {
        let frame = |name: &str| {
            model.frame_id(name).ok_or_else(|| ScheduleError::Parse {
                source_name: format!("model '{}'", model.name()),
                message: format!("no frame '{name}'"),
            })
        };
        let n = windows.len();
        Ok(WindowBook {
            data: Data::new(model),
            tip: frame("instrument_tip")?,
            base: frame("instrument_base")?,
            model: model.clone(),
            windows,
            rcm,
            transition_s,
            max_speed,
            reference: None,
            t0: schedule.segments.first().map_or(0.0, |s| s.start_s),
            tip_stats: vec![Stat::default(); n],
            rcm_stats: vec![Stat::default(); n],
        })
    }

    /// The reference the book scores against (known after the first sample at or after the
    /// first segment's start).
    pub fn reference(&self) -> Option<&BlendedReference> {
        self.reference.as_ref()
    }

    /// Adds the joint positions `q` (rad) of plant time `t` (s). The first sample at or
    /// after the schedule's start fixes the reference (its tip is where the daemon started
    /// it); samples before that are ignored.
    pub fn push(&mut self, t: f64, q: &[f64]) {
        if t < self.t0 - 1e-9 {
            return;
        }
        trocar_dynamics::forward_kinematics(&self.model, &mut self.data, q);
        let tip = self.data.frame_placement(self.tip).translation.vector;
        let base = self.data.frame_placement(self.base).translation.vector;
        let reference = *self.reference.get_or_insert_with(|| {
            BlendedReference::start(
                ReferencePath::Eight,
                t,
                tip,
                self.transition_s,
                self.max_speed,
            )
        });
        let e = (tip - reference.sample(t).position).norm();
        for (i, w) in self.windows.iter().enumerate() {
            if w.contains(t) {
                self.tip_stats[i].push(e);
                let rcm = self
                    .rcm
                    .get(w.segment)
                    .copied()
                    .unwrap_or_else(Vector3::zeros);
                self.rcm_stats[i].push(task::point_line_distance(&rcm, &base, &tip));
            }
        }
    }

    /// The figures so far, one per window.
    pub fn figures(&self) -> Vec<WindowFigures> {
        self.windows
            .iter()
            .enumerate()
            .map(|(i, w)| WindowFigures {
                window: *w,
                samples: self.tip_stats[i].count(),
                tip_rms: self.tip_stats[i].rms(),
                tip_max: self.tip_stats[i].max(),
                rcm_rms: self.rcm_stats[i].rms(),
                rcm_max: self.rcm_stats[i].max(),
            })
            .collect()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const REPORT: &str = r#"{
      "samples": 24001,
      "segments": [
        {"mechanism": "", "gain_set": "", "running_samples": 0},
        {"mechanism": "prismatic_extension", "gain_set": "paper_pe_w20", "running_samples": 8057,
         "first_running_sim_t_s": 0.011, "last_running_sim_t_s": 8.067},
        {"mechanism": "virtual_instrument", "gain_set": "paper_vi_w20", "running_samples": 7040,
         "first_running_sim_t_s": 8.068, "last_running_sim_t_s": 15.107},
        {"mechanism": "relaxed_rcm", "gain_set": "paper_relaxed_rcm", "running_samples": 8888,
         "first_running_sim_t_s": 15.108, "last_running_sim_t_s": 23.999}
      ]
    }"#;

    #[test]
    fn a_watch_report_gives_the_running_segments_from_their_first_running_tick() {
        let s = Schedule::from_report_json(REPORT, "report").unwrap();
        assert_eq!(s.segments.len(), 3);
        assert_eq!(s.segments[0].mechanism, "prismatic_extension");
        assert_eq!(s.segments[1].gains, "paper_vi_w20");
        assert_eq!(s.segments[2].start_s, 15.108);
        assert_eq!(s.end_s, 23.999);
    }

    #[test]
    fn a_schedule_file_parses_and_bad_ones_are_named() {
        let ok = "end_s = 3.0\n[[segment]]\nmechanism = \"prismatic_extension\"\ngains = \"paper_pe_w20\"\nstart_s = 0.0\n[[segment]]\nmechanism = \"relaxed_rcm\"\ngains = \"paper_relaxed_rcm\"\nstart_s = 1.5\n";
        let s = Schedule::from_toml_str(ok, "f").unwrap();
        assert_eq!(s.segments.len(), 2);
        assert_eq!(s.segments[1].start_s, 1.5);
        for (bad, says) in [
            (ok.replace("start_s = 1.5", "start_s = 0.0"), "not after"),
            (
                ok.replace("start_s = 1.5", "start_s = 3.5"),
                "not before end_s",
            ),
            (ok.replace("start_s = 1.5", "start_s = nan"), "finite"),
            (ok.replace("end_s = 3.0", "end_s = -1.0"), "end_s"),
            (
                ok.replace("gains = \"paper_pe_w20\"", "gains = \"\""),
                "named",
            ),
            (
                ok.replace("start_s = 1.5", "start_s = 1.5\nspeed = 2"),
                "unknown field",
            ),
            ("end_s = 1.0\n".to_string(), "segment"),
        ] {
            let e = Schedule::from_toml_str(&bad, "f").unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
        let e = Schedule::from_report_json(
            r#"{"segments": [{"mechanism": "joint_hold", "gain_set": "g", "running_samples": 3}]}"#,
            "r",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("first_running_sim_t_s"), "{e}");
    }

    #[test]
    fn windows_start_after_the_blend_and_end_at_the_next_start() {
        let s = Schedule::from_report_json(REPORT, "report").unwrap();
        let w = s.windows(0.2);
        assert_eq!(w.len(), 3);
        assert!((w[0].from - 0.211).abs() < 1e-12 && w[0].to == 8.068 && !w[0].includes_end);
        assert!((w[2].from - 15.308).abs() < 1e-12 && w[2].to == 23.999 && w[2].includes_end);
        // Half-open except at the end of the schedule, on a 1 ms grid.
        assert!(w[0].contains(0.211) && w[0].contains(8.067) && !w[0].contains(8.068));
        assert!(!w[1].contains(8.068) && w[1].contains(8.268));
        assert!(w[2].contains(23.999) && !w[2].contains(24.0));
        // Counting grid points: every tick after its segment's blend is in exactly one window.
        let mut counts = vec![0usize; 3];
        for k in 0..=24_000 {
            let t = k as f64 * 1e-3;
            let inside: Vec<usize> = (0..3).filter(|&i| w[i].contains(t)).collect();
            assert!(inside.len() <= 1, "t = {t}: {inside:?}");
            if let Some(&i) = inside.first() {
                counts[i] += 1;
            }
        }
        // 0.211..8.067, 8.268..15.107, 15.308..23.999 (both ends included).
        assert_eq!(counts, vec![7857, 6840, 8692]);
        // A blend longer than the segment leaves it empty, not reversed.
        let e = s.windows(100.0);
        assert!(e.iter().all(|w| w.from == w.to && !w.contains(w.from)));
    }
}
