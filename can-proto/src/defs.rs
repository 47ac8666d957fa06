//! The message table: the one source of truth for identifiers, lengths,
//! senders, receivers, cycle times and signal layouts. The codecs, the DBC
//! generator, the bus-load table and `docs/can-protocol.md` follow it.
//!
//! Identifier plan (lower is higher priority): emergency stop `0x010`;
//! commands `0x020`–`0x03F` (the joystick and the inhibit inputs too);
//! feedback and sensors `0x040`–`0x05F`; status
//! `0x060`, with the odometry `0x061`–`0x062`; test telemetry `0x120`;
//! heartbeats `0x700 + node id`. The ROS 2 bridge's autonomy command and
//! speed scale sit among the commands, below the joystick's inhibit
//! inputs in priority (`0x032`–`0x033`). Seating (issue 26): the
//! joystick module's SeatRequest and epwd's SeatCommand among the commands
//! (`0x038`–`0x039`), the seat module's SeatStatus among the sensors
//! (`0x051`).

use crate::signal::SignalDef;

/// A node on the bus, with its CANopen-style node id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Node {
    /// The drive controller daemon, epwd.
    Epwd = 0x01,
    /// The right drive board.
    DriveR = 0x02,
    /// The left drive board.
    DriveL = 0x03,
    /// The joystick module.
    Joystick = 0x04,
    /// The tilt sensor.
    Inclinometer = 0x05,
    /// The plant emulator's test telemetry node (not on a real chair).
    Plant = 0x06,
    /// The ROS 2 bridge (`epw-ros2`): autonomy commands and the collision
    /// monitor's speed scale in, odometry out.
    Ros2Bridge = 0x07,
    /// The attendant's joystick module, at the back of the chair.
    Attendant = 0x08,
    /// A switch array (forward, reverse, left, right, select) and the
    /// user's stop switch.
    SwitchInput = 0x09,
    /// A sip-and-puff pressure sensor and the user's stop switch.
    SipPuff = 0x0A,
    /// A head array: three proportional pads, a mode switch and the user's
    /// stop switch.
    HeadArray = 0x0B,
    /// The seat module: the tilt, recline, leg-rest and lift actuators
    /// and their angle sensors.
    Seat = 0x0C,
}

impl Node {
    /// Every node.
    pub const ALL: [Node; 12] = [
        Node::Epwd,
        Node::DriveR,
        Node::DriveL,
        Node::Joystick,
        Node::Inclinometer,
        Node::Plant,
        Node::Ros2Bridge,
        Node::Attendant,
        Node::SwitchInput,
        Node::SipPuff,
        Node::HeadArray,
        Node::Seat,
    ];

    /// Its DBC name.
    pub const fn dbc_name(self) -> &'static str {
        match self {
            Node::Epwd => "EPWD",
            Node::DriveR => "DRIVE_R",
            Node::DriveL => "DRIVE_L",
            Node::Joystick => "JOYSTICK",
            Node::Inclinometer => "INCLINOMETER",
            Node::Plant => "PLANT",
            Node::Ros2Bridge => "ROS2_BRIDGE",
            Node::Attendant => "ATTENDANT",
            Node::SwitchInput => "SWITCH_INPUT",
            Node::SipPuff => "SIP_PUFF",
            Node::HeadArray => "HEAD_ARRAY",
            Node::Seat => "SEAT",
        }
    }

    /// Its node id.
    pub const fn id(self) -> u8 {
        self as u8
    }

    /// The node with this id.
    pub fn from_id(id: u8) -> Option<Node> {
        Node::ALL.into_iter().find(|n| n.id() == id)
    }

    /// Its heartbeat identifier, `0x700 + id`.
    pub const fn heartbeat_id(self) -> u16 {
        0x700 + self as u16
    }
}

/// One message of the contract.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MessageDef {
    /// The DBC name.
    pub name: &'static str,
    /// The 11-bit identifier.
    pub id: u16,
    /// The data length.
    pub dlc: u8,
    /// The node that sends it.
    pub sender: Node,
    /// Other nodes that may send it too.
    pub other_senders: &'static [Node],
    /// The nodes that act on it.
    pub receivers: &'static [Node],
    /// Its period in the default schedule, ms; 0 for event-driven.
    pub cycle_ms: u32,
    /// The E2E data ID, for protected messages.
    pub data_id: Option<u16>,
    /// Its signals, in bit order.
    pub signals: &'static [SignalDef],
    /// What it is for.
    pub comment: &'static str,
}

impl MessageDef {
    /// The signal called `name`.
    pub fn signal(&self, name: &str) -> Option<&'static SignalDef> {
        self.signals.iter().find(|s| s.name == name)
    }

    /// The position of the signal called `name`, for the codecs to address
    /// signals by name with no lookup at run time (`const`; an unknown name
    /// fails the build).
    pub const fn index_of(&self, name: &str) -> usize {
        let mut i = 0;
        while i < self.signals.len() {
            if str_eq(self.signals[i].name, name) {
                return i;
            }
            i += 1;
        }
        panic!("no such signal in this message");
    }
}

const fn str_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// The messages a device made of `plays` listens to: those with one of
/// them among the receivers and none of them as the sender (a node does not
/// hear its own frames). The sockets' receive filters come from this, so
/// the table is their one source.
pub fn consumed_by(plays: &'static [Node]) -> impl Iterator<Item = &'static MessageDef> {
    ALL.iter().filter(move |m| m.receivers.iter().any(|r| plays.contains(r)) && !plays.contains(&m.sender))
}

/// The E2E CRC: byte 0.
pub const CRC: SignalDef = SignalDef::new(
    "CRC",
    0,
    8,
    false,
    1.0,
    0.0,
    0.0,
    255.0,
    "",
    "E2E Profile 1 CRC (J1850 polynomial, start 0x00, no final XOR) over the data ID (low byte, high byte) and data bytes 1..DLC-1",
);
/// The E2E alive counter: the low nibble of byte 1.
pub const COUNTER: SignalDef = SignalDef::new(
    "AliveCounter",
    8,
    4,
    false,
    1.0,
    0.0,
    0.0,
    14.0,
    "",
    "Alive counter, +1 per frame sent, wraps 14 to 0 (E2E Profile 1; 15 is invalid)",
);

/// Counts per wheel revolution that the DBC's `Position` scaling assumes:
/// a 4096-line quadrature encoder (16384 counts) on the motor behind a 32:1
/// gearbox.
pub const COUNTS_PER_REV: u32 = 524_288;

const TWO_PI: f64 = core::f64::consts::TAU;
const POS_SCALE: f64 = TWO_PI / COUNTS_PER_REV as f64;
const POS_MAX: f64 = 4294967295.0 * POS_SCALE;

pub(crate) mod sig {
    use super::*;
    /// A joystick module's stick (the user's and the attendant's).
    const STICK_X: SignalDef =
        SignalDef::new("X", 16, 16, true, 0.0001, 0.0, -1.0, 1.0, "", "Right deflection, -1 full left to 1 full right");
    const STICK_Y: SignalDef =
        SignalDef::new("Y", 32, 16, true, 0.0001, 0.0, -1.0, 1.0, "", "Forward deflection, -1 full back to 1 full forward");
    pub const ESTOP: [SignalDef; 4] = [
        CRC,
        COUNTER,
        SignalDef::new("Source", 16, 8, false, 1.0, 0.0, 0.0, 127.0, "", "Node id of the node that requests the stop"),
        SignalDef::new("Reason", 24, 8, false, 1.0, 0.0, 0.0, 5.0, "", "Why (see VAL_)"),
    ];
    pub const VOLTAGE: [SignalDef; 6] = [
        CRC,
        COUNTER,
        SignalDef::new("Enable", 12, 1, false, 1.0, 0.0, 0.0, 1.0, "", "1: drive the motors; 0: zero volts, bridge off"),
        SignalDef::new(
            "ReleaseBrake",
            13,
            1,
            false,
            1.0,
            0.0,
            0.0,
            1.0,
            "",
            "1: let the parking brake go (only with Enable); 0: engage it. The drive engages it whenever the bridge is off",
        ),
        SignalDef::new("VoltageR", 16, 16, true, 0.001, 0.0, -30.0, 30.0, "V", "Right motor terminal voltage"),
        SignalDef::new("VoltageL", 32, 16, true, 0.001, 0.0, -30.0, 30.0, "V", "Left motor terminal voltage"),
    ];
    pub const JOYSTICK: [SignalDef; 7] = [
        CRC,
        COUNTER,
        SignalDef::new("ButtonReset", 12, 1, false, 1.0, 0.0, 0.0, 1.0, "", "Fault-reset button held"),
        SignalDef::new("ButtonProfile", 13, 1, false, 1.0, 0.0, 0.0, 1.0, "", "Speed-profile button held"),
        SignalDef::new(
            "ButtonAutonomy",
            14,
            1,
            false,
            1.0,
            0.0,
            0.0,
            1.0,
            "",
            "Autonomy button held: a press at standstill hands driving to the autonomy command (where the profile allows it), the next takes it back",
        ),
        STICK_X,
        STICK_Y,
    ];
    pub const FEEDBACK: [SignalDef; 8] = [
        CRC,
        COUNTER,
        SignalDef::new(
            "WatchdogTripped",
            12,
            1,
            false,
            1.0,
            0.0,
            0.0,
            1.0,
            "",
            "No valid command for the drive's timeout: zero volts until Enable returns",
        ),
        SignalDef::new("OverCurrent", 13, 1, false, 1.0, 0.0, 0.0, 1.0, "", "Current limit exceeded"),
        SignalDef::new("UnderVoltage", 14, 1, false, 1.0, 0.0, 0.0, 1.0, "", "Battery below the drive's minimum"),
        SignalDef::new("OverTemperature", 15, 1, false, 1.0, 0.0, 0.0, 1.0, "", "Bridge or motor too hot"),
        SignalDef::new(
            "Position",
            16,
            32,
            false,
            POS_SCALE,
            0.0,
            0.0,
            POS_MAX,
            "rad",
            "Wheel encoder, wrapping 32-bit count; scale assumes 524288 counts/rev",
        ),
        SignalDef::new("Current", 48, 16, true, 0.001, 0.0, -32.768, 32.767, "A", "Armature current, positive driving forward"),
    ];
    pub const INCLINOMETER: [SignalDef; 4] = [
        CRC,
        COUNTER,
        SignalDef::new("Pitch", 16, 16, true, 0.01, 0.0, -90.0, 90.0, "deg", "Chassis pitch, nose up positive"),
        SignalDef::new("Roll", 32, 16, true, 0.01, 0.0, -90.0, 90.0, "deg", "Chassis roll, right side down positive"),
    ];
    pub const STATUS: [SignalDef; 15] = [
        CRC,
        COUNTER,
        SignalDef::new("State", 12, 4, false, 1.0, 0.0, 0.0, 6.0, "", "Supervisor state (see VAL_)"),
        SignalDef::new(
            "FaultCode",
            16,
            8,
            false,
            1.0,
            0.0,
            0.0,
            22.0,
            "",
            "Active or latched fault, or why it stops or stays inhibited (see VAL_)",
        ),
        SignalDef::new(
            "WorstLatency",
            24,
            16,
            false,
            1.0,
            0.0,
            0.0,
            65535.0,
            "us",
            "Worst scan-cycle wake-up latency since the last status, saturating",
        ),
        SignalDef::new("Overruns", 40, 8, false, 1.0, 0.0, 0.0, 255.0, "", "Scan-cycle overruns since the last status, saturating"),
        SignalDef::new(
            "Profile",
            48,
            4,
            false,
            1.0,
            0.0,
            0.0,
            15.0,
            "",
            "The active drive profile: its position in the configuration's list, from 0",
        ),
        SignalDef::new("Battery", 52, 3, false, 1.0, 0.0, 0.0, 5.0, "", "The battery's level against the configured thresholds (see VAL_)"),
        SignalDef::new("InhibitCharger", 56, 1, false, 1.0, 0.0, 0.0, 1.0, "", "Drive inhibited: the charger is connected"),
        SignalDef::new(
            "InhibitSeat",
            57,
            1,
            false,
            1.0,
            0.0,
            0.0,
            1.0,
            "",
            "Drive inhibited by the seat: raised (DriveInhibit's SeatRaised), above a top band, its module silent or implausible",
        ),
        SignalDef::new("InhibitExternal", 58, 1, false, 1.0, 0.0, 0.0, 1.0, "", "Drive inhibited: the external inhibit input is set"),
        SignalDef::new(
            "InhibitSilent",
            59,
            1,
            false,
            1.0,
            0.0,
            0.0,
            1.0,
            "",
            "Drive inhibited: the DriveInhibit frames stopped (or never came where required)",
        ),
        SignalDef::new(
            "BeyondEnvelope",
            60,
            1,
            false,
            1.0,
            0.0,
            0.0,
            1.0,
            "",
            "The measured slope is beyond what the chair can climb: uphill driving refused (docs/driving.md, the capability envelope)",
        ),
        SignalDef::new(
            "AutonomyEngaged",
            61,
            1,
            false,
            1.0,
            0.0,
            0.0,
            1.0,
            "",
            "The user has handed driving to the autonomy command (docs/ros2.md)",
        ),
        SignalDef::new(
            "AttendantControl",
            62,
            1,
            false,
            1.0,
            0.0,
            0.0,
            1.0,
            "",
            "The attendant's joystick drives (docs/driving.md, attendant control)",
        ),
    ];
    pub const SUPPLY: [SignalDef; 3] = [
        CRC,
        COUNTER,
        SignalDef::new(
            "BatteryVoltage",
            16,
            16,
            false,
            0.001,
            0.0,
            0.0,
            65.535,
            "V",
            "The battery voltage at the drive's bridge (its DC link), measured: what the bridge can apply to the motor",
        ),
    ];
    pub const INHIBIT: [SignalDef; 5] = [
        CRC,
        COUNTER,
        SignalDef::new("Charger", 12, 1, false, 1.0, 0.0, 0.0, 1.0, "", "The charger is connected: the chair must not drive"),
        SignalDef::new("SeatRaised", 13, 1, false, 1.0, 0.0, 0.0, 1.0, "", "The seat is raised (or tilted) beyond its drive limit"),
        SignalDef::new(
            "External",
            14,
            1,
            false,
            1.0,
            0.0,
            0.0,
            1.0,
            "",
            "Another inhibit input (an attendant's switch, a ramp of a vehicle)",
        ),
    ];
    pub const TRUTH: [SignalDef; 4] = [
        SignalDef::new("X", 0, 18, true, 0.001, 0.0, -131.072, 131.071, "m", "Emulated chassis x (world)"),
        SignalDef::new("Y", 18, 18, true, 0.001, 0.0, -131.072, 131.071, "m", "Emulated chassis y (world)"),
        SignalDef::new("Z", 36, 14, true, 0.001, 0.0, -8.192, 8.191, "m", "Emulated chassis height"),
        SignalDef::new("Heading", 50, 14, true, 0.0005, 0.0, -4.096, 4.0955, "rad", "Emulated heading, wrapped to (-pi, pi]"),
    ];
    pub const REFERENCE: [SignalDef; 4] = [
        CRC,
        COUNTER,
        SignalDef::new("ReferenceR", 16, 16, true, 0.001, 0.0, -32.768, 32.767, "rad/s", "Right wheel-speed reference after shaping"),
        SignalDef::new("ReferenceL", 32, 16, true, 0.001, 0.0, -32.768, 32.767, "rad/s", "Left wheel-speed reference after shaping"),
    ];
    pub const ATTENDANT: [SignalDef; 5] = [
        CRC,
        COUNTER,
        SignalDef::new(
            "ButtonControl",
            12,
            1,
            false,
            1.0,
            0.0,
            0.0,
            1.0,
            "",
            "Take-control button held: a press at standstill passes driving to the attendant, the next gives it back",
        ),
        STICK_X,
        STICK_Y,
    ];
    pub const AUTONOMY: [SignalDef; 4] = [
        CRC,
        COUNTER,
        SignalDef::new("LinearSpeed", 16, 16, true, 0.001, 0.0, -3.0, 3.0, "m/s", "Autonomy's forward speed (ROS 2 /cmd_vel linear.x)"),
        SignalDef::new(
            "YawRate",
            32,
            16,
            true,
            0.001,
            0.0,
            -4.0,
            4.0,
            "rad/s",
            "Autonomy's yaw rate, counter-clockwise positive (/cmd_vel angular.z)",
        ),
    ];
    pub const SPEED_SCALE: [SignalDef; 3] = [
        CRC,
        COUNTER,
        SignalDef::new(
            "Scale",
            16,
            8,
            false,
            0.005,
            0.0,
            0.0,
            1.0,
            "",
            "The collision monitor's speed factor (ROS 2 /speed_scale): 1 unchanged, 0 stop",
        ),
    ];
    pub const ODOM_POSE: [SignalDef; 3] = [
        SignalDef::new(
            "X",
            0,
            24,
            true,
            0.001,
            0.0,
            -8388.608,
            8388.607,
            "m",
            "Odometry x in the odom frame, wrapping (the bridge unwraps it)",
        ),
        SignalDef::new("Y", 24, 24, true, 0.001, 0.0, -8388.608, 8388.607, "m", "Odometry y in the odom frame, wrapping"),
        SignalDef::new("Heading", 48, 16, true, 0.0001, 0.0, -3.2768, 3.2767, "rad", "Odometry heading, wrapped to (-pi, pi]"),
    ];
    pub const ODOM_TWIST: [SignalDef; 4] = [
        CRC,
        COUNTER,
        SignalDef::new("LinearSpeed", 16, 16, true, 0.001, 0.0, -32.768, 32.767, "m/s", "Estimated forward speed"),
        SignalDef::new("YawRate", 32, 16, true, 0.001, 0.0, -32.768, 32.767, "rad/s", "Estimated yaw rate, counter-clockwise positive"),
    ];
    /// A bit of an input module: 1 while it is so.
    const fn bit(name: &'static str, start: u8, comment: &'static str) -> SignalDef {
        SignalDef::new(name, start, 1, false, 1.0, 0.0, 0.0, 1.0, "", comment)
    }
    /// The user's stop switch, as every alternative input module reads it.
    const STOP_SWITCH: &str = "The user's stop switch reads closed (it is normally closed: 0, pressed or a broken wire, is a stop)";
    pub const SWITCHES: [SignalDef; 8] = [
        CRC,
        COUNTER,
        bit("SwitchForward", 12, "The forward switch is pressed"),
        bit("SwitchReverse", 13, "The reverse switch is pressed"),
        bit("SwitchLeft", 14, "The left switch is pressed"),
        bit("SwitchRight", 15, "The right switch is pressed"),
        bit("SwitchSelect", 16, "The mode/select switch is pressed (cancels a latched drive; the single switch of scanning)"),
        bit("StopSwitchClosed", 17, STOP_SWITCH),
    ];
    pub const SIP_PUFF: [SignalDef; 4] = [
        CRC,
        COUNTER,
        bit("StopSwitchClosed", 12, STOP_SWITCH),
        SignalDef::new(
            "Pressure",
            16,
            16,
            true,
            1.0,
            0.0,
            -20000.0,
            20000.0,
            "Pa",
            "The mouthpiece's gauge pressure: a puff positive, a sip negative",
        ),
    ];
    pub const HEAD_ARRAY: [SignalDef; 7] = [
        CRC,
        COUNTER,
        bit("SwitchMode", 12, "The mode switch is pressed (at standstill it toggles forward and reverse)"),
        bit("StopSwitchClosed", 13, STOP_SWITCH),
        SignalDef::new(
            "PadBack",
            16,
            8,
            false,
            0.004,
            0.0,
            0.0,
            1.0,
            "",
            "The back pad's pressure, 0 to 1: drive (forward, or reverse when toggled)",
        ),
        SignalDef::new("PadLeft", 24, 8, false, 0.004, 0.0, 0.0, 1.0, "", "The left pad's pressure, 0 to 1: turn left"),
        SignalDef::new("PadRight", 32, 8, false, 0.004, 0.0, 0.0, 1.0, "", "The right pad's pressure, 0 to 1: turn right"),
    ];
    pub const INPUT_STATUS: [SignalDef; 8] = [
        CRC,
        COUNTER,
        SignalDef::new("ActiveInput", 12, 2, false, 1.0, 0.0, 0.0, 3.0, "", "The input that drives in the active profile (see VAL_)"),
        SignalDef::new("DriveMode", 14, 2, false, 1.0, 0.0, 0.0, 3.0, "", "How it drives (see VAL_)"),
        SignalDef::new("Latched", 16, 3, false, 1.0, 0.0, 0.0, 4.0, "", "The latched direction, if any (see VAL_)"),
        SignalDef::new("ScanOffer", 19, 3, false, 1.0, 0.0, 0.0, 4.0, "", "The direction scanning offers now (see VAL_)"),
        bit("StopSwitchOpen", 22, "The user's stop switch reads open (pressed, or a broken wire): the chair stops and stays stopped"),
        bit("HeadReverse", 23, "The head array drives in reverse"),
    ];
    pub const SEAT_REQUEST: [SignalDef; 5] = [
        CRC,
        COUNTER,
        SignalDef::new(
            "Actuator",
            12,
            3,
            false,
            1.0,
            0.0,
            0.0,
            4.0,
            "",
            "The actuator the user moves in seat mode (see VAL_), none: no move",
        ),
        SignalDef::new("Move", 15, 2, false, 1.0, 0.0, 0.0, 2.0, "", "Which way, while held (see VAL_)"),
        SignalDef::new("Memory", 17, 3, false, 1.0, 0.0, 0.0, 4.0, "", "A memory position recalled while held, 1-4 (0: none)"),
    ];
    pub const SEAT_COMMAND: [SignalDef; 6] = [
        CRC,
        COUNTER,
        SignalDef::new("Tilt", 12, 2, false, 1.0, 0.0, 0.0, 2.0, "", "The tilt actuator: stop, raise or lower (see VAL_)"),
        SignalDef::new("Recline", 14, 2, false, 1.0, 0.0, 0.0, 2.0, "", "The backrest's recline actuator (see VAL_)"),
        SignalDef::new("Legs", 16, 2, false, 1.0, 0.0, 0.0, 2.0, "", "The leg rests' actuator (see VAL_)"),
        SignalDef::new("Lift", 18, 2, false, 1.0, 0.0, 0.0, 2.0, "", "The seat lift's actuator (see VAL_)"),
    ];
    pub const SEAT_STATUS: [SignalDef; 7] = [
        CRC,
        COUNTER,
        SignalDef::new("TiltAngle", 16, 11, true, 0.1, 0.0, -102.4, 102.3, "deg", "The seat's tilt in space, from level"),
        SignalDef::new("ReclineAngle", 27, 11, true, 0.1, 0.0, -102.4, 102.3, "deg", "The backrest's recline beyond upright"),
        SignalDef::new("LegsAngle", 38, 11, true, 0.1, 0.0, -102.4, 102.3, "deg", "The leg rests' elevation from hanging"),
        SignalDef::new(
            "LiftAngle",
            49,
            11,
            true,
            0.1,
            0.0,
            -102.4,
            102.3,
            "deg",
            "The seat lift's arm from lowered (its linkage's angle sensor)",
        ),
        bit("ModuleFault", 60, "The seat module reports a fault of its own (an actuator's over-current or end switch)"),
    ];
    pub const HEARTBEAT: [SignalDef; 1] = [SignalDef::new("State", 0, 8, false, 1.0, 0.0, 0.0, 127.0, "", "CANopen NMT state (see VAL_)")];
}

/// `EmergencyStop`, `0x010`.
pub const EMERGENCY_STOP: MessageDef = MessageDef {
    name: "EmergencyStop",
    id: 0x010,
    dlc: 4,
    sender: Node::Joystick,
    other_senders: &[Node::Epwd, Node::DriveR, Node::DriveL, Node::Inclinometer, Node::Plant],
    receivers: &[Node::Epwd, Node::DriveR, Node::DriveL],
    cycle_ms: 0,
    data_id: Some(0x0E10),
    signals: &sig::ESTOP,
    comment: "Latched stop request from any node; repeated every 20 ms while the request stands",
};

/// `VoltageCommand`, `0x020`.
pub const VOLTAGE_COMMAND: MessageDef = MessageDef {
    name: "VoltageCommand",
    id: 0x020,
    dlc: 6,
    sender: Node::Epwd,
    other_senders: &[],
    receivers: &[Node::DriveR, Node::DriveL],
    cycle_ms: 1,
    data_id: Some(0x0E01),
    signals: &sig::VOLTAGE,
    comment: "Motor voltages, every control cycle; each drive board applies its own",
};

/// `Joystick`, `0x030`.
pub const JOYSTICK: MessageDef = MessageDef {
    name: "Joystick",
    id: 0x030,
    dlc: 6,
    sender: Node::Joystick,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 10,
    data_id: Some(0x0E02),
    signals: &sig::JOYSTICK,
    comment: "Joystick deflection and buttons",
};

/// `DriveInhibit`, `0x031`.
pub const DRIVE_INHIBIT: MessageDef = MessageDef {
    name: "DriveInhibit",
    id: 0x031,
    dlc: 2,
    sender: Node::Joystick,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 20,
    data_id: Some(0x0E08),
    signals: &sig::INHIBIT,
    comment: "The drive inhibit inputs (charger, seat, external), from the joystick module that has the charger socket and the inputs; any set: the chair does not drive",
};

/// `AttendantJoystick`, `0x034` (the attendant's joystick module).
pub const ATTENDANT_JOYSTICK: MessageDef = MessageDef {
    name: "AttendantJoystick",
    id: 0x034,
    dlc: 6,
    sender: Node::Attendant,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 10,
    data_id: Some(0x0E0E),
    signals: &sig::ATTENDANT,
    comment: "The attendant's joystick at the back of the chair and its take-control button; it drives only once control has passed to it at standstill",
};

/// `SwitchInput`, `0x035` (a switch array).
pub const SWITCH_INPUT: MessageDef = MessageDef {
    name: "SwitchInput",
    id: 0x035,
    dlc: 3,
    sender: Node::SwitchInput,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 20,
    data_id: Some(0x0E0F),
    signals: &sig::SWITCHES,
    comment: "A switch array's switches as read (bounce and all: epwd debounces) and the user's stop switch",
};

/// `SipPuffInput`, `0x036` (a sip-and-puff sensor).
pub const SIP_PUFF_INPUT: MessageDef = MessageDef {
    name: "SipPuffInput",
    id: 0x036,
    dlc: 4,
    sender: Node::SipPuff,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 20,
    data_id: Some(0x0E11),
    signals: &sig::SIP_PUFF,
    comment: "A sip-and-puff sensor's pressure (epwd classifies soft and hard against the user's calibration) and the user's stop switch",
};

/// `HeadArrayInput`, `0x037` (a head array).
pub const HEAD_ARRAY_INPUT: MessageDef = MessageDef {
    name: "HeadArrayInput",
    id: 0x037,
    dlc: 5,
    sender: Node::HeadArray,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 20,
    data_id: Some(0x0E12),
    signals: &sig::HEAD_ARRAY,
    comment: "A head array's three proportional pads, its mode switch and the user's stop switch",
};

/// `InputStatus`, `0x063` (epwd to the input modules' displays).
pub const INPUT_STATUS: MessageDef = MessageDef {
    name: "InputStatus",
    id: 0x063,
    dlc: 3,
    sender: Node::Epwd,
    other_senders: &[],
    receivers: &[Node::SwitchInput, Node::SipPuff, Node::HeadArray],
    cycle_ms: 100,
    data_id: Some(0x0E13),
    signals: &sig::INPUT_STATUS,
    comment: "What the active input does: its kind and mode, the latched direction, scanning's offer, the stop switch; for the modules' displays and the console",
};

/// `SeatRequest`, `0x038` (the joystick module in seat mode).
pub const SEAT_REQUEST: MessageDef = MessageDef {
    name: "SeatRequest",
    id: 0x038,
    dlc: 3,
    sender: Node::Joystick,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 50,
    data_id: Some(0x0E14),
    signals: &sig::SEAT_REQUEST,
    comment: "What the user asks of the seat, hold to run: an actuator and a way, or a memory position; epwd moves it only at standstill",
};

/// `SeatCommand`, `0x039` (epwd to the seat module).
pub const SEAT_COMMAND: MessageDef = MessageDef {
    name: "SeatCommand",
    id: 0x039,
    dlc: 3,
    sender: Node::Epwd,
    other_senders: &[],
    receivers: &[Node::Seat],
    cycle_ms: 50,
    data_id: Some(0x0E15),
    signals: &sig::SEAT_COMMAND,
    comment: "Each actuator's move, every 50 ms and at once on a change; the seat module stops an actuator whose command is older than 150 ms",
};

/// `SeatStatus`, `0x051` (the seat module's angle sensors).
pub const SEAT_STATUS: MessageDef = MessageDef {
    name: "SeatStatus",
    id: 0x051,
    dlc: 8,
    sender: Node::Seat,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 50,
    data_id: Some(0x0E16),
    signals: &sig::SEAT_STATUS,
    comment: "Each actuator's angle as its sensor reads it; the drive's top speed follows bands of these angles (docs/driving.md, seating)",
};

/// `AutonomyCommand`, `0x032` (the ROS 2 bridge's `/cmd_vel`).
pub const AUTONOMY_COMMAND: MessageDef = MessageDef {
    name: "AutonomyCommand",
    id: 0x032,
    dlc: 6,
    sender: Node::Ros2Bridge,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 20,
    data_id: Some(0x0E0B),
    signals: &sig::AUTONOMY,
    comment: "An autonomy velocity command, one per /cmd_vel sample (at most every 20 ms); epwd drives by it only when the user has handed over and stops when it is stale",
};

/// `SpeedScale`, `0x033` (the ROS 2 bridge's `/speed_scale`).
pub const SPEED_SCALE: MessageDef = MessageDef {
    name: "SpeedScale",
    id: 0x033,
    dlc: 3,
    sender: Node::Ros2Bridge,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 20,
    data_id: Some(0x0E0C),
    signals: &sig::SPEED_SCALE,
    comment: "A collision monitor's speed factor, one per /speed_scale sample (at most every 20 ms); it only ever lowers the speed, the joystick's too",
};

/// `MotorFeedbackR`, `0x040`.
pub const MOTOR_FEEDBACK_R: MessageDef = MessageDef {
    name: "MotorFeedbackR",
    id: 0x040,
    dlc: 8,
    sender: Node::DriveR,
    other_senders: &[],
    receivers: &[Node::Epwd, Node::Ros2Bridge],
    cycle_ms: 1,
    data_id: Some(0x0E03),
    signals: &sig::FEEDBACK,
    comment: "Right drive: encoder, current, status, every control cycle",
};

/// `MotorFeedbackL`, `0x041`.
pub const MOTOR_FEEDBACK_L: MessageDef = MessageDef {
    name: "MotorFeedbackL",
    id: 0x041,
    dlc: 8,
    sender: Node::DriveL,
    other_senders: &[],
    receivers: &[Node::Epwd, Node::Ros2Bridge],
    cycle_ms: 1,
    data_id: Some(0x0E04),
    signals: &sig::FEEDBACK,
    comment: "Left drive: encoder, current, status, every control cycle",
};

/// `DriveSupplyR`, `0x042`.
pub const DRIVE_SUPPLY_R: MessageDef = MessageDef {
    name: "DriveSupplyR",
    id: 0x042,
    dlc: 4,
    sender: Node::DriveR,
    other_senders: &[],
    receivers: &[Node::Epwd, Node::Ros2Bridge],
    cycle_ms: 10,
    data_id: Some(0x0E09),
    signals: &sig::SUPPLY,
    comment: "Right drive: the battery voltage at its bridge",
};

/// `DriveSupplyL`, `0x043`.
pub const DRIVE_SUPPLY_L: MessageDef = MessageDef {
    name: "DriveSupplyL",
    id: 0x043,
    dlc: 4,
    sender: Node::DriveL,
    other_senders: &[],
    receivers: &[Node::Epwd, Node::Ros2Bridge],
    cycle_ms: 10,
    data_id: Some(0x0E0A),
    signals: &sig::SUPPLY,
    comment: "Left drive: the battery voltage at its bridge",
};

/// `Inclinometer`, `0x050`.
pub const INCLINOMETER: MessageDef = MessageDef {
    name: "Inclinometer",
    id: 0x050,
    dlc: 6,
    sender: Node::Inclinometer,
    other_senders: &[],
    receivers: &[Node::Epwd],
    cycle_ms: 10,
    data_id: Some(0x0E05),
    signals: &sig::INCLINOMETER,
    comment: "Chassis pitch and roll",
};

/// `DaemonStatus`, `0x060`.
pub const DAEMON_STATUS: MessageDef = MessageDef {
    name: "DaemonStatus",
    id: 0x060,
    dlc: 8,
    sender: Node::Epwd,
    other_senders: &[],
    receivers: &[Node::Plant, Node::Ros2Bridge],
    cycle_ms: 50,
    data_id: Some(0x0E06),
    signals: &sig::STATUS,
    comment: "Supervisor state, fault, scan-cycle timing, the active profile, the battery's level and what inhibits driving",
};

/// `OdometryPose`, `0x061`.
pub const ODOMETRY_POSE: MessageDef = MessageDef {
    name: "OdometryPose",
    id: 0x061,
    dlc: 8,
    sender: Node::Epwd,
    other_senders: &[],
    receivers: &[Node::Ros2Bridge],
    cycle_ms: 20,
    data_id: None,
    signals: &sig::ODOM_POSE,
    comment: "epwd's wheel odometry, the pose in the odom frame (telemetry: all 64 bits are the pose, so unprotected; the bridge checks each step's plausibility)",
};

/// `OdometryTwist`, `0x062`.
pub const ODOMETRY_TWIST: MessageDef = MessageDef {
    name: "OdometryTwist",
    id: 0x062,
    dlc: 6,
    sender: Node::Epwd,
    other_senders: &[],
    receivers: &[Node::Ros2Bridge],
    cycle_ms: 20,
    data_id: Some(0x0E0D),
    signals: &sig::ODOM_TWIST,
    comment: "epwd's estimated body velocity, sent with each OdometryPose",
};

/// `DriveReference`, `0x070` (telemetry: what the daemon asks of each wheel).
pub const DRIVE_REFERENCE: MessageDef = MessageDef {
    name: "DriveReference",
    id: 0x070,
    dlc: 6,
    sender: Node::Epwd,
    other_senders: &[],
    receivers: &[Node::Plant],
    cycle_ms: 10,
    data_id: Some(0x0E07),
    signals: &sig::REFERENCE,
    comment: "The wheel-speed references the controller tracks (shaped joystick), for the console and logs; zero when not driving",
};

/// `PlantTruth`, `0x120` (test telemetry, emulator only).
pub const PLANT_TRUTH: MessageDef = MessageDef {
    name: "PlantTruth",
    id: 0x120,
    dlc: 8,
    sender: Node::Plant,
    other_senders: &[],
    receivers: &[],
    cycle_ms: 20,
    data_id: None,
    signals: &sig::TRUTH,
    comment: "Ground truth pose of the emulated chassis, for tests; never on a real chair",
};

/// The alternative input modules: a chair fits one of them beside its
/// joystick (a switch array, a sip-and-puff sensor or a head array), so the
/// bus load counts the busiest one (`busload::total`).
pub const ALTERNATIVE_INPUTS: [Node; 3] = [Node::SwitchInput, Node::SipPuff, Node::HeadArray];

/// The Heartbeat message of `node`.
pub const fn heartbeat(node: Node) -> MessageDef {
    MessageDef {
        name: match node {
            Node::Epwd => "Heartbeat_EPWD",
            Node::DriveR => "Heartbeat_DRIVE_R",
            Node::DriveL => "Heartbeat_DRIVE_L",
            Node::Joystick => "Heartbeat_JOYSTICK",
            Node::Inclinometer => "Heartbeat_INCLINOMETER",
            Node::Plant => "Heartbeat_PLANT",
            Node::Ros2Bridge => "Heartbeat_ROS2_BRIDGE",
            Node::Attendant => "Heartbeat_ATTENDANT",
            Node::SwitchInput => "Heartbeat_SWITCH_INPUT",
            Node::SipPuff => "Heartbeat_SIP_PUFF",
            Node::HeadArray => "Heartbeat_HEAD_ARRAY",
            Node::Seat => "Heartbeat_SEAT",
        },
        id: node.heartbeat_id(),
        dlc: 1,
        sender: node,
        other_senders: &[],
        receivers: &[],
        cycle_ms: 100,
        data_id: None,
        signals: &sig::HEARTBEAT,
        comment: "CANopen-style heartbeat: the node's NMT state every 100 ms",
    }
}

/// Every message, in identifier order.
pub static ALL: [MessageDef; 36] = [
    EMERGENCY_STOP,
    VOLTAGE_COMMAND,
    JOYSTICK,
    DRIVE_INHIBIT,
    AUTONOMY_COMMAND,
    SPEED_SCALE,
    ATTENDANT_JOYSTICK,
    SWITCH_INPUT,
    SIP_PUFF_INPUT,
    HEAD_ARRAY_INPUT,
    SEAT_REQUEST,
    SEAT_COMMAND,
    MOTOR_FEEDBACK_R,
    MOTOR_FEEDBACK_L,
    DRIVE_SUPPLY_R,
    DRIVE_SUPPLY_L,
    INCLINOMETER,
    SEAT_STATUS,
    DAEMON_STATUS,
    ODOMETRY_POSE,
    ODOMETRY_TWIST,
    INPUT_STATUS,
    DRIVE_REFERENCE,
    PLANT_TRUTH,
    heartbeat(Node::Epwd),
    heartbeat(Node::DriveR),
    heartbeat(Node::DriveL),
    heartbeat(Node::Joystick),
    heartbeat(Node::Inclinometer),
    heartbeat(Node::Plant),
    heartbeat(Node::Ros2Bridge),
    heartbeat(Node::Attendant),
    heartbeat(Node::SwitchInput),
    heartbeat(Node::SipPuff),
    heartbeat(Node::HeadArray),
    heartbeat(Node::Seat),
];

// Safety first, checked at compile time: stop lowest, then commands,
// feedback, status, telemetry.
const _: () = assert!(EMERGENCY_STOP.id < VOLTAGE_COMMAND.id && VOLTAGE_COMMAND.id < JOYSTICK.id && JOYSTICK.id < MOTOR_FEEDBACK_R.id);
const _: () = assert!(JOYSTICK.id < DRIVE_INHIBIT.id && DRIVE_INHIBIT.id < MOTOR_FEEDBACK_R.id);
const _: () =
    assert!(DRIVE_INHIBIT.id < AUTONOMY_COMMAND.id && AUTONOMY_COMMAND.id < SPEED_SCALE.id && SPEED_SCALE.id < MOTOR_FEEDBACK_R.id);
const _: () =
    assert!(DAEMON_STATUS.id < ODOMETRY_POSE.id && ODOMETRY_POSE.id < ODOMETRY_TWIST.id && ODOMETRY_TWIST.id < DRIVE_REFERENCE.id);
const _: () = assert!(MOTOR_FEEDBACK_L.id < DRIVE_SUPPLY_R.id && DRIVE_SUPPLY_L.id < INCLINOMETER.id);
const _: () = assert!(MOTOR_FEEDBACK_L.id < INCLINOMETER.id && INCLINOMETER.id < DAEMON_STATUS.id && DAEMON_STATUS.id < DRIVE_REFERENCE.id);
const _: () = assert!(DRIVE_REFERENCE.id < PLANT_TRUTH.id);
const _: () = assert!(
    ATTENDANT_JOYSTICK.id < SWITCH_INPUT.id
        && SWITCH_INPUT.id < SIP_PUFF_INPUT.id
        && SIP_PUFF_INPUT.id < HEAD_ARRAY_INPUT.id
        && HEAD_ARRAY_INPUT.id < MOTOR_FEEDBACK_R.id
);
const _: () = assert!(HEAD_ARRAY_INPUT.id < SEAT_REQUEST.id && SEAT_REQUEST.id < SEAT_COMMAND.id && SEAT_COMMAND.id < MOTOR_FEEDBACK_R.id);
const _: () = assert!(INCLINOMETER.id < SEAT_STATUS.id && SEAT_STATUS.id < DAEMON_STATUS.id);
const _: () = assert!(ODOMETRY_TWIST.id < INPUT_STATUS.id && INPUT_STATUS.id < DRIVE_REFERENCE.id);
// Inside CiA 301's restricted identifiers (0x001-0x07F, 0x101-0x180), so no
// CANopen device's predefined or configured COB-ID collides.
const _: () = {
    let ids = [
        EMERGENCY_STOP.id,
        VOLTAGE_COMMAND.id,
        JOYSTICK.id,
        DRIVE_INHIBIT.id,
        AUTONOMY_COMMAND.id,
        SPEED_SCALE.id,
        ATTENDANT_JOYSTICK.id,
        SWITCH_INPUT.id,
        SIP_PUFF_INPUT.id,
        HEAD_ARRAY_INPUT.id,
        SEAT_REQUEST.id,
        SEAT_COMMAND.id,
        SEAT_STATUS.id,
        ODOMETRY_POSE.id,
        INPUT_STATUS.id,
        ODOMETRY_TWIST.id,
        MOTOR_FEEDBACK_R.id,
        MOTOR_FEEDBACK_L.id,
        DRIVE_SUPPLY_R.id,
        DRIVE_SUPPLY_L.id,
        INCLINOMETER.id,
        DAEMON_STATUS.id,
        DRIVE_REFERENCE.id,
        PLANT_TRUTH.id,
    ];
    let mut i = 0;
    while i < ids.len() {
        assert!((ids[i] >= 0x001 && ids[i] <= 0x07F) || (ids[i] >= 0x101 && ids[i] <= 0x180));
        i += 1;
    }
};

/// The definition of the message with this identifier.
pub fn by_id(id: u16) -> Option<&'static MessageDef> {
    ALL.iter().find(|m| m.id == id)
}

/// The definition of the message called `name`.
pub fn by_name(name: &str) -> Option<&'static MessageDef> {
    ALL.iter().find(|m| m.name == name)
}

/// One value table: `(message, signal, [(raw, label)])`.
pub type ValueTable = (&'static str, &'static str, &'static [(u8, &'static str)]);

/// Value tables for the DBC's `VAL_`.
pub const VALUE_TABLES: [ValueTable; 26] = [
    ("DaemonStatus", "State", crate::messages::SupervisorState::TABLE),
    ("DaemonStatus", "FaultCode", crate::messages::FaultCode::TABLE),
    ("DaemonStatus", "Battery", crate::messages::BatteryLevel::TABLE),
    ("EmergencyStop", "Reason", crate::messages::StopReason::TABLE),
    ("Heartbeat_EPWD", "State", crate::messages::NmtState::TABLE),
    ("Heartbeat_DRIVE_R", "State", crate::messages::NmtState::TABLE),
    ("Heartbeat_DRIVE_L", "State", crate::messages::NmtState::TABLE),
    ("Heartbeat_JOYSTICK", "State", crate::messages::NmtState::TABLE),
    ("Heartbeat_INCLINOMETER", "State", crate::messages::NmtState::TABLE),
    ("Heartbeat_PLANT", "State", crate::messages::NmtState::TABLE),
    ("Heartbeat_ROS2_BRIDGE", "State", crate::messages::NmtState::TABLE),
    ("Heartbeat_ATTENDANT", "State", crate::messages::NmtState::TABLE),
    ("Heartbeat_SWITCH_INPUT", "State", crate::messages::NmtState::TABLE),
    ("Heartbeat_SIP_PUFF", "State", crate::messages::NmtState::TABLE),
    ("Heartbeat_HEAD_ARRAY", "State", crate::messages::NmtState::TABLE),
    ("InputStatus", "ActiveInput", crate::messages::InputKind::TABLE),
    ("InputStatus", "DriveMode", crate::messages::DriveMode::TABLE),
    ("InputStatus", "Latched", crate::messages::Direction::TABLE),
    ("InputStatus", "ScanOffer", crate::messages::Direction::TABLE),
    ("Heartbeat_SEAT", "State", crate::messages::NmtState::TABLE),
    ("SeatRequest", "Actuator", crate::messages::Actuator::TABLE),
    ("SeatRequest", "Move", crate::messages::SeatMove::TABLE),
    ("SeatCommand", "Tilt", crate::messages::SeatMove::TABLE),
    ("SeatCommand", "Recline", crate::messages::SeatMove::TABLE),
    ("SeatCommand", "Legs", crate::messages::SeatMove::TABLE),
    ("SeatCommand", "Lift", crate::messages::SeatMove::TABLE),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_consistent() {
        let mut ids: Vec<u16> = ALL.iter().map(|m| m.id).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), ALL.len(), "identifiers are unique");
        for m in ALL {
            assert!(m.id <= 0x7FF && m.dlc <= 8, "{}", m.name);
            let mut used = 0u64;
            for s in m.signals {
                assert!(s.len >= 1 && s.start_bit as u32 + s.len as u32 <= 8 * m.dlc as u32, "{}.{} fits", m.name, s.name);
                let bits = (if s.len == 64 { u64::MAX } else { (1u64 << s.len) - 1 }) << s.start_bit;
                assert_eq!(used & bits, 0, "{}.{} overlaps", m.name, s.name);
                used |= bits;
                assert!(s.min <= s.max);
            }
            if m.data_id.is_some() {
                assert_eq!(m.signals[0], CRC, "{}: CRC in byte 0", m.name);
                assert_eq!(m.signals[1], COUNTER, "{}: counter in byte 1", m.name);
            }
        }
        let mut data_ids: Vec<u16> = ALL.iter().filter_map(|m| m.data_id).collect();
        data_ids.sort();
        let n = data_ids.len();
        data_ids.dedup();
        assert_eq!(data_ids.len(), n, "data IDs are unique");
    }
}
