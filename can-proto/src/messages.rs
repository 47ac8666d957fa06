//! The typed messages, in SI units, with `encode` and `decode`. Layouts come
//! from [`crate::defs`]; nothing here repeats a bit position or a scale.

use crate::defs::{self, MessageDef, Node};
use crate::e2e;
use crate::frame::Frame;
use crate::signal::{SignalDef, word_of};
use core::fmt;

/// Why a frame is not a valid message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeError {
    /// No message of the contract has this identifier.
    UnknownId(u16),
    /// The data length is not the message's.
    WrongLength {
        /// The identifier.
        id: u16,
        /// The contract's length.
        expected: u8,
        /// The frame's.
        got: u8,
    },
    /// The E2E CRC does not match.
    CrcMismatch {
        /// The identifier.
        id: u16,
        /// The CRC computed over the frame.
        expected: u8,
        /// The CRC the frame carries.
        got: u8,
    },
    /// A signal's value is outside its range (or not a known code).
    OutOfRange {
        /// The identifier.
        id: u16,
        /// The signal.
        signal: &'static str,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DecodeError::UnknownId(id) => write!(f, "unknown identifier 0x{id:03X}"),
            DecodeError::WrongLength { id, expected, got } => write!(f, "0x{id:03X}: length {got}, expected {expected}"),
            DecodeError::CrcMismatch { id, expected, got } => write!(f, "0x{id:03X}: CRC 0x{got:02X}, expected 0x{expected:02X}"),
            DecodeError::OutOfRange { id, signal } => write!(f, "0x{id:03X}: {signal} out of range"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for DecodeError {}

/// Signal positions by name, resolved from the message table at compile
/// time (a name the table does not have fails the build).
mod at {
    use crate::defs;
    pub const ES_SOURCE: usize = defs::EMERGENCY_STOP.index_of("Source");
    pub const ES_REASON: usize = defs::EMERGENCY_STOP.index_of("Reason");
    pub const VC_ENABLE: usize = defs::VOLTAGE_COMMAND.index_of("Enable");
    pub const VC_RELEASE_BRAKE: usize = defs::VOLTAGE_COMMAND.index_of("ReleaseBrake");
    pub const VC_VOLTAGE_R: usize = defs::VOLTAGE_COMMAND.index_of("VoltageR");
    pub const VC_VOLTAGE_L: usize = defs::VOLTAGE_COMMAND.index_of("VoltageL");
    pub const JOY_RESET: usize = defs::JOYSTICK.index_of("ButtonReset");
    pub const JOY_PROFILE: usize = defs::JOYSTICK.index_of("ButtonProfile");
    pub const JOY_X: usize = defs::JOYSTICK.index_of("X");
    pub const JOY_Y: usize = defs::JOYSTICK.index_of("Y");
    pub const FB_WATCHDOG: usize = defs::MOTOR_FEEDBACK_R.index_of("WatchdogTripped");
    pub const FB_OVER_CURRENT: usize = defs::MOTOR_FEEDBACK_R.index_of("OverCurrent");
    pub const FB_UNDER_VOLTAGE: usize = defs::MOTOR_FEEDBACK_R.index_of("UnderVoltage");
    pub const FB_OVER_TEMPERATURE: usize = defs::MOTOR_FEEDBACK_R.index_of("OverTemperature");
    pub const FB_POSITION: usize = defs::MOTOR_FEEDBACK_R.index_of("Position");
    pub const FB_CURRENT: usize = defs::MOTOR_FEEDBACK_R.index_of("Current");
    pub const INC_PITCH: usize = defs::INCLINOMETER.index_of("Pitch");
    pub const INC_ROLL: usize = defs::INCLINOMETER.index_of("Roll");
    pub const ST_STATE: usize = defs::DAEMON_STATUS.index_of("State");
    pub const ST_FAULT: usize = defs::DAEMON_STATUS.index_of("FaultCode");
    pub const ST_LATENCY: usize = defs::DAEMON_STATUS.index_of("WorstLatency");
    pub const ST_OVERRUNS: usize = defs::DAEMON_STATUS.index_of("Overruns");
    pub const ST_PROFILE: usize = defs::DAEMON_STATUS.index_of("Profile");
    pub const ST_BATTERY: usize = defs::DAEMON_STATUS.index_of("Battery");
    pub const ST_INH_CHARGER: usize = defs::DAEMON_STATUS.index_of("InhibitCharger");
    pub const ST_INH_SEAT: usize = defs::DAEMON_STATUS.index_of("InhibitSeat");
    pub const ST_INH_EXTERNAL: usize = defs::DAEMON_STATUS.index_of("InhibitExternal");
    pub const ST_INH_SILENT: usize = defs::DAEMON_STATUS.index_of("InhibitSilent");
    pub const SUP_BATTERY: usize = defs::DRIVE_SUPPLY_R.index_of("BatteryVoltage");
    pub const INH_CHARGER: usize = defs::DRIVE_INHIBIT.index_of("Charger");
    pub const INH_SEAT: usize = defs::DRIVE_INHIBIT.index_of("SeatRaised");
    pub const INH_EXTERNAL: usize = defs::DRIVE_INHIBIT.index_of("External");
    pub const REF_R: usize = defs::DRIVE_REFERENCE.index_of("ReferenceR");
    pub const REF_L: usize = defs::DRIVE_REFERENCE.index_of("ReferenceL");
    pub const PT_X: usize = defs::PLANT_TRUTH.index_of("X");
    pub const PT_Y: usize = defs::PLANT_TRUTH.index_of("Y");
    pub const PT_Z: usize = defs::PLANT_TRUTH.index_of("Z");
    pub const PT_HEADING: usize = defs::PLANT_TRUTH.index_of("Heading");
    /// Heartbeat's one signal.
    pub const HB_STATE: usize = defs::heartbeat(defs::Node::Epwd).index_of("State");
}

/// A frame builder for one message definition.
struct Enc {
    def: &'static MessageDef,
    word: u64,
}

impl Enc {
    fn new(def: &'static MessageDef) -> Enc {
        Enc { def, word: 0 }
    }
    fn put(mut self, idx: usize, physical: f64) -> Enc {
        self.def.signals[idx].put(&mut self.word, physical);
        self
    }
    fn put_raw(mut self, idx: usize, raw: i64) -> Enc {
        self.def.signals[idx].put_raw(&mut self.word, raw);
        self
    }
    fn flag(self, idx: usize, on: bool) -> Enc {
        self.put_raw(idx, on as i64)
    }
    fn finish(self, counter: u8) -> Frame {
        let mut data = self.word.to_le_bytes();
        for b in &mut data[self.def.dlc as usize..] {
            *b = 0;
        }
        e2e::protect(self.def, &mut data, counter);
        Frame { id: self.def.id, len: self.def.dlc, data }
    }
}

/// A checked frame being read for one message definition.
struct Dec {
    def: &'static MessageDef,
    word: u64,
    counter: u8,
}

impl Dec {
    fn new(def: &'static MessageDef, frame: &Frame) -> Result<Dec, DecodeError> {
        if frame.len != def.dlc {
            return Err(DecodeError::WrongLength { id: def.id, expected: def.dlc, got: frame.len });
        }
        let counter = e2e::check(def, frame.bytes()).map_err(|(expected, got)| DecodeError::CrcMismatch { id: def.id, expected, got })?;
        Ok(Dec { def, word: word_of(&frame.data), counter })
    }
    fn sig(&self, idx: usize) -> &'static SignalDef {
        &self.def.signals[idx]
    }
    fn get(&self, idx: usize) -> Result<f64, DecodeError> {
        let s = self.sig(idx);
        s.checked(self.word).ok_or(DecodeError::OutOfRange { id: self.def.id, signal: s.name })
    }
    fn raw(&self, idx: usize) -> i64 {
        self.sig(idx).raw(self.word)
    }
    fn flag(&self, idx: usize) -> bool {
        self.raw(idx) != 0
    }
    fn code<T>(&self, idx: usize, f: impl Fn(u8) -> Option<T>) -> Result<T, DecodeError> {
        u8::try_from(self.raw(idx)).ok().and_then(f).ok_or(DecodeError::OutOfRange { id: self.def.id, signal: self.sig(idx).name })
    }
}

macro_rules! code_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $n:expr),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name { $($(#[$vm])* $v = $n),+ }
        impl $name {
            /// Every value.
            pub const ALL: &'static [$name] = &[$($name::$v),+];
            /// Every value's code and name: the DBC's value table.
            pub const TABLE: &'static [(u8, &'static str)] = &[$(($n, stringify!($v))),+];
            /// The value with this code.
            pub fn from_code(c: u8) -> Option<$name> { match c { $($n => Some($name::$v),)+ _ => None } }
            /// Its code on the wire.
            pub fn code(self) -> u8 { self as u8 }
            /// Its name.
            pub fn name(self) -> &'static str { match self { $($name::$v => stringify!($v)),+ } }
        }
    };
}

code_enum!(
    /// The supervisor's state, as `DaemonStatus` carries it.
    SupervisorState {
        /// Starting up.
        Init = 0,
        /// Waiting for the joystick to be seen centred.
        WaitNeutral = 1,
        /// At rest, ready to drive.
        Ready = 2,
        /// Driving.
        Driving = 3,
        /// A controlled ramp to standstill.
        Stopping = 4,
        /// Latched fault: zero volts, Enable off.
        Fault = 5,
        /// A drive inhibit input is set (charger, seat raised, external):
        /// zero volts, Enable off, brakes on; DaemonStatus says which.
        Inhibited = 6,
    }
);

code_enum!(
    /// Why the supervisor is in `Fault` (or `Stopping`).
    FaultCode {
        /// No fault.
        None = 0,
        /// No valid motor feedback within its timeout.
        FeedbackTimeout = 1,
        /// No valid joystick frame within its timeout.
        JoystickTimeout = 2,
        /// CRC or alive-counter errors above the tolerated rate.
        E2eErrors = 3,
        /// Motor current above its limit.
        OverCurrent = 4,
        /// A drive board reported a fault flag.
        DriveFault = 5,
        /// Battery under-voltage.
        UnderVoltage = 6,
        /// Encoder or current implausible against the model.
        Implausible = 7,
        /// The CAN controller went bus-off.
        BusOff = 8,
        /// The CAN controller is error-passive.
        ErrorPassive = 9,
        /// A streak of scan-cycle overruns.
        Overruns = 10,
        /// An EmergencyStop frame.
        EmergencyStop = 11,
        /// Values out of range.
        OutOfRange = 12,
        /// No valid inclinometer frame within its timeout.
        InclinometerTimeout = 13,
        /// An internal error (a non-finite controller output).
        Internal = 14,
        /// The wheels moved beyond the bound while the daemon held them
        /// (Ready, WaitNeutral, or holding torque).
        UnintendedMotion = 15,
        /// A wheel did not follow its reference, beyond the bound for
        /// longer than the time, while the command was not saturated.
        TrackingError = 16,
        /// A wheel faster than the overspeed bound.
        Overspeed = 17,
        /// A VoltageCommand on the bus that this daemon did not send (a
        /// second controller).
        ForeignCommand = 18,
        /// A drive inhibit input was set (the cause of a controlled stop and
        /// of `Inhibited`; not a fault: it clears when the input does).
        Inhibited = 19,
        /// The battery fell below `[battery] stop_below_v`: a controlled
        /// stop, then latched until it is back above with a reset.
        BatteryLow = 20,
    }
);

code_enum!(
    /// The battery's level against the configured thresholds, as
    /// `DaemonStatus` carries it.
    BatteryLevel {
        /// No DriveSupply frame within its timeout: saturation at the
        /// configured nominal voltage, no derating.
        Unknown = 0,
        /// Above `derate_below_v`.
        Normal = 1,
        /// Below `derate_below_v`: speed derated.
        Derated = 2,
        /// Below `warn_below_v`: derated, and a warning.
        Low = 3,
        /// Below `stop_below_v`: a controlled stop.
        Critical = 4,
    }
);

code_enum!(
    /// Why an `EmergencyStop` was sent.
    StopReason {
        /// Not given.
        Unspecified = 0,
        /// A stop button.
        Button = 1,
        /// A drive board fault.
        DriveFault = 2,
        /// Excessive tilt.
        Tilt = 3,
        /// The daemon's supervisor.
        Supervisor = 4,
        /// A test.
        Test = 5,
    }
);

code_enum!(
    /// A node's CANopen NMT state, as its heartbeat carries it.
    NmtState {
        /// Boot-up.
        BootUp = 0,
        /// Stopped.
        Stopped = 4,
        /// Operational.
        Operational = 5,
        /// Pre-operational.
        PreOperational = 127,
    }
);

/// A latched stop request from any node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmergencyStop {
    /// Alive counter.
    pub counter: u8,
    /// The requesting node's id.
    pub source: u8,
    /// Why.
    pub reason: StopReason,
}

impl EmergencyStop {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::EMERGENCY_STOP)
            .put_raw(at::ES_SOURCE, self.source as i64)
            .put_raw(at::ES_REASON, self.reason.code() as i64)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::EMERGENCY_STOP, frame)?;
        Ok(EmergencyStop { counter: d.counter, source: d.get(at::ES_SOURCE)? as u8, reason: d.code(at::ES_REASON, StopReason::from_code)? })
    }
}

/// Motor voltages for both drive boards.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoltageCommand {
    /// Alive counter.
    pub counter: u8,
    /// Drive the motors (false: zero volts, bridges off).
    pub enable: bool,
    /// Let the parking brakes go (only with `enable`; false engages them:
    /// the daemon holds torque while they close and opens them only once
    /// the torque is there).
    pub release_brake: bool,
    /// Voltage `[R, L]`, V, within ±30 V, 1 mV resolution.
    pub voltage_v: [f64; 2],
}

impl VoltageCommand {
    /// The frame (voltages saturate at ±30 V; NaN is sent as 0 V).
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::VOLTAGE_COMMAND)
            .flag(at::VC_ENABLE, self.enable)
            .flag(at::VC_RELEASE_BRAKE, self.release_brake)
            .put(at::VC_VOLTAGE_R, self.voltage_v[0])
            .put(at::VC_VOLTAGE_L, self.voltage_v[1])
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::VOLTAGE_COMMAND, frame)?;
        Ok(VoltageCommand {
            counter: d.counter,
            enable: d.flag(at::VC_ENABLE),
            release_brake: d.flag(at::VC_RELEASE_BRAKE),
            voltage_v: [d.get(at::VC_VOLTAGE_R)?, d.get(at::VC_VOLTAGE_L)?],
        })
    }
}

/// The joystick module's deflection and buttons.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joystick {
    /// Alive counter.
    pub counter: u8,
    /// Right deflection in [-1, 1].
    pub x: f64,
    /// Forward deflection in [-1, 1].
    pub y: f64,
    /// The fault-reset button is held.
    pub reset_button: bool,
    /// The speed-profile button is held.
    pub profile_button: bool,
}

impl Joystick {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::JOYSTICK)
            .flag(at::JOY_RESET, self.reset_button)
            .flag(at::JOY_PROFILE, self.profile_button)
            .put(at::JOY_X, self.x)
            .put(at::JOY_Y, self.y)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::JOYSTICK, frame)?;
        Ok(Joystick {
            counter: d.counter,
            reset_button: d.flag(at::JOY_RESET),
            profile_button: d.flag(at::JOY_PROFILE),
            x: d.get(at::JOY_X)?,
            y: d.get(at::JOY_Y)?,
        })
    }
}

/// Which drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// Right.
    R,
    /// Left.
    L,
}

impl Side {
    /// Index into `[R, L]` arrays.
    pub fn index(self) -> usize {
        match self {
            Side::R => 0,
            Side::L => 1,
        }
    }
    /// The feedback message definition of this side.
    pub fn feedback_def(self) -> &'static MessageDef {
        match self {
            Side::R => &defs::MOTOR_FEEDBACK_R,
            Side::L => &defs::MOTOR_FEEDBACK_L,
        }
    }
    /// The supply message definition of this side.
    pub fn supply_def(self) -> &'static MessageDef {
        match self {
            Side::R => &defs::DRIVE_SUPPLY_R,
            Side::L => &defs::DRIVE_SUPPLY_L,
        }
    }
    /// The drive board node of this side.
    pub fn node(self) -> Node {
        match self {
            Side::R => Node::DriveR,
            Side::L => Node::DriveL,
        }
    }
}

/// A drive board's status flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveFlags {
    /// No valid command for the drive's timeout: it holds zero volts.
    pub watchdog_tripped: bool,
    /// Current limit exceeded.
    pub over_current: bool,
    /// Battery below the drive's minimum.
    pub under_voltage: bool,
    /// Too hot.
    pub over_temperature: bool,
}

impl DriveFlags {
    /// Whether any flag is raised.
    pub fn any(&self) -> bool {
        self.watchdog_tripped || self.over_current || self.under_voltage || self.over_temperature
    }
}

/// A drive board's feedback: encoder, current, status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorFeedback {
    /// Which drive sent it.
    pub side: Side,
    /// Alive counter.
    pub counter: u8,
    /// Encoder position, counts, wrapping at 2³².
    pub position_counts: u32,
    /// Armature current, A, 1 mA resolution.
    pub current_a: f64,
    /// Status flags.
    pub flags: DriveFlags,
}

impl MotorFeedback {
    /// The frame (current saturates at its range).
    pub fn encode(&self) -> Frame {
        Enc::new(self.side.feedback_def())
            .flag(at::FB_WATCHDOG, self.flags.watchdog_tripped)
            .flag(at::FB_OVER_CURRENT, self.flags.over_current)
            .flag(at::FB_UNDER_VOLTAGE, self.flags.under_voltage)
            .flag(at::FB_OVER_TEMPERATURE, self.flags.over_temperature)
            .put_raw(at::FB_POSITION, self.position_counts as i64)
            .put(at::FB_CURRENT, self.current_a)
            .finish(self.counter)
    }
    /// From a frame of either side.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let side = match frame.id {
            id if id == defs::MOTOR_FEEDBACK_R.id => Side::R,
            id if id == defs::MOTOR_FEEDBACK_L.id => Side::L,
            id => return Err(DecodeError::UnknownId(id)),
        };
        let d = Dec::new(side.feedback_def(), frame)?;
        Ok(MotorFeedback {
            side,
            counter: d.counter,
            flags: DriveFlags {
                watchdog_tripped: d.flag(at::FB_WATCHDOG),
                over_current: d.flag(at::FB_OVER_CURRENT),
                under_voltage: d.flag(at::FB_UNDER_VOLTAGE),
                over_temperature: d.flag(at::FB_OVER_TEMPERATURE),
            },
            position_counts: d.raw(at::FB_POSITION) as u32,
            current_a: d.get(at::FB_CURRENT)?,
        })
    }
}

/// The tilt sensor's reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inclinometer {
    /// Alive counter.
    pub counter: u8,
    /// Pitch, rad, nose up positive (0.01° on the wire).
    pub pitch_rad: f64,
    /// Roll, rad, right side down positive (0.01° on the wire).
    pub roll_rad: f64,
}

impl Inclinometer {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::INCLINOMETER)
            .put(at::INC_PITCH, self.pitch_rad.to_degrees())
            .put(at::INC_ROLL, self.roll_rad.to_degrees())
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::INCLINOMETER, frame)?;
        Ok(Inclinometer { counter: d.counter, pitch_rad: d.get(at::INC_PITCH)?.to_radians(), roll_rad: d.get(at::INC_ROLL)?.to_radians() })
    }
}

/// The daemon's status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DaemonStatus {
    /// Alive counter.
    pub counter: u8,
    /// Supervisor state.
    pub state: SupervisorState,
    /// Active or latched fault.
    pub fault: FaultCode,
    /// Worst wake-up latency since the last status, µs (saturating).
    pub worst_latency_us: u16,
    /// Overruns since the last status (saturating at 255).
    pub overruns: u8,
    /// The active drive profile's position in the configured list.
    pub profile: u8,
    /// The battery's level.
    pub battery: BatteryLevel,
    /// What inhibits driving now.
    pub inhibit: InhibitFlags,
}

/// What inhibits driving, as `DaemonStatus` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct InhibitFlags {
    /// The charger is connected.
    pub charger: bool,
    /// The seat is raised.
    pub seat_raised: bool,
    /// The external inhibit input is set.
    pub external: bool,
    /// The DriveInhibit frames stopped (or, where required, never came).
    pub silent: bool,
}

impl InhibitFlags {
    /// Whether any is set.
    pub fn any(&self) -> bool {
        self.charger || self.seat_raised || self.external || self.silent
    }

    /// The names of those set, for logs and `epwd status` (`"charger,seat"`;
    /// `""` for none).
    pub fn names(&self) -> impl Iterator<Item = &'static str> + '_ {
        [(self.charger, "charger"), (self.seat_raised, "seat-raised"), (self.external, "external"), (self.silent, "inhibit-input-silent")]
            .into_iter()
            .filter_map(|(on, n)| on.then_some(n))
    }
}

impl Default for DaemonStatus {
    fn default() -> Self {
        DaemonStatus {
            counter: 0,
            state: SupervisorState::Init,
            fault: FaultCode::None,
            worst_latency_us: 0,
            overruns: 0,
            profile: 0,
            battery: BatteryLevel::Unknown,
            inhibit: InhibitFlags::default(),
        }
    }
}

impl DaemonStatus {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::DAEMON_STATUS)
            .put_raw(at::ST_STATE, self.state.code() as i64)
            .put_raw(at::ST_FAULT, self.fault.code() as i64)
            .put_raw(at::ST_LATENCY, self.worst_latency_us as i64)
            .put_raw(at::ST_OVERRUNS, self.overruns as i64)
            .put_raw(at::ST_PROFILE, self.profile.min(15) as i64)
            .put_raw(at::ST_BATTERY, self.battery.code() as i64)
            .flag(at::ST_INH_CHARGER, self.inhibit.charger)
            .flag(at::ST_INH_SEAT, self.inhibit.seat_raised)
            .flag(at::ST_INH_EXTERNAL, self.inhibit.external)
            .flag(at::ST_INH_SILENT, self.inhibit.silent)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::DAEMON_STATUS, frame)?;
        Ok(DaemonStatus {
            counter: d.counter,
            state: d.code(at::ST_STATE, SupervisorState::from_code)?,
            fault: d.code(at::ST_FAULT, FaultCode::from_code)?,
            worst_latency_us: d.raw(at::ST_LATENCY) as u16,
            overruns: d.raw(at::ST_OVERRUNS) as u8,
            profile: d.raw(at::ST_PROFILE) as u8,
            battery: d.code(at::ST_BATTERY, BatteryLevel::from_code)?,
            inhibit: InhibitFlags {
                charger: d.flag(at::ST_INH_CHARGER),
                seat_raised: d.flag(at::ST_INH_SEAT),
                external: d.flag(at::ST_INH_EXTERNAL),
                silent: d.flag(at::ST_INH_SILENT),
            },
        })
    }
}

/// A drive board's measured battery voltage at its bridge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSupply {
    /// Which drive sent it.
    pub side: Side,
    /// Alive counter.
    pub counter: u8,
    /// The voltage, V (1 mV, 0 to 65.535; saturating, NaN as 0).
    pub battery_v: f64,
}

impl DriveSupply {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(self.side.supply_def()).put(at::SUP_BATTERY, self.battery_v).finish(self.counter)
    }
    /// From a frame of either side.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let side = match frame.id {
            id if id == defs::DRIVE_SUPPLY_R.id => Side::R,
            id if id == defs::DRIVE_SUPPLY_L.id => Side::L,
            id => return Err(DecodeError::UnknownId(id)),
        };
        let d = Dec::new(side.supply_def(), frame)?;
        Ok(DriveSupply { side, counter: d.counter, battery_v: d.get(at::SUP_BATTERY)? })
    }
}

/// The drive inhibit inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveInhibit {
    /// Alive counter.
    pub counter: u8,
    /// The charger is connected.
    pub charger: bool,
    /// The seat is raised.
    pub seat_raised: bool,
    /// Another inhibit input.
    pub external: bool,
}

impl DriveInhibit {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::DRIVE_INHIBIT)
            .flag(at::INH_CHARGER, self.charger)
            .flag(at::INH_SEAT, self.seat_raised)
            .flag(at::INH_EXTERNAL, self.external)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::DRIVE_INHIBIT, frame)?;
        Ok(DriveInhibit {
            counter: d.counter,
            charger: d.flag(at::INH_CHARGER),
            seat_raised: d.flag(at::INH_SEAT),
            external: d.flag(at::INH_EXTERNAL),
        })
    }
}

/// The daemon's wheel-speed references (telemetry, 100 Hz).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveReference {
    /// Alive counter.
    pub counter: u8,
    /// References `[R, L]`, rad/s (1 mrad/s, ±32.767; saturating, NaN as 0).
    pub omega_rad_s: [f64; 2],
}

impl DriveReference {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::DRIVE_REFERENCE).put(at::REF_R, self.omega_rad_s[0]).put(at::REF_L, self.omega_rad_s[1]).finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::DRIVE_REFERENCE, frame)?;
        Ok(DriveReference { counter: d.counter, omega_rad_s: [d.get(at::REF_R)?, d.get(at::REF_L)?] })
    }
}

/// The emulated chassis' true pose (test telemetry; not protected).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantTruth {
    /// World x, m (1 mm, ±131 m).
    pub x_m: f64,
    /// World y, m (1 mm, ±131 m).
    pub y_m: f64,
    /// Height, m (1 mm, ±8.19 m).
    pub z_m: f64,
    /// Heading, rad, wrapped to (−π, π] on encoding.
    pub heading_rad: f64,
}

impl PlantTruth {
    /// The frame (values saturate at their ranges).
    pub fn encode(&self) -> Frame {
        let h = wrap_pi(self.heading_rad);
        Enc::new(&defs::PLANT_TRUTH)
            .put(at::PT_X, self.x_m)
            .put(at::PT_Y, self.y_m)
            .put(at::PT_Z, self.z_m)
            .put(at::PT_HEADING, h)
            .finish(0)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::PLANT_TRUTH, frame)?;
        Ok(PlantTruth { x_m: d.get(at::PT_X)?, y_m: d.get(at::PT_Y)?, z_m: d.get(at::PT_Z)?, heading_rad: d.get(at::PT_HEADING)? })
    }
}

/// An angle wrapped to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    if !a.is_finite() {
        return 0.0;
    }
    let tau = core::f64::consts::TAU;
    let mut w = a % tau;
    if w > core::f64::consts::PI {
        w -= tau;
    } else if w <= -core::f64::consts::PI {
        w += tau;
    }
    w
}

/// A node's heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    /// The node.
    pub node: Node,
    /// Its NMT state.
    pub state: NmtState,
}

impl Heartbeat {
    fn def(node: Node) -> &'static MessageDef {
        defs::by_id(node.heartbeat_id()).expect("every node has a heartbeat in the table")
    }
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(Heartbeat::def(self.node)).put_raw(at::HB_STATE, self.state.code() as i64).finish(0)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let node = frame.id.checked_sub(0x700).and_then(|n| Node::from_id(n as u8)).ok_or(DecodeError::UnknownId(frame.id))?;
        let d = Dec::new(Heartbeat::def(node), frame)?;
        Ok(Heartbeat { node, state: d.code(at::HB_STATE, NmtState::from_code)? })
    }
}

/// Any message of the contract.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// `EmergencyStop`.
    EmergencyStop(EmergencyStop),
    /// `VoltageCommand`.
    VoltageCommand(VoltageCommand),
    /// `Joystick`.
    Joystick(Joystick),
    /// `DriveInhibit`.
    DriveInhibit(DriveInhibit),
    /// `MotorFeedbackR` or `MotorFeedbackL`.
    MotorFeedback(MotorFeedback),
    /// `DriveSupplyR` or `DriveSupplyL`.
    DriveSupply(DriveSupply),
    /// `Inclinometer`.
    Inclinometer(Inclinometer),
    /// `DaemonStatus`.
    DaemonStatus(DaemonStatus),
    /// `DriveReference`.
    DriveReference(DriveReference),
    /// `PlantTruth`.
    PlantTruth(PlantTruth),
    /// `Heartbeat_*`.
    Heartbeat(Heartbeat),
}

impl Message {
    /// Decodes any frame of the contract.
    pub fn decode(frame: &Frame) -> Result<Message, DecodeError> {
        // By the table's identifiers (one source: defs.rs).
        const ESTOP: u16 = defs::EMERGENCY_STOP.id;
        const VOLTAGE: u16 = defs::VOLTAGE_COMMAND.id;
        const JOY: u16 = defs::JOYSTICK.id;
        const FB_R: u16 = defs::MOTOR_FEEDBACK_R.id;
        const FB_L: u16 = defs::MOTOR_FEEDBACK_L.id;
        const INHIBIT: u16 = defs::DRIVE_INHIBIT.id;
        const SUP_R: u16 = defs::DRIVE_SUPPLY_R.id;
        const SUP_L: u16 = defs::DRIVE_SUPPLY_L.id;
        const INC: u16 = defs::INCLINOMETER.id;
        const STATUS: u16 = defs::DAEMON_STATUS.id;
        const REFERENCE: u16 = defs::DRIVE_REFERENCE.id;
        const TRUTH: u16 = defs::PLANT_TRUTH.id;
        Ok(match frame.id {
            ESTOP => Message::EmergencyStop(EmergencyStop::decode(frame)?),
            VOLTAGE => Message::VoltageCommand(VoltageCommand::decode(frame)?),
            JOY => Message::Joystick(Joystick::decode(frame)?),
            FB_R | FB_L => Message::MotorFeedback(MotorFeedback::decode(frame)?),
            INHIBIT => Message::DriveInhibit(DriveInhibit::decode(frame)?),
            SUP_R | SUP_L => Message::DriveSupply(DriveSupply::decode(frame)?),
            INC => Message::Inclinometer(Inclinometer::decode(frame)?),
            STATUS => Message::DaemonStatus(DaemonStatus::decode(frame)?),
            REFERENCE => Message::DriveReference(DriveReference::decode(frame)?),
            TRUTH => Message::PlantTruth(PlantTruth::decode(frame)?),
            0x701..=0x77F => Message::Heartbeat(Heartbeat::decode(frame)?),
            id => return Err(DecodeError::UnknownId(id)),
        })
    }

    /// Encodes it.
    pub fn encode(&self) -> Frame {
        match self {
            Message::EmergencyStop(m) => m.encode(),
            Message::VoltageCommand(m) => m.encode(),
            Message::Joystick(m) => m.encode(),
            Message::MotorFeedback(m) => m.encode(),
            Message::DriveInhibit(m) => m.encode(),
            Message::DriveSupply(m) => m.encode(),
            Message::Inclinometer(m) => m.encode(),
            Message::DaemonStatus(m) => m.encode(),
            Message::DriveReference(m) => m.encode(),
            Message::PlantTruth(m) => m.encode(),
            Message::Heartbeat(m) => m.encode(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_table_identifier_decodes_to_its_message() {
        // Each identifier in the table reaches a decoder (a wrong length is
        // that decoder's answer, not UnknownId).
        for def in defs::ALL {
            let f = Frame { id: def.id, len: 0, data: [0; 8] };
            assert!(matches!(Message::decode(&f), Err(DecodeError::WrongLength { .. })), "{}", def.name);
        }
        assert_eq!(Message::decode(&Frame { id: 0x123, len: 8, data: [0; 8] }), Err(DecodeError::UnknownId(0x123)));
        assert_eq!(Message::decode(&Frame { id: 0x77F, len: 1, data: [0; 8] }), Err(DecodeError::UnknownId(0x77F)));
    }

    #[test]
    fn wrap_pi_wraps() {
        use core::f64::consts::PI;
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(0.5) - 0.5).abs() < 1e-12);
        assert_eq!(wrap_pi(f64::NAN), 0.0);
    }
}
