//! The joystick module: the stick (the scenario's timeline, or held by a
//! command), its reset, profile and autonomy buttons, the drive inhibit inputs, and
//! the emergency stop it sends.

use crate::{Emulator, FaultKind, TX_ATT, TX_ESTOP, TX_INH, TX_JOY};
use can_bus::Bus;
use can_proto::defs::Node;
use can_proto::{AttendantJoystick, DriveInhibit, EmergencyStop, Joystick, StopReason};
use epw_model::JoystickPosition;

impl Emulator {
    pub(crate) fn joystick_at(&mut self, t: f64) -> JoystickPosition {
        if let Some(p) = self.joystick_override {
            return p;
        }
        match &self.scenario {
            Some(s) => s.joystick_at(&mut self.joystick_cursor, t),
            None => JoystickPosition::CENTRE,
        }
    }

    /// The joystick module's stick frame, at its period.
    pub(crate) fn send_joystick(&mut self, bus: &mut impl Bus, t: f64) {
        // While a scenario's alternative input plays the timeline, the
        // joystick is held full right whenever the timeline deflects: a
        // decoy the chair must not follow.
        let stick = self.joystick_at(t);
        let stick = if self.input_plays() && stick != JoystickPosition::CENTRE { JoystickPosition { x: 1.0, y: 0.0 } } else { stick };
        if t + 1e-9 >= self.next_joystick_s {
            self.next_joystick_s = t + self.cfg.joystick_period_ms * 1e-3;
            self.last_joystick = stick;
            if !self.fault_on(t, |k| matches!(k, FaultKind::StopJoystick)) {
                let counter = self.next_counter(TX_JOY, t);
                let j = Joystick {
                    counter,
                    x: stick.x,
                    y: stick.y,
                    reset_button: t < self.reset_until_s,
                    profile_button: t < self.profile_until_s,
                    autonomy_button: t < self.autonomy_until_s,
                };
                self.send_stream(bus, TX_JOY, j.encode(), t);
            }
        }
    }

    /// The attendant's joystick module, at the joystick's period, while it
    /// is fitted (`PlantCommand::AttendantJoystick`).
    pub(crate) fn send_attendant(&mut self, bus: &mut impl Bus, t: f64) {
        let Some(stick) = self.attendant else { return };
        if t + 1e-9 >= self.next_attendant_s {
            self.next_attendant_s = t + self.cfg.joystick_period_ms * 1e-3;
            let counter = self.next_counter(TX_ATT, t);
            let a = AttendantJoystick { counter, x: stick.x, y: stick.y, control_button: t < self.attendant_until_s };
            self.send(bus, &a.encode());
        }
    }

    /// The joystick module's drive inhibit inputs (the control socket's,
    /// with the scenario's inhibit faults over them), at their period.
    pub(crate) fn send_inhibit(&mut self, bus: &mut impl Bus, t: f64) {
        if t + 1e-9 >= self.next_inhibit_s {
            self.next_inhibit_s = t + self.cfg.inhibit_period_ms * 1e-3;
            let mut set = self.inhibit;
            for k in self.faults_now(t) {
                if let FaultKind::Inhibit(i) = k {
                    set = set.or(i);
                }
            }
            self.last_inhibit = set;
            if !self.fault_on(t, |k| matches!(k, FaultKind::StopInhibit)) {
                let counter = self.next_counter(TX_INH, t);
                let m = DriveInhibit { counter, charger: set.charger, seat_raised: set.seat_raised, external: set.external };
                self.send(bus, &m.encode());
            }
        }
    }

    /// The joystick node's EmergencyStop, every 20 ms while the fault holds.
    pub(crate) fn send_emergency_stop(&mut self, bus: &mut impl Bus, t: f64) {
        if self.fault_on(t, |k| matches!(k, FaultKind::EmergencyStop)) && t + 1e-9 >= self.next_estop_s {
            self.next_estop_s = t + 0.020;
            let counter = self.next_counter(TX_ESTOP, t);
            let e = EmergencyStop { counter, source: Node::Joystick.id(), reason: StopReason::Test };
            self.send(bus, &e.encode());
        }
    }
}
