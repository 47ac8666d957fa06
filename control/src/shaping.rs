//! Reference shaping: joystick `(x, y)` to linear and rotation speed demands,
//! limited in speed, acceleration and jerk, then to wheel-speed references
//! (Eq. 21 inverted) and their time derivatives, so `ẏ_ref` in Eq. 26 is
//! bounded and continuous.

pub use epw_model::JoystickPosition;
use serde::{Deserialize, Serialize};

/// The limits of the shaped motion, declared once with their validation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShaperLimits {
    /// Linear speed at full forward deflection, m/s.
    pub max_forward_m_s: f64,
    /// Linear speed at full backward deflection, m/s.
    pub max_reverse_m_s: f64,
    /// Linear acceleration limit, m/s².
    pub max_accel_m_s2: f64,
    /// Linear jerk limit, m/s³.
    pub max_jerk_m_s3: f64,
    /// Rotation speed at full side deflection, rad/s.
    pub max_yaw_rate_rad_s: f64,
    /// Rotation acceleration limit, rad/s².
    pub max_yaw_accel_rad_s2: f64,
    /// Rotation jerk limit, rad/s³.
    pub max_yaw_jerk_rad_s3: f64,
    /// Joystick deflection below which an axis reads as zero.
    pub deadband: f64,
}

impl Default for ShaperLimits {
    fn default() -> Self {
        ShaperLimits {
            max_forward_m_s: 0.8,
            max_reverse_m_s: 0.4,
            max_accel_m_s2: 0.5,
            max_jerk_m_s3: 2.0,
            max_yaw_rate_rad_s: 0.8,
            max_yaw_accel_rad_s2: 1.0,
            max_yaw_jerk_rad_s3: 6.0,
            deadband: 0.05,
        }
    }
}

impl ShaperLimits {
    /// Checks every limit; returns the offending key and why.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let checks: [(&'static str, f64, f64); 8] = [
            ("max_forward_m_s", self.max_forward_m_s, 5.0),
            ("max_reverse_m_s", self.max_reverse_m_s, 5.0),
            ("max_accel_m_s2", self.max_accel_m_s2, 10.0),
            ("max_jerk_m_s3", self.max_jerk_m_s3, 100.0),
            ("max_yaw_rate_rad_s", self.max_yaw_rate_rad_s, 10.0),
            ("max_yaw_accel_rad_s2", self.max_yaw_accel_rad_s2, 50.0),
            ("max_yaw_jerk_rad_s3", self.max_yaw_jerk_rad_s3, 500.0),
            ("deadband", self.deadband, 0.5),
        ];
        for (key, v, hi) in checks {
            let positive_required = key != "deadband";
            let ok = v.is_finite() && (if positive_required { v > 0.0 } else { v >= 0.0 }) && v <= hi;
            if !ok {
                let lo = if positive_required { "(0" } else { "[0" };
                return Err((key, format!("must be in {lo}, {hi}] (got {v})")));
            }
        }
        Ok(())
    }
}

/// A jerk-limited first-order tracker of one axis: its `value` follows a
/// target with `|rate| ≤ a_max` and `|d rate/dt| ≤ j_max`, without
/// overshoot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Axis {
    /// The shaped value.
    pub value: f64,
    /// Its time derivative.
    pub rate: f64,
}

impl Axis {
    /// Moves one step of `dt_s` toward `target`.
    #[inline]
    pub fn track(&mut self, target: f64, a_max: f64, j_max: f64, dt_s: f64) {
        let e = target - self.value;
        let dj = j_max * dt_s;
        if e.abs() <= 0.5 * dj * dt_s && self.rate.abs() <= dj {
            self.value = target;
            self.rate = 0.0;
            return;
        }
        // Where the value would come to rest if the rate were brought to
        // zero now at full jerk, and the rate that still stops in time.
        let e_stop = e - self.rate * self.rate.abs() / (2.0 * j_max);
        let a_star = e_stop.signum() * (2.0 * j_max * e_stop.abs()).sqrt().min(a_max);
        self.rate += (a_star - self.rate).clamp(-dj, dj);
        // Do not step past the target: land on it. The rate left over at
        // landing is below 2·j·dt (the sampled sqrt law), so this last step's
        // jerk is at most twice the limit.
        let next = self.value + self.rate * dt_s;
        if (target - next) * e <= 0.0 {
            self.rate = 0.0;
            self.value = target;
        } else {
            self.value = next;
        }
    }
}

/// Wheel-speed references `[R, L]` and their time derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelReference {
    /// `ω_ref`, rad/s.
    pub omega_rad_s: [f64; 2],
    /// `dω_ref/dt`, rad/s².
    pub domega_rad_s2: [f64; 2],
}

/// The shaper: joystick → (ν, ψ̇) demands → limited → wheel references.
#[derive(Debug, Clone, Copy)]
pub struct ReferenceShaper {
    limits: ShaperLimits,
    wheel_radius_m: f64,
    half_track_m: f64,
    linear: Axis,
    yaw: Axis,
}

impl ReferenceShaper {
    /// A shaper at rest.
    pub fn new(limits: ShaperLimits, wheel_radius_m: f64, track_width_m: f64) -> ReferenceShaper {
        ReferenceShaper { limits, wheel_radius_m, half_track_m: 0.5 * track_width_m, linear: Axis::default(), yaw: Axis::default() }
    }

    /// The limits in use.
    pub fn limits(&self) -> &ShaperLimits {
        &self.limits
    }

    /// The demanded `(ν, ψ̇)` for a joystick position: `y` scales the
    /// forward (or reverse) speed, `x` the rotation (right is clockwise,
    /// negative ψ̇). Outside the unit disc the deflection is scaled onto it;
    /// a non-finite axis reads as centre.
    pub fn demand(&self, joystick: JoystickPosition) -> (f64, f64) {
        let lim = &self.limits;
        let clean = |v: f64| if v.is_finite() { v } else { 0.0 };
        let (mut x, mut y) = (clean(joystick.x), clean(joystick.y));
        let n = x.hypot(y);
        if n > 1.0 {
            x /= n;
            y /= n;
        }
        let db = |v: f64| {
            if v.abs() <= lim.deadband { 0.0 } else { v.signum() * (v.abs() - lim.deadband) / (1.0 - lim.deadband) }
        };
        let (x, y) = (db(x), db(y));
        let v = if y >= 0.0 { y * lim.max_forward_m_s } else { y * lim.max_reverse_m_s };
        (v, -x * lim.max_yaw_rate_rad_s)
    }

    /// One step toward the joystick's demand.
    #[inline]
    pub fn step(&mut self, joystick: JoystickPosition, dt_s: f64) -> WheelReference {
        let (v, yaw) = self.demand(joystick);
        self.step_toward(v, yaw, dt_s)
    }

    /// One step toward the demand `(v_m_s, yaw_rate_rad_s)` directly (the
    /// supervisor's controlled stop passes `(0, 0)`).
    #[inline]
    pub fn step_toward(&mut self, v_m_s: f64, yaw_rate_rad_s: f64, dt_s: f64) -> WheelReference {
        let lim = &self.limits;
        if dt_s.is_finite() && dt_s > 0.0 {
            self.linear.track(v_m_s, lim.max_accel_m_s2, lim.max_jerk_m_s3, dt_s);
            self.yaw.track(yaw_rate_rad_s, lim.max_yaw_accel_rad_s2, lim.max_yaw_jerk_rad_s3, dt_s);
        }
        self.reference()
    }

    /// The current reference without stepping.
    pub fn reference(&self) -> WheelReference {
        let (r, d) = (self.wheel_radius_m, self.half_track_m);
        let (v, a) = (self.linear.value, self.linear.rate);
        let (w, wd) = (self.yaw.value, self.yaw.rate);
        WheelReference { omega_rad_s: [(v + d * w) / r, (v - d * w) / r], domega_rad_s2: [(a + d * wd) / r, (a - d * wd) / r] }
    }

    /// The shaped `(ν, ψ̇)`.
    pub fn body_velocity(&self) -> (f64, f64) {
        (self.linear.value, self.yaw.value)
    }

    /// Whether both shaped axes are at rest.
    pub fn at_rest(&self) -> bool {
        self.linear.value == 0.0 && self.linear.rate == 0.0 && self.yaw.value == 0.0 && self.yaw.rate == 0.0
    }

    /// Before a controlled stop: each axis whose shaped value runs ahead of
    /// the chair's measured `(ν, ψ̇)` (same sign, larger: the motors
    /// saturated on a ramp) restarts from the measured value with no rate,
    /// so the stop ramps down from the speed the chair has instead of
    /// holding full voltage while the reference comes down to it. An axis
    /// behind or opposite the measurement is left alone.
    pub fn restart_from_measured(&mut self, v_m_s: f64, yaw_rate_rad_s: f64) {
        for (axis, m) in [(&mut self.linear, v_m_s), (&mut self.yaw, yaw_rate_rad_s)] {
            if m.is_finite() && axis.value * m > 0.0 && m.abs() < axis.value.abs() {
                axis.value = m;
                axis.rate = 0.0;
            }
        }
    }

    /// Sets the shaped state to rest at once (after a fault stop).
    pub fn halt(&mut self) {
        self.linear = Axis::default();
        self.yaw = Axis::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn demand_maps_axes() {
        let s = ReferenceShaper::new(ShaperLimits::default(), 0.2, 0.4);
        let lim = ShaperLimits::default();
        assert_eq!(s.demand(JoystickPosition { x: 0.0, y: 1.0 }), (lim.max_forward_m_s, 0.0));
        assert_eq!(s.demand(JoystickPosition { x: 0.0, y: -1.0 }), (-lim.max_reverse_m_s, 0.0));
        let (v, w) = s.demand(JoystickPosition { x: 1.0, y: 0.0 });
        assert_eq!(v, 0.0);
        assert!(w < 0.0, "right is clockwise");
        assert_eq!(s.demand(JoystickPosition { x: 0.03, y: -0.04 }), (0.0, 0.0));
        assert_eq!(s.demand(JoystickPosition { x: f64::NAN, y: f64::INFINITY }), (0.0, 0.0));
    }

    fn run_axis(target: f64, a: f64, j: f64, dt: f64, steps: usize) -> Vec<Axis> {
        let mut ax = Axis::default();
        (0..steps)
            .map(|_| {
                ax.track(target, a, j, dt);
                ax
            })
            .collect()
    }

    #[test]
    fn axis_reaches_target_within_limits_without_overshoot() {
        let dt = 1e-3;
        let (a, j) = (0.5, 2.0);
        let trace = run_axis(1.0, a, j, dt, 6000);
        let mut prev = Axis::default();
        for s in &trace {
            assert!(s.value <= 1.0 + 1e-12, "overshoot {}", s.value);
            assert!(s.rate.abs() <= a + 1e-9);
            let landing = s.value == 1.0 && prev.value != 1.0;
            let limit = if landing { 2.0 * j * dt } else { j * dt };
            assert!((s.rate - prev.rate).abs() <= limit + 1e-9, "jerk at {}: {} -> {}", s.value, prev.rate, s.rate);
            prev = *s;
        }
        let last = trace.last().unwrap();
        assert_eq!(last.value, 1.0);
        assert_eq!(last.rate, 0.0);
        // Minimum-time profile: a/j + v/a = 0.25 + 2 = 2.25 s, reached within a few ms of it.
        let t_done = trace.iter().position(|s| s.value == 1.0).unwrap() as f64 * dt;
        assert!((2.2..2.4).contains(&t_done), "{t_done}");
    }

    #[test]
    fn wheel_references_invert_eq_21() {
        let mut s = ReferenceShaper::new(ShaperLimits::default(), 0.2, 0.4);
        for _ in 0..5000 {
            s.step(JoystickPosition::named("NE").unwrap(), 1e-3);
        }
        let r = s.reference();
        let (v, w) = s.body_velocity();
        assert!((0.1 * (r.omega_rad_s[0] + r.omega_rad_s[1]) - v).abs() < 1e-12);
        assert!((0.2 / 0.4 * (r.omega_rad_s[0] - r.omega_rad_s[1]) - w).abs() < 1e-12);
        assert!(w < 0.0 && v > 0.0);
    }

    proptest! {
        #[test]
        fn shaped_rates_stay_bounded(xs in proptest::collection::vec((-1.5f64..1.5, -1.5f64..1.5, 1usize..800), 1..8)) {
            let lim = ShaperLimits::default();
            let mut s = ReferenceShaper::new(lim, 0.2, 0.4);
            let dt = 1e-3;
            let mut prev = s.reference();
            for (x, y, n) in xs {
                for _ in 0..n {
                    let r = s.step(JoystickPosition { x, y }, dt);
                    let (v, w) = s.body_velocity();
                    prop_assert!(v <= lim.max_forward_m_s + 1e-9 && v >= -lim.max_reverse_m_s - 1e-9);
                    prop_assert!(w.abs() <= lim.max_yaw_rate_rad_s + 1e-9);
                    let wheel_acc_max = (lim.max_accel_m_s2 + 0.2 * lim.max_yaw_accel_rad_s2) / 0.2;
                    for k in 0..2 {
                        prop_assert!(r.domega_rad_s2[k].abs() <= wheel_acc_max + 1e-6);
                        prop_assert!((r.omega_rad_s[k] - prev.omega_rad_s[k]).abs() <= wheel_acc_max * dt + 1e-6);
                    }
                    prev = r;
                }
            }
        }
    }
}
