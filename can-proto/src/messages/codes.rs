//! The coded signals (states, faults, reasons, levels): each a `u8` enum
//! with its names, the DBC's value tables.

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
        /// The chair rolled against its reference with the command at the
        /// battery's limit (a slope it cannot climb): the brakes close at
        /// once, the motors' torque held until they have.
        RollBack = 21,
        /// The user's stop switch opened (pressed, or its wire broken): a
        /// controlled stop, then WaitNeutral until it reads closed again
        /// and the input is at rest.
        StopSwitch = 22,
    }
);

code_enum!(
    /// The kind of input that drives in a profile (docs/driving.md,
    /// "Inputs"), as `InputStatus` carries it.
    InputKind {
        /// A proportional joystick (the Joystick module).
        Joystick = 0,
        /// A switch array (SwitchInput).
        Switches = 1,
        /// A sip-and-puff sensor (SipPuffInput).
        SipPuff = 2,
        /// A head array (HeadArrayInput).
        HeadArray = 3,
    }
);

code_enum!(
    /// How an input drives, as `InputStatus` carries it.
    DriveMode {
        /// As deflected (a joystick, a head array).
        Proportional = 0,
        /// Only while a direction is held.
        Momentary = 1,
        /// A forward or reverse command holds until cancelled (cruise).
        Latched = 2,
        /// Single-switch scanning: the directions offered in turn.
        Scanning = 3,
    }
);

code_enum!(
    /// A direction of a switch input, as `InputStatus` carries it.
    Direction {
        /// None.
        None = 0,
        /// Forward.
        Forward = 1,
        /// Reverse.
        Reverse = 2,
        /// Turn left.
        Left = 3,
        /// Turn right.
        Right = 4,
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
        /// Below `limp_below_v`: the limp home's crawl, and a warning.
        Limp = 5,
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

code_enum!(
    /// A seat actuator (docs/driving.md, "Seating"), as `SeatRequest`
    /// carries it; its position in [`Actuator::MOVABLE`] indexes the four.
    Actuator {
        /// None: no move asked.
        None = 0,
        /// The seat's tilt in space.
        Tilt = 1,
        /// The backrest's recline.
        Recline = 2,
        /// The elevating leg rests.
        Legs = 3,
        /// The seat lift.
        Lift = 4,
    }
);

impl Actuator {
    /// The four actuators, in the order every per-actuator array has them.
    pub const MOVABLE: [Actuator; 4] = [Actuator::Tilt, Actuator::Recline, Actuator::Legs, Actuator::Lift];

    /// Its index in [`Actuator::MOVABLE`] (`None` has none).
    pub fn index(self) -> Option<usize> {
        (self.code() as usize).checked_sub(1)
    }

    /// Its name in a configuration (`tilt`, `recline`, `legs`, `lift`).
    pub fn key(self) -> &'static str {
        match self {
            Actuator::None => "none",
            Actuator::Tilt => "tilt",
            Actuator::Recline => "recline",
            Actuator::Legs => "legs",
            Actuator::Lift => "lift",
        }
    }
}

code_enum!(
    /// Which way a seat actuator moves.
    SeatMove {
        /// Stopped.
        Stop = 0,
        /// Towards a larger angle (tilt back, recline, legs up, lift up).
        Raise = 1,
        /// Towards a smaller angle.
        Lower = 2,
    }
);

// The enum comes from `code_enum!`, which derives no Default.
#[allow(clippy::derivable_impls)]
impl Default for SeatMove {
    fn default() -> Self {
        SeatMove::Stop
    }
}

impl SeatMove {
    /// Its sign on the angle: +1, −1 or 0.
    pub fn sign(self) -> f64 {
        match self {
            SeatMove::Stop => 0.0,
            SeatMove::Raise => 1.0,
            SeatMove::Lower => -1.0,
        }
    }
}
