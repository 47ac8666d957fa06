//! The alternative input modules (docs/driving.md, "Inputs"): a switch
//! array, a sip-and-puff sensor and a head array, each fitted once a
//! command sets it (`PlantCommand::Switches`, `SipPuff`, `HeadArray`) and
//! sending at its period until `InputUnplug`; each reads the user's stop
//! switch (`PlantCommand::StopSwitch`; closed unless set). What they send
//! is what they read: the daemon debounces and classifies.

use crate::{Emulator, TX_HEAD, TX_SIP, TX_SWITCH};
use can_bus::Bus;
use can_proto::defs;
use can_proto::{HeadArrayInput, SipPuffInput, SwitchInput};

/// The switches held on the emulated switch array.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Switches {
    /// Forward.
    pub forward: bool,
    /// Reverse.
    pub reverse: bool,
    /// Left.
    pub left: bool,
    /// Right.
    pub right: bool,
    /// The mode/select switch.
    pub select: bool,
}

/// The emulated head array's pads and mode switch.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pads {
    /// Back, 0-1.
    pub back: f64,
    /// Left, 0-1.
    pub left: f64,
    /// Right, 0-1.
    pub right: f64,
    /// The mode switch.
    pub mode: bool,
}

/// The modules fitted and what they read.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct InputModules {
    pub switches: Option<Switches>,
    pub sip_puff_pa: Option<f64>,
    pub head: Option<Pads>,
    /// The stop switch reads open (pressed, or its wire broken).
    pub stop_switch_open: bool,
    pub next_s: [f64; 3],
}

impl Emulator {
    /// Each fitted module's frame, at its period.
    pub(crate) fn send_inputs(&mut self, bus: &mut impl Bus, t: f64) {
        let m = self.inputs;
        let closed = !m.stop_switch_open;
        let due = |next: &mut f64, period_ms: u32| {
            if t + 1e-9 >= *next {
                *next = t + period_ms as f64 * 1e-3;
                true
            } else {
                false
            }
        };
        if let Some(s) = m.switches
            && due(&mut self.inputs.next_s[0], defs::SWITCH_INPUT.cycle_ms)
        {
            let counter = self.next_counter(TX_SWITCH, t);
            let f = SwitchInput {
                counter,
                forward: s.forward,
                reverse: s.reverse,
                left: s.left,
                right: s.right,
                select: s.select,
                stop_switch_closed: closed,
            };
            self.send(bus, &f.encode());
        }
        if let Some(p) = m.sip_puff_pa
            && due(&mut self.inputs.next_s[1], defs::SIP_PUFF_INPUT.cycle_ms)
        {
            let counter = self.next_counter(TX_SIP, t);
            self.send(bus, &SipPuffInput { counter, pressure_pa: p, stop_switch_closed: closed }.encode());
        }
        if let Some(h) = m.head
            && due(&mut self.inputs.next_s[2], defs::HEAD_ARRAY_INPUT.cycle_ms)
        {
            let counter = self.next_counter(TX_HEAD, t);
            let f = HeadArrayInput { counter, back: h.back, left: h.left, right: h.right, mode: h.mode, stop_switch_closed: closed };
            self.send(bus, &f.encode());
        }
    }
}
