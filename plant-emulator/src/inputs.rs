//! The alternative input modules (docs/driving.md, "Inputs"): a switch
//! array, a sip-and-puff sensor and a head array, each fitted once a
//! command sets it (`PlantCommand::Switches`, `SipPuff`, `HeadArray`) and
//! sending at its period until `InputUnplug`; each reads the user's stop
//! switch (`PlantCommand::StopSwitch`; closed unless set). What they send
//! is what they read: the daemon debounces and classifies.

use crate::rng::SplitMix64;
use crate::scenario::{InputModule, InputPlay};
use crate::{Emulator, FaultKind, TX_HEAD, TX_SIP, TX_SWITCH};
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
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct InputModules {
    pub switches: Option<Switches>,
    pub sip_puff_pa: Option<f64>,
    pub head: Option<Pads>,
    /// The stop switch reads open (pressed, or its wire broken).
    pub stop_switch_open: bool,
    pub next_s: [f64; 3],
    /// A scenario's input playing the joystick timeline, and its state.
    pub play: Option<Play>,
}

/// How a scenario's input plays the timeline (`[input]`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Play {
    setup: InputPlay,
    /// The timeline deflected forward at the last frame.
    was_forward: bool,
    /// A press being held: until when, and whether it is the cancel.
    pulse: Option<(f64, bool)>,
    /// Which readings chattered in the last frame (no two in a row).
    bounced: [bool; 5],
    rng: SplitMix64,
}

/// A press of a latched drive, s: long enough for the debounce, short as
/// a user's.
const PRESS_S: f64 = 0.1;
/// A sip or puff of a latched drive, s: past sip-and-puff's settle.
const PUFF_S: f64 = 0.3;
/// A hard sip or puff as the emulated user blows, Pa (the default
/// calibration's hard threshold is 2000).
const HARD_PA: f64 = 3000.0;
/// A soft one, Pa (soft from 500).
const SOFT_PA: f64 = 1000.0;
/// Each module's frame period, ms `[switches, sip-and-puff, head array]`.
const PERIODS_MS: [u32; 3] = [defs::SWITCH_INPUT.cycle_ms, defs::SIP_PUFF_INPUT.cycle_ms, defs::HEAD_ARRAY_INPUT.cycle_ms];

impl InputModule {
    /// Its slot in [`PERIODS_MS`] and `InputModules::next_s`.
    fn slot(self) -> usize {
        match self {
            InputModule::Switches => 0,
            InputModule::SipPuff => 1,
            InputModule::HeadArray => 2,
        }
    }
}

/// How often a reading chatters in a frame while `InputBounce` stands.
const BOUNCE_P: f64 = 0.3;

impl Emulator {
    /// Plays the scenario's joystick timeline through `setup`'s module
    /// (from the start; the joystick module then holds full right whenever
    /// the timeline deflects, a decoy the chair must never follow).
    pub fn play_input(&mut self, setup: InputPlay) {
        let m = &mut self.inputs;
        m.play = Some(Play { setup, was_forward: false, pulse: None, bounced: [false; 5], rng: SplitMix64::new(0x5EED_0026) });
        match setup.kind {
            InputModule::Switches => m.switches = Some(Switches::default()),
            InputModule::SipPuff => m.sip_puff_pa = Some(0.0),
            InputModule::HeadArray => m.head = Some(Pads::default()),
        }
    }

    /// Whether a scenario's input plays the timeline (the joystick module
    /// then sends the decoy).
    pub(crate) fn input_plays(&self) -> bool {
        self.inputs.play.is_some()
    }

    /// The readings a scenario's input gives at `t`: the timeline as the
    /// module's user would press it, with `InputBounce`'s chatter.
    fn play_frame(&mut self, t: f64) {
        let Some(mut p) = self.inputs.play else { return };
        let stick = self.joystick_at(t);
        let forward = stick.y > 0.5;
        let (kind, latched) = (p.setup.kind, p.setup.latched);
        if latched {
            if forward && !p.was_forward {
                p.pulse = Some((t + if kind == InputModule::SipPuff { PUFF_S } else { PRESS_S }, false));
            } else if !forward && p.was_forward {
                p.pulse = Some((t + if kind == InputModule::SipPuff { PUFF_S } else { PRESS_S }, true));
            }
        }
        p.was_forward = forward;
        let pulse = p.pulse.filter(|(until, _)| t < *until).map(|(_, cancel)| cancel);
        let bouncing = self.fault_on(t, |k| matches!(k, FaultKind::InputBounce));
        let (mut rng, bounced) = (p.rng, &mut p.bounced);
        let mut chatter = |k: usize, rng: &mut SplitMix64| {
            let on = bouncing && !bounced[k] && rng.uniform() < BOUNCE_P;
            bounced[k] = on;
            on
        };
        match kind {
            InputModule::Switches => {
                let mut s = if latched {
                    Switches { forward: pulse == Some(false), select: pulse == Some(true), ..Switches::default() }
                } else {
                    Switches { forward, reverse: stick.y < -0.5, left: stick.x < -0.5, right: stick.x > 0.5, select: false }
                };
                for (k, b) in [&mut s.forward, &mut s.reverse, &mut s.left, &mut s.right, &mut s.select].into_iter().enumerate() {
                    if chatter(k, &mut rng) {
                        *b = !*b;
                    }
                }
                self.inputs.switches = Some(s);
            }
            InputModule::SipPuff => {
                let mut pa = match pulse {
                    Some(false) => HARD_PA,
                    Some(true) => -HARD_PA,
                    None if latched => 0.0,
                    None if forward => HARD_PA,
                    None if stick.y < -0.5 => -HARD_PA,
                    None if stick.x > 0.5 => SOFT_PA,
                    None if stick.x < -0.5 => -SOFT_PA,
                    None => 0.0,
                };
                if chatter(0, &mut rng) {
                    pa += if rng.uniform() < 0.5 { HARD_PA } else { -HARD_PA };
                }
                self.inputs.sip_puff_pa = Some(pa.clamp(-20_000.0, 20_000.0));
            }
            InputModule::HeadArray => {
                let mut pads =
                    Pads { back: stick.y.clamp(0.0, 1.0), left: (-stick.x).clamp(0.0, 1.0), right: stick.x.clamp(0.0, 1.0), mode: false };
                for (k, v) in [&mut pads.back, &mut pads.left, &mut pads.right].into_iter().enumerate() {
                    if chatter(k, &mut rng) {
                        *v = 0.0;
                    }
                }
                self.inputs.head = Some(pads);
            }
        }
        p.rng = rng;
        self.inputs.play = Some(p);
    }
}

impl Emulator {
    /// Each fitted module's frame, at its period.
    pub(crate) fn send_inputs(&mut self, bus: &mut impl Bus, t: f64) {
        // Once per frame of the playing module (its chatter is per frame).
        if let Some(p) = self.inputs.play
            && t + 1e-9 >= self.inputs.next_s[p.setup.kind.slot()]
        {
            self.play_frame(t);
        }
        if self.fault_on(t, |k| matches!(k, FaultKind::StopInput)) {
            // Silent, but on its grid.
            for (n, ms) in self.inputs.next_s.iter_mut().zip(PERIODS_MS) {
                if t + 1e-9 >= *n {
                    *n = t + ms as f64 * 1e-3;
                }
            }
            return;
        }
        let m = self.inputs;
        let closed = !m.stop_switch_open && !self.fault_on(t, |k| matches!(k, FaultKind::StopSwitchOpen));
        let due = |next: &mut f64, period_ms: u32| {
            if t + 1e-9 >= *next {
                *next = t + period_ms as f64 * 1e-3;
                true
            } else {
                false
            }
        };
        if let Some(s) = m.switches
            && due(&mut self.inputs.next_s[0], PERIODS_MS[0])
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
            && due(&mut self.inputs.next_s[1], PERIODS_MS[1])
        {
            let counter = self.next_counter(TX_SIP, t);
            self.send(bus, &SipPuffInput { counter, pressure_pa: p, stop_switch_closed: closed }.encode());
        }
        if let Some(h) = m.head
            && due(&mut self.inputs.next_s[2], PERIODS_MS[2])
        {
            let counter = self.next_counter(TX_HEAD, t);
            let f = HeadArrayInput { counter, back: h.back, left: h.left, right: h.right, mode: h.mode, stop_switch_closed: closed };
            self.send(bus, &f.encode());
        }
    }
}
