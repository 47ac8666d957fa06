//! The alternative input modules (docs/driving.md, "Inputs"): a switch
//! array, a sip-and-puff sensor, a head array, each with the user's stop
//! switch; and what epwd tells them back (InputStatus). The modules send
//! what they read, raw: debouncing, thresholds and the drive modes are the
//! daemon's (`epw_cycle::inputs`), so one calibration lives in one place.

use super::*;

/// A switch array's switches and the user's stop switch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SwitchInput {
    /// Alive counter.
    pub counter: u8,
    /// Forward is pressed.
    pub forward: bool,
    /// Reverse is pressed.
    pub reverse: bool,
    /// Left is pressed.
    pub left: bool,
    /// Right is pressed.
    pub right: bool,
    /// The mode/select switch is pressed.
    pub select: bool,
    /// The stop switch reads closed (normally closed: open is a stop).
    pub stop_switch_closed: bool,
}

impl SwitchInput {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::SWITCH_INPUT)
            .flag(at::SW_FORWARD, self.forward)
            .flag(at::SW_REVERSE, self.reverse)
            .flag(at::SW_LEFT, self.left)
            .flag(at::SW_RIGHT, self.right)
            .flag(at::SW_SELECT, self.select)
            .flag(at::SW_STOP, self.stop_switch_closed)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::SWITCH_INPUT, frame)?;
        Ok(SwitchInput {
            counter: d.counter,
            forward: d.flag(at::SW_FORWARD),
            reverse: d.flag(at::SW_REVERSE),
            left: d.flag(at::SW_LEFT),
            right: d.flag(at::SW_RIGHT),
            select: d.flag(at::SW_SELECT),
            stop_switch_closed: d.flag(at::SW_STOP),
        })
    }
}

/// A sip-and-puff sensor's pressure and the user's stop switch.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SipPuffInput {
    /// Alive counter.
    pub counter: u8,
    /// Gauge pressure at the mouthpiece, Pa: a puff positive, a sip
    /// negative (1 Pa on the wire, ±20 kPa).
    pub pressure_pa: f64,
    /// The stop switch reads closed.
    pub stop_switch_closed: bool,
}

impl SipPuffInput {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::SIP_PUFF_INPUT)
            .flag(at::SP_STOP, self.stop_switch_closed)
            .put(at::SP_PRESSURE, self.pressure_pa)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::SIP_PUFF_INPUT, frame)?;
        Ok(SipPuffInput { counter: d.counter, stop_switch_closed: d.flag(at::SP_STOP), pressure_pa: d.get(at::SP_PRESSURE)? })
    }
}

/// A head array's pads, its mode switch and the user's stop switch.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeadArrayInput {
    /// Alive counter.
    pub counter: u8,
    /// The back pad, 0 to 1.
    pub back: f64,
    /// The left pad, 0 to 1.
    pub left: f64,
    /// The right pad, 0 to 1.
    pub right: f64,
    /// The mode switch is pressed.
    pub mode: bool,
    /// The stop switch reads closed.
    pub stop_switch_closed: bool,
}

impl HeadArrayInput {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::HEAD_ARRAY_INPUT)
            .flag(at::HA_MODE, self.mode)
            .flag(at::HA_STOP, self.stop_switch_closed)
            .put(at::HA_BACK, self.back)
            .put(at::HA_LEFT, self.left)
            .put(at::HA_RIGHT, self.right)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::HEAD_ARRAY_INPUT, frame)?;
        Ok(HeadArrayInput {
            counter: d.counter,
            mode: d.flag(at::HA_MODE),
            stop_switch_closed: d.flag(at::HA_STOP),
            back: d.get(at::HA_BACK)?,
            left: d.get(at::HA_LEFT)?,
            right: d.get(at::HA_RIGHT)?,
        })
    }
}

/// What the active input does, for the modules' displays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputStatus {
    /// Alive counter.
    pub counter: u8,
    /// The input that drives in the active profile.
    pub input: InputKind,
    /// How it drives.
    pub mode: DriveMode,
    /// The latched direction (`None` when nothing is latched).
    pub latched: Direction,
    /// The direction scanning offers now (`None` when not scanning).
    pub scan_offer: Direction,
    /// The stop switch reads open.
    pub stop_switch_open: bool,
    /// The head array drives in reverse.
    pub head_reverse: bool,
}

impl InputStatus {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::INPUT_STATUS)
            .put_raw(at::IS_INPUT, self.input.code() as i64)
            .put_raw(at::IS_MODE, self.mode.code() as i64)
            .put_raw(at::IS_LATCHED, self.latched.code() as i64)
            .put_raw(at::IS_OFFER, self.scan_offer.code() as i64)
            .flag(at::IS_STOP_OPEN, self.stop_switch_open)
            .flag(at::IS_HEAD_REVERSE, self.head_reverse)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::INPUT_STATUS, frame)?;
        Ok(InputStatus {
            counter: d.counter,
            input: d.code(at::IS_INPUT, InputKind::from_code)?,
            mode: d.code(at::IS_MODE, DriveMode::from_code)?,
            latched: d.code(at::IS_LATCHED, Direction::from_code)?,
            scan_offer: d.code(at::IS_OFFER, Direction::from_code)?,
            stop_switch_open: d.flag(at::IS_STOP_OPEN),
            head_reverse: d.flag(at::IS_HEAD_REVERSE),
        })
    }
}
