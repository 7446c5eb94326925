//! Stages 6a–6b of a tick, the run-time guard: the passivity tank ([`super::tank`]) on
//! every fresh sample and the divergence monitor ([`super::monitor`]) while running,
//! between the blend and the safety stage. A monitor breach holds at once: the tick that
//! sees it already answers with the hold torque.

use std::sync::atomic::Ordering;

use trocar_protocol::{MAX_JOINTS, Telemetry};

use super::ControlStep;
use super::intake::Sample;
use super::monitor::Observed;
use super::sources::{Blended, Mix, Source};
use super::tank::Ramp;
use crate::lifecycle::{HoldReason, Lifecycle};
use crate::shared::RtReport;

impl ControlStep {
    /// The run-time guard of one tick (stages 6a–6b): the tank on every fresh sample, the
    /// monitor while running; returns the telemetry flags it raises.
    pub(super) fn guard(
        &mut self,
        sample: &Sample,
        blended: &mut Blended,
        hold: &[f64; MAX_JOINTS],
        mix: Mix,
    ) -> u32 {
        let n = self.cfg.n;
        self.breach = None;
        if !sample.fresh() {
            // The last period's work is unknown (stale, out of order, gap): start over.
            self.tank.forget_state();
            self.monitor.forget_state();
            return 0;
        }
        let (q, qd) = (&sample.q[..n], &sample.qd[..n]);
        let ramp = Ramp {
            last: self.safety.last_control(),
            step: self.safety.limits().rate_limit * sample.dt,
        };
        let t = self.tank.guard(
            q,
            qd,
            sample.dt,
            mix.ticks_controller(),
            blended.energy,
            &mut blended.control[..n],
            &hold[..n],
            &ramp,
        );
        self.tank_tick = t;
        let s = &self.shared;
        s.tank_level.store(t.level.to_bits(), Ordering::Relaxed);
        s.tank_paid_sum
            .store(self.tank.paid_sum.to_bits(), Ordering::Relaxed);
        s.tank_acting_ticks
            .store(self.tank.acting_ticks, Ordering::Relaxed);
        let mut flags = if t.acting {
            Telemetry::FLAG_TANK_ACTING
        } else {
            0
        };
        if t.scale <= 0.0
            && mix.ticks_controller()
            && self.lifecycle == Lifecycle::Running
            && !self.tank_drained_reported
        {
            self.tank_drained_reported = true;
            self.report(RtReport::TankDrained {
                level: t.level,
                plant_seq: sample.seq,
            });
        }
        let Some(a) = self
            .sources
            .active
            .as_ref()
            .filter(|_| self.lifecycle == Lifecycle::Running && mix.uses_active())
        else {
            // Not checked: the next check's acceleration must not span this tick.
            self.monitor.forget_state();
            return flags;
        };
        self.monitor
            .select(a.mechanism_id, a.controller.mechanism().name(), &a.watch);
        let out = a.controller.output();
        let e = out.n_ext.min(trocar_protocol::MAX_EXTENSION);
        let observed = Observed {
            q,
            qd,
            ext_q: &out.ext_q[..e],
            ext_qd: &out.ext_qd[..e],
            stored: blended.energy,
            limited: self.last_limited,
            defect: t.defect,
            dt: sample.dt,
            check_acceleration: mix.from != Source::Hold && mix.to != Source::Hold,
        };
        if let Some(b) = self.monitor.check(&observed, &self.model, &mut self.data) {
            flags |= Telemetry::FLAG_MONITOR_BREACH;
            self.breach = Some(b);
            let s = &self.shared;
            s.monitor_value.store(b.value.to_bits(), Ordering::Relaxed);
            s.monitor_limit.store(b.limit.to_bits(), Ordering::Relaxed);
            s.monitor_bound.store(b.bound as u32, Ordering::Relaxed);
            s.monitor_index.store(b.index, Ordering::Relaxed);
            s.monitor_breaches
                .store(self.monitor.breaches, Ordering::Release);
            self.report(RtReport::MonitorBreach {
                breach: b,
                plant_seq: sample.seq,
            });
            // Hold now, disarmed until `arm`: this tick already answers with the hold.
            self.armed = false;
            self.enter_hold_now(Lifecycle::SafeHold, HoldReason::Diverged, sample.seq);
            let hold_mix = Mix {
                from: Source::Hold,
                to: Source::Hold,
                w: 1.0,
            };
            *blended = self.sources.blend(hold_mix, n);
            self.tank.hold_now(&mut blended.control[..n], &hold[..n]);
        }
        flags
    }

    /// Tells the tank which control torque this tick sends (after safety, `g` excluded).
    pub(super) fn record_sent(&mut self, blended: &Blended) {
        let n = self.cfg.n;
        let mut control = [0.0; MAX_JOINTS];
        for ((c, t), f) in control[..n]
            .iter_mut()
            .zip(&self.tau)
            .zip(&blended.feedforward)
        {
            *c = t - f;
        }
        self.tank.record_sent(&control[..n]);
    }
}
