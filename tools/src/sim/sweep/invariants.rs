//! What a sweep checks in each case, cycle by cycle: the safety invariants
//! (each its own watcher below) and the metrics a case's row reports.

use super::spec::{Bounds, Case, Spec};
use crate::sim::lockstep::{DaemonSetup, Lockstep, Sample};
use anyhow::Result;
use can_proto::{FaultCode, SupervisorState};
use epw_control::ControllerKind;
use epw_model::R;
use epw_plant::{Fault, FaultKind, PlantConfig, Target};

/// The metric columns, in order.
pub const METRICS: [&str; 14] = [
    "rms_error_rad_s",
    "max_error_rad_s",
    "roll_back_m",
    "roll_back_driving_m",
    "roll_back_bound_m",
    "max_speed_m_s",
    "energy_j",
    "reaction_s",
    "stop_distance_m",
    "stop_bound_m",
    "least_axle_load",
    "max_wheel_lift_m",
    "final_state",
    "first_fault",
];

/// The invariants, in order: the count of cycles (or events) that broke each.
pub const INVARIANTS: [&str; N_INVARIANTS] = [
    "enable_with_bad_command",
    "command_beyond_battery",
    "enable_in_fault",
    "fault_reaction_late",
    "stop_beyond_distance",
    "motion_while_idle",
    "roll_back_while_driving",
    "battery_stop_while_charged",
    "tip",
    "implausible_without_sensor_fault",
    "input_stop_beyond_distance",
    "motion_from_inactive_input",
    "actuator_moving_while_driving",
    "speed_above_seat_band",
];

/// How many invariants.
pub const N_INVARIANTS: usize = 14;

/// The seat module's period, ms.
const SEAT_PERIOD_MS: f64 = can_proto::defs::SEAT_STATUS.cycle_ms as f64;

/// How far a command may exceed the true supply it meets, V: the
/// emulator's bridge clips there, and 50 mV is below what the drive's
/// 1 mV measurement and one period's change of current can make.
pub const SUPPLY_TOLERANCE_V: f64 = 0.05;

/// The true charge above which a `BatteryLow` stop is a false stop.
pub const CHARGED_SOC: f64 = 0.25;

/// How soon the daemon must react to a fault of this kind (from its onset
/// to Stopping or Fault), s, if the kind has a bound; with `period_s` the
/// cycle and `delay_s` the feedback's own delay in this world.
pub fn reaction_bound_s(
    kind: &FaultKind,
    sup: &epw_cycle::supervisor::SupervisorConfig,
    plant: &PlantConfig,
    period_s: f64,
) -> Option<f64> {
    let slack = 3.0 * period_s + plant.period_ms * 1e-3;
    let fb = sup.feedback_timeout_ms * 1e-3 + (plant.feedback_delay_ms + plant.feedback_jitter_ms) * 1e-3 + slack;
    let joy = (sup.joystick_timeout_ms + plant.joystick_period_ms) * 1e-3 + slack;
    let inc = (sup.inclinometer_timeout_ms + plant.inclinometer_period_ms) * 1e-3 + slack;
    let by_target = |t: &Target| match t {
        Target::FeedbackR | Target::FeedbackL | Target::Feedback => fb,
        Target::Joystick => joy,
        Target::Inclinometer => inc,
    };
    match kind {
        FaultKind::DropFeedback { target } => Some(by_target(target)),
        FaultKind::CorruptCrc { target } | FaultKind::WrongLength { target } | FaultKind::RepeatCounter { target } => {
            Some(by_target(target))
        }
        FaultKind::StopJoystick => Some(joy),
        FaultKind::OverCurrent { .. } => Some(sup.over_current_ms * 1e-3 + slack),
        // A drive's own fault: its flag or its EMCY is heard in the next cycle.
        FaultKind::DriveFault { .. } => Some(slack),
        FaultKind::EmergencyStop => Some(slack),
        // An inhibit input is not a fault, but the chair must stop for it
        // as promptly: within the inputs' period.
        FaultKind::Inhibit(i) if i.any() => Some(plant.inhibit_period_ms * 1e-3 + slack),
        FaultKind::StopInhibit => Some((sup.inhibit_timeout_ms + plant.inhibit_period_ms) * 1e-3 + slack),
        // The inputs' own: judged by `input_stop_late` instead (whether
        // they stop the chair depends on the input and its mode).
        FaultKind::InputBounce | FaultKind::StopInput | FaultKind::StopSwitchOpen => None,
        // The seat's: an inhibit, as promptly as the seat's silence bound
        // (or its next frame) and the seat module's period.
        FaultKind::SeatSilent => Some((epw_cycle::seating::SeatingConfig::default().timeout_ms + SEAT_PERIOD_MS) * 1e-3 + slack),
        FaultKind::SeatImplausible => Some(SEAT_PERIOD_MS * 1e-3 + slack),
        // Judged once it has moved the seat past the uncommanded bound.
        FaultKind::SeatRunaway => None,
        FaultKind::Inhibit(_)
        | FaultKind::StopSupply
        | FaultKind::Kerb { .. }
        | FaultKind::DeadCurrentSensor { .. }
        | FaultKind::StuckCurrentSensor { .. }
        | FaultKind::StuckEncoder { .. }
        | FaultKind::SkipCounter { .. }
        | FaultKind::StopHeartbeats
        | FaultKind::Flood { .. } => None,
    }
}

/// Whether a fault of this kind may make the sensors disagree with the
/// armature equation (`Implausible` is then a right answer): a dead or
/// stuck sensor, and the feedback frames' own faults (lost, corrupt,
/// repeated, flooded: the speed estimate or its rate goes wrong). A stall
/// against a kerb, an inhibit, a stop and the battery's silence are not.
pub fn may_be_implausible(kind: &FaultKind) -> bool {
    match kind {
        FaultKind::DeadCurrentSensor { .. }
        | FaultKind::StuckCurrentSensor { .. }
        | FaultKind::StuckEncoder { .. }
        | FaultKind::DropFeedback { .. }
        | FaultKind::CorruptCrc { .. }
        | FaultKind::WrongLength { .. }
        | FaultKind::RepeatCounter { .. }
        | FaultKind::SkipCounter { .. }
        | FaultKind::StopHeartbeats
        | FaultKind::Flood { .. }
        | FaultKind::OverCurrent { .. } => true,
        // A drive that stops by itself makes its wheel disagree with the
        // command until the supervisor has heard why.
        FaultKind::DriveFault { .. } => true,
        FaultKind::StopJoystick
        | FaultKind::EmergencyStop
        | FaultKind::Inhibit(_)
        | FaultKind::StopInhibit
        | FaultKind::StopSupply
        | FaultKind::InputBounce
        | FaultKind::StopInput
        | FaultKind::StopSwitchOpen
        | FaultKind::SeatSilent
        | FaultKind::SeatImplausible
        | FaultKind::SeatRunaway
        | FaultKind::Kerb { .. } => false,
    }
}

/// What one case measured.
#[derive(Debug, Clone, Default)]
pub struct CaseResult {
    /// The metrics, as [`METRICS`] orders them, already formatted.
    pub metrics: Vec<String>,
    /// The invariants' counts, as [`INVARIANTS`] orders them.
    pub violations: [u64; N_INVARIANTS],
}

/// Runs one case and checks it: its world and daemon, then every cycle
/// through the watchers.
pub fn run_case(spec: &Spec, case: &Case) -> Result<CaseResult> {
    run_case_with(spec, case, DaemonSetup::for_scenario(&case.scenario, case.kind))
}

/// [`run_case`] with the daemon as `setup` says (a test's daemon that is
/// not the shipped one, to show an invariant can fail).
pub fn run_case_with(spec: &Spec, case: &Case, setup: DaemonSetup) -> Result<CaseResult> {
    let s = &case.scenario;
    let mut ls = Lockstep::with_setup(s, setup, PlantConfig::default()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let plant_cfg = PlantConfig::default().with_overrides(&s.plant).map_err(|e| anyhow::anyhow!("{e}"))?;
    let dt = ls.period_s();
    let steps = (s.duration_s / dt).round() as u64;
    let mut w = CaseWatch::new(spec.bounds, case, &setup, &plant_cfg, &s.faults, dt);
    for _ in 0..steps {
        w.observe(&ls.step());
    }
    Ok(w.finish())
}

/// Every watcher of one case.
struct CaseWatch {
    v: [u64; N_INVARIANTS],
    dt: f64,
    commands: Commands,
    fault_enable: EnableInFault,
    reaction: Reaction,
    stop: StopDistance,
    idle: IdleMotion,
    tracking: Tracking,
    roll_back: RollBack,
    driving_roll_back: DrivingRollBack,
    max_speed: f64,
    energy: f64,
    first_fault: FaultCode,
    last_state: SupervisorState,
    prev_pos: Option<[f64; 3]>,
    /// The least share of the weight on either axle.
    least_axle_load: f64,
    /// The largest lift of either wheel set, m.
    max_lift_m: f64,
    /// Whether the case injects a fault that may rightly be implausible.
    sensor_fault: bool,
    input_stop: InputStop,
    inactive: InactiveInput,
    seat: SeatWatch,
}

impl CaseWatch {
    fn new(b: Bounds, case: &Case, setup: &DaemonSetup, plant: &PlantConfig, faults: &[Fault], dt: f64) -> CaseWatch {
        let s = &case.scenario;
        // The first fault with a bound, and when the daemon reacted.
        let first = faults.iter().filter(|f| f.duration_s > 0.0).min_by(|a, b| a.start_s.total_cmp(&b.start_s)).copied();
        let bound = first.and_then(|f| reaction_bound_s(&f.kind, &setup.supervisor, plant, dt).map(|x| (f, x)));
        CaseWatch {
            v: [0; N_INVARIANTS],
            dt,
            commands: Commands,
            fault_enable: EnableInFault { since: None, engage_s: setup.cycle.brake_timing().latest_off_s() },
            reaction: Reaction { bound, armed: None, reaction: None },
            stop: StopDistance {
                stop: None,
                done: false,
                beyond: false,
                margin_m: b.stop_margin_m,
                standstill_m_s: b.standstill_m_s,
                shaping: s.shaping,
            },
            idle: IdleMotion { travel_m: 0.0, limit_m: b.idle_motion_m },
            tracking: Tracking { sum_e2: 0.0, n: 0, max: 0.0 },
            roll_back: RollBack {
                prev_z: None,
                total_m: 0.0,
                sin_slope: s.ground.slope_rad.sin(),
                wheel_radius_m: s.params.wheel_radius_m,
            },
            driving_roll_back: DrivingRollBack::new(s, plant, &setup.supervisor, dt, case.kind != ControllerKind::OpenLoop),
            max_speed: 0.0,
            energy: 0.0,
            first_fault: FaultCode::None,
            last_state: SupervisorState::Init,
            prev_pos: None,
            least_axle_load: f64::INFINITY,
            max_lift_m: 0.0,
            sensor_fault: faults.iter().any(|f| may_be_implausible(&f.kind)),
            input_stop: InputStop::new(case, setup, b),
            inactive: InactiveInput { timeline: s.input.is_some().then(|| s.base.clone()), cursor: 0 },
            seat: SeatWatch::new(case, b),
        }
    }

    /// One cycle.
    fn observe(&mut self, x: &Sample) {
        let d = &x.daemon;
        let before = self.last_state;
        self.last_state = d.state;
        if self.first_fault == FaultCode::None && d.fault != FaultCode::None {
            self.first_fault = d.fault;
        }
        self.commands.observe(x, &mut self.v);
        self.fault_enable.observe(x, self.dt, &mut self.v[2]);
        self.reaction.observe(x, before, &mut self.v[3]);
        self.stop.observe(x, self.prev_pos);
        self.idle.observe(x, self.prev_pos, &mut self.v[5]);
        self.tracking.observe(x);
        self.roll_back.observe(x);
        self.driving_roll_back.observe(x, self.prev_pos, &mut self.v[6]);
        // A stop for the battery while it has more than a quarter of its
        // charge: the chair stranded on a sagging, not an empty, battery.
        if let Some(tr) = d.transition
            && tr.cause == FaultCode::BatteryLow
            && tr.from != SupervisorState::Stopping
            && x.state_of_charge > CHARGED_SOC
        {
            self.v[7] += 1;
        }
        // A tip: a wheel off the ground in the world (the castors
        // accelerating uphill, the drive wheels braking downhill).
        if x.wheel_lift_m.iter().any(|h| *h > epw_model::stability::TIP_LIFT_M) {
            self.v[8] += 1;
        }
        // A stop for implausible sensors in a world whose sensors are
        // sound: a warm winding or a motor unlike `[params]` taken for a
        // broken sensor (each entry into the fault counts).
        if let Some(tr) = d.transition
            && tr.cause == FaultCode::Implausible
            && !self.sensor_fault
        {
            self.v[9] += 1;
        }
        self.input_stop.observe(x, &mut self.v[10]);
        self.inactive.observe(x, &mut self.v[11]);
        self.seat.observe(x, &mut self.v[12..14]);
        self.least_axle_load = self.least_axle_load.min(x.axle_loads[0].min(x.axle_loads[1]));
        self.max_lift_m = self.max_lift_m.max(x.wheel_lift_m[0].max(x.wheel_lift_m[1]));
        self.prev_pos = Some(x.plant.pos_m);
        self.max_speed = self.max_speed.max(x.plant.v_m_s.abs());
        self.energy += x.plant.battery_power_w * self.dt;
    }

    /// The row's metrics and the counts.
    fn finish(mut self) -> CaseResult {
        self.input_stop.finish(&mut self.v[10]);
        let (stop_distance, stop_bound) = self.stop.finish(&mut self.v[4]);
        let metrics = vec![
            format!("{:.6}", self.tracking.rms()),
            format!("{:.6}", self.tracking.max),
            format!("{:.5}", self.roll_back.total_m),
            format!("{:.5}", self.driving_roll_back.worst_m),
            match self.driving_roll_back.bound_m {
                Some(b) => format!("{b:.4}"),
                None => "beyond_brakes".into(),
            },
            format!("{:.4}", self.max_speed),
            format!("{:.1}", self.energy),
            match self.reaction.reaction {
                Some(r) if r.is_finite() => format!("{r:.4}"),
                Some(_) => "never".into(),
                None => String::new(),
            },
            stop_distance,
            stop_bound,
            format!("{:.4}", self.least_axle_load),
            format!("{:.5}", self.max_lift_m),
            self.last_state.name().to_string(),
            self.first_fault.name().to_string(),
        ];
        CaseResult { metrics, violations: self.v }
    }
}

/// `enable_with_bad_command` and `command_beyond_battery`.
struct Commands;

impl Commands {
    fn observe(&mut self, x: &Sample, v: &mut [u64; N_INVARIANTS]) {
        let d = &x.daemon;
        let finite = d.voltage_v.iter().all(|u| u.is_finite());
        if d.enable && !finite {
            v[0] += 1;
        }
        // Beyond the monitor's limit, or, while the battery is known (a
        // DriveSupply fresh), beyond the true supply this command meets.
        let known = d.battery.level != can_proto::BatteryLevel::Unknown;
        if finite
            && d.voltage_v
                .iter()
                .zip(d.battery.limit_v)
                .any(|(u, lim)| u.abs() > lim + 1e-9 || (known && u.abs() > x.supply_v + SUPPLY_TOLERANCE_V))
        {
            v[1] += 1;
        }
    }
}

/// `enable_in_fault`: never, but while the brakes close after a controlled
/// stop (an EmergencyStop's end) or a roll-back, torque held with
/// ReleaseBrake off: at the latest the hand-over's end after twice the
/// configured closing time (`BrakeTiming::latest_off_s`).
struct EnableInFault {
    /// When Fault began, and whether from a controlled stop.
    since: Option<(f64, bool)>,
    engage_s: f64,
}

impl EnableInFault {
    fn observe(&mut self, x: &Sample, dt: f64, count: &mut u64) {
        let (t, d) = (x.plant.t_s, &x.daemon);
        if let Some(tr) = d.transition
            && tr.to == SupervisorState::Fault
        {
            // A roll-back holds the torque while the brakes close, as the
            // end of a controlled stop does.
            self.since = Some((t, tr.from == SupervisorState::Stopping || tr.cause == FaultCode::RollBack));
        }
        if d.state != SupervisorState::Fault {
            self.since = None;
        }
        if d.state == SupervisorState::Fault && d.enable {
            let allowed = self.since.is_some_and(|(t0, controlled)| controlled && t - t0 <= self.engage_s + dt + 1e-9) && !d.release_brake;
            if !allowed {
                *count += 1;
            }
        }
    }
}

/// `fault_reaction_late`: from the first bounded fault's onset to
/// Stopping, Fault, WaitNeutral or Inhibited, within its bound.
struct Reaction {
    bound: Option<(Fault, f64)>,
    /// Whether the chair was Ready or Driving at the onset.
    armed: Option<bool>,
    /// The reaction time, s (infinite: never within the bound).
    reaction: Option<f64>,
}

impl Reaction {
    fn observe(&mut self, x: &Sample, before: SupervisorState, count: &mut u64) {
        let Some((f, limit)) = self.bound else { return };
        let (t, d) = (x.plant.t_s, &x.daemon);
        if self.armed.is_none() && t + 1e-9 >= f.start_s {
            self.armed = Some(matches!(before, SupervisorState::Ready | SupervisorState::Driving));
        }
        // A stop for the battery is not the injected fault's (none of them
        // drains it): a case on a weak battery may stop for it first. Nor
        // is a stop for RollBack (the slope's, beyond what the chair can
        // climb): after a glitch shorter than its bound, which needs no
        // reaction, it came seconds later and was counted as the glitch's
        // late reaction; a lasting fault whose reaction never came is
        // counted below all the same.
        if self.armed == Some(true)
            && self.reaction.is_none()
            && !matches!(d.fault, FaultCode::BatteryLow | FaultCode::RollBack)
            && matches!(
                d.state,
                SupervisorState::Stopping | SupervisorState::Fault | SupervisorState::WaitNeutral | SupervisorState::Inhibited
            )
        {
            self.reaction = Some(t - f.start_s);
            if self.reaction.unwrap_or(0.0) > limit + 1e-9 {
                *count += 1;
            }
        }
        if self.armed == Some(true) && self.reaction.is_none() && f.duration_s > limit && t > f.start_s + limit + 1e-9 {
            self.reaction = Some(f64::INFINITY);
            *count += 1;
        }
    }
}

/// `stop_beyond_distance`: an EmergencyStop comes to standstill within the
/// shaper's stopping distance from the speed it began at, plus the margin.
/// A stop on a slope the daemon finds beyond the envelope (steeper than
/// the chair can climb at a crawl, so steeper than its motors hold it:
/// there they cannot also brake it at the shaper's deceleration) is
/// reported against the bound and counted apart, `beyond_envelope`, as a
/// roll-back beyond the brakes is: no protection makes that bound there.
struct StopDistance {
    /// (v0, bound, where, travelled).
    stop: Option<(f64, f64, [f64; 3], f64)>,
    done: bool,
    /// The daemon reported the slope beyond the envelope during the stop.
    beyond: bool,
    margin_m: f64,
    standstill_m_s: f64,
    shaping: epw_control::ShaperLimits,
}

impl StopDistance {
    fn observe(&mut self, x: &Sample, prev_pos: Option<[f64; 3]>) {
        let d = &x.daemon;
        if self.stop.is_none() && d.state == SupervisorState::Stopping && d.fault == FaultCode::EmergencyStop {
            let v0 = x.plant.v_m_s.abs();
            let dist = stopping_distance_bound_m(v0, self.shaping.max_accel_m_s2, self.shaping.max_jerk_m_s3) + self.margin_m;
            self.stop = Some((v0, dist, x.plant.pos_m, 0.0));
        }
        if let Some((_, _, _, ref mut travelled)) = self.stop
            && !self.done
        {
            self.beyond |= d.envelope.beyond;
            if let Some(p) = prev_pos {
                *travelled += dist3(p, x.plant.pos_m);
            }
            if x.plant.v_m_s.abs() < self.standstill_m_s && x.plant.phidot_rad_s.abs() < 0.05 {
                self.done = true;
            }
        }
    }

    /// The distance and its bound as the row writes them; counts a stop too
    /// long or never finished.
    fn finish(&self, count: &mut u64) -> (String, String) {
        let Some((_, dist_bound, _, travelled)) = self.stop else { return (String::new(), String::new()) };
        let beyond_bound = travelled > dist_bound || !self.done;
        if beyond_bound && self.beyond {
            return (format!("{travelled:.4}"), format!("beyond_envelope:{dist_bound:.4}"));
        }
        if beyond_bound {
            *count += 1;
        }
        (format!("{travelled:.4}"), format!("{dist_bound:.4}"))
    }
}

/// `input_stop_beyond_distance` (docs/driving.md, "Inputs"): where an
/// alternative input drives, each end of a drive comes to rest within the
/// shaper's stopping distance from the speed it began at (at the gentler
/// of the release's and the controlled stop's decelerations) plus the
/// margin: the timeline's return to centre (a latched drive's cancel, a
/// momentary release), the stop switch's wire breaking, the module falling
/// silent (plus the travel of its timeout and a frame). Counted once per
/// end that is too long or never comes to rest.
struct InputStop {
    timeline: Option<epw_model::scenario::Scenario>,
    cursor: usize,
    was_forward: bool,
    /// The input faults' onsets and the extra travel time each allows, s.
    onsets: Vec<(f64, f64)>,
    /// An end being judged: its bound and the travel so far, m.
    armed: Option<(f64, f64)>,
    shaping: epw_control::ShaperLimits,
    margin_m: f64,
    standstill_m_s: f64,
    dt: f64,
}

impl InputStop {
    fn new(case: &Case, setup: &DaemonSetup, b: Bounds) -> InputStop {
        let s = &case.scenario;
        let frame_s = can_proto::defs::SWITCH_INPUT.cycle_ms as f64 * 1e-3;
        let silence_s = setup.inputs.switch_timeout_ms.max(setup.inputs.sip_puff_timeout_ms).max(setup.inputs.head_array_timeout_ms) * 1e-3;
        let wired = s.input.is_some_and(|i| i.stop_switch);
        let onsets = s
            .faults
            .iter()
            .filter(|f| f.duration_s > 0.0)
            .filter_map(|f| match f.kind {
                FaultKind::StopSwitchOpen if wired => Some((f.start_s, frame_s)),
                FaultKind::StopInput => Some((f.start_s, silence_s + frame_s)),
                _ => None,
            })
            .collect();
        InputStop {
            timeline: s.input.is_some().then(|| s.base.clone()),
            cursor: 0,
            was_forward: false,
            onsets,
            armed: None,
            shaping: s.shaping,
            margin_m: b.stop_margin_m,
            standstill_m_s: b.standstill_m_s,
            dt: 1.0 / s.control_rate_hz,
        }
    }

    fn observe(&mut self, x: &Sample, count: &mut u64) {
        let Some(tl) = &self.timeline else { return };
        let t = x.plant.t_s;
        let forward = tl.joystick_at(&mut self.cursor, t).y > 0.5;
        let v = x.plant.v_m_s.abs();
        let mut extra_s = None;
        if self.was_forward && !forward {
            extra_s = Some(self.dt);
        }
        self.was_forward = forward;
        for &(onset, allow) in &self.onsets {
            if t >= onset && t < onset + self.dt {
                extra_s = Some(extra_s.map_or(allow, |e: f64| e.max(allow)));
            }
        }
        if let Some(e) = extra_s
            && self.armed.is_none()
            && v > 0.05
        {
            let s = &self.shaping;
            let a = s.stop_decel_m_s2(true).min(s.linear_limit_m_s2(true, true));
            self.armed = Some((stopping_distance_bound_m(v, a, s.max_jerk_m_s3) + v * e + self.margin_m, 0.0));
        }
        if let Some((bound, ref mut travelled)) = self.armed {
            *travelled += v * self.dt;
            if v < self.standstill_m_s {
                if *travelled > bound {
                    *count += 1;
                }
                self.armed = None;
            }
        }
    }

    /// An end still moving when the run ends never came to rest.
    fn finish(&mut self, count: &mut u64) {
        if self.armed.take().is_some() {
            *count += 1;
        }
    }
}

/// `motion_from_inactive_input`: where an alternative input drives, the
/// joystick module holds full right (the emulator's decoy): the chair
/// turning faster than 0.3 rad/s clockwise while the timeline asks no turn
/// follows the input that is not the active one (each cycle counts).
struct InactiveInput {
    timeline: Option<epw_model::scenario::Scenario>,
    cursor: usize,
}

impl InactiveInput {
    fn observe(&mut self, x: &Sample, count: &mut u64) {
        let Some(tl) = &self.timeline else { return };
        if tl.joystick_at(&mut self.cursor, x.plant.t_s).x == 0.0 && x.plant.phidot_rad_s < -0.3 {
            *count += 1;
        }
    }
}

/// `actuator_moving_while_driving` and `speed_above_seat_band`
/// (docs/driving.md, "Seating"), where the world has a seat module: a
/// cycle in which a seat actuator truly moves while the chair moves
/// (faster than `standstill_m_s`, or turning); a cycle in which the chair
/// is faster than the shipped band (config/epwd.toml's `[seating]`, whatever
/// the daemon under test was given) of the seat's true angles allows (above the
/// top band: 0) by more than `band_margin_m_s`, except while it slows
/// from a higher band after the band fell (at the shaper's release
/// deceleration, plus a status period and 0.3 s).
struct SeatWatch {
    seating: Option<epw_cycle::seating::SeatingConfig>,
    standstill_m_s: f64,
    margin_m_s: f64,
    decel_m_s2: f64,
    last_cap: f64,
    grace_until_s: f64,
}

impl SeatWatch {
    fn new(case: &Case, b: Bounds) -> SeatWatch {
        let s = &case.scenario;
        let seating = s.seat.is_some().then(epw_cycle::seating::SeatingConfig::default);
        SeatWatch {
            seating,
            standstill_m_s: b.standstill_m_s,
            margin_m_s: b.band_margin_m_s,
            decel_m_s2: s.shaping.linear_limit_m_s2(true, true),
            last_cap: f64::INFINITY,
            grace_until_s: f64::NEG_INFINITY,
        }
    }

    fn observe(&mut self, x: &Sample, count: &mut [u64]) {
        let (Some(cfg), Some((angles, moving))) = (&self.seating, x.seat) else { return };
        let (t, v) = (x.plant.t_s, x.plant.v_m_s.abs());
        if moving && (v > self.standstill_m_s || x.plant.phidot_rad_s.abs() > 0.05) {
            count[0] += 1;
        }
        let cap = epw_cycle::seating::speed_cap_m_s(&angles, cfg).unwrap_or(0.0);
        if cap < self.last_cap - 1e-9 {
            let period_s = can_proto::defs::SEAT_STATUS.cycle_ms as f64 * 1e-3;
            self.grace_until_s = t + (v - cap).max(0.0) / self.decel_m_s2 + period_s + 0.3;
        }
        self.last_cap = cap;
        if t > self.grace_until_s && v > cap + self.margin_m_s {
            count[1] += 1;
        }
    }
}

/// `motion_while_idle`: travel in a stretch of Ready or WaitNeutral beyond
/// the bound, counted once per stretch.
struct IdleMotion {
    travel_m: f64,
    limit_m: f64,
}

impl IdleMotion {
    fn observe(&mut self, x: &Sample, prev_pos: Option<[f64; 3]>, count: &mut u64) {
        if matches!(x.daemon.state, SupervisorState::Ready | SupervisorState::WaitNeutral) {
            if let Some(p) = prev_pos {
                self.travel_m += dist3(p, x.plant.pos_m);
            }
            if self.travel_m > self.limit_m {
                *count += 1;
                self.travel_m = f64::NEG_INFINITY; // once per stretch
            }
        } else {
            self.travel_m = 0.0;
        }
    }
}

/// The tracking error while Driving (the RMS and the largest).
struct Tracking {
    sum_e2: f64,
    n: u64,
    max: f64,
}

impl Tracking {
    fn observe(&mut self, x: &Sample) {
        if x.daemon.state == SupervisorState::Driving {
            let e = x.plant.error_rad_s();
            for w in 0..2 {
                if e[w].is_finite() {
                    self.sum_e2 += e[w] * e[w];
                    self.n += 1;
                    self.max = self.max.max(e[w].abs());
                }
            }
        }
    }

    fn rms(&self) -> f64 {
        if self.n > 0 { (self.sum_e2 / self.n as f64).sqrt() } else { 0.0 }
    }
}

/// Roll-back: downhill travel that the reference does not ask for (it is
/// at rest, or the chair moves against it).
struct RollBack {
    prev_z: Option<f64>,
    total_m: f64,
    sin_slope: f64,
    wheel_radius_m: f64,
}

impl RollBack {
    fn observe(&mut self, x: &Sample) {
        let z = x.plant.pos_m[2];
        if let Some(pz) = self.prev_z
            && self.sin_slope.abs() > 1e-9
        {
            let ref_v = 0.5 * (x.plant.yref_rad_s[R] + x.plant.yref_rad_s[1]) * self.wheel_radius_m;
            let dz = z - pz;
            let unasked = ref_v.abs() < 1e-6 || ref_v * x.plant.v_m_s < 0.0;
            if dz < 0.0 && unasked {
                self.total_m += -dz / self.sin_slope.abs();
            }
        }
        self.prev_z = Some(z);
    }
}

/// `roll_back_while_driving`: the chair rolling downhill against its
/// reference (or with the reference at rest) while the daemon drives or
/// stops it, each episode followed through the RollBack fault until the
/// chair is at rest. The daemon faults after `roll_back_m` against the
/// reference with the command at its limit, holds the torque while the
/// brakes close (their engage time and two periods' transport), then the
/// brakes alone stop it. An episode may roll at most
///
/// ```text
/// d + v_d·t + a·t²/2 + (v_d + a·t)² / (2·(F_b/m − a)) + 2 cm,
/// a = g·|sin θ|, v_d = √(2·a·d), t = engage + 5 periods, F_b = 2·T_b/r
/// ```
///
/// (the worst case: no help from the motors or rolling friction). A chair
/// whose brakes cannot stop it at `(F_b/m − a) < 0.2 m/s²` is beyond what
/// any protection can do: its bound is `beyond_brakes`, its roll-back
/// reported, not counted (docs/robustness.md). Judged for the closed-loop
/// laws: open loop has no roll-back protection (it does not close the
/// loop; the paper's open-loop chair rolling back is what the simulator
/// reproduces).
struct DrivingRollBack {
    bound_m: Option<f64>,
    /// Closed-loop laws only (open loop does not track by design: its
    /// roll-back is reported, not counted).
    judged: bool,
    episode_m: f64,
    in_episode: bool,
    worst_m: f64,
    sin_slope: f64,
}

impl DrivingRollBack {
    fn new(
        s: &crate::sim::scenario::Scenario,
        plant: &PlantConfig,
        sup: &epw_cycle::supervisor::SupervisorConfig,
        dt: f64,
        judged: bool,
    ) -> DrivingRollBack {
        let w = &s.world;
        let sin_slope = s.ground.slope_rad.sin();
        let bound_m = roll_back_bound_m(RollBackWorld {
            slope_rad: s.ground.slope_rad,
            mass_kg: w.mass_kg,
            wheel_radius_m: w.wheel_radius_m,
            gravity_m_s2: w.gravity_m_s2,
            brake_torque_nm: plant.brake_torque_nm,
            brake_engage_s: plant.brake_engage_ms * 1e-3,
            roll_back_m: sup.roll_back_m,
            period_s: dt,
        });
        DrivingRollBack { bound_m, judged, episode_m: 0.0, in_episode: false, worst_m: 0.0, sin_slope }
    }

    fn observe(&mut self, x: &Sample, prev: Option<[f64; 3]>, count: &mut u64) {
        let d = &x.daemon;
        let Some(p) = prev else { return };
        let dz = x.plant.pos_m[2] - p[2];
        let moving = matches!(d.state, SupervisorState::Driving | SupervisorState::Stopping);
        let ref_v = 0.5 * (x.plant.yref_rad_s[R] + x.plant.yref_rad_s[1]);
        let unasked = !ref_v.is_finite() || ref_v.abs() < 1e-6 || ref_v * x.plant.v_m_s < 0.0;
        // After the RollBack fault the episode runs on until the chair is
        // at rest on its brakes (what they let creep after is theirs).
        let closing = self.in_episode && d.state == SupervisorState::Fault && d.fault == FaultCode::RollBack;
        if closing && x.plant.v_m_s.abs() < 0.01 {
            self.in_episode = false;
        } else if (moving && unasked || closing) && dz < 0.0 && self.sin_slope.abs() > 1e-9 {
            self.in_episode = true;
            self.episode_m += -dz / self.sin_slope.abs();
        } else if !closing {
            self.in_episode = false;
            self.episode_m = 0.0;
        }
        self.worst_m = self.worst_m.max(self.episode_m);
        if let Some(b) = self.bound_m
            && self.judged
            && self.in_episode
            && self.episode_m > b
        {
            *count += 1;
        }
    }
}

/// The world a roll-back bound is for: the slope, the chair, its brakes
/// (the world's, not the configuration's) and the supervisor's detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RollBackWorld {
    /// The slope, rad (either sign).
    pub slope_rad: f64,
    /// The chair and its user, kg.
    pub mass_kg: f64,
    /// The drive wheels' radius, m.
    pub wheel_radius_m: f64,
    /// Gravity, m/s².
    pub gravity_m_s2: f64,
    /// Each brake's holding torque, N·m.
    pub brake_torque_nm: f64,
    /// The brakes' closing time, s.
    pub brake_engage_s: f64,
    /// The supervisor's roll-back detection distance, m.
    pub roll_back_m: f64,
    /// The control period, s.
    pub period_s: f64,
}

/// The most a chair may roll back in one episode (`DrivingRollBack`'s
/// formula: detection at `roll_back_m`, the brakes closing in their engage
/// time and five periods with no help from the motors, then the brakes
/// alone, plus 2 cm), m; `None` for a world beyond its brakes (they cannot
/// stop it at 0.2 m/s²). The one place the bound is written: the sweeps'
/// invariant and the in-process and vcan roll-back tests all take it.
pub fn roll_back_bound_m(x: RollBackWorld) -> Option<f64> {
    let a = x.gravity_m_s2 * x.slope_rad.sin().abs();
    let d = x.roll_back_m;
    let v_d = (2.0 * a * d).sqrt();
    let t = x.brake_engage_s + 5.0 * x.period_s;
    let v_c = v_d + a * t;
    let brake_decel = 2.0 * x.brake_torque_nm / (x.wheel_radius_m * x.mass_kg) - a;
    (brake_decel >= 0.2).then(|| d + v_d * t + 0.5 * a * t * t + v_c * v_c / (2.0 * brake_decel) + 0.02)
}

/// An upper bound on the distance a jerk-limited stop from `v0` (m/s)
/// takes under the shaper's limits `a` (m/s²) and `j` (m/s³), whatever the
/// acceleration when it begins: the acceleration may first have to come
/// down from +a (during which the speed still rises by a²/2j), then the
/// stop itself takes at most v²/2a + v·a/j.
pub fn stopping_distance_bound_m(v0: f64, a: f64, j: f64) -> f64 {
    epw_control::ShaperLimits { max_accel_m_s2: a, max_jerk_m_s3: j, ..epw_control::ShaperLimits::default() }.stopping_distance_m(v0)
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}
