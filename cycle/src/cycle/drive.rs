//! The drive logic, between the input and the output stage: from the
//! input image to this cycle's command. The measurement, the armature
//! residual, standstill travel, the battery and the inhibit inputs, then
//! the supervisor, the profile switch, the brakes, and the command from the
//! cycle's [`ControlSource`].

use super::{CRAWL_M_S, ControlSource, Decision, EnvelopeStatus, HOLD_DEADBAND_RAD, MIN_ACCEL_M_S2, ScanCycle, TimingInput};
use crate::battery::BatteryLoad;
use crate::supervisor::{Action, SupervisorInput};
use can_proto::{BatteryLevel, FaultCode, InhibitFlags, SupervisorState};
use epw_control::{ControlInput, ControllerKind, JoystickPosition, Measurement, WheelReference};
use epw_model::thermal::Windings;

/// The armature fit's resistance factor is taken as the cold winding's once
/// its standard deviation is below this (±5 K of copper).
const CREDIBLE_RA_SIGMA: f64 = 0.02;

/// One cycle's measurement and what came with it.
#[derive(Debug, Clone, Copy, Default)]
struct Measured {
    m: Measurement,
    feedback_age_s: [Option<f64>; 2],
    drive_fault: Option<FaultCode>,
    rate_error: f64,
}

impl ScanCycle {
    /// The drive logic of one cycle, in order: measure, supervise, switch
    /// profile, sequence the brakes, make the command.
    pub(super) fn drive(&mut self, now_s: f64, dt: f64, rejected: u32, timing: TimingInput) -> Decision {
        let hold_s = self.supervisor.config().emergency_stop_hold_ms * 1e-3;
        self.input.image.emergency_stop = self.input.image.emergency_stop_s.is_some_and(|t| now_s - t <= hold_s);
        self.reset_cia402_faults(now_s, timing.reset_request);
        let measured = self.measure(now_s);
        self.last_omega_rad_s = measured.m.omega_rad_s;
        self.update_residual(&measured.m, dt);
        self.update_windings(&measured.m, dt);
        self.update_standstill_travel(&measured.m, dt);
        self.update_roll_back(&measured.m, dt);
        self.update_battery_and_inhibit(measured.m.current_a, now_s, dt);
        self.update_seat_sense(now_s, timing.reset_request);
        self.update_envelope(&measured.m);
        self.odometry.advance(measured.m.omega_rad_s, self.params.wheel_radius_m, self.params.track_width_m, dt);
        self.update_user_input(now_s);
        self.switch_control(now_s);
        self.arbitrate(now_s);
        let input = self.supervisor_input(&measured, rejected, timing, now_s);
        let (action, transition) = self.supervisor.step(&input, dt);
        self.input.image.foreign_command = false;
        self.switch_profile(self.input.image.joystick.is_some_and(|(j, _)| j.profile_button));
        let (jx, jy) = input.joystick_xy;
        let stick = JoystickPosition { x: jx, y: jy };
        let testing = !self.source.judged_against_model();
        // The brakes: a controlled stop's end waits (as Hold) until they
        // have closed; the shaper waits until they have opened.
        let rest = self.supervisor.config().rest_speed_rad_s;
        let wheels_still = measured.m.omega_rad_s.iter().all(|w| w.abs() < rest);
        let at_rest = self.shaper.at_rest() && wheels_still && !testing;
        let autonomy = self.arbitration.engaged.then_some(self.arbitration.demand);
        let wants_to_move = self.shaper.demand(stick) != (0.0, 0.0)
            || testing
            || autonomy.is_some_and(|(v, w)| self.shaper.limit_demand(v, w) != (0.0, 0.0));
        // Creeping while the motors alone hold it (a heavier user than
        // configured on a ramp): park on the brakes at half the travel the
        // supervisor allows, before it has to fault.
        if action == Action::Hold && input.standstill_travel_m > 0.5 * self.supervisor.config().standstill_motion_m {
            self.brake.park_now(now_s);
        }
        // A commissioning test moves the wheels from Ready: to the brakes it is a drive.
        let brake_action = if testing && action == Action::Hold { Action::Drive } else { action };
        let motion = crate::brake::Motion {
            was_enabled: self.output.last_enable,
            at_rest,
            wheels_still,
            wheel_speed_rad_s: measured.m.omega_rad_s[0].abs().max(measured.m.omega_rad_s[1].abs()),
            wants_to_move,
        };
        let mut b = self.brake.step(now_s, brake_action, transition, motion);
        if brake_action != action && b.action == brake_action {
            b.action = action;
        }
        let action = b.action;
        let (reference, voltage_v, enable) = match self.source {
            ControlSource::Test { voltage_v }
                if matches!(action, Action::Hold | Action::Drive) && self.supervisor.state() == SupervisorState::Ready && b.may_move =>
            {
                self.last_action = action;
                self.last_controller_invalid = false;
                let lim = self.battery_status.limit_v;
                (WheelReference::default(), [voltage_v[0].clamp(-lim[0], lim[0]), voltage_v[1].clamp(-lim[1], lim[1])], true)
            }
            _ => self.control(action, &measured.m, stick, autonomy, b.may_move, dt),
        };
        // No voltage step when the bridges come on (the ramp), nor when
        // they go off (the hand-over to the closed brakes).
        let voltage_v = self.brake.slew(enable, self.output.last_enable, voltage_v, dt).map(|v| v * b.torque_scale);
        // The seat moves only with the chair at standstill, nothing asking
        // it to drive (after this cycle's decision: a deflection stops the
        // seat in the cycle it is heard) and parked on its brakes for
        // `SEAT_PARKED_S`: a seat request at rest parks it now. (The inputs
        // sweep found the seat moving while the position hold corrected a
        // creep at 1 cm/s on 12°, and while a chair that had just stopped
        // on 12° down still settled on its brakes at 1 cm/s.)
        let seat_permit = {
            use crate::seating::SeatPermit;
            let still = self.supervisor.at_standstill() && at_rest && !wants_to_move;
            let parked = still && self.brake.state() == crate::brake::BrakeState::Engaged;
            self.parked_since_s = if parked { self.parked_since_s.or(Some(now_s)) } else { None };
            if !still {
                SeatPermit::Refused
            } else if self.parked_since_s.is_some_and(|t| now_s - t >= crate::seating::SEAT_PARKED_S) {
                SeatPermit::Granted
            } else {
                if crate::seating::Seat::requested(&self.seating_cfg, self.input.image.seat_request, now_s) {
                    self.brake.park_now(now_s);
                }
                SeatPermit::Pending
            }
        };
        let seat_moves = self.update_seat_command(now_s, seat_permit);
        Decision {
            action,
            transition,
            reference,
            measurement: measured.m,
            voltage_v,
            enable,
            release_brake: enable && b.release_brake,
            seat_moves,
        }
    }

    /// The seat's sensors judged (`crate::seating::Seat::sense`): above a
    /// top band, silent or implausible, the seat inhibits driving (the
    /// `seat_raised` flag, with DriveInhibit's own SeatRaised for a chair
    /// that has only a seat switch); its speed cap goes to the shaper with
    /// the envelope's (`update_envelope`). A reset (the joystick's button
    /// or the socket's) clears an implausible seat that reads plausible.
    fn update_seat_sense(&mut self, now_s: f64, reset_request: bool) {
        let reset = reset_request || self.input.image.joystick.is_some_and(|(j, _)| j.reset_button);
        let sense = self.seat.sense(&self.seating_cfg, self.input.image.seat_status, now_s, reset);
        self.inhibit_flags.seat_raised |= sense.inhibits();
    }

    /// Each seat actuator's move this cycle from the user's request, and
    /// what happened counted.
    fn update_seat_command(&mut self, now_s: f64, permit: crate::seating::SeatPermit) -> [can_proto::SeatMove; 4] {
        let (moves, e) = self.seat.command(&self.seating_cfg, self.input.image.seat_request, permit, now_s);
        let c = &mut self.counters;
        c.seat_moves += u64::from(e.started);
        c.seat_refused += u64::from(e.refused);
        c.seat_memory_landed += u64::from(e.landed);
        c.seat_implausible += u64::from(e.implausible);
        moves
    }

    /// Attendant control (issue 26): the attendant's take-control button
    /// (an edge: to the attendant, and back) or the socket's request passes
    /// control only at standstill (the supervisor and the references at
    /// rest), with the receiving joystick heard within the joystick timeout
    /// and centred, and no autonomy driving; otherwise refused and counted.
    fn switch_control(&mut self, now_s: f64) {
        let image = &self.input.image;
        let button = image.attendant.is_some_and(|(a, _)| a.control_button);
        let edge = button && !self.last_control_button;
        self.last_control_button = button;
        let Some(to_attendant) = self.control_request.take().or(edge.then_some(!self.attendant_control)) else { return };
        if to_attendant == self.attendant_control {
            return;
        }
        let c = self.supervisor.config();
        let (band, timeout_s) = (c.neutral_band, c.joystick_timeout_ms * 1e-3);
        let receiving = if to_attendant { image.attendant.map(|(a, t)| (a.x, a.y, t)) } else { image.joystick.map(|(j, t)| (j.x, j.y, t)) };
        let ready = receiving.is_some_and(|(x, y, t)| now_s - t <= timeout_s && x.abs() <= band && y.abs() <= band);
        let standstill = self.supervisor.at_standstill() && self.shaper.at_rest();
        if standstill && ready && !self.arbitration.engaged {
            self.attendant_control = to_attendant;
            self.counters.control_changes += 1;
        } else {
            self.counters.control_refused += 1;
        }
    }

    /// The active profile's input made into a deflection (`crate::inputs`),
    /// from the input image, with the supervisor's state as the last cycle
    /// left it: the joystick as it is; a switch array or sip-and-puff
    /// debounced (stepped on each new frame, at its time, so a press counts
    /// once two frames `debounce_ms` apart agree) and through its drive
    /// mode; a head array's pads. An alternative input's stop switch (where
    /// `[inputs] stop_switch`) reads open: a stop, and nothing latched.
    fn update_user_input(&mut self, now_s: f64) {
        use crate::inputs::{HeadEvent, Held, LatchEvent};
        use can_proto::InputKind;
        let p = self.profiles.input(self.active_profile);
        let c = self.inputs_cfg;
        let timeout_s = c.timeout_s(p.kind, self.supervisor.config().joystick_timeout_ms);
        let st = &mut self.input_state;
        if st.kind != Some(p.kind) {
            *st = super::InputState { kind: Some(p.kind), ..Default::default() };
        }
        let image = &self.input.image;
        let moving_allowed = matches!(self.supervisor.state(), SupervisorState::Ready | SupervisorState::Driving);
        let standstill = self.supervisor.at_standstill() && self.shaper.at_rest();
        let mut u = super::UserInput { input: p, timeout_s, ..super::UserInput::default() };
        let heard = |t: f64| now_s - t <= timeout_s;
        match p.kind {
            InputKind::Joystick => {
                if let Some((j, t)) = image.joystick {
                    (u.xy, u.heard_s) = ((j.x, j.y), Some(t));
                }
            }
            InputKind::Switches | InputKind::SipPuff => {
                let (frame, debounce_ms) = if p.kind == InputKind::Switches {
                    let f = image.switches.map(|(m, t)| (Held::from(&m), m.stop_switch_closed, t));
                    (f, c.debounce_ms)
                } else {
                    let f = image.sip_puff.map(|(m, t)| (crate::inputs::classify_sip_puff(m.pressure_pa, &c), m.stop_switch_closed, t));
                    (f, c.sip_puff_settle_ms)
                };
                u.heard_s = frame.map(|(_, _, t)| t);
                let live = frame.filter(|&(_, _, t)| heard(t));
                let (raw, closed) = live.map_or((Held::default(), false), |(h, closed, _)| (h, closed));
                u.stop_switch_open = c.stop_switch && live.is_some() && !closed;
                match live {
                    Some((h, _, t)) if st.last_frame_s != Some(t) => {
                        st.last_frame_s = Some(t);
                        st.debounced.step(h, t, debounce_ms * 1e-3);
                    }
                    Some(_) => {}
                    None => st.debounced.reset(),
                }
                let may_drive = moving_allowed && live.is_some() && !u.stop_switch_open;
                let step = st.drive.step(p.mode, raw, st.debounced.held(), may_drive, now_s, &c);
                (u.xy, u.latched, u.scan_offer) = (step.xy, step.latched, step.offer);
                match step.event {
                    Some(LatchEvent::Latched) => self.counters.latches += 1,
                    Some(LatchEvent::Cancelled) => self.counters.latch_cancels += 1,
                    Some(LatchEvent::TimedOut) => self.counters.latch_timeouts += 1,
                    Some(LatchEvent::Aborted) => self.counters.latch_aborts += 1,
                    Some(LatchEvent::Renewed) | None => {}
                }
            }
            InputKind::HeadArray => {
                u.heard_s = image.head_array.map(|(_, t)| t);
                let live = image.head_array.filter(|&(_, t)| heard(t));
                u.stop_switch_open = c.stop_switch && live.is_some_and(|(m, _)| !m.stop_switch_closed);
                let may_drive = moving_allowed && live.is_some() && !u.stop_switch_open;
                let m = live.map(|(m, _)| m).unwrap_or_default();
                let (xy, event) = st.head.step(&m, standstill, may_drive, c.head_deadband);
                u.xy = xy;
                match event {
                    Some(HeadEvent::Toggled) => self.counters.head_reverse_toggles += 1,
                    Some(HeadEvent::Refused) => self.counters.head_reverse_refused += 1,
                    None => {}
                }
            }
        }
        u.head_reverse = st.head.reverse;
        self.user_input = u;
    }

    /// A profile asked for by the button (the next) or the socket, applied
    /// only at standstill with the references at rest.
    fn switch_profile(&mut self, button: bool) {
        let edge = button && !self.last_profile_button;
        self.last_profile_button = button;
        let want = self.profile_request.take().or(edge.then(|| (self.active_profile + 1) % self.profiles.len().max(1)));
        let Some(i) = want else { return };
        let standstill = self.supervisor.at_standstill() && self.shaper.at_rest();
        match self.profiles.get(i) {
            Some(l) if standstill => {
                if i != self.active_profile {
                    self.use_shaping(*l);
                    self.active_profile = i;
                    self.counters.profile_changes += 1;
                }
            }
            _ => self.counters.profile_refused += 1,
        }
    }

    /// A reset (the joystick's button held, or `epwd reset`) clears the
    /// CiA 402 master's latched faults whose causes have gone, before the
    /// supervisor asks in this cycle whether its DriveFault's cause has
    /// gone (cleared after it, the supervisor saw the fault still there on
    /// the reset's only edge, and stayed in Fault).
    fn reset_cia402_faults(&mut self, now_s: f64, reset_request: bool) {
        let reset = reset_request || self.input.image.joystick.is_some_and(|(j, _)| j.reset_button);
        if let Some(c) = self.cia402.as_deref_mut()
            && reset
        {
            c.master.clear_faults(now_s);
        }
    }

    /// The measurement from the input image: each drive's estimated speed
    /// (reset when its feedback is stale), current and flags, the tilt.
    fn measure(&mut self, now_s: f64) -> Measured {
        let age = |t: Option<f64>| t.map(|t| (now_s - t).max(0.0));
        let mut x = Measured::default();
        if let Some(c) = self.cia402.as_deref() {
            // CiA 402 drives: each one's own speed (0x606C) and torque
            // (0x6077, as the current k i that makes it), its TPDO1's age as
            // the feedback's, a fault the master latched as a drive fault.
            let timeout_s = self.supervisor.config().feedback_timeout_ms * 1e-3;
            for w in 0..2 {
                let l = &c.master.links[w];
                x.feedback_age_s[w] = age(l.tpdo1_s);
                let fresh = x.feedback_age_s[w].is_some_and(|a| a <= timeout_s);
                x.m.omega_rad_s[w] = if fresh { l.speed_at(now_s) } else { 0.0 };
                x.m.current_a[w] = l.torque_nm / self.params.k_nm_per_a;
            }
            x.drive_fault = c.master.fault().map(|_| FaultCode::DriveFault);
            if let Some((inc, _)) = self.input.image.inclinometer {
                x.m.pitch_rad = inc.pitch_rad;
                x.m.roll_rad = inc.roll_rad;
            }
            return x;
        }
        let mut resyncs = 0;
        for w in 0..2 {
            x.feedback_age_s[w] = age(self.input.image.feedback[w].map(|(_, t)| t));
            let fresh = x.feedback_age_s[w].is_some_and(|a| a * 1e3 <= self.supervisor.config().feedback_timeout_ms);
            let est = &mut self.input.estimators[w];
            if !fresh {
                est.reset();
            }
            x.m.omega_rad_s[w] = est.speed_at(now_s);
            resyncs += est.resyncs();
            x.rate_error = est.rate_ratio().map_or(x.rate_error, |r| x.rate_error.max((r - 1.0).abs()));
            if let Some((fb, _)) = self.input.image.feedback[w] {
                x.m.current_a[w] = fb.current_a;
                x.drive_fault = self.drive_fault(fb.flags).or(x.drive_fault);
            }
        }
        self.counters.feedback_resyncs = resyncs;
        if let Some((inc, _)) = self.input.image.inclinometer {
            x.m.pitch_rad = inc.pitch_rad;
            x.m.roll_rad = inc.roll_rad;
        }
        x
    }

    /// What a drive's flags say, the most specific first. A tripped
    /// watchdog counts only once Enable has been on for five cycles (it is
    /// set from before the first command).
    fn drive_fault(&self, f: can_proto::DriveFlags) -> Option<FaultCode> {
        if f.over_current {
            Some(FaultCode::OverCurrent)
        } else if f.under_voltage {
            Some(FaultCode::UnderVoltage)
        } else if f.over_temperature || (f.watchdog_tripped && self.output.enabled_cycles > 5) {
            Some(FaultCode::DriveFault)
        } else {
            None
        }
    }

    /// The armature-equation residual at low frequency, only while the
    /// bridges were on: `u − Ra i − k ω` beyond what each wheel's online
    /// fit of the equation ([`crate::armature`]) has learnt, low-pass
    /// filtered. (La di/dt is left out: it averages to nothing over the
    /// filter, and the transport delay between command and feedback makes it
    /// noise cycle by cycle.)
    fn update_residual(&mut self, m: &Measurement, dt: f64) {
        let p = &self.params;
        // With CiA 402 drives the armature is inside each drive, which closes
        // the current loop and judges its own sensors (its faults come as
        // EMCY and statusword): no residual here (docs/can-protocol.md).
        if self.output.last_enable && self.source.judged_against_model() && self.cia402.is_none() {
            let alpha = (dt / (self.supervisor.config().implausible_filter_ms * 1e-3)).min(1.0);
            let mut worst = 0.0f64;
            for w in 0..2 {
                let ra = p.ra_ohm * self.ra_scale[w];
                let r = self.armature[w].step(self.output.last_voltage_v[w], m.current_a[w], m.omega_rad_s[w], ra, p.k_nm_per_a, dt);
                // A NaN residual is the worst, not ignored.
                worst = if r.is_nan() || r.abs() > worst.abs() { r } else { worst };
            }
            self.residual_v += alpha * (worst - self.residual_v);
        } else {
            self.residual_v = 0.0;
        }
        self.last_current_a = m.current_a;
    }

    /// The windings' temperatures estimated from the measured currents (an
    /// I²t model with `[params]`' thermal keys, `epw_model::thermal`): the
    /// armature resistance the CLF's feed-forward and the plausibility
    /// residual use, and each wheel's current limit, which falls from no
    /// limit at `[supervisor] winding_derate_above_c` to the current the
    /// winding carries for ever at `winding_limit_c` (the way commercial
    /// controllers fold back, instead of tripping). Where the windings are
    /// not modelled (heat capacity 0) the temperature comes from the
    /// armature fit instead ([`crate::armature`]): its resistance factor,
    /// once credible (σ below `CREDIBLE_RA_SIGMA`), is taken as the winding
    /// at ambient, and its rise since then as copper's (0.393 %/K). Ra
    /// for the CLF stays `[params]`' there.
    fn update_windings(&mut self, m: &Measurement, dt: f64) {
        let p = &self.params;
        if Windings::modelled(p) {
            self.windings.step(p, m.current_a, dt);
            self.ra_scale = self.windings.ra_scale(p);
            self.controller.set_ra_scale(self.ra_scale);
        } else {
            let at_ambient = epw_model::thermal::ra_scale_at(p, p.ambient_c);
            for w in 0..2 {
                let fit = &self.armature[w];
                if self.armature_cold[w].is_none() && fit.ra_factor_sigma() < CREDIBLE_RA_SIGMA {
                    self.armature_cold[w] = Some(fit.ra_factor());
                }
                self.windings.temp_c[w] = match self.armature_cold[w] {
                    Some(cold) => p.ra_reference_c + (fit.ra_factor() / cold * at_ambient - 1.0) / epw_model::thermal::COPPER_PER_K,
                    None => p.ambient_c,
                };
            }
        }
        let c = self.supervisor.config();
        let (above, limit) = (c.winding_derate_above_c, c.winding_limit_c);
        let ra_hot = p.ra_ohm * epw_model::thermal::ra_scale_at(p, limit);
        let continuous_a = ((limit - p.ambient_c).max(0.0) / (p.winding_thermal_resistance_k_per_w * ra_hot)).sqrt();
        for w in 0..2 {
            let t = self.windings.temp_c[w];
            let stall_a = p.battery_v / (p.ra_ohm * self.ra_scale[w]);
            self.current_limit_a[w] = if t <= above {
                f64::INFINITY
            } else if t >= limit {
                continuous_a
            } else {
                let s = (t - above) / (limit - above);
                stall_a + s * (continuous_a - stall_a)
            };
        }
    }

    /// Position hold at standstill (issue 24): while the references are at
    /// rest and the motors alone hold the chair (Ready, or Driving with the
    /// stick let go), a PI loop on each wheel's travel beyond `HOLD_DEADBAND_RAD` bends its
    /// speed reference back (`−Kp e − Kp²/4 ∫e`, critically damped, `Kp` =
    /// `[supervisor] position_hold_per_s`), so a chair heavier than
    /// configured holds a slope within its envelope instead of creeping
    /// until the brakes close. Outside the law: Eq. 26 is as the paper
    /// has it, only its reference moves; a chair that holds by itself (the
    /// configured one) never leaves the deadband and sees nothing.
    fn hold_position(&mut self, action: Action, reference: &mut WheelReference, dt: f64) {
        let kp = self.supervisor.config().position_hold_per_s;
        if !matches!(action, Action::Hold | Action::Drive)
            || kp <= 0.0
            || !self.holding_at_rest
            || self.cfg.controller == ControllerKind::OpenLoop
        {
            self.hold_integral_rad_s = [0.0; 2];
            return;
        }
        let travel = self.hold_travel_rad;
        for w in 0..2 {
            let e = if travel[w].abs() > HOLD_DEADBAND_RAD { travel[w] - HOLD_DEADBAND_RAD.copysign(travel[w]) } else { 0.0 };
            self.hold_integral_rad_s[w] += e * dt;
            reference.omega_rad_s[w] -= kp * e + 0.25 * kp * kp * self.hold_integral_rad_s[w];
        }
    }

    /// How far each wheel has turned since the chair was last asked to
    /// hold still on the motors' torque alone (Ready, the references at
    /// rest, the bridges on and the brakes open). Parked or with the
    /// bridges off the brakes hold it: what they let through is theirs.
    fn update_standstill_travel(&mut self, m: &Measurement, dt: f64) {
        use crate::brake::BrakeState;
        let brake = self.brake.state();
        let torque_on = self.shaper.at_rest() && self.output.last_enable && self.source.judged_against_model();
        let motors_alone = torque_on && brake == BrakeState::Released;
        let state = self.supervisor.state();
        let holding = motors_alone && state == SupervisorState::Ready;
        // The position hold's own travel: also Driving with the stick let go
        // (a chair creeping faster than the rest speed never leaves Driving),
        // and on until the brakes have closed: while they engage the motors
        // still hold alone (the envelope sweep: a light user's chair, its
        // gravity fed forward for the configured mass, let go of the hold
        // when the park began and drove itself uphill at 3.5 cm/s for the
        // brakes' 260 ms).
        let closing = matches!(brake, BrakeState::Released | BrakeState::Engaging { .. } | BrakeState::HandingOver { .. });
        self.holding_at_rest = torque_on && closing && matches!(state, SupervisorState::Ready | SupervisorState::Driving);
        for w in 0..2 {
            self.hold_travel_rad[w] = if self.holding_at_rest { self.hold_travel_rad[w] + m.omega_rad_s[w] * dt } else { 0.0 };
        }
        let travel = &mut self.input.image.standstill_travel_rad;
        for w in 0..2 {
            travel[w] = if holding { travel[w] + m.omega_rad_s[w] * dt } else { 0.0 };
        }
    }

    /// The chassis' travel against its reference while Driving or Stopping
    /// with the command at the battery's limit (a slope the chair cannot
    /// climb, or hold in a stop): the supervisor's roll-back check. With
    /// the reference at rest (below 1 cm/s) any motion counts; moving with
    /// the reference, or a command within the limit, starts it again.
    /// Open loop is not judged: it never reaches the limit for this (it
    /// does not close the loop), and its roll-back on a ramp is the paper's
    /// finding, which the simulator reproduces (docs/driving.md).
    fn update_roll_back(&mut self, m: &Measurement, dt: f64) {
        let r = self.params.wheel_radius_m;
        let v = 0.5 * (m.omega_rad_s[0] + m.omega_rad_s[1]) * r;
        let reference = self.shaper.reference().omega_rad_s;
        let v_ref = 0.5 * (reference[0] + reference[1]) * r;
        let judged = matches!(self.supervisor.state(), SupervisorState::Driving | SupervisorState::Stopping)
            && self.source.judged_against_model()
            && self.cfg.controller != ControllerKind::OpenLoop
            && self.saturated();
        let travel = &mut self.input.image.roll_back_m;
        *travel = if judged && (v * v_ref < 0.0 || v_ref.abs() < 0.01) { *travel + v.abs() * dt } else { 0.0 };
    }

    /// The last command was at the battery's limit (within 0.5 V) or held
    /// at a warm winding's current limit: what the chair can do, not a
    /// failure to track.
    fn saturated(&self) -> bool {
        self.current_limited
            || self.supply_limited
            || self.output.last_voltage_v.iter().zip(self.battery_status.limit_v).any(|(v, lim)| v.abs() >= lim - 0.5)
    }

    /// Each armature's resistance `[R, L]` and back-EMF at the measured
    /// speed as this cycle's fits have them, Ω and V: what the battery's
    /// prediction of the current uses.
    fn fitted_armatures(&self) -> ([f64; 2], [f64; 2]) {
        let p = &self.params;
        let (mut ohm, mut emf) = ([0.0; 2], [0.0; 2]);
        for w in 0..2 {
            ohm[w] = p.ra_ohm * self.ra_scale[w] * self.armature[w].ra_factor();
            emf[w] = p.k_nm_per_a * self.armature[w].k_factor() * self.last_omega_rad_s[w];
        }
        (ohm, emf)
    }

    /// The battery monitor's step (under the load of the last command at
    /// the measured currents) and the inhibit inputs' state, from the input
    /// image: a DriveInhibit older than `inhibit_timeout_ms` (once one
    /// was heard, or from the start where required) is `silent`.
    fn update_battery_and_inhibit(&mut self, current_a: [f64; 2], now_s: f64, dt: f64) {
        let age = |t: f64| (now_s - t).max(0.0);
        let supply = match self.cia402.as_deref() {
            // Each CiA 402 drive's DC link voltage (0x6079).
            Some(c) => c.master.links.map(|l| l.supply_s.map(|t| (l.supply_v, age(t)))),
            None => self.input.image.supply.map(|s| s.map(|(m, t)| (m.battery_v, age(t)))),
        };
        let at_rest = self.supervisor.at_standstill() && self.shaper.at_rest();
        let (armature_ohm, back_emf_v) = self.fitted_armatures();
        let voltage_v = if self.output.last_enable { self.output.last_voltage_v } else { [0.0; 2] };
        let load = BatteryLoad { voltage_v, current_a, armature_ohm, back_emf_v };
        self.battery_status = self.battery.step(supply, &load, at_rest, dt);
        self.shaper.set_speed_scale(self.battery_status.speed_fraction);
        let c = self.supervisor.config();
        self.inhibit_flags = match self.input.image.inhibit {
            Some((m, t)) if age(t) * 1e3 <= c.inhibit_timeout_ms => {
                InhibitFlags { charger: m.charger, seat_raised: m.seat_raised, external: m.external, silent: false }
            }
            Some(_) => InhibitFlags { silent: true, ..InhibitFlags::default() },
            None => InhibitFlags { silent: c.inhibit_required, ..InhibitFlags::default() },
        };
    }

    /// The capability envelope at the measured slope (issue 24): the
    /// shaper's speed caps, uphill and down, at
    /// `[supervisor] envelope_speed_fraction` of the top speed this chair
    /// makes there on the supply predicted now; a slope whose uphill top
    /// speed is below a crawl is beyond the envelope (reported, and the
    /// uphill direction refused). Closed-loop laws only (open loop is the
    /// paper's baseline), and only while the inclinometer is heard.
    ///
    /// Dynamic stability, for every law: the shaper's linear acceleration is
    /// capped so that each axle keeps `[supervisor] axle_load_margin` of the
    /// weight at the measured slope (no lower than `MIN_ACCEL_M_S2`, or a
    /// stop would never end: where that binds the envelope refuses the
    /// climb anyway).
    fn update_envelope(&mut self, m: &Measurement) {
        let c = self.supervisor.config();
        let (fraction, margin) = (c.envelope_speed_fraction, c.axle_load_margin);
        let heard = self.input.image.inclinometer.is_some();
        let accel_cap = if heard && margin > 0.0 {
            let (least, most) = epw_model::stability::accel_limits_m_s2(&self.params, m.pitch_rad, margin);
            most.min(-least).max(MIN_ACCEL_M_S2)
        } else {
            f64::INFINITY
        };
        self.shaper.set_accel_cap(accel_cap);
        // The seat's band caps both ways, for every law.
        let seat = self.seat.last_sense().cap_m_s;
        if fraction <= 0.0 || !heard || self.cfg.controller == ControllerKind::OpenLoop {
            self.shaper.set_speed_caps(seat, seat);
            self.envelope = EnvelopeStatus { accel_cap_m_s2: accel_cap, ..EnvelopeStatus::default() };
            return;
        }
        let supply_v = self.battery_status.limit_v[0].min(self.battery_status.limit_v[1]);
        let e = epw_model::Envelope::of(&self.params, supply_v);
        let cap = [fraction * e.top_speed_m_s(m.pitch_rad), fraction * e.top_speed_m_s(-m.pitch_rad)];
        self.shaper.set_speed_caps(cap[0].min(seat), cap[1].min(seat));
        self.envelope = EnvelopeStatus { speed_cap_m_s: cap, accel_cap_m_s2: accel_cap, beyond: cap[0].min(cap[1]) < CRAWL_M_S };
    }

    /// Everything the supervisor decides on, this cycle.
    fn supervisor_input(&self, x: &Measured, rejected: u32, timing: TimingInput, now_s: f64) -> SupervisorInput {
        let age = |t: Option<f64>| t.map(|t| (now_s - t).max(0.0));
        let image = &self.input.image;
        let reset_button = image.joystick.is_some_and(|(j, _)| j.reset_button);
        // What drives: the user's active input (`update_user_input`), or
        // the attendant's stick once control has passed to it (its silence
        // is then the joystick's).
        let u = &self.user_input;
        let (jx, jy, stick_t, input_timeout_ms, stop_switch_open) = if self.attendant_control {
            let (x, y, t) = image.attendant.map(|(a, t)| (a.x, a.y, Some(t))).unwrap_or((0.0, 0.0, None));
            (x, y, t, None, false)
        } else {
            let own = (u.input.kind != can_proto::InputKind::Joystick).then_some(u.timeout_s * 1e3);
            (u.xy.0, u.xy.1, u.heard_s, own, u.stop_switch_open)
        };
        let m = &x.m;
        SupervisorInput {
            feedback_age_s: x.feedback_age_s,
            joystick_age_s: age(stick_t),
            input_timeout_ms,
            stop_switch_open,
            joystick_xy: (jx, jy),
            reset_button,
            inclinometer_age_s: age(image.inclinometer.map(|(_, t)| t)),
            drive_fault: x.drive_fault,
            max_abs_current_a: m.current_a[0].abs().max(m.current_a[1].abs()),
            max_abs_speed_rad_s: m.omega_rad_s[0].abs().max(m.omega_rad_s[1].abs()),
            rejected_frames: rejected,
            emergency_stop: image.emergency_stop,
            bus_off: image.bus_off,
            error_passive: image.error_passive,
            overrun_streak: timing.overrun_streak,
            residual_v: self.residual_v,
            feedback_rate_error: x.rate_error,
            reset_request: timing.reset_request,
            shutdown: timing.shutdown,
            references_at_rest: self.shaper.at_rest(),
            controller_invalid: self.last_controller_invalid,
            standstill_travel_m: self.params.wheel_radius_m
                * image.standstill_travel_rad[0].abs().max(image.standstill_travel_rad[1].abs()),
            max_abs_error_rad_s: {
                let r = self.shaper.reference().omega_rad_s;
                (r[0] - m.omega_rad_s[0]).abs().max((r[1] - m.omega_rad_s[1]).abs())
            },
            saturated: self.saturated(),
            roll_back_m: image.roll_back_m,
            foreign_command: image.foreign_command,
            tracking_judged: self.cfg.controller != ControllerKind::OpenLoop && self.source.judged_against_model(),
            inhibit: self.inhibit_flags.any(),
            battery_critical: self.battery_status.level == BatteryLevel::Critical,
            autonomy_demand: self.arbitration.engaged && {
                let (v, w) = self.arbitration.demand;
                self.shaper.limit_demand(v, w) != (0.0, 0.0)
            },
        }
    }

    /// Who drives this cycle (`crate::autonomy`): the arbiter over the
    /// input image, the supervisor's state as the last cycle left it, the
    /// active profile; the collision monitor's scale into the shaper; each
    /// event counted.
    fn arbitrate(&mut self, now_s: f64) {
        use crate::autonomy::{ArbiterEvent, ArbiterInput};
        let age = |t: f64| (now_s - t).max(0.0);
        let image = &self.input.image;
        let band = self.supervisor.config().neutral_band;
        let (jx, jy, button) = image.joystick.map(|(j, _)| (j.x, j.y, j.autonomy_button)).unwrap_or((0.0, 0.0, false));
        let state = self.supervisor.state();
        let input = ArbiterInput {
            // Not while the attendant drives: the user's stick is not the
            // one that could take control back.
            allowed: self.profiles.allows_autonomy(self.active_profile) && !self.attendant_control,
            button,
            user_deflected: !(jx.abs() <= band && jy.abs() <= band),
            ready: state == SupervisorState::Ready && self.shaper.at_rest(),
            moving_allowed: matches!(state, SupervisorState::Ready | SupervisorState::Driving),
            command: image.autonomy.map(|(c, t)| ((c.linear_m_s, c.yaw_rate_rad_s), age(t))),
            speed_scale: image.speed_scale.map(|(s, t)| (s.scale, age(t))),
        };
        let was_stale = self.arbitration.stale;
        let a = self.arbiter.step(&self.autonomy_cfg, &input);
        match a.event {
            Some(ArbiterEvent::Engaged) => self.counters.autonomy_engaged += 1,
            Some(ArbiterEvent::Refused) => self.counters.autonomy_refused += 1,
            Some(ArbiterEvent::Preempted) => self.counters.autonomy_preempted += 1,
            Some(ArbiterEvent::Released | ArbiterEvent::Ended) | None => {}
        }
        if a.stale && !was_stale {
            self.counters.autonomy_stale += 1;
        }
        self.shaper.set_monitor_scale(a.speed_scale);
        self.arbitration = a;
    }

    /// The supervisor's action made into a reference and a command: the
    /// shaper, the controller, and the last guard before the bridges.
    fn control(
        &mut self,
        action: Action,
        m: &Measurement,
        stick: JoystickPosition,
        autonomy: Option<(f64, f64)>,
        may_move: bool,
        dt: f64,
    ) -> (WheelReference, [f64; 2], bool) {
        // A stop begins from the speed the chair has, not from a reference
        // that saturation left ahead of it (found by the fault sweep: the
        // chair accelerated for 0.6 s after an EmergencyStop uphill).
        if matches!(action, Action::Hold | Action::Stop) && self.last_action == Action::Drive {
            let r = self.params.wheel_radius_m;
            let v = 0.5 * r * (m.omega_rad_s[0] + m.omega_rad_s[1]);
            let w = r / self.params.track_width_m * (m.omega_rad_s[0] - m.omega_rad_s[1]);
            self.shaper.restart_from_measured(v, w);
        }
        self.last_action = action;
        let mut reference = match action {
            Action::Drive if may_move => match autonomy {
                Some((v, w)) => self.shaper.step_demand(v, w, dt),
                None => self.shaper.step(stick, dt),
            },
            // The brakes are not open yet: hold at rest.
            Action::Drive => self.shaper.step_toward(0.0, 0.0, dt),
            Action::Hold => self.shaper.step_toward(0.0, 0.0, dt),
            // The supervisor's controlled stop: the emergency deceleration.
            Action::Stop => self.shaper.step_stop(dt),
            Action::Disable | Action::Exit => {
                self.shaper.halt();
                self.controller.reset();
                WheelReference::default()
            }
        };
        self.hold_position(action, &mut reference, dt);
        self.current_limited = false;
        self.supply_limited = false;
        let (voltage_v, enable) = match action {
            Action::Drive | Action::Hold | Action::Stop => {
                let limit_v = self.battery_status.limit_v;
                // Parked (the brakes closed, the bridges on) and still: the
                // load observer does not learn the brakes' torque. Moving
                // while parked (brakes that slip or have failed) it learns,
                // and the motors hold the chair (the sweep test's chair with
                // no brake torque at all, 1.5x the mass on 6°).
                let rest = self.supervisor.config().rest_speed_rad_s;
                let still = m.omega_rad_s.iter().all(|w| w.abs() < rest);
                self.controller.set_observer_frozen(self.brake.state() == crate::brake::BrakeState::Engaged && still);
                let mut out = self.controller.step(&ControlInput { reference, measurement: *m, supply_v: Some(limit_v) }, dt);
                // A warm winding's current limit, as a band of voltage about
                // the back-EMF (the armature's steady state).
                for w in 0..2 {
                    let i_max = self.current_limit_a[w];
                    if i_max.is_finite() {
                        let emf = self.params.k_nm_per_a * m.omega_rad_s[w];
                        let band = self.params.ra_ohm * self.ra_scale[w] * i_max;
                        let u = out.voltage_v[w].clamp(emf - band, emf + band).clamp(-limit_v[w], limit_v[w]);
                        self.current_limited |= u != out.voltage_v[w];
                        out.voltage_v[w] = u;
                    }
                }
                // Within the supply this command will meet (the battery's
                // fit and each armature's: `battery::clamp_to_supply`).
                let (armature_ohm, back_emf_v) = self.fitted_armatures();
                let b = &self.battery_status;
                if b.level != BatteryLevel::Unknown {
                    let (u, _) = crate::battery::clamp_to_supply(out.voltage_v, b.ocv_v, b.resistance_ohm, armature_ohm, back_emf_v);
                    self.supply_limited = u != out.voltage_v;
                    out.voltage_v = u;
                }
                // The last guard before the bridges: only a finite command
                // within each bridge's measured supply goes out with Enable.
                let sendable = out.valid && out.voltage_v.iter().zip(limit_v).all(|(v, lim)| v.is_finite() && v.abs() <= lim);
                self.last_controller_invalid = !sendable;
                if sendable {
                    (out.voltage_v, true)
                } else {
                    self.counters.controller_invalid += 1;
                    ([0.0; 2], false)
                }
            }
            Action::Disable | Action::Exit => {
                self.last_controller_invalid = false;
                ([0.0; 2], false)
            }
        };
        (reference, voltage_v, enable)
    }
}
