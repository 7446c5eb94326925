//! `tick`, `evaluate`, `set_gains`, `activate`, `initialize_extension` and
//! `jacobian_condition` allocate nothing: counted by a global allocator over many ticks of
//! every preset (own test binary, counting only on the test's thread).
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::Vector3;
use trocar_mechanism::pose::task;
use trocar_mechanism::{Controller, GainSet, Law, Reference};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if COUNTING.try_with(|c| c.get()).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note();
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, usize) {
    ALLOCATIONS.store(0, Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.load(Ordering::Relaxed))
}

#[test]
fn control_path_does_not_allocate() {
    // The counter itself works.
    let (_, n) = counted(|| std::hint::black_box(vec![1u8; 16]));
    assert!(n >= 1, "the counting allocator must see a Vec");

    let centre = common::centre_pose(&common::mechanism("prismatic_extension"));
    for name in trocar_mechanism::preset_names() {
        let mech = common::mechanism(name);
        let gains = GainSet::default_for(&mech).unwrap();
        let ns = mech.n_springs();
        let k: Vec<f64> = (0..ns)
            .map(|i| {
                if mech.spring(i).is_present() {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let c: Vec<f64> = (0..ns)
            .map(|i| {
                if mech.damper(i).is_present() {
                    0.5
                } else {
                    0.0
                }
            })
            .collect();
        let other = GainSet::from_values(&mech, &k, &c, "test").unwrap();
        let filtered = Law {
            velocity_filter_hz: 30.0,
            ..Law::implicit(1)
        };
        for law in [Law::EXPLICIT, Law::implicit(1), Law::implicit(0), filtered] {
            let mut ctl = Controller::with_law(mech.clone(), &gains, law).unwrap();
            let q0: Vec<f64> = centre.q_e.as_slice()[..7].to_vec();
            let mut q = q0.clone();
            let mut qd = vec![0.0; 7];
            let n = mech.n_extension();
            let (qc, qdc) = (vec![0.1; n], vec![0.0; n]);
            let nan_q = {
                let mut v = q0.clone();
                v[3] = f64::NAN;
                v
            };
            let dt = 1e-3;
            let ((), count) = counted(|| {
                let r0 = Reference::fixed(task::centre_tip());
                ctl.activate(&q, &qd, &r0).unwrap();
                for k in 0..5000 {
                    let t = k as f64 * dt;
                    for j in 0..7 {
                        q[j] = q0[j] + 0.05 * (t * (1.0 + j as f64)).sin();
                        qd[j] = 0.05 * (1.0 + j as f64) * (t * (1.0 + j as f64)).cos();
                    }
                    let r = Reference {
                        position: task::centre_tip()
                            + Vector3::new(0.05 * (1.2 * t).sin(), 0.0, 0.025 * (0.6 * t).sin()),
                        velocity: Vector3::new(
                            0.06 * (1.2 * t).cos(),
                            0.0,
                            0.015 * (0.6 * t).cos(),
                        ),
                    };
                    let out = ctl.tick(&q, &qd, &r, t, dt).unwrap();
                    std::hint::black_box(out.tau[0]);
                    if k % 1000 == 0 {
                        ctl.set_gains(if k % 2000 == 0 { &other } else { &gains })
                            .unwrap();
                        std::hint::black_box(ctl.jacobian_condition());
                        ctl.initialize_extension(&q, &qd, &r).unwrap();
                        std::hint::black_box(
                            ctl.evaluate(&q, &qd, &qc, &qdc, &r, t).unwrap().tau[0],
                        );
                        // Error paths allocate nothing either.
                        assert!(ctl.tick(&nan_q, &qd, &r, t, dt).is_err());
                        assert!(ctl.tick(&q, &qd, &r, t, f64::NAN).is_err());
                        assert!(ctl.tick(&q[..3], &qd, &r, t, dt).is_err());
                        assert!(ctl.set_torque_in_flight(&nan_q).is_err());
                        let flight = ctl.torque_in_flight()[0];
                        std::hint::black_box(flight);
                        ctl.set_torque_in_flight(&q0).unwrap();
                    }
                }
            });
            assert_eq!(
                count, 0,
                "{name} ({law:?}): {count} allocations on the control path"
            );
        }
    }
}
