//! The CiA 402 drive profile's device control (CiA 402-2 §6.3): the
//! statusword's state (its bits 0–3, 5 and 6), the controlword's commands,
//! the transitions between, the modes of operation, and the object indices
//! epw uses. The masks and transition table are the standard's; the
//! gate's python-canopen (`BaseNode402`) reads the same words.

/// Controlword `0x6040`.
pub const CONTROLWORD: u16 = 0x6040;
/// Statusword `0x6041`.
pub const STATUSWORD: u16 = 0x6041;
/// Quick stop option code `0x605A`.
pub const QUICK_STOP_OPTION: u16 = 0x605A;
/// Modes of operation `0x6060`.
pub const MODES_OF_OPERATION: u16 = 0x6060;
/// Modes of operation display `0x6061`.
pub const MODES_DISPLAY: u16 = 0x6061;
/// Position actual value `0x6064` (increments).
pub const POSITION_ACTUAL: u16 = 0x6064;
/// Velocity actual value `0x606C`.
pub const VELOCITY_ACTUAL: u16 = 0x606C;
/// Target torque `0x6071` (per mille of the rated torque).
pub const TARGET_TORQUE: u16 = 0x6071;
/// Max torque `0x6072` (per mille of the rated torque).
pub const MAX_TORQUE: u16 = 0x6072;
/// Max current `0x6073` (per mille of the rated current).
pub const MAX_CURRENT: u16 = 0x6073;
/// Motor rated current `0x6075` (mA).
pub const MOTOR_RATED_CURRENT: u16 = 0x6075;
/// Motor rated torque `0x6076` (mN·m).
pub const MOTOR_RATED_TORQUE: u16 = 0x6076;
/// Torque actual value `0x6077` (per mille of the rated torque).
pub const TORQUE_ACTUAL: u16 = 0x6077;
/// Current actual value `0x6078` (per mille of the rated current).
pub const CURRENT_ACTUAL: u16 = 0x6078;
/// DC link circuit voltage `0x6079` (mV).
pub const DC_LINK_VOLTAGE: u16 = 0x6079;
/// Target velocity `0x60FF` (cyclic synchronous velocity).
pub const TARGET_VELOCITY: u16 = 0x60FF;
/// Supported drive modes `0x6502`.
pub const SUPPORTED_MODES: u16 = 0x6502;
/// Error code `0x603F` (the last EMCY's code).
pub const ERROR_CODE: u16 = 0x603F;

/// A state of the CiA 402 power drive system's state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum State402 {
    /// Initialising (automatic → Switch on disabled).
    NotReadyToSwitchOn,
    /// Power stage off, may not be switched on until shut down.
    SwitchOnDisabled,
    /// Ready to switch on (the bridge may have voltage, no torque).
    ReadyToSwitchOn,
    /// Switched on (no torque).
    SwitchedOn,
    /// Operation enabled: the drive follows its target.
    OperationEnabled,
    /// Quick stop active: the drive brakes by its quick stop option.
    QuickStopActive,
    /// Fault reaction active (automatic → Fault).
    FaultReactionActive,
    /// Fault: power off until a fault reset.
    Fault,
}

impl State402 {
    /// Every state.
    pub const ALL: [State402; 8] = [
        State402::NotReadyToSwitchOn,
        State402::SwitchOnDisabled,
        State402::ReadyToSwitchOn,
        State402::SwitchedOn,
        State402::OperationEnabled,
        State402::QuickStopActive,
        State402::FaultReactionActive,
        State402::Fault,
    ];

    /// The statusword's (mask, value) for this state (CiA 402-2 Table 30).
    pub const fn mask(self) -> (u16, u16) {
        match self {
            State402::NotReadyToSwitchOn => (0x4F, 0x00),
            State402::SwitchOnDisabled => (0x4F, 0x40),
            State402::ReadyToSwitchOn => (0x6F, 0x21),
            State402::SwitchedOn => (0x6F, 0x23),
            State402::OperationEnabled => (0x6F, 0x27),
            State402::QuickStopActive => (0x6F, 0x07),
            State402::FaultReactionActive => (0x4F, 0x0F),
            State402::Fault => (0x4F, 0x08),
        }
    }

    /// Its name as python-canopen spells it (`"OPERATION ENABLED"`).
    pub fn name(self) -> &'static str {
        match self {
            State402::NotReadyToSwitchOn => "NOT READY TO SWITCH ON",
            State402::SwitchOnDisabled => "SWITCH ON DISABLED",
            State402::ReadyToSwitchOn => "READY TO SWITCH ON",
            State402::SwitchedOn => "SWITCHED ON",
            State402::OperationEnabled => "OPERATION ENABLED",
            State402::QuickStopActive => "QUICK STOP ACTIVE",
            State402::FaultReactionActive => "FAULT REACTION ACTIVE",
            State402::Fault => "FAULT",
        }
    }

    /// Whether the drive makes torque in this state.
    pub fn torque_on(self) -> bool {
        matches!(self, State402::OperationEnabled | State402::QuickStopActive | State402::FaultReactionActive)
    }
}

/// A statusword.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Statusword(pub u16);

impl Statusword {
    /// Bit 4: voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Bit 7: warning.
    pub const WARNING: u16 = 1 << 7;
    /// Bit 9: remote (the controlword is obeyed).
    pub const REMOTE: u16 = 1 << 9;
    /// Bit 10: target reached.
    pub const TARGET_REACHED: u16 = 1 << 10;
    /// Bit 11: internal limit active.
    pub const INTERNAL_LIMIT: u16 = 1 << 11;

    /// The state it shows, or `None` for a word no state matches.
    pub fn state(self) -> Option<State402> {
        State402::ALL.into_iter().find(|s| {
            let (m, v) = s.mask();
            self.0 & m == v
        })
    }

    /// The word a drive in `state` reports, with `extra` bits (4, 7, 9–15).
    pub fn of(state: State402, extra: u16) -> Statusword {
        let (m, v) = state.mask();
        // Bit 5 (quick stop) is 1 outside quick stop where the mask leaves it free.
        let qs = if m & 0x20 == 0 && !matches!(state, State402::Fault | State402::FaultReactionActive) { 0x20 } else { 0 };
        Statusword(v | qs | (extra & !0x6F))
    }
}

/// A controlword: a command (bits 0–3 and 7) plus the halt bit (8) and the
/// mode-specific bits (4–6), which epw leaves 0 in torque mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Controlword(pub u16);

impl Controlword {
    /// Shutdown (transitions 2, 6, 8).
    pub const SHUTDOWN: Controlword = Controlword(0x0006);
    /// Switch on (3, and 5 from Operation enabled).
    pub const SWITCH_ON: Controlword = Controlword(0x0007);
    /// Enable operation (4, and 16 from Quick stop active).
    pub const ENABLE_OPERATION: Controlword = Controlword(0x000F);
    /// Disable voltage (7, 9, 10, 12).
    pub const DISABLE_VOLTAGE: Controlword = Controlword(0x0000);
    /// Quick stop (11; and 7, 10 from the states before).
    pub const QUICK_STOP: Controlword = Controlword(0x0002);
    /// Fault reset (15, on the rising edge of bit 7).
    pub const FAULT_RESET: Controlword = Controlword(0x0080);

    /// The command a drive in `from` obeys (CiA 402-2 Table 27: the bits
    /// that matter in each state; `None` when it asks for nothing there).
    /// `fault_reset_edge` is bit 7's rising edge.
    pub fn transition(self, from: State402, fault_reset_edge: bool) -> Option<State402> {
        let w = self.0;
        let disable_voltage = w & 0b0010 == 0;
        let quick_stop = w & 0b0110 == 0b0010;
        let shutdown = w & 0b0111 == 0b0110;
        let switch_on = w & 0b0111 == 0b0111;
        let enable = w & 0b1111 == 0b1111;
        if w & 0x80 != 0 {
            // Bit 7 set: fault reset in Fault (on its edge); elsewhere a
            // stand-in for "no command" (the drive ignores it).
            return (from == State402::Fault && fault_reset_edge).then_some(State402::SwitchOnDisabled);
        }
        use State402::*;
        match from {
            SwitchOnDisabled if shutdown => Some(ReadyToSwitchOn),
            ReadyToSwitchOn if switch_on && !enable => Some(SwitchedOn),
            ReadyToSwitchOn if enable => Some(SwitchedOn), // 3 then 4, one step at a time
            ReadyToSwitchOn if disable_voltage || quick_stop => Some(SwitchOnDisabled),
            SwitchedOn if enable => Some(OperationEnabled),
            SwitchedOn if shutdown => Some(ReadyToSwitchOn),
            SwitchedOn if disable_voltage || quick_stop => Some(SwitchOnDisabled),
            OperationEnabled if quick_stop => Some(QuickStopActive),
            OperationEnabled if disable_voltage => Some(SwitchOnDisabled),
            OperationEnabled if shutdown => Some(ReadyToSwitchOn),
            OperationEnabled if switch_on && !enable => Some(SwitchedOn),
            QuickStopActive if disable_voltage => Some(SwitchOnDisabled),
            QuickStopActive if enable => Some(OperationEnabled),
            _ => None,
        }
    }

    /// The command that takes a drive one step from `from` toward
    /// Operation enabled (the master's start-up walk); in Fault, the fault
    /// reset (send [`Controlword::DISABLE_VOLTAGE`] first for its edge).
    pub fn toward_enabled(from: State402) -> Controlword {
        match from {
            State402::NotReadyToSwitchOn | State402::FaultReactionActive => Controlword::DISABLE_VOLTAGE,
            State402::SwitchOnDisabled => Controlword::SHUTDOWN,
            State402::ReadyToSwitchOn => Controlword::SWITCH_ON,
            State402::SwitchedOn | State402::OperationEnabled => Controlword::ENABLE_OPERATION,
            State402::QuickStopActive => Controlword::DISABLE_VOLTAGE,
            State402::Fault => Controlword::FAULT_RESET,
        }
    }
}

/// Modes of operation (`0x6060`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(i8)]
pub enum OperationMode {
    /// No mode.
    NoMode = 0,
    /// Profile velocity.
    ProfileVelocity = 3,
    /// Profile torque.
    ProfileTorque = 4,
    /// Cyclic synchronous velocity.
    CyclicSyncVelocity = 9,
    /// Cyclic synchronous torque: what epw uses.
    CyclicSyncTorque = 10,
}

impl OperationMode {
    /// The mode with this code.
    pub fn from_code(c: i8) -> Option<OperationMode> {
        use OperationMode::*;
        [NoMode, ProfileVelocity, ProfileTorque, CyclicSyncVelocity, CyclicSyncTorque].into_iter().find(|m| *m as i8 == c)
    }

    /// Its bit in supported drive modes (`0x6502`).
    pub fn supported_bit(self) -> u32 {
        match self {
            OperationMode::NoMode => 0,
            m => 1 << (m as i8 as u32 - 1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_states_word_reads_back_as_that_state() {
        for s in State402::ALL {
            for extra in [0u16, Statusword::VOLTAGE_ENABLED | Statusword::REMOTE, 0xFF80] {
                assert_eq!(Statusword::of(s, extra).state(), Some(s), "{s:?} with {extra:#x}");
            }
        }
        // Words from real drives' manuals.
        assert_eq!(Statusword(0x0250).state(), Some(State402::SwitchOnDisabled));
        assert_eq!(Statusword(0x0231).state(), Some(State402::ReadyToSwitchOn));
        assert_eq!(Statusword(0x0233).state(), Some(State402::SwitchedOn));
        assert_eq!(Statusword(0x0237).state(), Some(State402::OperationEnabled));
        assert_eq!(Statusword(0x0217).state(), Some(State402::QuickStopActive));
        assert_eq!(Statusword(0x0218).state(), Some(State402::Fault));
    }

    #[test]
    fn the_walk_toward_enabled_reaches_it_from_every_state() {
        for start in State402::ALL {
            let mut s = start;
            let mut last = Controlword::DISABLE_VOLTAGE;
            for _ in 0..8 {
                if s == State402::OperationEnabled {
                    break;
                }
                let cw = Controlword::toward_enabled(s);
                let edge = cw.0 & 0x80 != 0 && last.0 & 0x80 == 0;
                s = match s {
                    State402::NotReadyToSwitchOn => State402::SwitchOnDisabled,
                    State402::FaultReactionActive => State402::Fault,
                    _ => cw.transition(s, edge).unwrap_or(s),
                };
                last = cw;
            }
            assert_eq!(s, State402::OperationEnabled, "from {start:?}");
        }
        assert_eq!(Controlword::QUICK_STOP.transition(State402::OperationEnabled, false), Some(State402::QuickStopActive));
        assert_eq!(Controlword::FAULT_RESET.transition(State402::Fault, false), None, "a reset needs bit 7's edge");
        assert_eq!(OperationMode::CyclicSyncTorque.supported_bit(), 0x200);
        assert_eq!(OperationMode::from_code(10), Some(OperationMode::CyclicSyncTorque));
    }
}
