//! The signals of a frame by name: positions resolved from the message
//! table at compile time, and the word they are packed into.

use super::*;

/// Signal positions by name, resolved from the message table at compile
/// time (a name the table does not have fails the build).
pub(crate) mod at {
    use crate::defs;
    pub const ES_SOURCE: usize = defs::EMERGENCY_STOP.index_of("Source");
    pub const ES_REASON: usize = defs::EMERGENCY_STOP.index_of("Reason");
    pub const VC_ENABLE: usize = defs::VOLTAGE_COMMAND.index_of("Enable");
    pub const VC_RELEASE_BRAKE: usize = defs::VOLTAGE_COMMAND.index_of("ReleaseBrake");
    pub const VC_VOLTAGE_R: usize = defs::VOLTAGE_COMMAND.index_of("VoltageR");
    pub const VC_VOLTAGE_L: usize = defs::VOLTAGE_COMMAND.index_of("VoltageL");
    pub const JOY_RESET: usize = defs::JOYSTICK.index_of("ButtonReset");
    pub const JOY_PROFILE: usize = defs::JOYSTICK.index_of("ButtonProfile");
    pub const JOY_AUTONOMY: usize = defs::JOYSTICK.index_of("ButtonAutonomy");
    pub const AU_LINEAR: usize = defs::AUTONOMY_COMMAND.index_of("LinearSpeed");
    pub const AU_YAW: usize = defs::AUTONOMY_COMMAND.index_of("YawRate");
    pub const SS_SCALE: usize = defs::SPEED_SCALE.index_of("Scale");
    pub const OP_X: usize = defs::ODOMETRY_POSE.index_of("X");
    pub const OP_Y: usize = defs::ODOMETRY_POSE.index_of("Y");
    pub const OP_HEADING: usize = defs::ODOMETRY_POSE.index_of("Heading");
    pub const OT_LINEAR: usize = defs::ODOMETRY_TWIST.index_of("LinearSpeed");
    pub const OT_YAW: usize = defs::ODOMETRY_TWIST.index_of("YawRate");
    pub const ST_ATTENDANT: usize = defs::DAEMON_STATUS.index_of("AttendantControl");
    pub const ATT_CONTROL: usize = defs::ATTENDANT_JOYSTICK.index_of("ButtonControl");
    pub const ATT_X: usize = defs::ATTENDANT_JOYSTICK.index_of("X");
    pub const ATT_Y: usize = defs::ATTENDANT_JOYSTICK.index_of("Y");
    pub const SW_FORWARD: usize = defs::SWITCH_INPUT.index_of("SwitchForward");
    pub const SW_REVERSE: usize = defs::SWITCH_INPUT.index_of("SwitchReverse");
    pub const SW_LEFT: usize = defs::SWITCH_INPUT.index_of("SwitchLeft");
    pub const SW_RIGHT: usize = defs::SWITCH_INPUT.index_of("SwitchRight");
    pub const SW_SELECT: usize = defs::SWITCH_INPUT.index_of("SwitchSelect");
    pub const SW_STOP: usize = defs::SWITCH_INPUT.index_of("StopSwitchClosed");
    pub const SP_STOP: usize = defs::SIP_PUFF_INPUT.index_of("StopSwitchClosed");
    pub const SP_PRESSURE: usize = defs::SIP_PUFF_INPUT.index_of("Pressure");
    pub const HA_MODE: usize = defs::HEAD_ARRAY_INPUT.index_of("SwitchMode");
    pub const HA_STOP: usize = defs::HEAD_ARRAY_INPUT.index_of("StopSwitchClosed");
    pub const HA_BACK: usize = defs::HEAD_ARRAY_INPUT.index_of("PadBack");
    pub const HA_LEFT: usize = defs::HEAD_ARRAY_INPUT.index_of("PadLeft");
    pub const HA_RIGHT: usize = defs::HEAD_ARRAY_INPUT.index_of("PadRight");
    pub const IS_INPUT: usize = defs::INPUT_STATUS.index_of("ActiveInput");
    pub const IS_MODE: usize = defs::INPUT_STATUS.index_of("DriveMode");
    pub const IS_LATCHED: usize = defs::INPUT_STATUS.index_of("Latched");
    pub const IS_OFFER: usize = defs::INPUT_STATUS.index_of("ScanOffer");
    pub const IS_STOP_OPEN: usize = defs::INPUT_STATUS.index_of("StopSwitchOpen");
    pub const IS_HEAD_REVERSE: usize = defs::INPUT_STATUS.index_of("HeadReverse");
    pub const SR_ACTUATOR: usize = defs::SEAT_REQUEST.index_of("Actuator");
    pub const SR_MOVE: usize = defs::SEAT_REQUEST.index_of("Move");
    pub const SR_MEMORY: usize = defs::SEAT_REQUEST.index_of("Memory");
    /// The first of SeatCommand's four moves, in `Actuator::MOVABLE`'s order.
    pub const SC_TILT: usize = defs::SEAT_COMMAND.index_of("Tilt");
    /// The first of SeatStatus's four angles, in `Actuator::MOVABLE`'s order.
    pub const SS_TILT: usize = defs::SEAT_STATUS.index_of("TiltAngle");
    pub const SS_FAULT: usize = defs::SEAT_STATUS.index_of("ModuleFault");
    pub const ST_AUTONOMY: usize = defs::DAEMON_STATUS.index_of("AutonomyEngaged");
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
    pub const ST_BEYOND_ENVELOPE: usize = defs::DAEMON_STATUS.index_of("BeyondEnvelope");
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
    const _: () = assert!(defs::SEAT_COMMAND.index_of("Lift") == SC_TILT + 3 && defs::SEAT_STATUS.index_of("LiftAngle") == SS_TILT + 3);
    /// Heartbeat's one signal.
    pub const HB_STATE: usize = defs::heartbeat(defs::Node::Epwd).index_of("State");
}

/// A frame builder for one message definition.
pub(crate) struct Enc {
    def: &'static MessageDef,
    word: u64,
}

impl Enc {
    pub(crate) fn new(def: &'static MessageDef) -> Enc {
        Enc { def, word: 0 }
    }
    pub(crate) fn put(mut self, idx: usize, physical: f64) -> Enc {
        self.def.signals[idx].put(&mut self.word, physical);
        self
    }
    pub(crate) fn put_raw(mut self, idx: usize, raw: i64) -> Enc {
        self.def.signals[idx].put_raw(&mut self.word, raw);
        self
    }
    pub(crate) fn flag(self, idx: usize, on: bool) -> Enc {
        self.put_raw(idx, on as i64)
    }
    pub(crate) fn finish(self, counter: u8) -> Frame {
        let mut data = self.word.to_le_bytes();
        for b in &mut data[self.def.dlc as usize..] {
            *b = 0;
        }
        e2e::protect(self.def, &mut data, counter);
        Frame { id: self.def.id, len: self.def.dlc, data }
    }
}

/// A checked frame being read for one message definition.
pub(crate) struct Dec {
    def: &'static MessageDef,
    word: u64,
    /// The frame's alive counter (0 for an unprotected message).
    pub(crate) counter: u8,
}

impl Dec {
    pub(crate) fn new(def: &'static MessageDef, frame: &Frame) -> Result<Dec, DecodeError> {
        if frame.len != def.dlc {
            return Err(DecodeError::WrongLength { id: def.id, expected: def.dlc, got: frame.len });
        }
        let counter = e2e::check(def, frame.bytes()).map_err(|(expected, got)| DecodeError::CrcMismatch { id: def.id, expected, got })?;
        Ok(Dec { def, word: word_of(&frame.data), counter })
    }
    pub(crate) fn sig(&self, idx: usize) -> &'static SignalDef {
        &self.def.signals[idx]
    }
    pub(crate) fn get(&self, idx: usize) -> Result<f64, DecodeError> {
        let s = self.sig(idx);
        s.checked(self.word).ok_or(DecodeError::OutOfRange { id: self.def.id, signal: s.name })
    }
    pub(crate) fn raw(&self, idx: usize) -> i64 {
        self.sig(idx).raw(self.word)
    }
    pub(crate) fn flag(&self, idx: usize) -> bool {
        self.raw(idx) != 0
    }
    pub(crate) fn code<T>(&self, idx: usize, f: impl Fn(u8) -> Option<T>) -> Result<T, DecodeError> {
        u8::try_from(self.raw(idx)).ok().and_then(f).ok_or(DecodeError::OutOfRange { id: self.def.id, signal: self.sig(idx).name })
    }
}
