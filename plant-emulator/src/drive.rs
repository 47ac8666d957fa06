//! The two drive boards: each hears the VoltageCommand (its own alive
//! check), keeps a watchdog that disarms its bridge when commands stop
//! (ODrive's rule: every command feeds it, an expired one disarms the
//! motor), holds its wheel with the parking brake while the bridge is off,
//! and reports its battery voltage. The bus is heard here too (the
//! daemon's status and reference, for the trace).

use crate::{Emulator, FaultKind, TX_SUP_L, TX_SUP_R};
use can_bus::{Bus, Received};
use can_proto::defs;
use can_proto::{CounterCheck, DaemonStatus, DriveReference, DriveSupply, Side, VoltageCommand};
use epw_model::{L, R};
use serde::Serialize;

/// One drive board's state.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct DriveBoard {
    /// When the last valid command arrived, s (emulator time).
    pub last_valid_s: Option<f64>,
    /// The voltage it applies, V.
    pub voltage_v: f64,
    /// Its bridge is enabled.
    pub enabled: bool,
    /// Its watchdog has tripped.
    pub watchdog_tripped: bool,
    /// The last valid command asked to let the brake go (with Enable).
    pub release_brake: bool,
    /// Its parking brake holds: it engages `brake_engage_ms` after the
    /// bridge switches off or `ReleaseBrake` goes, and lets go
    /// `brake_release_ms` after both are on.
    pub brake_applied: bool,
    /// When the brake began to change towards the bridge's state, s.
    pub brake_change_since_s: Option<f64>,
}

impl Emulator {
    /// Hears every frame waiting: commands for the drives, the daemon's
    /// status and reference; counts what it ignores or refuses.
    pub(crate) fn drain(&mut self, bus: &mut impl Bus, t: f64) {
        while let Ok(Some(item)) = bus.try_recv() {
            self.counters.frames_rx += 1;
            let Received::Frame(frame) = item else {
                self.counters.ignored += 1;
                continue;
            };
            if self.cia402_hears(&frame, t) {
                continue;
            }
            if frame.id == defs::VOLTAGE_COMMAND.id && self.cia402.is_some() {
                // CiA 402 drives do not take the native command.
                self.counters.ignored += 1;
            } else if frame.id == defs::VOLTAGE_COMMAND.id {
                match VoltageCommand::decode(&frame) {
                    Ok(cmd) => {
                        for w in [R, L] {
                            match self.checkers[w].check(cmd.counter) {
                                CounterCheck::Repeated | CounterCheck::Jump { .. } | CounterCheck::Invalid => {
                                    self.counters.commands_out_of_sequence += 1;
                                    continue;
                                }
                                _ => {}
                            }
                            let d = &mut self.drives[w];
                            d.last_valid_s = Some(t);
                            if cmd.enable {
                                d.watchdog_tripped = false;
                            }
                            d.enabled = cmd.enable && !d.watchdog_tripped;
                            d.release_brake = d.enabled && cmd.release_brake;
                            d.voltage_v = if d.enabled { cmd.voltage_v[w] } else { 0.0 };
                            self.counters.commands_applied += 1;
                        }
                    }
                    Err(_) => self.counters.commands_rejected += 1,
                }
            } else if frame.id == defs::SEAT_COMMAND.id {
                self.seat_command(&frame, t);
            } else if frame.id == defs::DAEMON_STATUS.id {
                if let Ok(s) = DaemonStatus::decode(&frame) {
                    self.last_daemon_status = Some(s);
                }
            } else if frame.id == defs::DRIVE_REFERENCE.id {
                match DriveReference::decode(&frame) {
                    Ok(r) => self.last_reference = Some((t, r.omega_rad_s)),
                    Err(_) => self.counters.references_rejected += 1,
                }
            } else {
                self.counters.ignored += 1;
            }
        }
    }

    /// Each drive's watchdog at emulator time `t`: stale once a whole
    /// timeout has passed since the period that received the last valid
    /// command (≥, to a nanosecond: the periods' times are sums of floats),
    /// so it trips within the timeout plus one period of the command's
    /// arrival; a tripped drive applies nothing and lets its brake hold.
    pub(crate) fn run_watchdogs(&mut self, t: f64) {
        let timeout = self.cfg.command_timeout_ms * 1e-3;
        for d in &mut self.drives {
            let stale = d.last_valid_s.is_none_or(|s| t - s >= timeout - 1e-9);
            if stale && t > timeout {
                if !d.watchdog_tripped {
                    self.counters.watchdog_trips += 1;
                }
                d.watchdog_tripped = true;
                d.enabled = false;
                d.release_brake = false;
                d.voltage_v = 0.0;
            }
        }
    }

    /// Each parking brake moves towards what its drive asks (holds while the
    /// bridge is off or `ReleaseBrake` is not set, lets go while both are
    /// on) once the change has lasted its delay.
    pub(crate) fn update_brakes(&mut self, t: f64) {
        let (engage_s, release_s) = (self.cfg.brake_engage_ms * 1e-3, self.cfg.brake_release_ms * 1e-3);
        for d in &mut self.drives {
            let want = !d.enabled || !d.release_brake;
            if want == d.brake_applied {
                d.brake_change_since_s = None;
                continue;
            }
            let since = *d.brake_change_since_s.get_or_insert(t);
            let delay = if want { engage_s } else { release_s };
            if t - since >= delay - 1e-9 {
                d.brake_applied = want;
                d.brake_change_since_s = None;
            }
        }
    }

    /// The drives' measured battery voltage (DriveSupply), at its period.
    pub(crate) fn send_supply(&mut self, bus: &mut impl Bus, t: f64) {
        if t + 1e-9 >= self.next_supply_s {
            self.next_supply_s = t + self.cfg.supply_period_ms * 1e-3;
            if !self.fault_on(t, |k| matches!(k, FaultKind::StopSupply)) {
                let v = self.supply_v();
                for (side, stream) in [(Side::R, TX_SUP_R), (Side::L, TX_SUP_L)] {
                    let counter = self.next_counter(stream, t);
                    self.send(bus, &DriveSupply { side, counter, battery_v: v }.encode());
                }
            }
        }
    }
}
