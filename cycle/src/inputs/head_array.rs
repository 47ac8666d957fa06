//! A head array: three proportional pads (back: drive; left and right:
//! turn) and a mode switch that toggles forward and reverse, only at
//! standstill (a toggle while moving is refused and counted). A pad below
//! `head_deadband` is not pressed; above it, rescaled to 0-1.

use can_proto::HeadArrayInput;

/// A toggle of the reverse, or one refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeadEvent {
    /// Reverse toggled.
    Toggled,
    /// The mode switch pressed while moving: refused.
    Refused,
}

/// The head array's state: reverse, and the mode switch's last reading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeadArray {
    /// Driving in reverse.
    pub reverse: bool,
    last_mode: bool,
}

impl HeadArray {
    /// One reading: the deflection `(x, y)` and a toggle, if any.
    /// `standstill`: the chair at rest with its references (a toggle may
    /// happen); `may_drive` false forgets nothing but drives nothing.
    pub fn step(&mut self, m: &HeadArrayInput, standstill: bool, may_drive: bool, deadband: f64) -> ((f64, f64), Option<HeadEvent>) {
        let pad = |p: f64| if p.is_finite() && p > deadband { ((p - deadband) / (1.0 - deadband)).min(1.0) } else { 0.0 };
        let (b, l, r, mode) = (pad(m.back), pad(m.left), pad(m.right), m.mode);
        let edge = mode && !self.last_mode;
        self.last_mode = mode;
        let mut event = None;
        if edge {
            if standstill && b == 0.0 && l == 0.0 && r == 0.0 {
                self.reverse = !self.reverse;
                event = Some(HeadEvent::Toggled);
            } else {
                event = Some(HeadEvent::Refused);
            }
        }
        if !may_drive {
            return ((0.0, 0.0), event);
        }
        let y = if self.reverse { -b } else { b };
        ((r - l, y), event)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pads_drive_proportionally_and_reverse_toggles_only_at_standstill() {
        let mut h = HeadArray::default();
        let db = 0.1;
        let pads = |back: f64, left: f64, right: f64, mode: bool| HeadArrayInput { back, left, right, mode, ..HeadArrayInput::default() };
        assert_eq!(h.step(&pads(0.05, 0.0, 0.0, false), true, true, db).0, (0.0, 0.0), "inside the deadband");
        let ((x, y), _) = h.step(&pads(0.55, 0.0, 1.0, false), true, true, db);
        assert!((y - 0.5).abs() < 1e-12 && (x - 1.0).abs() < 1e-12);
        assert_eq!(h.step(&pads(0.55, 0.0, 0.0, true), false, true, db).1, Some(HeadEvent::Refused));
        assert!(!h.reverse);
        h.step(&pads(0.0, 0.0, 0.0, false), true, true, db);
        assert_eq!(h.step(&pads(0.0, 0.0, 0.0, true), true, true, db).1, Some(HeadEvent::Toggled));
        let ((_, y), _) = h.step(&pads(1.0, 0.0, 0.0, true), true, true, db);
        assert_eq!(y, -1.0, "in reverse; the held switch is no new toggle");
        assert_eq!(h.step(&pads(1.0, 0.0, 0.0, false), true, false, db).0, (0.0, 0.0), "may not drive");
        assert_eq!(h.step(&pads(f64::NAN, 0.0, 0.0, false), true, true, db).0, (0.0, 0.0));
    }
}
