//! Tests of [`super`] (tank.rs).
#![allow(clippy::unwrap_used)]

use super::*;
use crate::safety::{SafetyLimits, SafetyStage};

/// Mass `m` (kg) on a line under a ZOH force applied `delay` periods after the state it
/// answers, integrated exactly (constant force over a period: a parabola).
struct Mass {
    m: f64,
    x: f64,
    v: f64,
    queue: Vec<f64>,
    work: f64,
}

impl Mass {
    fn new(m: f64, x: f64, delay: usize) -> Self {
        Self {
            m,
            x,
            v: 0.0,
            queue: vec![0.0; delay],
            work: 0.0,
        }
    }

    /// Sends the answer `f` to the present state, then advances one period `t`.
    fn step(&mut self, f: f64, t: f64) {
        self.queue.push(f);
        let f = self.queue.remove(0);
        let a = f / self.m;
        let dx = self.v * t + 0.5 * a * t * t;
        // Work of a constant force, computed from the energy theorem (independent of
        // the tank's formula): ΔKE.
        let v1 = self.v + a * t;
        self.work += 0.5 * self.m * (v1 * v1 - self.v * self.v);
        self.x += dx;
        self.v = v1;
    }
}

fn cfg(delay: u32) -> TankSection {
    TankSection {
        port_delay: delay,
        upper_j: 1e9,
        initial_j: 1.0,
        ..TankSection::default()
    }
}

#[test]
fn port_energy_is_the_exact_zoh_work() {
    // An arbitrary force sequence on a free mass: the tank's port energy summed over
    // the run equals the kinetic energy the mass gained (energy theorem), for both
    // timings, to rounding.
    for delay in [0u32, 1, 2] {
        let t = 1e-3;
        let mut m = Mass::new(0.7, 0.1, delay as usize);
        let mut tank = Tank::new(cfg(delay), 1);
        let mut ports = 0.0;
        for k in 0..2000 {
            let f = 3.0 * (k as f64 * 0.013).sin() + 1.5 * (k as f64 * 0.21).cos();
            let mut u = [0.0];
            let tick = tank.guard(&[m.x], &[m.v], t, false, 0.0, &mut u, &[0.0], &Ramp::NONE);
            ports += tick.defect; // no stored energy: the defect is the port energy
            tank.record_sent(&[f]);
            m.step(f, t);
        }
        // The last period is not yet counted: count it.
        let tick = tank.guard(
            &[m.x],
            &[m.v],
            t,
            false,
            0.0,
            &mut [0.0],
            &[0.0],
            &Ramp::NONE,
        );
        ports += tick.defect;
        let rel = (ports - m.work).abs() / m.work.abs().max(1e-12);
        assert!(rel < 1e-9, "delay {delay}: port {ports} vs ΔKE {}", m.work);
    }
}

/// A spring `k` to the origin and damper `c` on the mass, the controller's stored
/// energy `k x²/2` at the measured state; explicit law with one sample of delay.
/// Returns the largest |x| (m), the ticks the tank acted, the largest kinetic energy
/// (J) and the first tick's defect (J).
fn run_spring(
    k: f64,
    c: f64,
    m: f64,
    t: f64,
    steps: usize,
    tank: &mut Tank,
) -> (f64, u32, f64, f64) {
    let mut mass = Mass::new(m, 0.05, 1);
    let mut max_x = 0.0f64;
    let mut max_ke = 0.0f64;
    let mut first = None;
    let mut acting = 0;
    for _ in 0..steps {
        let mut u = [-k * mass.x - c * mass.v];
        let stored = 0.5 * k * mass.x * mass.x;
        let tick = tank.guard(
            &[mass.x],
            &[mass.v],
            t,
            true,
            stored,
            &mut u,
            &[-0.1 * c * mass.v],
            &Ramp::NONE,
        );
        first.get_or_insert(tick.defect);
        if tick.acting {
            acting += 1;
        }
        tank.record_sent(&u);
        mass.step(u[0], t);
        max_x = max_x.max(mass.x.abs());
        max_ke = max_ke.max(0.5 * m * mass.v * mass.v);
    }
    (max_x, acting, max_ke, first.unwrap_or(0.0))
}

#[test]
fn nominal_stable_loop_never_acts_and_its_defects_sum_to_minus_the_dissipation() {
    // cT/m = 0.2 with one delay: stable (radius sqrt(0.2)); the tank fills.
    let (k, c, m, t) = (50.0, 20.0, 0.1, 1e-3);
    let mut tank = Tank::new(
        TankSection {
            upper_j: 10.0,
            initial_j: 0.2,
            ..TankSection::default()
        },
        1,
    );
    let (max_x, acting, _, first) = run_spring(k, c, m, t, 3000, &mut tank);
    assert_eq!(acting, 0);
    assert!(max_x <= 0.05 + 1e-12);
    // The first tick charges the spring's initial k x0²/2 = 0.0625 J (the tank counts
    // stored energy from the moment the command carries it). The mass starts at rest
    // and ends at rest, relaxed: every later defect is dissipation, and they sum to
    // −0.0625 J (energy theorem on the mass, independent of the tank's formula).
    let h0 = 0.5 * k * 0.05 * 0.05;
    assert!((first - h0).abs() < 1e-12, "first defect {first}");
    let later = tank.defect_sum - first;
    assert!((later + h0).abs() < 1e-4 * h0, "later defects {later} J");
}

#[test]
fn unstable_rate_is_stopped_and_stays_bounded() {
    // cT/m = 1.5 with one sample of delay: the explicit law diverges (radius > 1).
    let (k, c, m, t) = (50.0, 150.0, 0.1, 1e-3);
    let mut off = Tank::new(
        TankSection {
            enabled: false,
            ..cfg(1)
        },
        1,
    );
    let (free, _, _, _) = run_spring(k, c, m, t, 400, &mut off);
    assert!(free > 10.0, "the free loop should diverge ({free} m)");
    let mut tank = Tank::new(
        TankSection {
            upper_j: 1.0,
            initial_j: 1.0,
            floor_j: 0.01,
            ..TankSection::default()
        },
        1,
    );
    let (guarded, acting, max_ke, _) = run_spring(k, c, m, t, 4000, &mut tank);
    assert!(acting > 0, "the tank never acted");
    // Passive up to the work in flight: the mass's kinetic energy (all the
    // controller's work, energy theorem) exceeds what the tank and the spring held at
    // the start (1 J + 0.0625 J) only by the work of torques sent before the tank could
    // withdraw them (one sample of delay; the reservation for them assumes the present
    // velocity, which an oscillation at half the sampling rate reverses every tick).
    let budget = 1.0 + 0.5 * k * 0.05 * 0.05;
    eprintln!(
        "explicit law, cT/m = 1.5, one sample of delay, 4 s: max kinetic energy {max_ke:.3} J \
         (budget {budget:.4} J), tank acting on {acting} ticks, |x| max {guarded:.4} m, \
         final level {:.3} J",
        tank.level()
    );
    assert!(
        max_ke <= 2.0 * budget,
        "kinetic energy {max_ke} J > 2 x {budget} J"
    );
    assert!(guarded < 1.0, "the guarded loop went to {guarded} m");
}

#[test]
fn scale_recovers_gradually() {
    let mut tank = Tank::new(cfg(0), 1);
    // Drain: a command costing more than the tank holds.
    let mut u = [1.0];
    let tick = tank.guard(
        &[0.0],
        &[0.0],
        1e-3,
        true,
        50.0,
        &mut u,
        &[0.0],
        &Ramp::NONE,
    );
    assert!(tick.scale < 0.05, "{tick:?}");
    // Then nothing stored, nothing moving: β rises by dt/recover_s per tick.
    let mut prev = tick.scale;
    for _ in 0..10 {
        let mut u = [0.0];
        let s = tank
            .guard(&[0.0], &[0.0], 1e-3, true, 0.0, &mut u, &[0.0], &Ramp::NONE)
            .scale;
        assert!(s - prev <= 1e-3 / 0.05 + 1e-12);
        prev = s;
    }
}

/// A mass `m` on a plant spring `k` (a stiff contact), the hold damping `−d v`
/// applied `delay` periods late through `tank` (controller off: the hold). Integrated
/// with 200 symplectic sub-steps per period; returns the largest plant energy
/// `m v²/2 + k x²/2` (J) and the ticks the damping was cut.
fn hold_on_spring(k: f64, m: f64, d: f64, t: f64, steps: usize, tank: &mut Tank) -> (f64, u32) {
    let (mut x, mut v) = (1e-3, 0.0);
    let mut queue = vec![0.0; 1];
    let mut e_max = 0.0f64;
    let mut cut = 0;
    for _ in 0..steps {
        let mut u = [-d * v];
        let tick = tank.guard(&[x], &[v], t, false, 0.0, &mut u, &[-d * v], &Ramp::NONE);
        if tick.damping_scale < 1.0 {
            cut += 1;
        }
        tank.record_sent(&u);
        queue.push(u[0]);
        let f = queue.remove(0);
        let h = t / 200.0;
        for _ in 0..200 {
            v += h * (f - k * x) / m;
            x += h * v;
        }
        e_max = e_max.max(0.5 * m * v * v + 0.5 * k * x * x);
    }
    (e_max, cut)
}

#[test]
fn late_damping_on_a_stiff_contact_is_cut_and_a_free_mass_is_still_braked() {
    // ω T = 1.5 rad per period, one sample of delay: the damping lags by about
    // 1.5 periods (2.25 rad > π/2) and injects energy.
    let (k, m, d, t) = (2.25e6, 1.0, 20.0, 1e-3);
    let e0 = 0.5 * k * 1e-6;
    let mut off = Tank::new(
        TankSection {
            enabled: false,
            ..TankSection::default()
        },
        1,
    );
    let (free, _) = hold_on_spring(k, m, d, t, 2000, &mut off);
    assert!(
        free > 100.0 * e0,
        "the late damping should diverge: {free} J"
    );
    let mut tank = Tank::new(TankSection::default(), 1);
    let (guarded, cut) = hold_on_spring(k, m, d, t, 2000, &mut tank);
    eprintln!(
        "late damping on k = {k} N/m, m = {m} kg at 1 kHz: unguarded energy to {free:.3e} J, \
         guarded at most {guarded:.4} J (start {e0:.4} J, reserve 0.05 J), cut on {cut} ticks"
    );
    assert!(cut > 0);
    // Passive up to the reserve and the work of the torque in flight when it is cut.
    assert!(guarded < e0 + 2.0 * 0.05, "guarded energy {guarded} J");
    // An ordinary coasting mass (no contact): the damping dissipates every period,
    // is never cut, and brakes it.
    let mut tank = Tank::new(TankSection::default(), 1);
    let mut mass = Mass::new(2.0, 0.0, 1);
    mass.v = 1.0;
    for _ in 0..3000 {
        let mut u = [-5.0 * mass.v];
        let tick = tank.guard(
            &[mass.x],
            &[mass.v],
            t,
            false,
            0.0,
            &mut u,
            &[-5.0 * mass.v],
            &Ramp::NONE,
        );
        assert_eq!(tick.damping_scale, 1.0);
        tank.record_sent(&u);
        mass.step(u[0], t);
    }
    assert!(mass.v.abs() < 1e-2, "still moving at {} m/s", mass.v);
}

#[test]
fn bad_sections_are_refused_by_name() {
    let bad = [
        (
            TankSection {
                floor_j: 20.0,
                ..TankSection::default()
            },
            "floor_j",
        ),
        (
            TankSection {
                upper_j: f64::NAN,
                ..TankSection::default()
            },
            "upper_j",
        ),
        (
            TankSection {
                initial_j: 0.0,
                ..TankSection::default()
            },
            "initial_j",
        ),
        (
            TankSection {
                port_delay: 9,
                ..TankSection::default()
            },
            "port_delay",
        ),
        (
            TankSection {
                recover_s: -1.0,
                ..TankSection::default()
            },
            "recover_s",
        ),
        (
            TankSection {
                damper_reserve_j: 0.0,
                ..TankSection::default()
            },
            "damper_reserve_j",
        ),
    ];
    for (s, key) in bad {
        let e = s.validate().unwrap_err();
        assert_eq!(e.key, key, "{e}");
    }
    TankSection::default().validate().unwrap();
}

/// A spring `k` (N/m) with a negative damper `c` (N·s/m: the controller creates energy)
/// on a mass `m` (kg), one sample of delay, through `tank` and the safety stage's rate
/// limit `rate` (N/s, the tank told the ramp); the hold damping is `−0.5 v`. Returns the
/// lowest level (J), the ticks the tank acted, the largest kinetic energy (J) and the
/// controller's work on the mass over the run (J, by the energy theorem).
fn anti_damped_rate_limited(
    (k, c, m, t): (f64, f64, f64, f64),
    rate: f64,
    steps: usize,
    tank: &mut Tank,
) -> (f64, u32, f64, f64) {
    let mut safety = SafetyStage::new(SafetyLimits::new(&[1e6], rate).unwrap());
    let mut mass = Mass::new(m, 0.05, 1);
    let (mut level_min, mut acting, mut max_ke) = (f64::MAX, 0, 0.0f64);
    for _ in 0..steps {
        let mut u = [-k * mass.x + c * mass.v];
        let stored = 0.5 * k * mass.x * mass.x;
        let ramp = Ramp {
            last: safety.last_control(),
            step: rate * t,
        };
        let tick = tank.guard(
            &[mass.x],
            &[mass.v],
            t,
            true,
            stored,
            &mut u,
            &[-0.5 * mass.v],
            &ramp,
        );
        level_min = level_min.min(tick.level);
        acting += u32::from(tick.acting);
        let mut sent = [0.0];
        safety.apply(&u, &[0.0], &[0.0], t, &mut sent);
        tank.record_sent(&sent);
        mass.step(sent[0], t);
        max_ke = max_ke.max(0.5 * m * mass.v * mass.v);
    }
    (level_min, acting, max_ke, mass.work)
}

#[test]
fn the_level_stays_at_the_floor_under_the_torque_rate_limit() {
    // 1 kg on 50 N/m (1.1 Hz) with a negative damper of 2 N·s/m: the controller creates
    // energy every period and the tank (0.2 J, floor 0.05 J) must stop it. The safety
    // stage lets the sent force move by at most `rate * T` per tick, so a cut reaches the
    // mass over several ticks, during which the sent force keeps working on it.
    // The share chosen on the command itself (before the rate limit was judged) took the
    // level to 0.0334 J at 30 N/s. With 400 N/m the spring stores 0.5 J at the start, more
    // than the tank's upper bound.
    let section = TankSection {
        upper_j: 0.2,
        initial_j: 0.2,
        floor_j: 0.05,
        ..TankSection::default()
    };
    for (k, rate) in [
        (50.0, 1e9),
        (50.0, 100.0),
        (50.0, 30.0),
        (50.0, 10.0),
        (400.0, 1e9),
        (400.0, 1000.0),
        (400.0, 100.0),
    ] {
        let mut tank = Tank::new(section, 1);
        let (level_min, acting, max_ke, work) =
            anti_damped_rate_limited((k, 2.0, 1.0, 1e-3), rate, 6000, &mut tank);
        eprintln!(
            "anti-damped spring {k} N/m, one sample of delay, 1 kHz, 6 s, rate limit {rate} \
             N/s: level min {level_min:.5} J (floor 0.05 J), acting on {acting} ticks, \
             kinetic energy max {max_ke:.4} J, work on the mass {work:.4} J"
        );
        assert!(acting > 0, "rate {rate}: the tank never acted");
        assert!(
            level_min >= 0.05 - 1e-4,
            "rate {rate} N/s: level {level_min} J below the 0.05 J floor"
        );
    }
}
