//! The RT step allocates and frees nothing: thousands of ticks of a closed loop, with a
//! reference change, a gain swap, a mechanism swap and its ramp, disarm/arm, an
//! out-of-order sample, a plant fault and the stop ramp, all under a counting global
//! allocator that counts only while `ControlStep::tick` / `on_timeout` run.
#![allow(clippy::unwrap_used)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use common::{Plant, Rig, centre_pose, model, step_config};
use trocar_daemon::config::ReferenceConfig;
use trocar_daemon::lifecycle::Lifecycle;
use trocar_daemon::shared::{RtCommand, SwapKind};
use trocar_protocol::JointState;

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
static FREES: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if COUNTING.load(Ordering::Relaxed) {
            FREES.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<T>(f: impl FnOnce() -> T) -> T {
    COUNTING.store(true, Ordering::SeqCst);
    let r = f();
    COUNTING.store(false, Ordering::SeqCst);
    r
}

#[test]
fn rt_step_allocates_and_frees_nothing() {
    let model = model();
    let q0 = centre_pose(&model);
    let mut plant = Plant::new(model.clone(), &q0, 4000.0);
    let mut rig = Rig::new(model.clone(), step_config(4000.0, ReferenceConfig::Eight));
    rig.send(
        "prismatic_extension",
        "paper_pe_w20",
        SwapKind::Mechanism,
        1,
        1,
    );

    let mut ticks = 0u64;
    let mut run = |rig: &mut Rig, plant: &mut Plant, n: usize, edit: &dyn Fn(&mut JointState)| {
        for _ in 0..n {
            let mut s = plant.state();
            edit(&mut s);
            let answered = counted(|| rig.step.tick(&s, s.t_ns, &mut rig.cmd, &mut rig.tel));
            assert!(answered);
            let tau = rig.cmd.tau().unwrap().to_vec();
            rig.ctl.preparer.collect_retired();
            plant.step(&tau);
            ticks += 1;
        }
    };
    let none = |_: &mut JointState| {};
    run(&mut rig, &mut plant, 400, &none);
    assert_eq!(rig.step.lifecycle(), Lifecycle::Running);

    rig.ctl
        .commands
        .push(RtCommand::Reference(ReferenceConfig::Point([
            0.46, 0.01, 0.16,
        ])))
        .unwrap();
    run(&mut rig, &mut plant, 400, &none);
    rig.send("prismatic_extension", "paper_pe_w20", SwapKind::Gains, 1, 2);
    run(&mut rig, &mut plant, 1200, &none);
    assert_eq!(rig.step.active_ids(), (1, 2));
    rig.send(
        "relaxed_rcm",
        "paper_relaxed_rcm",
        SwapKind::Mechanism,
        2,
        3,
    );
    run(&mut rig, &mut plant, 1200, &none);
    rig.send(
        "virtual_instrument",
        "paper_vi_w20",
        SwapKind::Mechanism,
        3,
        4,
    );
    run(&mut rig, &mut plant, 1200, &none);
    assert_eq!(rig.step.active_ids(), (3, 4));
    rig.ctl.commands.push(RtCommand::Disarm).unwrap();
    run(&mut rig, &mut plant, 1000, &none);
    assert_eq!(rig.step.lifecycle(), Lifecycle::SafeHold);
    rig.ctl.commands.push(RtCommand::Arm).unwrap();
    run(&mut rig, &mut plant, 1000, &none);
    assert_eq!(rig.step.lifecycle(), Lifecycle::Running);
    // An out-of-order sample, then a faulted plant, then recovery.
    let mut s = plant.state();
    s.seq -= 5;
    counted(|| rig.step.tick(&s, s.t_ns, &mut rig.cmd, &mut rig.tel));
    run(&mut rig, &mut plant, 100, &|s: &mut JointState| {
        s.flags |= JointState::FLAG_FAULT
    });
    run(&mut rig, &mut plant, 600, &none);
    assert_eq!(rig.step.lifecycle(), Lifecycle::Running);
    counted(|| rig.step.on_timeout());
    run(&mut rig, &mut plant, 600, &none);
    rig.ctl.commands.push(RtCommand::Stop).unwrap();
    run(&mut rig, &mut plant, 1000, &none);
    assert!(rig.step.stopped());

    assert!(ticks > 8000);
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        0,
        "allocations inside the RT step"
    );
    assert_eq!(FREES.load(Ordering::SeqCst), 0, "frees inside the RT step");
    // The counter does count: an allocation inside a counted region is seen.
    counted(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert!(ALLOCS.load(Ordering::SeqCst) >= 1);
}
