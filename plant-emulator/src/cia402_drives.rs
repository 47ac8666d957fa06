//! The chair's drives as CiA 402 drives (`drives = "cia402"`): each
//! period every drive senses its wheel (speed, current, angle, the
//! battery's terminal voltage) and sets its bridge by its current loop;
//! its brake holds while its bridge is off (the boards' brake timing);
//! what it sends goes on the bus after the period, as the native boards'
//! feedback does. The feedback faults act on a drive's frames: dropped
//! feedback silences the drive (its PDOs, heartbeats and EMCYs), stopped
//! heartbeats drop its heartbeats; the sensor faults on what the drive
//! senses (its current loop and its actual values).

use crate::{Emulator, FaultKind, TX_FB_L, TX_FB_R};
use can_bus::Bus;
use can_proto::Frame;
use epw_model::{L, R};

impl Emulator {
    /// Whether a frame is for the CiA 402 drives (NMT, SYNC, SDO requests,
    /// RPDOs, the master's heartbeat).
    pub(crate) fn cia402_hears(&mut self, frame: &Frame, t: f64) -> bool {
        use can_proto::canopen::{CobKind, classify};
        let Some(drives) = self.cia402.as_deref_mut() else { return false };
        match classify(frame.id) {
            Some(CobKind::Nmt | CobKind::Sync | CobKind::SdoRx(_) | CobKind::Rpdo(..) | CobKind::Heartbeat(_)) => {
                for d in drives.iter_mut() {
                    d.hear(frame, t);
                }
                true
            }
            _ => false,
        }
    }

    /// Each drive's period from `t`: its sensed wheel, its bridge voltage.
    pub(crate) fn step_cia402(&mut self, t: f64, period: f64) {
        let st = self.plant.output().state;
        let supply_v = self.supply_v();
        let mut faults = [None; 2];
        for (w, stream) in [(R, TX_FB_R), (L, TX_FB_L)] {
            if !self.scenario_faults.is_empty() || self.runtime_faults.iter().any(Option::is_some) {
                for k in self.faults_now(t) {
                    if let FaultKind::DriveFault { target, error_code } = k
                        && Self::targets(target, stream)
                    {
                        faults[w] = Some(error_code);
                    }
                }
            }
        }
        // The drive's own sensors: a dead current sensor reads 0 (its
        // current loop then runs open, and its following error sees it); a
        // stuck one holds its reading; a stuck encoder holds the angle and
        // reads no speed.
        let mut sensed = [R, L].map(|w| crate::cia402::Sensed {
            omega_rad_s: st.omega_rad_s[w],
            current_a: st.current_a[w],
            position_rad: st.theta_rad[w],
            supply_v,
        });
        for (w, stream) in [(R, TX_FB_R), (L, TX_FB_L)] {
            let bits = self.sensor_faults(t, stream);
            let x = &mut sensed[w];
            let stuck = &mut self.stuck_cia402[w];
            if bits & 1 != 0 {
                x.current_a = 0.0;
            }
            stuck.0 = if bits & 2 != 0 { Some(stuck.0.unwrap_or(x.current_a)) } else { None };
            stuck.1 = if bits & 4 != 0 { Some(stuck.1.unwrap_or(x.position_rad)) } else { None };
            if let Some(i) = stuck.0 {
                x.current_a = i;
            }
            if let Some(p) = stuck.1 {
                x.position_rad = p;
                x.omega_rad_s = 0.0;
            }
        }
        let Some(drives) = self.cia402.as_deref_mut() else { return };
        for w in [R, L] {
            if let Some(code) = faults[w] {
                drives[w].inject_fault(code);
            }
        }
        for w in [R, L] {
            let sensed = sensed[w];
            let u = drives[w].step(t, period, sensed);
            let on = drives[w].torque_on();
            let b = &mut self.drives[w];
            b.enabled = on;
            b.release_brake = on;
            b.voltage_v = u;
            b.last_valid_s = Some(t);
        }
    }

    /// What the drives sent in the period that began at `t`, after the
    /// feedback faults.
    pub(crate) fn send_cia402(&mut self, bus: &mut impl Bus, t: f64) {
        let mut frames: [Option<(usize, Frame)>; 32] = [None; 32];
        let mut n = 0;
        if let Some(drives) = self.cia402.as_deref_mut() {
            for (w, d) in drives.iter_mut().enumerate() {
                for f in d.outbox.drain(..) {
                    if n < frames.len() {
                        frames[n] = Some((w, f));
                        n += 1;
                    } else {
                        self.counters.tx_errors += 1;
                    }
                }
            }
        }
        for (w, f) in frames.iter().take(n).flatten().copied() {
            let stream = if w == R { TX_FB_R } else { TX_FB_L };
            let silent = self.fault_on(t, |k| matches!(k, FaultKind::DropFeedback { target } if Self::targets(*target, stream)));
            let heartbeat = f.id & 0x780 == 0x700;
            let no_heartbeats = heartbeat && self.fault_on(t, |k| matches!(k, FaultKind::StopHeartbeats));
            if !silent && !no_heartbeats {
                self.send(bus, &f);
            }
        }
    }
}
