//! The drives' MotorFeedback: encoder counts and measured current (its
//! quantum, noise and offset) at the end of each period, sent at once or
//! after the configured delay and jitter, in order per drive.

use crate::{Emulator, FaultKind, TX_FB_L, TX_FB_R};
use can_bus::Bus;
use can_proto::{DriveFlags, Frame, MotorFeedback, Side};
use epw_model::{L, R};

impl Emulator {
    /// The drives' feedback frames for the state `out` at the end of the
    /// period that began at `t`.
    pub(crate) fn send_feedback(&mut self, bus: &mut impl Bus, t: f64, out: &epw_model::PlantOutput) {
        let st = out.state;
        for (w, side, stream) in [(R, Side::R, TX_FB_R), (L, Side::L, TX_FB_L)] {
            let dropped = self.fault_on(t, |k| matches!(k, FaultKind::DropFeedback { target } if Self::targets(*target, stream)));
            if dropped {
                continue;
            }
            let over = self.fault_on(t, |k| matches!(k, FaultKind::OverCurrent { target } if Self::targets(*target, stream)));
            let turns = st.theta_rad[w] / core::f64::consts::TAU * self.cfg.counts_per_rev as f64;
            let mut counts = (turns.floor() as i64).rem_euclid(1i64 << 32) as u32;
            let mut current_a = if over { 1.2 * self.cfg.drive_over_current_a } else { self.quantise_current(st.current_a[w]) };
            // Sensor faults: a dead current sensor reads 0; a stuck one, and
            // a stuck encoder, hold what they read at the fault's onset.
            let sensor = self.sensor_faults(t, stream);
            if sensor & 1 != 0 {
                current_a = 0.0;
            }
            let stuck = &mut self.stuck_sensors[w];
            stuck.0 = if sensor & 2 != 0 { Some(stuck.0.unwrap_or(current_a)) } else { None };
            stuck.1 = if sensor & 4 != 0 { Some(stuck.1.unwrap_or(counts)) } else { None };
            if let Some(i) = stuck.0 {
                current_a = i;
            }
            if let Some(c) = stuck.1 {
                counts = c;
            }
            let flags = DriveFlags {
                watchdog_tripped: self.drives[w].watchdog_tripped,
                over_current: over || current_a.abs() > self.cfg.drive_over_current_a,
                under_voltage: false,
                over_temperature: self.fault_on(t, |k| matches!(k, FaultKind::DriveFault { target, .. } if Self::targets(*target, stream))),
            };
            let counter = self.next_counter(stream, t);
            let fb = MotorFeedback { side, counter, position_counts: counts, current_a, flags };
            if self.cfg.feedback_delay_ms > 0.0 || self.cfg.feedback_jitter_ms > 0.0 {
                self.delay_feedback(bus, w, stream, fb.encode(), t);
            } else {
                self.send_stream(bus, stream, fb.encode(), t);
            }
        }
    }

    /// The sensor faults on drive `stream` at `t`: bit 0 its current
    /// sensor dead, bit 1 stuck, bit 2 its encoder stuck.
    pub(crate) fn sensor_faults(&self, t: f64, stream: usize) -> u8 {
        let on = |k: &FaultKind| -> u8 {
            match k {
                FaultKind::DeadCurrentSensor { target } if Self::targets(*target, stream) => 1,
                FaultKind::StuckCurrentSensor { target } if Self::targets(*target, stream) => 2,
                FaultKind::StuckEncoder { target } if Self::targets(*target, stream) => 4,
                _ => 0,
            }
        };
        if self.scenario_faults.is_empty() && self.runtime_faults.iter().all(Option::is_none) {
            0
        } else {
            self.faults_now(t).fold(0, |acc, k| acc | on(&k))
        }
    }

    /// Holds a drive's feedback frame for its delay (in order per drive); a
    /// full queue sends it at once (counted as a send error).
    fn delay_feedback(&mut self, bus: &mut impl Bus, w: usize, stream: usize, mut frame: Frame, t: f64) {
        let period = self.cfg.period_ms * 1e-3;
        let jitter = if self.cfg.feedback_jitter_ms > 0.0 { self.cfg.feedback_jitter_ms * 1e-3 * self.rng.uniform() } else { 0.0 };
        let due = (t + period + self.cfg.feedback_delay_ms * 1e-3 + jitter).max(self.last_due_s[w]);
        self.last_due_s[w] = due;
        // The frame faults apply as it is made (its stream's, at its time).
        self.apply_frame_faults(&mut frame, stream, t);
        match self.delayed.iter_mut().find(|s| s.is_none()) {
            Some(slot) => *slot = Some((due, frame)),
            None => {
                self.counters.tx_errors += 1;
                self.send(bus, &frame);
            }
        }
    }

    /// Sends the delayed frames that are due by `now`, oldest first.
    pub(crate) fn send_due_feedback(&mut self, bus: &mut impl Bus, now: f64) {
        loop {
            let mut best: Option<(usize, f64)> = None;
            for (i, s) in self.delayed.iter().enumerate() {
                if let Some((due, _)) = s
                    && *due <= now + 1e-9
                    && best.is_none_or(|(_, b)| *due < b)
                {
                    best = Some((i, *due));
                }
            }
            let Some((i, _)) = best else { break };
            if let Some((_, f)) = self.delayed[i].take() {
                self.send(bus, &f);
            }
        }
    }

    fn quantise_current(&mut self, i: f64) -> f64 {
        let i = i + self.cfg.current_offset_a;
        let noisy = if self.cfg.current_noise_a > 0.0 { i + self.cfg.current_noise_a * self.rng.gaussian() } else { i };
        let q = self.cfg.current_quantum_a;
        if q > 0.0 { (noisy / q).round() * q } else { noisy }
    }
}
