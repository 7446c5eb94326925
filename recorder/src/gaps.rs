//! Sequence-gap counting per topic and publisher.
//!
//! Every recorded sample carries a counter that its publisher increments by one per sample
//! (`JointState.seq`, `TorqueCommand.seq` = the answered plant step, `Telemetry.tick`,
//! `Event.seq`). A jump forward by more than one means samples were lost between the
//! publisher and the recorder (a full queue overwrote them) or, for `torque`, that the
//! controller did not answer every plant step. A jump backwards or a repeat is a restart of
//! the publisher (or a duplicate) and is counted as a reset, not as a gap.

/// What one observed counter value tells.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// First sample of this publisher, or the next one in order.
    InOrder,
    /// `lost` samples between `expected` and `got` (exclusive) are missing.
    Gap {
        /// The counter value that was due.
        expected: u64,
        /// The counter value received.
        got: u64,
        /// `got - expected`.
        lost: u64,
    },
    /// The counter went back or repeated (publisher restart or duplicate).
    Reset {
        /// The previous counter value.
        previous: u64,
        /// The counter value received.
        got: u64,
    },
}

/// Counters of one topic, summed over its publishers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct GapTotals {
    /// Number of forward jumps.
    pub gaps: u64,
    /// Samples missing over all gaps.
    pub lost: u64,
    /// Counter restarts or repeats.
    pub resets: u64,
    /// Distinct publishers seen.
    pub publishers: u64,
}

/// Tracks the last counter value of each publisher of one topic.
#[derive(Debug, Clone, Default)]
pub struct GapCounter {
    last: Vec<(u128, u64)>,
    totals: GapTotals,
}

impl GapCounter {
    /// An empty counter.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records counter value `seq` from `publisher` (an iceoryx2 publisher id).
    pub fn observe(&mut self, publisher: u128, seq: u64) -> SeqEvent {
        let Some(slot) = self.last.iter_mut().find(|(p, _)| *p == publisher) else {
            self.last.push((publisher, seq));
            self.totals.publishers += 1;
            return SeqEvent::InOrder;
        };
        let previous = slot.1;
        slot.1 = seq;
        if seq == previous.wrapping_add(1) {
            SeqEvent::InOrder
        } else if seq > previous {
            let expected = previous + 1;
            let lost = seq - expected;
            self.totals.gaps += 1;
            self.totals.lost += lost;
            SeqEvent::Gap {
                expected,
                got: seq,
                lost,
            }
        } else {
            self.totals.resets += 1;
            SeqEvent::Reset { previous, got: seq }
        }
    }

    /// Totals so far.
    pub fn totals(&self) -> GapTotals {
        self.totals
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_resets_and_publishers_are_counted_separately() {
        let mut g = GapCounter::new();
        assert_eq!(g.observe(1, 10), SeqEvent::InOrder);
        assert_eq!(g.observe(1, 11), SeqEvent::InOrder);
        assert_eq!(
            g.observe(1, 15),
            SeqEvent::Gap {
                expected: 12,
                got: 15,
                lost: 3
            }
        );
        // A second publisher has its own sequence.
        assert_eq!(g.observe(2, 0), SeqEvent::InOrder);
        assert_eq!(g.observe(2, 1), SeqEvent::InOrder);
        assert_eq!(
            g.observe(1, 3),
            SeqEvent::Reset {
                previous: 15,
                got: 3
            }
        );
        assert_eq!(
            g.observe(1, 3),
            SeqEvent::Reset {
                previous: 3,
                got: 3
            }
        );
        assert_eq!(
            g.observe(2, 3),
            SeqEvent::Gap {
                expected: 2,
                got: 3,
                lost: 1
            }
        );
        assert_eq!(
            g.totals(),
            GapTotals {
                gaps: 2,
                lost: 4,
                resets: 2,
                publishers: 2
            }
        );
    }

    #[test]
    fn lost_count_equals_skipped_values_of_a_random_subsequence() {
        // Keep a pseudo-random subset of 0..1000 in order; lost = skipped values between the
        // first and last kept value.
        let mut g = GapCounter::new();
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut kept = Vec::new();
        for s in 0..1000u64 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            if !x.is_multiple_of(3) {
                kept.push(s);
                g.observe(7, s);
            }
        }
        let (first, last) = (kept[0], kept[kept.len() - 1]);
        let expected_lost = (last - first + 1) - kept.len() as u64;
        let expected_gaps = kept.windows(2).filter(|w| w[1] != w[0] + 1).count() as u64;
        assert_eq!(g.totals().lost, expected_lost);
        assert_eq!(g.totals().gaps, expected_gaps);
        assert_eq!(g.totals().resets, 0);
    }
}
