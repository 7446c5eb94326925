//! The run-time guard with the real binaries (lockstep, one sample of delay as a robot:
//! the answer to state `k` acts over `[t_(k+1), t_(k+2))`). The scenarios that diverged
//! with the paper's explicit law (the synthesized 1 kHz Virtual Instrument sets, the
//! paper's Table 1 gains at 5 kHz) are run with the daemon's default implicit law and
//! must stay bounded and accurate; nominal runs never trip the default monitor bounds nor
//! make the tank act; with the monitor off, lost answers and an instrument inertia error
//! leave the loop bounded; the daemon's counters match independent counts; a breach names
//! its bound and `arm` resumes, the hold keeping the pose where it began. A stiff body wall
//! (10⁶ N/m) diverges and is held within 50 ms of the onset by the joint-acceleration
//! bound, the shaft kept at the port and the arm brought to rest; with the monitor off, a wrist lighter than the
//! controller's model makes the tank act and the loop stays bounded.
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use trocar_daemon::step::MonitorBounds;
use trocar_e2e::scripted::ScriptedPlant;
use trocar_e2e::{Rig, Robot, SimOpts, TelemetryLog, serial};
use trocar_mechanism::task::eight;
use trocar_protocol::{EventKind, JointState, Lifecycle, MonitorBound, Telemetry};

const RUNNING: u8 = Lifecycle::Running.as_u8();
const SAFE_HOLD: u8 = Lifecycle::SafeHold.as_u8();

/// One closed-loop run of `trocard` against `trocar-sim` in lockstep.
struct Outcome {
    tel: Vec<Telemetry>,
    summary: serde_json::Value,
    daemon_alive: bool,
    daemon_log: String,
}

/// Runs `trocard` (at `rate` Hz, `daemon` TOML appended) against `trocar-sim` in lockstep
/// at the same rate for `seconds` of plant time, with the sim configuration `sim` (a
/// `[plant]` section, may be empty).
fn run(test: &str, rate: f64, daemon: &str, sim: &str, seconds: f64) -> Outcome {
    let rig = Rig::new(test).unwrap();
    let cfg = rig.daemon_config("trocard.toml", rate, daemon).unwrap();
    let mut d = rig.start_daemon(&cfg, "trocard.log").unwrap();
    let mut log = TelemetryLog::new(&rig).unwrap();
    let mut opts = SimOpts::lockstep(rate, seconds);
    if !sim.is_empty() {
        let p = rig.path("sim.toml");
        std::fs::write(&p, sim).unwrap();
        opts.extra = vec!["--config".into(), p.display().to_string()];
    }
    let mut s = rig.start_sim(&opts, "sim.log").unwrap();
    log.drain_while_running(&mut s, Duration::from_secs(600))
        .unwrap();
    assert_eq!(
        s.wait_exit(Duration::from_secs(5)).unwrap(),
        Some(0),
        "{}",
        s.log_text()
    );
    let summary = rig.sim_summary("sim.log").unwrap();
    let daemon_alive = d.running();
    let daemon_log = d.log_text();
    d.signal(libc::SIGTERM);
    let _ = d.wait_exit(Duration::from_secs(20));
    Outcome {
        tel: log.samples,
        summary,
        daemon_alive,
        daemon_log,
    }
}

fn max_speed(t: &Telemetry) -> f64 {
    t.qd().unwrap().iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

/// What a run did from its first running tick on, judged by the test from the published
/// joint states with its own robot model (not the daemon's figures).
#[derive(Debug)]
struct Figures {
    /// Running ticks received.
    running: usize,
    /// Every tick after the first running one stayed running.
    stayed_running: bool,
    /// Largest joint speed after the first 0.5 s of running (the blend-in), rad/s.
    speed_max: f64,
    /// Largest distance of the shaft from the RCM after 0.5 s, mm.
    rcm_max_mm: f64,
    /// Tip error against the eight curve after 1.5 s (the reference's 1 s transition and
    /// the blend done), largest and RMS, mm. The plant runs long enough (the gate's check of
    /// the initial controller takes plant time in lockstep) that several seconds are running.
    tip_max_mm: f64,
    tip_rms_mm: f64,
    /// Largest energy stored in the virtual mechanism while running, J.
    stored_max: f64,
    /// Ticks with a monitor breach, with the tank acting, limited by the safety stage.
    breaches: usize,
    tank_acting: usize,
    limited: usize,
    /// Lowest tank level, J.
    tank_min: f64,
}

fn figures(o: &Outcome, rate: f64, what: &str) -> Figures {
    assert!(o.daemon_alive, "{what}: trocard died\n{}", o.daemon_log);
    for key in ["faults", "misses", "timeouts"] {
        assert_eq!(o.summary[key].as_u64(), Some(0), "{what}: sim {key}");
    }
    let first = o
        .tel
        .iter()
        .position(|t| t.lifecycle == RUNNING)
        .unwrap_or_else(|| panic!("{what}: never running\n{}", o.daemon_log));
    let tel = &o.tel[first..];
    let t0 = tel[0].plant_seq as f64 / rate;
    let mut robot = Robot::new();
    let mut f = Figures {
        running: 0,
        stayed_running: tel.iter().all(|t| t.lifecycle == RUNNING),
        speed_max: 0.0,
        rcm_max_mm: 0.0,
        tip_max_mm: 0.0,
        tip_rms_mm: 0.0,
        stored_max: 0.0,
        breaches: 0,
        tank_acting: 0,
        limited: 0,
        tank_min: f64::MAX,
    };
    let (mut sq, mut n) = (0.0, 0usize);
    for t in tel {
        f.breaches += usize::from(t.has(Telemetry::FLAG_MONITOR_BREACH));
        f.tank_acting += usize::from(t.has(Telemetry::FLAG_TANK_ACTING));
        f.tank_min = f.tank_min.min(t.tank_level);
        if t.lifecycle != RUNNING {
            continue;
        }
        f.running += 1;
        f.limited += usize::from(t.has(Telemetry::FLAG_SAFETY_LIMITED));
        f.stored_max = f.stored_max.max(t.energy);
        let tau = t.plant_seq as f64 / rate - t0;
        let q = t.q().unwrap();
        if tau >= 0.5 {
            f.speed_max = f.speed_max.max(max_speed(t));
            f.rcm_max_mm = f.rcm_max_mm.max(robot.rcm_distance(q) * 1e3);
        }
        if tau >= 1.5 {
            let e = (robot.tip(q) - eight(tau).position).norm() * 1e3;
            f.tip_max_mm = f.tip_max_mm.max(e);
            sq += e * e;
            n += 1;
        }
    }
    f.tip_rms_mm = (sq / n.max(1) as f64).sqrt();
    eprintln!("{what}: {f:?}");
    f
}

/// Bounded and accurate over the run: running throughout, no breach, the tank never
/// acted, joint speed, RCM distance and tip error below the given bounds.
fn bounded_and_accurate(f: &Figures, what: &str, speed: f64, rcm_mm: f64, tip_mm: f64) {
    assert!(f.stayed_running, "{what}: left running");
    assert!(f.running > 1000, "{what}: {} running ticks", f.running);
    assert_eq!(f.breaches, 0, "{what}: monitor breach");
    assert_eq!(f.tank_acting, 0, "{what}: the tank acted");
    assert!(f.speed_max < speed, "{what}: joint speed {}", f.speed_max);
    assert!(f.rcm_max_mm < rcm_mm, "{what}: RCM {} mm", f.rcm_max_mm);
    assert!(f.tip_max_mm < tip_mm, "{what}: tip {} mm", f.tip_max_mm);
}

/// The synthesized 1 kHz Virtual Instrument sets diverged with the explicit law (centre
/// to 6.8 m, RCM past 800 mm, 254–410 rad/s). With the implicit law they are accepted
/// (discrete-loop radius 0.99989 at worst over the 21 checked poses) and no longer diverge:
/// over 4 s at 1 kHz they track the eight. Measured: joint speed 0.616 / 0.625 rad/s (the
/// eight itself), RCM 0.50 / 0.33 mm, tip max 0.60 / 0.39 mm (W1 = 20 / 100). Bounds:
/// 1 rad/s, 1.5 mm, 1.5 mm.
#[test]
fn synthesized_vi_1khz_sets_stay_bounded_and_accurate_with_the_implicit_law() {
    let _g = serial();
    for (test, gains) in [
        ("guard_vi20", "synth_vi_w20_1khz"),
        ("guard_vi100", "synth_vi_w100_1khz"),
    ] {
        let daemon =
            format!("[controller]\nmechanism = \"virtual_instrument\"\ngains = \"{gains}\"\n");
        let o = run(test, 1000.0, &daemon, "", 8.0);
        assert!(
            o.daemon_log.contains("initial controller accepted")
                && o.daemon_log.contains("implicit law"),
            "{}",
            o.daemon_log
        );
        let f = figures(&o, 1000.0, gains);
        bounded_and_accurate(&f, gains, 1.0, 1.5, 1.5);
    }
}

/// The paper's Table 1 gains at 5 kHz with the plant one period late diverged 1.6 s in
/// with the explicit law (which the gate now refuses there, `gate.rs`); with the implicit
/// law they track the eight for 3 s. Measured: joint speed 0.636 rad/s, RCM 0.67 mm, tip
/// max 0.56 mm. Bounds: 1 rad/s, 1.5 mm, 1.5 mm.
#[test]
fn paper_pe_gains_at_5khz_with_one_sample_delay_stay_bounded_and_accurate() {
    let _g = serial();
    let o = run("guard_pe5k", 5000.0, "", "", 5.0);
    let f = figures(&o, 5000.0, "PE Table 1 5 kHz");
    bounded_and_accurate(&f, "PE Table 1 5 kHz", 1.0, 1.5, 1.5);
}

/// Nominal runs at 1 kHz with the paper's gains (Table 1 PE, Table 2 VI, relaxed RCM)
/// trip none of the default monitor bounds and never make the tank act, with margins:
/// measured joint speed 0.636 / 0.645 / 0.451 rad/s (bound 2), RCM 0.68 / 0.58 / 15.96 mm
/// (bound 25: the relaxed RCM's square reaches 21.2 mm), stored energy below 0.1 J (bound
/// 5), no safety-limited tick (the share bound is 0.5), and the tank paid at most 0.888 /
/// 0.966 / 0.401 mJ over any 10 ms (the `paid_energy_j` value 0.002 J leaves 2x; asserted
/// below 1.5 mJ). The largest joint acceleration (`|Δq̇| / T`, any joint, from the
/// published states of one run each) is 1.68 / 1.73 / 1.17 rad/s² against the default
/// `joint_acceleration` bound of 8 rad/s² RMS over 5 ms.
#[test]
fn nominal_runs_at_1khz_trip_no_default_bound_and_the_tank_never_acts() {
    let _g = serial();
    for (test, mechanism, gains, rcm_mm, tip_mm) in [
        (
            "guard_nom_pe",
            "prismatic_extension",
            "paper_pe_w20",
            1.5,
            1.5,
        ),
        (
            "guard_nom_vi",
            "virtual_instrument",
            "paper_vi_w20",
            1.5,
            2.5,
        ),
        (
            "guard_nom_rr",
            "relaxed_rcm",
            "paper_relaxed_rcm",
            20.0,
            1.5,
        ),
    ] {
        let daemon = format!("[controller]\nmechanism = \"{mechanism}\"\ngains = \"{gains}\"\n");
        let o = run(test, 1000.0, &daemon, "", 8.0);
        let f = figures(&o, 1000.0, gains);
        bounded_and_accurate(&f, gains, 1.0, rcm_mm, tip_mm);
        assert!(f.stored_max < 1.0, "{gains}: stored {} J", f.stored_max);
        assert_eq!(f.limited, 0, "{gains}: safety-limited ticks");
        assert!(f.tank_min > 9.0, "{gains}: tank down to {} J", f.tank_min);
        let paid = windowed_defects(&o.tel, 10)
            .iter()
            .map(|x| x.2)
            .fold(0.0f64, f64::max);
        eprintln!(
            "{gains}: the tank paid at most {:.3} mJ per 10 ms",
            paid * 1e3
        );
        assert!(paid < 1.5e-3, "{gains}: paid {paid} J in 10 ms");
    }
}

const MONITOR_OFF: &str = "[monitor]\nenabled = false\n";

/// Lost answers (monitor off): 30 % of the answers lost and the rest up to 2 periods late
/// (`[plant.link]`; the plant keeps the newest answer due). With the implicit law at
/// 1 kHz the loop stays bounded and accurate and the tank never needs to act: measured
/// (6 s) joint speed 0.636 rad/s, RCM 0.69 mm, tip max 0.59 mm.
#[test]
fn lost_and_late_answers_leave_the_loop_bounded() {
    let _g = serial();
    let sim = "[plant.link]\nloss = 0.3\nrandom_delay = 2\n";
    let o = run("guard_loss", 1000.0, MONITOR_OFF, sim, 10.0);
    let lost = o.summary["lost"].as_u64().unwrap();
    eprintln!("lost answers: {lost} of {}", o.summary["steps"]);
    assert!(lost > 1000, "{lost} lost");
    let f = figures(&o, 1000.0, "30 % lost answers, up to 2 periods late");
    bounded_and_accurate(&f, "lost answers", 1.0, 1.5, 1.5);
}

/// Inertia error (monitor off): the instrument's rotational inertia at 0.1 of the URDF's
/// in the plant (the controller over-estimates it: the unsafe side of the implicit law's
/// predictor; its mass, hence gravity, kept). The loop stays bounded and accurate at 1 kHz
/// and the tank never needs to act: measured joint speed 0.635 rad/s, RCM 0.68 mm, tip
/// max 0.57 mm.
#[test]
fn instrument_inertia_error_leaves_the_loop_bounded() {
    let _g = serial();
    let sim = "[plant.instrument]\ninertia_scale = 0.1\n";
    let o = run("guard_inertia", 1000.0, MONITOR_OFF, sim, 6.0);
    let f = figures(&o, 1000.0, "instrument rotational inertia x0.1");
    bounded_and_accurate(&f, "instrument inertia x0.1", 1.0, 1.5, 1.5);
}

/// The passivity defects the daemon published while running (`tank_defect`, J), summed
/// over a sliding window of `window` ticks: per running sample (index into `tel`), the
/// signed sum (energy created over the window) and the sum of the positive defects (what
/// the tank paid), J. A window does not reach back over a tick that was not running.
fn windowed_defects(tel: &[Telemetry], window: usize) -> Vec<(usize, f64, f64)> {
    let mut out = Vec::new();
    let mut from = 0usize;
    for (i, t) in tel.iter().enumerate() {
        if t.lifecycle != RUNNING {
            from = i + 1;
            continue;
        }
        let lo = from.max((i + 1).saturating_sub(window));
        let w = &tel[lo..=i];
        let signed: f64 = w.iter().map(|t| t.tank_defect).sum();
        let paid: f64 = w.iter().map(|t| t.tank_defect.max(0.0)).sum();
        out.push((i, signed, paid));
    }
    out
}

/// Largest joint acceleration `|Δq̇| / T` over the joints between consecutive running
/// samples from 50 ms of running on, rad/s², and per sample (index into `tel`).
fn accelerations(tel: &[Telemetry], rate: f64) -> Vec<(usize, f64)> {
    let mut out = Vec::new();
    for (i, w) in tel.windows(2).enumerate() {
        let (a, b) = (&w[0], &w[1]);
        if a.lifecycle != RUNNING || b.lifecycle != RUNNING || b.plant_seq != a.plant_seq + 1 {
            continue;
        }
        let acc = a
            .qd()
            .unwrap()
            .iter()
            .zip(b.qd().unwrap())
            .fold(0.0f64, |m, (x, y)| m.max((y - x).abs() * rate));
        out.push((i + 1, acc));
    }
    out
}

/// A stiff body wall at the RCM (10⁶ N/m, undamped, `[plant.wall]`) against the Prismatic
/// Extension with the paper's Table 1 gains at 1 kHz (sampled, one sample of delay, 8 s of
/// plant time): an oscillation near 160 Hz grows from inside the nominal envelope. The
/// promise: the default monitor holds within 50 ms of the onset (the first tick from which
/// the joint-acceleration envelope, its largest over 6 ms, stays above twice the nominal
/// run's largest for 20 ms, or until the breach if that comes sooner), the loop stays up, and the hold (a joint spring-damper about the pose where it
/// began, acting at the state extrapolated half a period past the answer's arrival) keeps
/// the shaft at the port and brings the arm to rest. Measured before (seven runs, 8 s
/// each): the `joint_acceleration` bound (8 rad/s² RMS over 5 ms) held 34, 36, 36, 37, 37
/// and 45 ms after the onset, and once (the gate's check had taken 5.9 s of plant time)
/// `joint_speed` 21 ms after it (with the implicit law's disturbance estimate on: 25–32
/// ms, nine runs); the hold at the measured state then kept the shaft within 0.40–0.80 mm
/// of the RCM and the tip within 3.0–6.4 mm of where the hold began, but a wrist
/// oscillation near 190 Hz persisted, 2.4–4.1 rad/s peak in the last 0.3 s: the hold's
/// damping applied 1.5 samples late injects energy into the wall's mode near 200 Hz
/// (discrete radius 1.0055, `daemon/src/step/hold_loop_tests.rs`). With the hold at the
/// extrapolated state (radius 0.9937 there), five runs: held 28, 28, 28, 32 and 32 ms
/// after the onset by `joint_acceleration`, the shaft within 0.0056–0.0058 mm of the RCM,
/// the tip within 0.86–0.90 mm of where the hold began, and at rest: at most 4.5·10⁻¹¹
/// rad/s in the last 0.3 s.
#[test]
fn stiff_body_wall_divergence_is_held_within_50_ms() {
    let _g = serial();
    let rate = 1000.0;
    let nominal = run("guard_wall_nom", rate, "", "", 6.0);
    let nominal_acc = accelerations(&nominal.tel, rate);
    assert!(
        nominal_acc.len() > 1000,
        "nominal run: {} running ticks",
        nominal_acc.len()
    );
    let nominal_acc = nominal_acc
        .iter()
        .skip(50)
        .map(|a| a.1)
        .fold(0.0f64, f64::max);
    let sim = "[plant.wall]\nenabled = true\nstiffness = 1000000.0\ndamping = 0.0\n";
    let o = run("guard_wall", rate, "", sim, 8.0);
    assert!(o.daemon_alive, "trocard died\n{}", o.daemon_log);
    // The envelope: the largest acceleration over the last 6 ms (a period near 160 Hz).
    let raw = accelerations(&o.tel, rate);
    let acc: Vec<(usize, f64)> = (0..raw.len())
        .map(|k| {
            let lo = k.saturating_sub(5);
            (
                raw[k].0,
                raw[lo..=k].iter().map(|a| a.1).fold(0.0f64, f64::max),
            )
        })
        .collect();
    let level = 2.0 * nominal_acc;
    let breach = o
        .tel
        .iter()
        .position(|t| t.has(Telemetry::FLAG_MONITOR_BREACH))
        .unwrap_or_else(|| panic!("no monitor breach\n{}", o.daemon_log));
    // The onset: the first tick from which the acceleration stays above the level for
    // 20 ms, or up to the breach if that comes first (then at least 5 ticks).
    let start = (0..acc.len())
        .find(|&k| {
            let run: Vec<_> = acc[k..]
                .iter()
                .take_while(|a| a.0 <= breach)
                .take(20)
                .collect();
            run.len() >= 5
                && run
                    .iter()
                    .all(|a| a.1 > level && o.tel[a.0].lifecycle == RUNNING)
        })
        .map(|k| acc[k].0)
        .unwrap_or_else(|| {
            let first = o.tel.iter().find(|t| t.lifecycle == RUNNING);
            panic!(
                "the run never left the nominal envelope (running from seq {:?})\n{}",
                first.map(|t| t.plant_seq),
                o.daemon_log
            )
        });
    let lag = (o.tel[breach].plant_seq as f64 - o.tel[start].plant_seq as f64) / rate;
    let bound = MonitorBound::from_u32(o.tel[breach].monitor_bound);
    let drift = hold_drift(&o.tel[breach..]);
    let tail = &o.tel[o.tel.len().saturating_sub(300)..];
    let v_end = tail.iter().map(max_speed).fold(0.0f64, f64::max);
    eprintln!(
        "stiff wall: nominal acceleration {nominal_acc:.2} rad/s², onset at seq {}, breach at seq {} ({:.1} ms later, {}, {:.2} > {:.2}), {drift:?}, speed in the last 0.3 s {v_end:.2e} rad/s",
        o.tel[start].plant_seq,
        o.tel[breach].plant_seq,
        lag * 1e3,
        bound.name(),
        o.tel[breach].monitor_value,
        MonitorBounds::default().joint_acceleration,
    );
    assert!((0.0..=0.050).contains(&lag), "held {lag} s after the onset");
    // The acceleration bound, or the joint speed when the wall's oscillation starts in the
    // blend-in (where the acceleration is not judged).
    assert!(
        [MonitorBound::JointAcceleration, MonitorBound::JointSpeed].contains(&bound),
        "{bound:?}"
    );
    assert!(o.tel[breach..].iter().all(|t| t.lifecycle == SAFE_HOLD));
    assert!(
        drift.rcm_max_mm < 0.05,
        "the shaft left the port: {drift:?}"
    );
    // Without the hold's spring the shaft drifted 58-76 mm out of the wall.
    assert!(drift.tip_max_mm < 2.0, "the tip drifted: {drift:?}");
    // At rest: the wall's mode near 200 Hz is damped by the hold at the extrapolated
    // state (before, at the measured state, it persisted at 2.4-4.1 rad/s).
    assert!(v_end < 1e-3, "moving at {v_end} rad/s in the hold");
}

/// How far the arm went during a hold (from its first tick `hold[0]` on), judged from the
/// published joint states with the test's own model: the shaft's largest distance from
/// the RCM and the tip's largest distance from where it was at the hold's first tick, mm.
#[derive(Debug)]
#[allow(dead_code)]
struct HoldDrift {
    ticks: usize,
    rcm_max_mm: f64,
    tip_max_mm: f64,
}

fn hold_drift(hold: &[Telemetry]) -> HoldDrift {
    let mut robot = Robot::new();
    let tip0 = robot.tip(hold[0].q().unwrap());
    let mut d = HoldDrift {
        ticks: hold.len(),
        rcm_max_mm: 0.0,
        tip_max_mm: 0.0,
    };
    for t in hold {
        let q = t.q().unwrap();
        d.rcm_max_mm = d.rcm_max_mm.max(robot.rcm_distance(q) * 1e3);
        d.tip_max_mm = d.tip_max_mm.max((robot.tip(q) - tip0).norm() * 1e3);
    }
    d
}

/// The tank acting, end to end: the plant's wrist (the bodies joints 5–7 move) carries 0.3
/// of the URDF's inertia, which the controller's model does not know (the gate checks the
/// model it has and accepts; the implicit law's predictor over-estimates the wrist, its
/// unsafe side). PE Table 1 at 1 kHz, sampled with one sample of delay, `trocar-sim`'s
/// ideal plant otherwise, 10 s of plant time, monitor off. Without the tank the loop
/// diverges (measured 244–580 rad/s in four runs before, 299–399 rad/s in seven since);
/// with a 0.5 J tank (floor 0.05 J) the tank acts on most ticks and the loop stays
/// `running` with the joint speed below 20 rad/s (measured 3.5–4.7 rad/s in five runs):
/// held far below the unguarded run, but not accurate (the wrist's gravity is also 0.3 of
/// the model's, so the feed-forward, which the tank does not scale, lifts it: the shaft
/// leaves the port by 30–41 mm). The level never goes below the floor: the tank chooses
/// its share on the torque the safety stage's rate limit (1000 N·m/s) will let through
/// and keeps in reserve the work of ramping it down at that limit (before, it fell to
/// −0.07, −0.87, −0.98 J in three of four runs). Measured minimum levels: 0.0504, 0.0506,
/// 0.0503, 0.0504, 0.0514 J in five runs (0.050 J in three with the hold at the measured
/// state). The test judges the runs from the published joint states (speed,
/// RCM distance with its own model) and the tank's telemetry (acting flag, level).
#[test]
fn wrist_lighter_than_the_model_makes_the_tank_act_and_the_loop_stays_bounded() {
    let _g = serial();
    let sim = "[plant]\nmass_scale = [1.0, 1.0, 1.0, 1.0, 0.3, 0.3, 0.3]\n";
    let free = run(
        "guard_tank_free",
        1000.0,
        "[monitor]\nenabled = false\n[tank]\nenabled = false\n",
        sim,
        10.0,
    );
    let free_v = running_speed_max(&free.tel);
    let o = run(
        "guard_tank",
        1000.0,
        "[monitor]\nenabled = false\n[tank]\nupper_j = 0.5\ninitial_j = 0.5\nfloor_j = 0.05\n",
        sim,
        10.0,
    );
    assert!(o.daemon_alive, "trocard died\n{}", o.daemon_log);
    let first = o
        .tel
        .iter()
        .position(|t| t.lifecycle == RUNNING)
        .expect("never running");
    let tel = &o.tel[first..];
    let acting = tel
        .iter()
        .filter(|t| t.has(Telemetry::FLAG_TANK_ACTING))
        .count();
    let v = running_speed_max(tel);
    let level_min = tel.iter().map(|t| t.tank_level).fold(f64::MAX, f64::min);
    let paid_end = tel.last().unwrap().tank_paid_sum;
    let mut robot = Robot::new();
    let rcm_max_mm = tel
        .iter()
        .map(|t| robot.rcm_distance(t.q().unwrap()) * 1e3)
        .fold(0.0f64, f64::max);
    eprintln!(
        "wrist inertia x0.3, PE Table 1, 1 kHz: without the tank max joint speed {free_v:.2} rad/s; with a 0.5 J tank: {v:.3} rad/s, RCM max {rcm_max_mm:.2} mm, acting on {acting} of {} running ticks, level min {level_min:.5} J, paid {paid_end:.3} J",
        tel.len()
    );
    assert!(
        free_v > 50.0,
        "the unguarded loop should diverge ({free_v} rad/s)"
    );
    assert!(acting > tel.len() / 2, "the tank acted on {acting} ticks");
    assert!(tel.iter().all(|t| t.lifecycle == RUNNING), "left running");
    assert!(
        v < 0.1 * free_v,
        "joint speed {v} rad/s: no better than unguarded"
    );
    assert!(v < 20.0, "joint speed {v} rad/s with the tank");
    // The floor, to the rounding of the present-speed forecast the reserve is made with.
    assert!(
        level_min >= 0.05 - 5e-4,
        "the tank level went to {level_min} J, below its 0.05 J floor"
    );
}

/// Largest joint speed over the running samples, rad/s.
fn running_speed_max(tel: &[Telemetry]) -> f64 {
    tel.iter()
        .filter(|t| t.lifecycle == RUNNING)
        .map(max_speed)
        .fold(0.0f64, f64::max)
}

#[test]
fn counters_match_independent_counts() {
    let _g = serial();
    let rig = Rig::new("guard_counters").unwrap();
    let cfg = rig
        .daemon_config(
            "trocard.toml",
            1000.0,
            "[controller]\nmechanism = \"joint_hold\"\n",
        )
        .unwrap();
    let daemon = rig.start_daemon(&cfg, "trocard.log").unwrap();
    let mut log = TelemetryLog::new(&rig).unwrap();
    let mut plant = ScriptedPlant::new(&rig.prefix, 1000.0).unwrap();
    plant
        .run_until(&mut log, 20_000, "running", |t| t.lifecycle == RUNNING)
        .unwrap_or_else(|e| panic!("{e:#}\n{}", daemon.log_text()));
    plant.run(300).unwrap();
    let t = Duration::from_secs(5);
    log.drain().unwrap();
    let base = log.samples.last().unwrap().misses;
    // Independent counts, kept by the test: samples skipped, plant faults raised.
    let mut skipped = 0u64;
    let mut plant_faults = 0u64;
    // A short gap (5 < max_seq_gap = 50) and a long one (80 > 50: the loop holds and
    // re-initialises, and the 80 samples are still misses).
    for gap in [5u64, 80, 3] {
        for _ in 0..gap {
            plant.advance(None).unwrap();
        }
        skipped += gap;
        plant.step(t).unwrap();
        plant.run(100).unwrap();
    }
    // Three faults of the plant, 4, 1 and 7 faulted samples long.
    for len in [4, 1, 7] {
        for _ in 0..len {
            plant
                .step_edited(t, |x| x.flags |= JointState::FLAG_FAULT)
                .unwrap();
        }
        plant_faults += 1;
        plant.run(100).unwrap();
    }
    plant.run(50).unwrap();
    // Every answer is in (the plant waited for each); the last ticks' telemetry, published
    // after the answer, and the status may still be on their way.
    let answered = plant.received.len() as u64;
    log.drain_until(t, "the last answered tick", |s| s.tick + 1 == answered)
        .unwrap();
    let last = *log.samples.last().unwrap();
    assert_eq!(last.misses - base, skipped, "telemetry misses");
    let st = rig
        .wait_status(t, "caught up", |s| s.tick == answered)
        .unwrap();
    eprintln!(
        "counters: skipped {skipped} (daemon {}), plant faults {plant_faults} (daemon {}), answers {answered} (daemon ticks {})",
        st.misses - base,
        st.plant_faults,
        st.tick
    );
    assert_eq!(st.misses - base, skipped, "status misses");
    assert_eq!(st.plant_faults, plant_faults, "status plant faults");
    assert_eq!(st.faults, 0, "daemon faults");
    assert_eq!(st.tick, answered, "every answered sample is a tick");
    assert_eq!(st.monitor_breaches, 0);
    let mut daemon = daemon;
    daemon.signal(libc::SIGTERM);
    for _ in 0..5000 {
        if !daemon.running() {
            break;
        }
        let _ = plant.step_edited(Duration::from_millis(20), |_| {});
    }
    assert_eq!(daemon.wait_exit(Duration::from_secs(10)).unwrap(), Some(0));
}

#[test]
fn breach_event_names_the_bound_and_arm_resumes() {
    let _g = serial();
    // A joint-speed bound below what the eight needs: the breach is certain, and `arm`
    // brings the loop back (the controller re-initialised from the robot state).
    let daemon = "[controller]\nmechanism = \"prismatic_extension\"\ngains = \"synth_pe_w20_1khz\"\n[monitor]\njoint_speed = 0.02\n";
    let rig = Rig::new("guard_arm").unwrap();
    let cfg = rig.daemon_config("trocard.toml", 1000.0, daemon).unwrap();
    let mut d = rig.start_daemon(&cfg, "trocard.log").unwrap();
    let events = rig.client.events_subscriber().unwrap();
    let mut log = TelemetryLog::new(&rig).unwrap();
    let mut s = rig
        .start_sim(&SimOpts::lockstep(1000.0, 30.0), "sim.log")
        .unwrap();
    // Telemetry drained as it comes (the subscriber's buffer is bounded).
    let t0 = std::time::Instant::now();
    while t0.elapsed() < Duration::from_secs(60)
        && !log
            .samples
            .iter()
            .any(|t| t.has(Telemetry::FLAG_MONITOR_BREACH))
    {
        log.drain().unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    let st = rig
        .wait_status(Duration::from_secs(60), "diverged hold", |s| {
            s.monitor_breaches >= 1 && s.lifecycle == SAFE_HOLD
        })
        .unwrap_or_else(|e| panic!("{e:#}\n{}", d.log_text()));
    assert_eq!(st.monitor_bound, MonitorBound::JointSpeed as u32);
    assert!(
        st.monitor_value > 0.02 && st.monitor_limit == 0.02,
        "{st:?}"
    );
    let (code, out, err) = rig.ctl(&["status"]).unwrap();
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("monitor breaches 1"), "{out}");
    assert!(out.contains("joint_speed"), "{out}");
    let mut fault = None;
    for _ in 0..200 {
        while let Some(e) = events.receive().unwrap() {
            if e.kind().ok() == Some(EventKind::Fault) {
                fault = Some(*e);
            }
        }
        if fault.is_some() {
            break;
        }
        log.drain().unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let fault = fault.expect("no fault event");
    let msg = fault.message().unwrap().to_owned();
    assert!(
        msg.contains("joint_speed") && msg.contains("> 0.02"),
        "{msg}"
    );
    assert_eq!(fault.old_id, MonitorBound::JointSpeed as u64);
    // Stays held (disarmed) until `arm`, at the pose where the hold began: the arm was
    // following the eight, and the hold's spring brings it back to that pose.
    for _ in 0..150 {
        log.drain().unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    let st2 = rig.client.status(Duration::from_secs(1)).unwrap().unwrap();
    assert_eq!(st2.lifecycle, SAFE_HOLD);
    log.drain().unwrap();
    let b = log
        .samples
        .iter()
        .position(|t| t.has(Telemetry::FLAG_MONITOR_BREACH))
        .expect("no breach in the telemetry");
    let held: Vec<Telemetry> = log.samples[b..]
        .iter()
        .take_while(|t| t.lifecycle == SAFE_HOLD)
        .copied()
        .collect();
    let drift = hold_drift(&held);
    let v_end = held[held.len().saturating_sub(100)..]
        .iter()
        .map(max_speed)
        .fold(0.0f64, f64::max);
    eprintln!(
        "breach hold: {drift:?}, speed at the breach {:.3} rad/s, in the last 0.1 s {v_end:.4} rad/s",
        max_speed(&held[0])
    );
    assert!(held.len() > 200, "{} held ticks", held.len());
    assert!(drift.rcm_max_mm < 2.0, "the shaft left the port: {drift:?}");
    assert!(drift.tip_max_mm < 2.0, "the tip drifted: {drift:?}");
    assert!(v_end < 0.01, "moving at {v_end} rad/s in the hold");
    let (code, _, err) = rig.ctl(&["arm"]).unwrap();
    assert_eq!(code, 0, "{err}");
    rig.wait_status(Duration::from_secs(20), "running or breached again", |s| {
        s.monitor_breaches >= 2 || s.lifecycle == RUNNING
    })
    .unwrap();
    s.kill9();
    d.signal(libc::SIGTERM);
    let _ = d.wait_exit(Duration::from_secs(20));
}
