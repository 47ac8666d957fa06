//! Dynamic stability of a rear-wheel-drive chair: the normal forces on the
//! drive wheels and the castors from the slope and the acceleration, and
//! the accelerations that keep each above a margin. docs/model.md,
//! "Dynamic stability", derives them.
//!
//! In the chair's sagittal plane, on a slope of pitch `θ` (positive: nose
//! up) and with an acceleration `a` along it (positive: forward), d'Alembert's
//! moments about each axle's contact give, per unit weight `m g`,
//!
//! - castors: `n_c = [cos θ · x_c − (sin θ + a/g) · h] / L`,
//! - drive wheels: `n_d = cos θ − n_c`,
//!
//! with `h` the centre of mass's height, `x_c` its distance ahead of the
//! drive axle and `L` the wheelbase. A negative `n_c` is a tip backwards
//! (accelerating hard uphill), a negative `n_d` a tip forwards over the
//! castors (braking hard downhill). The wheels' own inertia and the
//! suspension are left out (they shift a few per cent; the margin is for
//! them).

use crate::Params;

/// A lifted wheel's height above the ground that counts as a tip, m.
pub const TIP_LIFT_M: f64 = 0.01;

/// The chassis's rotation off one axle while the other's normal force would
/// be negative: the castors' lift (pivoting on the drive wheels) and the
/// drive wheels' (pivoting on the castors). A rigid model's normal force
/// goes negative for a millisecond when a brake stops a creep (an
/// impulse of a fraction of a newton-second) without lifting anything; a
/// tip is a wheel that really leaves the ground, so the rotation is
/// integrated: `α = −n · g · L / (h² + d²)` about the pivot (`d` the centre
/// of mass's distance along the chassis to it, the chair a point mass
/// there), gravity bringing it back once `n` is positive again, the lift
/// `φ · L`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Wheelie {
    /// `[castors, drive wheels]`: angle off the ground, rad, and its rate.
    angle_rad: [f64; 2],
    rate_rad_s: [f64; 2],
}

impl Wheelie {
    /// One period of `dt_s` at the axle loads `[drive, castors]` of
    /// [`axle_loads`]; returns each lift `[castors, drive wheels]`, m.
    pub fn step(&mut self, p: &Params, loads: [f64; 2], dt_s: f64) -> [f64; 2] {
        let (g, h, l, x) = (p.gravity_m_s2, p.com_height_m, p.wheelbase_m, p.com_ahead_of_axle_m);
        // Castors lift about the drive axle; drive wheels about the castors'.
        let cases = [(loads[1], x), (loads[0], l - x)];
        for (i, (n, d)) in cases.into_iter().enumerate() {
            if !(n.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
                continue;
            }
            if self.angle_rad[i] > 0.0 || n < 0.0 {
                let alpha = -n * g * l / (h * h + d * d);
                self.rate_rad_s[i] += alpha * dt_s;
                self.angle_rad[i] += self.rate_rad_s[i] * dt_s;
                if self.angle_rad[i] <= 0.0 {
                    self.angle_rad[i] = 0.0;
                    self.rate_rad_s[i] = 0.0;
                }
            }
        }
        [self.angle_rad[0] * l, self.angle_rad[1] * l]
    }
}

/// The share of the chair's weight on each axle `[drive wheels, castors]`
/// at pitch `pitch_rad` and acceleration `accel_m_s2` (negative: tipping).
pub fn axle_loads(p: &Params, pitch_rad: f64, accel_m_s2: f64) -> [f64; 2] {
    let (s, c) = pitch_rad.sin_cos();
    let castors = (c * p.com_ahead_of_axle_m - (s + accel_m_s2 / p.gravity_m_s2) * p.com_height_m) / p.wheelbase_m;
    [c - castors, castors]
}

/// The accelerations `(least, greatest)` along the slope, m/s², that keep
/// at least `margin` of the weight (times `cos θ`) on each axle.
pub fn accel_limits_m_s2(p: &Params, pitch_rad: f64, margin: f64) -> (f64, f64) {
    let (s, c) = pitch_rad.sin_cos();
    let (g, h, l, x) = (p.gravity_m_s2, p.com_height_m, p.wheelbase_m, p.com_ahead_of_axle_m);
    // n_c ≥ margin·cos θ  ⇔  a ≤ g [cos θ (x − margin L) / h − sin θ];
    // n_d ≥ margin·cos θ  ⇔  a ≥ −g [cos θ (L − x − margin L) / h + sin θ].
    let most = g * (c * (x - margin * l) / h - s);
    let least = -g * (c * (l - x - margin * l) / h + s);
    (least, most)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_sum_to_the_weight_and_shift_with_slope_and_acceleration() {
        let p = Params::TABLE_1;
        let [d, c] = axle_loads(&p, 0.0, 0.0);
        assert!((d - 0.7).abs() < 1e-12 && (c - 0.3).abs() < 1e-12, "{d} {c}");
        // Uphill and accelerating: the castors lighten.
        let [_, c_up] = axle_loads(&p, 6f64.to_radians(), 0.5);
        assert!(c_up < 0.2 && c_up > 0.0, "{c_up}");
        let t = 8f64.to_radians();
        let [d2, c2] = axle_loads(&p, t, 1.0);
        assert!((d2 + c2 - t.cos()).abs() < 1e-12);
        // The static tip backwards: tan θ = x_c / h = 0.3, 16.7°.
        let tip = (0.15f64 / 0.5).atan();
        assert!(axle_loads(&p, tip - 1e-6, 0.0)[1] > 0.0 && axle_loads(&p, tip + 1e-6, 0.0)[1] < 0.0);
    }

    #[test]
    fn a_millisecond_spike_lifts_nothing_a_sustained_deficit_tips() {
        let p = Params::TABLE_1;
        let mut w = Wheelie::default();
        // A brake stopping a creep: −0.024 for 2 ms, then the static 0.16.
        let mut lift = [0.0; 2];
        for k in 0..1000 {
            let n_c = if k < 2 { -0.024 } else { 0.16 };
            lift = w.step(&p, [0.8, n_c], 1e-3);
            assert!(lift[0] < 1e-5, "{lift:?} at {k} ms");
        }
        assert_eq!(lift, [0.0, 0.0], "landed");
        // A deficit of 1 % of the weight held for a second: a wheelie of 4.5 cm.
        let mut w = Wheelie::default();
        for _ in 0..1000 {
            lift = w.step(&p, [1.0, -0.01], 1e-3);
        }
        assert!(lift[0] > TIP_LIFT_M && (lift[0] - 0.045).abs() < 0.002, "{lift:?}");
        // The drive wheels off the ground, braking hard downhill.
        let mut w = Wheelie::default();
        for _ in 0..500 {
            lift = w.step(&p, [-0.05, 1.0], 1e-3);
        }
        assert!(lift[1] > TIP_LIFT_M && lift[0] == 0.0, "{lift:?}");
    }

    #[test]
    fn the_limits_keep_the_margin_on_both_axles() {
        let p = Params::TABLE_1;
        for deg in [-12.0, -6.0, 0.0, 6.0, 8.0, 12.0] {
            let t = f64::to_radians(deg);
            let (lo, hi) = accel_limits_m_s2(&p, t, 0.1);
            let at_hi = axle_loads(&p, t, hi);
            let at_lo = axle_loads(&p, t, lo);
            assert!((at_hi[1] - 0.1 * t.cos()).abs() < 1e-12, "{deg}°: castors {at_hi:?} at {hi}");
            assert!((at_lo[0] - 0.1 * t.cos()).abs() < 1e-12, "{deg}°: drive wheels {at_lo:?} at {lo}");
            assert!(lo < hi);
        }
        // Table 1's defaults: on the flat 1.77 m/s² forward; up 8° only
        // 0.39 m/s² (below the shipped 0.5 m/s²).
        let (_, flat) = accel_limits_m_s2(&p, 0.0, 0.1);
        let (_, up8) = accel_limits_m_s2(&p, 8f64.to_radians(), 0.1);
        assert!((flat - 1.962).abs() < 1e-3 && (up8 - 0.577).abs() < 1e-3, "{flat} {up8}");
    }
}
