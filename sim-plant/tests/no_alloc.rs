//! `Plant::step` and `Disturbances::at` allocate nothing once constructed (counting allocator).
#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use trocar_dynamics::Model;
use trocar_sim_plant::disturbance::Disturbances;
use trocar_sim_plant::plant::{Plant, PlantConfig};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator and only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const URDF: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/panda_instrument.urdf"
);

#[test]
fn step_with_disturbance_and_brake_does_not_allocate() {
    let model = Model::from_urdf_file(URDF).unwrap();
    let specs = Disturbances::parse_specs(
        "[[disturbance]]\nframe = \"instrument_tip\"\nstart = 0.0\nduration = 1.0\nforce = [1.0, 0.0, 0.0]\nprofile = \"half_sine\"\n",
        "<test>",
    )
    .unwrap();
    let mut d = Disturbances::new(&model, &specs).unwrap();
    let mut p = Plant::new(model, PlantConfig::default()).unwrap();
    p.reset(&[0.0, 0.5, 0.0, -2.0, 0.0, 2.6, 0.0], &[0.1; 7])
        .unwrap();
    p.set_brake(Some(&[5.0; 7])).unwrap();
    let tau = [1.0; 7];
    // Warm up, then count.
    p.step(&tau, 1e-3, d.at(0.0005)).unwrap();
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for k in 1..200 {
        let t = (k as f64 + 0.5) * 1e-3;
        let w = d.at(t);
        assert_eq!(w.len(), 1);
        p.step(&tau, 1e-3, w).unwrap();
        p.set_brake(Some(&[5.0; 7])).unwrap();
        let _ = p.gravity_torques();
        let _ = p.total_energy();
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert_eq!(
        after - before,
        0,
        "{} allocations in 199 steps",
        after - before
    );
}
