//! The joystick's deflection and the paper's named positions.

use serde::{Deserialize, Serialize};

/// A joystick deflection: `x` right, `y` forward, each in `[-1, 1]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct JoystickPosition {
    /// Right deflection, −1 (full left) to 1 (full right).
    pub x: f64,
    /// Forward deflection, −1 (full back) to 1 (full forward).
    pub y: f64,
}

impl JoystickPosition {
    /// The centre (neutral) position.
    pub const CENTRE: JoystickPosition = JoystickPosition { x: 0.0, y: 0.0 };

    /// The paper's named positions: `N NE E SE S SW W NW` and `C` (centre),
    /// case-insensitive; diagonals lie on the unit circle.
    pub fn named(name: &str) -> Option<JoystickPosition> {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let (x, y) = match name.to_ascii_uppercase().as_str() {
            "C" | "CENTRE" | "CENTER" | "NEUTRAL" => (0.0, 0.0),
            "N" => (0.0, 1.0),
            "NE" => (h, h),
            "E" => (1.0, 0.0),
            "SE" => (h, -h),
            "S" => (0.0, -1.0),
            "SW" => (-h, -h),
            "W" => (-1.0, 0.0),
            "NW" => (-h, h),
            _ => return None,
        };
        Some(JoystickPosition { x, y })
    }

    /// The names [`JoystickPosition::named`] accepts.
    pub const NAMES: [&'static str; 9] = ["C", "N", "NE", "E", "SE", "S", "SW", "W", "NW"];

    /// Whether both axes are within `deadband` of the centre.
    pub fn is_neutral(&self, deadband: f64) -> bool {
        self.x.abs() <= deadband && self.y.abs() <= deadband
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_positions() {
        assert_eq!(JoystickPosition::named("n"), Some(JoystickPosition { x: 0.0, y: 1.0 }));
        assert_eq!(JoystickPosition::named("C"), Some(JoystickPosition::CENTRE));
        let ne = JoystickPosition::named("NE").unwrap();
        assert!((ne.x.hypot(ne.y) - 1.0).abs() < 1e-12);
        assert!(JoystickPosition::named("NNE").is_none());
        for n in JoystickPosition::NAMES {
            assert!(JoystickPosition::named(n).is_some());
        }
    }
}
