//! Lock-free handover of prepared objects (controllers, gain sets) from the non-RT thread
//! to the RT thread, and of retired ones back, so that the RT thread never allocates or
//! frees.
//!
//! Two wait-free single-producer single-consumer ring buffers (`rtrb`) of boxes: one
//! carries new objects to the RT thread, the other carries the replaced ones back to be
//! dropped off the RT path. The RT side only takes a new object when the retire ring has
//! room, so retiring can never fail and nothing is ever dropped on the RT thread.

use rtrb::{Consumer, Producer, RingBuffer};

/// The non-RT end: sends prepared objects, collects (and drops) retired ones.
#[derive(Debug)]
pub struct Preparer<T> {
    to_rt: Producer<Box<T>>,
    retired: Consumer<Box<T>>,
}

/// The RT end: swaps in prepared objects at a tick boundary.
#[derive(Debug)]
pub struct Applier<T> {
    from_prep: Consumer<Box<T>>,
    retire: Producer<Box<T>>,
}

/// A handover with room for `depth` (>= 1) objects in flight each way.
pub fn handover<T>(depth: usize) -> (Preparer<T>, Applier<T>) {
    let depth = depth.max(1);
    let (to_rt, from_prep) = RingBuffer::new(depth);
    let (retire, retired) = RingBuffer::new(depth);
    (Preparer { to_rt, retired }, Applier { from_prep, retire })
}

impl<T> Preparer<T> {
    /// Queues `item` for the RT thread; gives it back if the ring is full (a swap is
    /// still pending: the caller answers "busy").
    pub fn send(&mut self, item: Box<T>) -> Result<(), Box<T>> {
        self.to_rt
            .push(item)
            .map_err(|rtrb::PushError::Full(item)| item)
    }

    /// Objects sent but not yet taken by the RT thread.
    pub fn pending(&self) -> usize {
        self.to_rt.buffer().capacity() - self.to_rt.slots()
    }

    /// Drops every object the RT thread has retired; returns how many.
    pub fn collect_retired(&mut self) -> usize {
        let mut n = 0;
        while let Ok(old) = self.retired.pop() {
            drop(old);
            n += 1;
        }
        n
    }

    /// True once the RT end was dropped (the RT thread ended).
    pub fn is_abandoned(&self) -> bool {
        self.to_rt.is_abandoned()
    }
}

impl<T> Applier<T> {
    /// If a prepared object is waiting and the retire ring has room, swaps it into
    /// `active` and sends the old one back. Wait-free, allocation-free; returns true when
    /// a swap happened.
    pub fn swap_in(&mut self, active: &mut Box<T>) -> bool {
        if self.retire.is_full() {
            return false;
        }
        match self.from_prep.pop() {
            Ok(new) => {
                let old = std::mem::replace(active, new);
                // Cannot fail: checked for room above and this is the only producer.
                if let Err(rtrb::PushError::Full(old)) = self.retire.push(old) {
                    // Unreachable by construction; keep the object alive rather than
                    // drop it on the RT thread.
                    std::mem::forget(old);
                }
                true
            }
            Err(_) => false,
        }
    }

    /// Two-phase form of [`Applier::swap_in`] for objects that must stay alive for a while
    /// after being replaced (a controller faded out over a ramp): takes a prepared object
    /// only if the retire ring has room for one, so the single [`Applier::retire`] that
    /// follows cannot fail as long as no other object is retired in between.
    pub fn take_new(&mut self) -> Option<Box<T>> {
        if self.retire.is_full() {
            return None;
        }
        self.from_prep.pop().ok()
    }

    /// Sends `old` back to the non-RT thread to be dropped there. Gives it back if the
    /// retire ring is full (the caller keeps it and retries later; never drop it here).
    pub fn retire(&mut self, old: Box<T>) -> Result<(), Box<T>> {
        self.retire
            .push(old)
            .map_err(|rtrb::PushError::Full(old)| old)
    }

    /// True if a prepared object is waiting.
    pub fn has_pending(&self) -> bool {
        !self.from_prep.is_empty()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};

    struct Counted(u32, Arc<AtomicUsize>);
    impl Drop for Counted {
        fn drop(&mut self) {
            self.1.fetch_add(1, Ordering::SeqCst);
        }
    }

    #[test]
    fn swaps_in_order_and_retires_every_old_object() {
        let drops = Arc::new(AtomicUsize::new(0));
        let (mut prep, mut rt) = handover::<Counted>(2);
        let mut active = Box::new(Counted(0, drops.clone()));
        assert!(!rt.swap_in(&mut active));
        prep.send(Box::new(Counted(1, drops.clone()))).ok().unwrap();
        prep.send(Box::new(Counted(2, drops.clone()))).ok().unwrap();
        assert_eq!(prep.pending(), 2);
        // Full: the third is given back, not lost.
        let back = prep.send(Box::new(Counted(3, drops.clone()))).unwrap_err();
        assert_eq!(back.0, 3);
        drop(back);
        assert_eq!(drops.load(Ordering::SeqCst), 1);

        assert!(rt.swap_in(&mut active));
        assert_eq!(active.0, 1);
        assert!(rt.swap_in(&mut active));
        assert_eq!(active.0, 2);
        // Nothing retired has been dropped on the RT side.
        assert_eq!(drops.load(Ordering::SeqCst), 1);
        assert_eq!(prep.collect_retired(), 2);
        assert_eq!(drops.load(Ordering::SeqCst), 3);
    }

    #[test]
    fn rt_side_waits_when_retired_objects_are_not_collected() {
        let drops = Arc::new(AtomicUsize::new(0));
        let (mut prep, mut rt) = handover::<Counted>(1);
        let mut active = Box::new(Counted(0, drops.clone()));
        prep.send(Box::new(Counted(1, drops.clone()))).ok().unwrap();
        assert!(rt.swap_in(&mut active));
        prep.send(Box::new(Counted(2, drops.clone()))).ok().unwrap();
        // Retire ring full: no swap, nothing dropped, the new one stays pending.
        assert!(!rt.swap_in(&mut active));
        assert_eq!(active.0, 1);
        assert_eq!(drops.load(Ordering::SeqCst), 0);
        prep.collect_retired();
        assert!(rt.swap_in(&mut active));
        assert_eq!(active.0, 2);
    }

    #[test]
    fn take_then_retire_keeps_the_old_object_alive_until_retired() {
        let drops = Arc::new(AtomicUsize::new(0));
        let (mut prep, mut rt) = handover::<Counted>(1);
        assert!(rt.take_new().is_none());
        prep.send(Box::new(Counted(1, drops.clone()))).ok().unwrap();
        assert!(rt.has_pending());
        let new = rt.take_new().unwrap();
        assert_eq!(new.0, 1);
        let old = Box::new(Counted(0, drops.clone()));
        // The old one may keep running; retiring it later succeeds.
        prep.send(Box::new(Counted(2, drops.clone()))).ok().unwrap();
        rt.retire(old).ok().unwrap();
        assert_eq!(drops.load(Ordering::SeqCst), 0);
        // Retire ring full now: nothing more is taken, and a second retire is refused.
        assert!(rt.take_new().is_none());
        let back = rt.retire(new).unwrap_err();
        assert_eq!(back.0, 1);
        assert_eq!(prep.collect_retired(), 1);
        assert_eq!(drops.load(Ordering::SeqCst), 1);
        rt.retire(back).ok().unwrap();
        assert_eq!(prep.collect_retired(), 1);
        assert_eq!(rt.take_new().unwrap().0, 2);
    }

    #[test]
    fn works_across_threads() {
        let drops = Arc::new(AtomicUsize::new(0));
        let (mut prep, mut rt) = handover::<Counted>(1);
        let d2 = drops.clone();
        let worker = std::thread::spawn(move || {
            let mut active = Box::new(Counted(0, d2));
            let mut seen = vec![0];
            while active.0 < 20 {
                if rt.swap_in(&mut active) {
                    seen.push(active.0);
                }
                std::thread::sleep(std::time::Duration::from_micros(100));
            }
            seen
        });
        for next in 1..=20 {
            let mut item = Box::new(Counted(next, drops.clone()));
            loop {
                match prep.send(item) {
                    Ok(()) => break,
                    Err(back) => {
                        item = back;
                        prep.collect_retired();
                        std::thread::sleep(std::time::Duration::from_micros(100));
                    }
                }
            }
        }
        // The RT side takes the last one only once the retire ring has room again.
        while !worker.is_finished() {
            prep.collect_retired();
            std::thread::sleep(std::time::Duration::from_micros(100));
        }
        let seen = worker.join().unwrap();
        assert_eq!(seen, (0..=20).collect::<Vec<_>>());
    }
}
