//! Debouncing a switch input: a press counts once it has been read
//! continuously for `debounce_ms` (from the first frame that showed it); a
//! release counts at once. What starts motion waits out a bounce; what
//! stops it is never delayed (a bounce that opens a held switch is a
//! stop of one frame, which the shaper's jerk limit makes nothing of).

/// The five directions of a switch input, as read or as accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Held {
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

impl From<&can_proto::SwitchInput> for Held {
    fn from(m: &can_proto::SwitchInput) -> Held {
        Held { forward: m.forward, reverse: m.reverse, left: m.left, right: m.right, select: m.select }
    }
}

impl Held {
    /// Nothing is held.
    pub fn none(&self) -> bool {
        !(self.forward || self.reverse || self.left || self.right || self.select)
    }

    fn bits(&self) -> [bool; 5] {
        [self.forward, self.reverse, self.left, self.right, self.select]
    }

    fn from_bits(b: [bool; 5]) -> Held {
        Held { forward: b[0], reverse: b[1], left: b[2], right: b[3], select: b[4] }
    }
}

/// Five switches debounced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Debounced {
    accepted: [bool; 5],
    pressed_since_s: [Option<f64>; 5],
}

impl Debounced {
    /// One reading of the switches at `now_s`: what counts now.
    pub fn step(&mut self, raw: Held, now_s: f64, debounce_s: f64) -> Held {
        let raw = raw.bits();
        for k in 0..5 {
            if !raw[k] {
                self.accepted[k] = false;
                self.pressed_since_s[k] = None;
            } else if !self.accepted[k] {
                let since = *self.pressed_since_s[k].get_or_insert(now_s);
                self.accepted[k] = now_s - since >= debounce_s - 1e-9;
            }
        }
        self.held()
    }

    /// What counts now (as the last reading left it).
    pub fn held(&self) -> Held {
        Held::from_bits(self.accepted)
    }

    /// Forgets every press (the module fell silent).
    pub fn reset(&mut self) {
        *self = Debounced::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_press_counts_after_the_debounce_and_a_release_at_once() {
        let mut d = Debounced::default();
        let fwd = Held { forward: true, ..Held::default() };
        assert!(!d.step(fwd, 0.00, 0.02).forward);
        assert!(!d.step(fwd, 0.01, 0.02).forward);
        assert!(d.step(fwd, 0.02, 0.02).forward);
        assert!(!d.step(Held::default(), 0.03, 0.02).forward, "released at once");
        // A bounce shorter than the debounce never counts.
        assert!(!d.step(fwd, 0.04, 0.02).forward);
        assert!(!d.step(Held::default(), 0.05, 0.02).forward);
        assert!(!d.step(fwd, 0.06, 0.02).forward, "the press starts again");
        assert!(d.step(fwd, 0.08, 0.02).forward);
        // No debounce: at once.
        let mut d = Debounced::default();
        assert!(d.step(fwd, 0.0, 0.0).forward);
    }
}
