//! Reference shaping: joystick `(x, y)` to linear and rotation speed demands,
//! limited in speed, acceleration and jerk, then to wheel-speed references
//! (Eq. 21 inverted) and their time derivatives, so `ẏ_ref` in Eq. 26 is
//! bounded and continuous.

use epw_model::check::{Interval, KeyError};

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
    /// Linear acceleration limit, m/s²: each direction's acceleration and
    /// deceleration below, where those are 0.
    pub max_accel_m_s2: f64,
    /// Speeding up forward, m/s² (0: `max_accel_m_s2`).
    pub forward_accel_m_s2: f64,
    /// Slowing down from forward (the stick let go or pulled back), m/s²
    /// (0: `max_accel_m_s2`).
    pub forward_decel_m_s2: f64,
    /// Speeding up in reverse, m/s² (0: `max_accel_m_s2`).
    pub reverse_accel_m_s2: f64,
    /// Slowing down from reverse, m/s² (0: `max_accel_m_s2`).
    pub reverse_decel_m_s2: f64,
    /// The supervisor's controlled stops (joystick lost, EmergencyStop,
    /// inhibit, battery critical, shutdown), m/s² (0: the direction's
    /// deceleration).
    pub emergency_decel_m_s2: f64,
    /// Linear jerk limit, m/s³.
    pub max_jerk_m_s3: f64,
    /// Rotation speed at full side deflection, rad/s.
    pub max_yaw_rate_rad_s: f64,
    /// Rotation speed at full side deflection while at full forward (or
    /// reverse) speed, rad/s, falling linearly from `max_yaw_rate_rad_s` at
    /// rest (0, or above it: `max_yaw_rate_rad_s` at every speed).
    pub yaw_rate_at_top_speed_rad_s: f64,
    /// Rotation acceleration limit, rad/s².
    pub max_yaw_accel_rad_s2: f64,
    /// Rotation jerk limit, rad/s³.
    pub max_yaw_jerk_rad_s3: f64,
    /// Joystick deflection below which an axis reads as zero (the dead
    /// zone).
    pub deadband: f64,
    /// Gain on the side axis (turning) before the dead zone: below 1 a
    /// weak or spastic hand's full deflection asks for less.
    pub gain_x: f64,
    /// Gain on the forward axis before the dead zone.
    pub gain_y: f64,
    /// The response curve after the dead zone: `(1 − e)·u + e·u³`, from
    /// linear (0) to cubic (1), finer control near the centre.
    pub curve_expo: f64,
    /// The tremor filter's pole frequency, Hz (0: off): a second-order
    /// low-pass (Q = 1/√2) with a transmission zero at
    /// `tremor_notch_hz` ([`TremorFilter`]).
    pub tremor_cutoff_hz: f64,
    /// The tremor filter's zero, Hz: where it passes nothing.
    pub tremor_notch_hz: f64,
    /// Shape the references (the default). `false` passes each demand to
    /// the controller as a raw step, as the paper's runs did: for the
    /// simulator only (`epw simulate --no-shaping`); epwd refuses it.
    pub enabled: bool,
}

impl Default for ShaperLimits {
    fn default() -> Self {
        ShaperLimits {
            max_forward_m_s: 0.8,
            max_reverse_m_s: 0.4,
            max_accel_m_s2: 0.5,
            forward_accel_m_s2: 0.0,
            forward_decel_m_s2: 0.0,
            reverse_accel_m_s2: 0.0,
            reverse_decel_m_s2: 0.0,
            emergency_decel_m_s2: 0.0,
            max_jerk_m_s3: 2.0,
            max_yaw_rate_rad_s: 0.8,
            yaw_rate_at_top_speed_rad_s: 0.0,
            max_yaw_accel_rad_s2: 1.0,
            max_yaw_jerk_rad_s3: 6.0,
            deadband: 0.05,
            gain_x: 1.0,
            gain_y: 1.0,
            curve_expo: 0.0,
            tremor_cutoff_hz: 0.0,
            tremor_notch_hz: 5.5,
            enabled: true,
        }
    }
}

impl ShaperLimits {
    /// The distance a stop from `v0_m_s` takes under these limits, at most,
    /// m: the jerk-limited stop whatever the acceleration when it begins
    /// (`v1·a/j + v1²/2a + v1·a/j`, `v1 = v0 + a²/2j`: docs/robustness.md,
    /// `stop_beyond_distance`).
    pub fn stopping_distance_m(&self, v0_m_s: f64) -> f64 {
        let (a, j) = (self.stop_decel_m_s2(v0_m_s >= 0.0), self.max_jerk_m_s3);
        let t1 = a / j;
        let v1 = v0_m_s.abs() + a * a / (2.0 * j);
        v1 * t1 + v1 * v1 / (2.0 * a) + v1 * a / j
    }

    /// A key that falls back to `max_accel_m_s2` at 0.
    fn or_max(&self, k: f64) -> f64 {
        if k > 0.0 { k } else { self.max_accel_m_s2 }
    }

    /// The linear acceleration limit of a move, m/s²: speeding up or
    /// slowing down, forward or in reverse (the clinician's four).
    pub fn linear_limit_m_s2(&self, forward: bool, braking: bool) -> f64 {
        self.or_max(match (forward, braking) {
            (true, false) => self.forward_accel_m_s2,
            (true, true) => self.forward_decel_m_s2,
            (false, false) => self.reverse_accel_m_s2,
            (false, true) => self.reverse_decel_m_s2,
        })
    }

    /// A controlled stop's deceleration from forward (or reverse), m/s²:
    /// `emergency_decel_m_s2`, else the direction's deceleration.
    pub fn stop_decel_m_s2(&self, forward: bool) -> f64 {
        if self.emergency_decel_m_s2 > 0.0 { self.emergency_decel_m_s2 } else { self.linear_limit_m_s2(forward, true) }
    }

    /// The yaw rate a full side deflection asks for at `speed_fraction`
    /// (0 at rest, 1 at full speed) of the top speed, rad/s.
    pub fn yaw_rate_at(&self, speed_fraction: f64) -> f64 {
        let top = self.yaw_rate_at_top_speed_rad_s;
        if !(top > 0.0 && top < self.max_yaw_rate_rad_s) {
            return self.max_yaw_rate_rad_s;
        }
        let f = if speed_fraction.is_finite() { speed_fraction.abs().min(1.0) } else { 0.0 };
        (1.0 - f) * self.max_yaw_rate_rad_s + f * top
    }

    /// Checks every limit; returns the offending key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        epw_model::check::all_within(&[
            ("max_forward_m_s", self.max_forward_m_s, Interval::above(0.0, 5.0)),
            ("max_reverse_m_s", self.max_reverse_m_s, Interval::above(0.0, 5.0)),
            ("max_accel_m_s2", self.max_accel_m_s2, Interval::above(0.0, 10.0)),
            ("forward_accel_m_s2", self.forward_accel_m_s2, Interval::closed(0.0, 10.0)),
            ("forward_decel_m_s2", self.forward_decel_m_s2, Interval::closed(0.0, 10.0)),
            ("reverse_accel_m_s2", self.reverse_accel_m_s2, Interval::closed(0.0, 10.0)),
            ("reverse_decel_m_s2", self.reverse_decel_m_s2, Interval::closed(0.0, 10.0)),
            ("emergency_decel_m_s2", self.emergency_decel_m_s2, Interval::closed(0.0, 10.0)),
            ("max_jerk_m_s3", self.max_jerk_m_s3, Interval::above(0.0, 100.0)),
            ("max_yaw_rate_rad_s", self.max_yaw_rate_rad_s, Interval::above(0.0, 10.0)),
            ("yaw_rate_at_top_speed_rad_s", self.yaw_rate_at_top_speed_rad_s, Interval::closed(0.0, 10.0)),
            ("max_yaw_accel_rad_s2", self.max_yaw_accel_rad_s2, Interval::above(0.0, 50.0)),
            ("max_yaw_jerk_rad_s3", self.max_yaw_jerk_rad_s3, Interval::above(0.0, 500.0)),
            ("deadband", self.deadband, Interval::closed(0.0, 0.5)),
            ("gain_x", self.gain_x, Interval::above(0.0, 2.0)),
            ("gain_y", self.gain_y, Interval::above(0.0, 2.0)),
            ("curve_expo", self.curve_expo, Interval::closed(0.0, 1.0)),
        ])?;
        let (fc, fz) = (self.tremor_cutoff_hz, self.tremor_notch_hz);
        if !(fc.is_finite() && (fc == 0.0 || (0.5..=20.0).contains(&fc))) {
            return Err(KeyError::new("tremor_cutoff_hz", format!("must be 0 (off) or in [0.5, 20] Hz (got {fc})")));
        }
        if !(fz.is_finite() && fz <= 50.0 && fz >= 1.2 * fc && fz > 0.0) {
            return Err(KeyError::new(
                "tremor_notch_hz",
                format!("must be in [1.2 × tremor_cutoff_hz, 50] Hz (got {fz} with a {fc} Hz cutoff)"),
            ));
        }
        Ok(())
    }
}

/// A jerk-limited tracker of one axis: its `value` follows a target with
/// `|rate| ≤ a_max` and `|d rate/dt| ≤ j_max`, on the time-optimal profile
/// under those limits.
///
/// Each step plans the time-optimal way from `(value, rate)` to
/// `(target, 0)` in closed form (up to three phases of constant jerk:
/// [`Axis::plan`]) and moves along it for exactly `dt_s`, switching phases
/// inside the step where the plan says. A state on such a plan replans to
/// the same plan's remainder, so a transition reaches its target within one
/// step of the continuous time-optimal profile (checked against Ruckig in
/// the tests), and the jerk over every step, the last included, is within
/// `j_max`. The old law (a sampled braking curve) braked early: full
/// forward in 1.505 s against 1.45 s optimal.
///
/// Without overshoot from rest or on a profile that is not cut short. When
/// a new target arrives that the rate cannot stop short of (slowing from
/// accelerating toward a higher speed), the optimal profile passes it by
/// `rate²/(2 j_max)` and comes back; that peak is where the value would have
/// come to rest anyway, so it never leaves the range of the targets given.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Axis {
    /// The shaped value.
    pub value: f64,
    /// Its time derivative.
    pub rate: f64,
}

/// The time-optimal profile of one [`Axis`] to its target: the jerk and the
/// length, s, of each of its three phases (some of zero length).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisPlan {
    /// Jerk of each phase.
    pub jerk: [f64; 3],
    /// Length of each phase, s.
    pub duration_s: [f64; 3],
}

impl AxisPlan {
    /// The whole profile's length, s.
    pub fn total_s(&self) -> f64 {
        self.duration_s.iter().sum()
    }
}

impl Axis {
    /// The time-optimal profile from `(value, rate)` to `(target, 0)` with
    /// `|rate| ≤ a_max`, `|jerk| ≤ j_max` (a rate beyond `a_max` counts as
    /// `a_max`): ramp the rate at full jerk toward a peak, hold it at
    /// `a_max` if the peak would pass it, ramp it back to zero at full
    /// jerk landing on the target. The direction is the side of the
    /// braking curve the state is on: where the value would come to rest if
    /// the rate were brought to zero now.
    pub fn plan(&self, target: f64, a_max: f64, j_max: f64) -> AxisPlan {
        let e = target - self.value;
        let a0 = self.rate.clamp(-a_max, a_max);
        let e_stop = e - a0 * a0.abs() / (2.0 * j_max);
        if e_stop == 0.0 {
            return AxisPlan { jerk: [-a0.signum() * j_max, 0.0, 0.0], duration_s: [a0.abs() / j_max, 0.0, 0.0] };
        }
        let s = e_stop.signum();
        // The peak rate without the rate limit: the two ramps together
        // cover e, (2·ap² − a0²) / (2·s·j) = e.
        let mut peak = s * (s * j_max * e + 0.5 * a0 * a0).max(0.0).sqrt();
        let mut hold_s = 0.0;
        if peak.abs() > a_max {
            peak = s * a_max;
            let ramps = (2.0 * peak * peak - a0 * a0) / (2.0 * s * j_max);
            hold_s = ((e - ramps) / peak).max(0.0);
        }
        AxisPlan { jerk: [s * j_max, 0.0, -s * j_max], duration_s: [((peak - a0) / (s * j_max)).max(0.0), hold_s, peak.abs() / j_max] }
    }

    /// The plan to `target` stretched to last `duration_s` (when it would
    /// take less) by lowering the rate limit to what takes that long, never
    /// below the rate the axis has now; returns the plan and the rate limit
    /// it uses. Two axes moved together then end together, the quicker one
    /// with less rate than it could have: the transition takes no longer
    /// (the slower axis is still time-optimal), the motion is gentler.
    pub fn plan_within(&self, target: f64, a_max: f64, j_max: f64, duration_s: f64) -> (AxisPlan, f64) {
        let fastest = self.plan(target, a_max, j_max);
        if fastest.total_s() >= duration_s {
            return (fastest, a_max);
        }
        let lowest = self.rate.abs().min(a_max).max(a_max * 1e-6);
        let at_lowest = self.plan(target, lowest, j_max);
        if at_lowest.total_s() <= duration_s {
            return (at_lowest, lowest);
        }
        // The length falls as the rate limit rises: bisect.
        let (mut lo, mut hi) = (lowest, a_max);
        for _ in 0..48 {
            let mid = 0.5 * (lo + hi);
            if self.plan(target, mid, j_max).total_s() > duration_s {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        (self.plan(target, hi, j_max), hi)
    }

    /// Moves one step of `dt_s` toward `target` along [`Axis::plan`].
    #[inline]
    pub fn track(&mut self, target: f64, a_max: f64, j_max: f64, dt_s: f64) {
        if !(target.is_finite() && a_max > 0.0 && j_max > 0.0 && dt_s > 0.0) {
            return;
        }
        let plan = self.plan(target, a_max, j_max);
        self.follow(&plan, target, a_max, dt_s);
    }

    /// Moves one step of `dt_s` along `plan` (to `target`, rate within
    /// `a_max`).
    #[inline]
    pub fn follow(&mut self, plan: &AxisPlan, target: f64, a_max: f64, dt_s: f64) {
        if plan.total_s() <= dt_s {
            self.value = target;
            self.rate = 0.0;
            return;
        }
        let (mut v, mut a, mut left) = (self.value, self.rate.clamp(-a_max, a_max), dt_s);
        for k in 0..3 {
            let tau = plan.duration_s[k].min(left);
            v += a * tau + 0.5 * plan.jerk[k] * tau * tau;
            a += plan.jerk[k] * tau;
            left -= tau;
            if left <= 0.0 {
                break;
            }
        }
        self.value = v;
        self.rate = a.clamp(-a_max, a_max);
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
    /// The tremor filter of each axis `[x, y]`, made at the first step
    /// that drives (it needs the period).
    tremor: Option<[TremorFilter; 2]>,
    /// The fraction of the limits' speeds a full deflection asks for (the
    /// battery's derating), in (0, 1].
    speed_scale: f64,
    /// A collision monitor's factor on every speed, 0-1.
    monitor_scale: f64,
    /// The largest linear speed forward and in reverse the chair can make
    /// here (the capability envelope at the measured slope), m/s.
    speed_cap_m_s: [f64; 2],
    /// The largest linear acceleration (either way) the chair keeps its
    /// axles loaded at, here, m/s².
    accel_cap_m_s2: f64,
}

impl ReferenceShaper {
    /// A shaper at rest.
    pub fn new(limits: ShaperLimits, wheel_radius_m: f64, track_width_m: f64) -> ReferenceShaper {
        ReferenceShaper {
            limits,
            wheel_radius_m,
            half_track_m: 0.5 * track_width_m,
            linear: Axis::default(),
            yaw: Axis::default(),
            tremor: None,
            speed_scale: 1.0,
            monitor_scale: 1.0,
            speed_cap_m_s: [f64::INFINITY; 2],
            accel_cap_m_s2: f64::INFINITY,
        }
    }

    /// Caps the linear acceleration (both ways, m/s², > 0; a NaN leaves it):
    /// the dynamic-stability limit at the measured slope.
    pub fn set_accel_cap(&mut self, accel_m_s2: f64) {
        if accel_m_s2 > 0.0 {
            self.accel_cap_m_s2 = accel_m_s2;
        }
    }

    /// The linear acceleration in use, m/s²: the limits' or the cap.
    pub fn linear_accel_m_s2(&self) -> f64 {
        self.limits.max_accel_m_s2.min(self.accel_cap_m_s2)
    }

    /// Caps the linear speed a deflection asks for, forward and in reverse
    /// (m/s, both ≥ 0; a NaN leaves a cap as it is): the capability
    /// envelope at the measured slope, so that the command stays off the
    /// battery's limit. Reached within the acceleration and jerk limits.
    pub fn set_speed_caps(&mut self, forward_m_s: f64, reverse_m_s: f64) {
        for (cap, v) in self.speed_cap_m_s.iter_mut().zip([forward_m_s, reverse_m_s]) {
            if !v.is_nan() {
                *cap = v.max(0.0);
            }
        }
    }

    /// The caps in use `[forward, reverse]`, m/s.
    pub fn speed_caps_m_s(&self) -> [f64; 2] {
        self.speed_cap_m_s
    }

    /// Scales the speeds a deflection asks for (linear and yaw) by
    /// `fraction`, clamped to [0.05, 1] (a NaN leaves it as it is): the
    /// battery monitor's derating. The shaped motion reaches a new scale
    /// within the acceleration and jerk limits, as any new demand.
    pub fn set_speed_scale(&mut self, fraction: f64) {
        if !fraction.is_nan() {
            self.speed_scale = fraction.clamp(0.05, 1.0);
        }
    }

    /// The speed scale in use.
    pub fn speed_scale(&self) -> f64 {
        self.speed_scale
    }

    /// A collision monitor's factor on every speed (linear and yaw, the
    /// stick's and an autonomy's), clamped to [0, 1] (a NaN is 0): unlike
    /// the battery's it may stop the chair. It multiplies the battery's.
    pub fn set_monitor_scale(&mut self, fraction: f64) {
        self.monitor_scale = if fraction.is_nan() { 0.0 } else { fraction.clamp(0.0, 1.0) };
    }

    /// The collision monitor's factor in use.
    pub fn monitor_scale(&self) -> f64 {
        self.monitor_scale
    }

    /// An autonomy's demand `(ν m/s, ψ̇ rad/s)` within every limit a
    /// deflection meets: multiplied by the collision monitor's scale (as
    /// Nav2's collision monitor slows a `cmd_vel`), then held within the
    /// profile's top speeds each way and yaw rate at the battery's scale
    /// (the battery's derating is a cap here: the stick's full deflection
    /// maps onto it, an autonomy's metres per second do not) and the
    /// envelope's caps. A non-finite axis is 0.
    pub fn limit_demand(&self, v_m_s: f64, yaw_rate_rad_s: f64) -> (f64, f64) {
        let lim = &self.limits;
        let clean = |v: f64| if v.is_finite() { v * self.monitor_scale } else { 0.0 };
        let scale = self.speed_scale * self.monitor_scale;
        let [fwd, rev] = self.speed_cap_m_s;
        let v = clean(v_m_s).clamp(-lim.max_reverse_m_s * scale, lim.max_forward_m_s * scale).clamp(-rev, fwd);
        let top = if v >= 0.0 { lim.max_forward_m_s } else { lim.max_reverse_m_s };
        let yaw_max = lim.yaw_rate_at(v / (top * scale).max(1e-9)) * scale;
        (v, clean(yaw_rate_rad_s).clamp(-yaw_max, yaw_max))
    }

    /// One step toward an autonomy's demand, limited as
    /// [`ReferenceShaper::limit_demand`] says (no tremor filter: the stick
    /// is not in it).
    #[inline]
    pub fn step_demand(&mut self, v_m_s: f64, yaw_rate_rad_s: f64, dt_s: f64) -> WheelReference {
        let (v, w) = self.limit_demand(v_m_s, yaw_rate_rad_s);
        self.step_toward(v, w, dt_s)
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
        let (x, y) = self.condition(joystick);
        self.speeds(x, y)
    }

    /// The joystick conditioned, before the tremor filter: each axis's gain,
    /// onto the unit disc, the dead zone, the response curve. A non-finite
    /// axis reads as centre.
    pub fn condition(&self, joystick: JoystickPosition) -> (f64, f64) {
        let lim = &self.limits;
        let clean = |v: f64| if v.is_finite() { v } else { 0.0 };
        let (mut x, mut y) = (clean(joystick.x) * lim.gain_x, clean(joystick.y) * lim.gain_y);
        let n = x.hypot(y);
        if n > 1.0 {
            x /= n;
            y /= n;
        }
        let shape = |v: f64| {
            if v.abs() <= lim.deadband {
                0.0
            } else {
                let u = (v.abs() - lim.deadband) / (1.0 - lim.deadband);
                v.signum() * ((1.0 - lim.curve_expo) * u + lim.curve_expo * u * u * u)
            }
        };
        (shape(x), shape(y))
    }

    /// `(ν, ψ̇)` for conditioned deflections.
    fn speeds(&self, x: f64, y: f64) -> (f64, f64) {
        let lim = &self.limits;
        let v = if y >= 0.0 { y * lim.max_forward_m_s } else { y * lim.max_reverse_m_s };
        let [fwd, rev] = self.speed_cap_m_s;
        let scale = self.speed_scale * self.monitor_scale;
        ((scale * v).clamp(-rev, fwd), -x * scale * lim.yaw_rate_at(y))
    }

    /// One step toward the joystick's demand, through the tremor filter
    /// when it is on.
    #[inline]
    pub fn step(&mut self, joystick: JoystickPosition, dt_s: f64) -> WheelReference {
        let (mut x, mut y) = self.condition(joystick);
        if self.limits.tremor_cutoff_hz > 0.0 && dt_s.is_finite() && dt_s > 0.0 {
            let f =
                self.tremor.get_or_insert_with(|| [TremorFilter::new(self.limits.tremor_cutoff_hz, self.limits.tremor_notch_hz, dt_s); 2]);
            x = f[0].step(x).clamp(-1.0, 1.0);
            y = f[1].step(y).clamp(-1.0, 1.0);
        }
        let (v, yaw) = self.speeds(x, y);
        self.move_toward(v, yaw, dt_s)
    }

    /// One step toward the demand `(v_m_s, yaw_rate_rad_s)` directly (the
    /// supervisor's controlled stop passes `(0, 0)`). The tremor filter
    /// starts again from the centre when the stick next drives.
    #[inline]
    pub fn step_toward(&mut self, v_m_s: f64, yaw_rate_rad_s: f64, dt_s: f64) -> WheelReference {
        self.tremor = None;
        self.move_toward(v_m_s, yaw_rate_rad_s, dt_s)
    }

    #[inline]
    fn move_toward(&mut self, v_m_s: f64, yaw_rate_rad_s: f64, dt_s: f64) -> WheelReference {
        self.move_toward_as(v_m_s, yaw_rate_rad_s, dt_s, false)
    }

    /// One step of a controlled stop (the supervisor's): toward rest at
    /// `emergency_decel_m_s2` (else the direction's deceleration).
    #[inline]
    pub fn step_stop(&mut self, dt_s: f64) -> WheelReference {
        self.tremor = None;
        self.move_toward_as(0.0, 0.0, dt_s, true)
    }

    /// The linear acceleration limit of this step toward `v_m_s`: slowing
    /// down (toward zero, or across it) takes the deceleration of the
    /// direction the chair moves in, speeding up the acceleration of the
    /// direction it goes; a controlled stop the emergency deceleration.
    /// Where the limit falls below the rate the axis has (let go while
    /// speeding up harder than it may slow down), the rate steps down to
    /// it: the one step in the shaped acceleration, always toward less.
    fn linear_limit_toward(&self, v_m_s: f64, stop: bool) -> f64 {
        let v = self.linear.value;
        let braking = v != 0.0 && (v_m_s * v <= 0.0 || v_m_s.abs() < v.abs());
        let forward = if braking { v > 0.0 } else { v_m_s > 0.0 || (v_m_s == 0.0 && v >= 0.0) };
        let a = if stop { self.limits.stop_decel_m_s2(v >= 0.0) } else { self.limits.linear_limit_m_s2(forward, braking) };
        a.min(self.accel_cap_m_s2)
    }

    #[inline]
    fn move_toward_as(&mut self, v_m_s: f64, yaw_rate_rad_s: f64, dt_s: f64, stop: bool) -> WheelReference {
        let al = self.linear_limit_toward(v_m_s, stop);
        let lim = &self.limits;
        if !lim.enabled {
            if v_m_s.is_finite() && yaw_rate_rad_s.is_finite() {
                self.linear = Axis { value: v_m_s, rate: 0.0 };
                self.yaw = Axis { value: yaw_rate_rad_s, rate: 0.0 };
            }
        } else if dt_s.is_finite() && dt_s > 0.0 && v_m_s.is_finite() && yaw_rate_rad_s.is_finite() {
            // Both axes time-optimal, then the quicker one stretched to end
            // with the other (time synchronisation, as Ruckig does for
            // several axes): a turn into a straight run would otherwise
            // ask one wheel for both axes' full rates at once, more than
            // the motors have near full speed on a ramp.
            let (jl, ay, jy) = (lim.max_jerk_m_s3, lim.max_yaw_accel_rad_s2, lim.max_yaw_jerk_rad_s3);
            let (pl, py) = (self.linear.plan(v_m_s, al, jl), self.yaw.plan(yaw_rate_rad_s, ay, jy));
            let t = pl.total_s().max(py.total_s());
            let ((pl, al), (py, ay)) = if pl.total_s() < t && pl.total_s() > 0.0 {
                (self.linear.plan_within(v_m_s, al, jl, t), (py, ay))
            } else if py.total_s() < t && py.total_s() > 0.0 {
                ((pl, al), self.yaw.plan_within(yaw_rate_rad_s, ay, jy, t))
            } else {
                ((pl, al), (py, ay))
            };
            self.linear.follow(&pl, v_m_s, al, dt_s);
            self.yaw.follow(&py, yaw_rate_rad_s, ay, dt_s);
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

    /// Whether both shaped axes have reached `(v_m_s, yaw_rate_rad_s)` with no rate.
    pub fn at_rest_at(&self, v_m_s: f64, yaw_rate_rad_s: f64) -> bool {
        self.linear.value == v_m_s && self.linear.rate == 0.0 && self.yaw.value == yaw_rate_rad_s && self.yaw.rate == 0.0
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
        self.tremor = None;
    }
}

/// The tremor filter of one joystick axis: `H(s) = (ωp²/ωz²)·(s² + ωz²) /
/// (s² + √2·ωp·s + ωp²)`, a second-order low-pass whose zero on the jω axis
/// passes nothing at `ωz`, discretised by the bilinear transform prewarped
/// at the zero (so it stays exactly there). Unit gain at rest; its zero
/// adds no phase below `ωz`, so at 1 Hz the delay is the low-pass's alone.
/// With the defaults offered for tremor (3 Hz, zero at 5.5 Hz; docs/driving.md)
/// it takes 24.6 dB off a 5 Hz tremor and delays a 1 Hz move by 77 ms
/// (measured in the tests). Pure: no clock, no allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TremorFilter {
    b: [f64; 3],
    a: [f64; 2],
    z: [f64; 2],
}

impl TremorFilter {
    /// The filter for pole frequency `cutoff_hz`, zero `notch_hz`, period `dt_s`.
    pub fn new(cutoff_hz: f64, notch_hz: f64, dt_s: f64) -> TremorFilter {
        let tau = std::f64::consts::TAU;
        let (wp, wz) = (tau * cutoff_hz, tau * notch_hz);
        let c = wz / (0.5 * wz * dt_s).tan();
        let k = wp * wp / (wz * wz);
        let q = std::f64::consts::FRAC_1_SQRT_2;
        let a0 = c * c + wp * c / q + wp * wp;
        TremorFilter {
            b: [k * (c * c + wz * wz) / a0, k * (2.0 * wz * wz - 2.0 * c * c) / a0, k * (c * c + wz * wz) / a0],
            a: [(2.0 * wp * wp - 2.0 * c * c) / a0, (c * c - wp * c / q + wp * wp) / a0],
            z: [0.0; 2],
        }
    }

    /// One sample in, one out (direct form II transposed). A non-finite
    /// input reads as centre.
    #[inline]
    pub fn step(&mut self, u: f64) -> f64 {
        let u = if u.is_finite() { u } else { 0.0 };
        let y = self.b[0] * u + self.z[0];
        self.z[0] = self.b[1] * u - self.a[0] * y + self.z[1];
        self.z[1] = self.b[2] * u - self.a[1] * y;
        y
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

    #[test]
    fn the_clinicians_accelerations_apply_each_way_and_the_emergency_one_to_stops() {
        let lim = ShaperLimits {
            forward_accel_m_s2: 0.6,
            forward_decel_m_s2: 0.4,
            reverse_accel_m_s2: 0.3,
            reverse_decel_m_s2: 0.25,
            emergency_decel_m_s2: 0.9,
            ..ShaperLimits::default()
        };
        assert!(lim.validate().is_ok());
        let (r, track) = (0.3, 0.6);
        let mut s = ReferenceShaper::new(lim, r, track);
        let dt = 1e-3;
        // The extreme linear rates of 4 s of steps, and the largest change
        // of rate between two steps (the jerk).
        let run = |s: &mut ReferenceShaper, step: &dyn Fn(&mut ReferenceShaper) -> WheelReference| {
            let (mut lo, mut hi, mut jerk) = (0.0f64, 0.0f64, 0.0f64);
            let mut last = 0.5 * r * s.reference().domega_rad_s2.iter().sum::<f64>();
            for _ in 0..4000 {
                let a = 0.5 * r * step(s).domega_rad_s2.iter().sum::<f64>();
                lo = lo.min(a);
                hi = hi.max(a);
                jerk = jerk.max((a - last).abs() / dt);
                last = a;
            }
            (lo, hi, jerk, s.body_velocity().0)
        };
        let stick = |y: f64| move |s: &mut ReferenceShaper| s.step(JoystickPosition { x: 0.0, y }, 1e-3);
        let near = |a: f64, b: f64| (a - b).abs() < 1e-9;
        let (_, hi, j, v) = run(&mut s, &stick(1.0));
        assert!(near(hi, 0.6) && near(v, 0.8) && j <= 2.0 + 1e-6, "forward up {hi} {v} {j}");
        let (lo, _, j, v) = run(&mut s, &stick(0.0));
        assert!(near(lo, -0.4) && near(v, 0.0) && j <= 2.0 + 1e-6, "forward down {lo} {j}");
        let (lo, _, _, v) = run(&mut s, &stick(-1.0));
        assert!(near(lo, -0.3) && near(v, -0.4), "reverse up {lo} {v}");
        let (_, hi, _, v) = run(&mut s, &stick(0.0));
        assert!(near(hi, 0.25) && near(v, 0.0), "reverse down {hi}");
        run(&mut s, &stick(1.0));
        let (lo, _, j, v) = run(&mut s, &|s: &mut ReferenceShaper| s.step_stop(1e-3));
        assert!(near(lo, -0.9) && near(v, 0.0) && j <= 2.0 + 1e-6, "controlled stop {lo} {j}");
        // Pulled from full forward to full reverse: forward's deceleration
        // down to zero, then reverse's acceleration.
        run(&mut s, &stick(1.0));
        let (lo, _, _, v) = run(&mut s, &stick(-1.0));
        assert!(near(lo, -0.4) && near(v, -0.4), "across zero {lo} {v}");
        // Zeros are max_accel_m_s2's; the stop's is the direction's.
        let d = ShaperLimits::default();
        assert_eq!((d.linear_limit_m_s2(true, true), d.stop_decel_m_s2(false)), (0.5, 0.5));
        assert_eq!(ShaperLimits { reverse_decel_m_s2: 0.2, ..d }.stop_decel_m_s2(false), 0.2);
        let bad = ShaperLimits { forward_decel_m_s2: -0.1, ..d };
        assert_eq!(bad.validate().unwrap_err().key, "forward_decel_m_s2");
    }

    #[test]
    fn the_turn_rate_falls_to_its_top_speed_value() {
        let lim = ShaperLimits { yaw_rate_at_top_speed_rad_s: 0.3, deadband: 0.0, ..ShaperLimits::default() };
        assert_eq!((lim.yaw_rate_at(0.0), lim.yaw_rate_at(1.0), lim.yaw_rate_at(f64::NAN)), (0.8, 0.3, 0.8));
        assert!((lim.yaw_rate_at(0.5) - 0.55).abs() < 1e-12);
        let s = ReferenceShaper::new(lim, 0.3, 0.6);
        // On the unit circle: 0.8 forward, 0.6 right.
        let (v, w) = s.demand(JoystickPosition { x: 0.6, y: 0.8 });
        assert!((v - 0.64).abs() < 1e-12 && (w + 0.6 * 0.4).abs() < 1e-12, "{v} {w}");
        assert_eq!(s.demand(JoystickPosition { x: 1.0, y: 0.0 }).1, -0.8, "at rest: the full turn rate");
        assert!((s.limit_demand(0.8, 2.0).1 - 0.3).abs() < 1e-12, "an autonomy at full speed");
        // 0, or above the rate at rest: no reduction.
        assert_eq!(ShaperLimits { yaw_rate_at_top_speed_rad_s: 2.0, ..lim }.yaw_rate_at(1.0), 0.8);
        assert_eq!(ShaperLimits::default().yaw_rate_at(1.0), 0.8);
    }

    #[test]
    fn an_autonomys_demand_meets_every_limit_the_sticks_does() {
        let mut s = ReferenceShaper::new(ShaperLimits::default(), 0.3, 0.6);
        assert_eq!(s.limit_demand(0.5, -0.3), (0.5, -0.3));
        assert_eq!(s.limit_demand(3.0, 4.0), (0.8, 0.8), "the profile's top speed and yaw rate");
        assert_eq!(s.limit_demand(-3.0, -4.0), (-0.4, -0.8));
        assert_eq!(s.limit_demand(f64::NAN, f64::INFINITY), (0.0, 0.0));
        s.set_monitor_scale(0.5);
        assert_eq!(s.limit_demand(0.6, 0.2), (0.3, 0.1), "the monitor slows it");
        assert_eq!(s.demand(JoystickPosition { x: 0.0, y: 1.0 }), (0.4, 0.0), "and the stick");
        s.set_monitor_scale(f64::NAN);
        assert_eq!(s.limit_demand(0.6, 0.2), (0.0, 0.0), "a NaN scale stops");
        s.set_monitor_scale(7.0);
        assert_eq!(s.monitor_scale(), 1.0, "never above 1");
        s.set_speed_scale(0.5);
        assert_eq!(s.limit_demand(0.3, 0.0), (0.3, 0.0), "the battery caps, it does not scale");
        assert_eq!(s.limit_demand(0.6, 0.0), (0.4, 0.0));
        s.set_speed_caps(0.1, 0.0);
        assert_eq!(s.limit_demand(0.3, 0.0), (0.1, 0.0), "the envelope's cap");
        assert_eq!(s.limit_demand(-0.3, 0.0), (0.0, 0.0));
    }

    #[test]
    fn speed_caps_bound_the_demand_each_way() {
        let mut s = ReferenceShaper::new(ShaperLimits::default(), 0.2, 0.4);
        s.set_speed_caps(0.3, 0.1);
        assert_eq!(s.demand(JoystickPosition { x: 0.0, y: 1.0 }), (0.3, 0.0));
        assert_eq!(s.demand(JoystickPosition { x: 0.0, y: -1.0 }), (-0.1, 0.0));
        // Below the cap the deflection is as it was; a NaN leaves it; 0
        // refuses the direction.
        let half = s.demand(JoystickPosition { x: 0.0, y: 0.2 }).0;
        assert!(half > 0.0 && half < 0.3);
        s.set_speed_caps(f64::NAN, 0.0);
        assert_eq!(s.speed_caps_m_s(), [0.3, 0.0]);
        assert_eq!(s.demand(JoystickPosition { x: 0.0, y: -1.0 }).0, 0.0);
        assert!(ShaperLimits::default().stopping_distance_m(0.0) > 0.0);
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
            assert!((s.rate - prev.rate).abs() <= j * dt + 1e-9, "jerk at {}: {} -> {}", s.value, prev.rate, s.rate);
            prev = *s;
        }
        let last = trace.last().unwrap();
        assert_eq!(last.value, 1.0);
        assert_eq!(last.rate, 0.0);
        // The minimum time a/j + v/a = 0.25 + 2 = 2.25 s, within one step.
        let t_done = (trace.iter().position(|s| s.value == 1.0).unwrap() + 1) as f64 * dt;
        assert!((2.25..=2.25 + dt + 1e-9).contains(&t_done), "{t_done}");
    }

    /// The plan's own closed forms: from rest, a/j + v/a when the rate
    /// limit is reached, 2·sqrt(v/j) when it is not.
    #[test]
    fn plans_from_rest_have_the_textbook_lengths() {
        let ax = Axis::default();
        assert!((ax.plan(0.8, 0.5, 2.0).total_s() - (0.25 + 1.6)).abs() < 1e-12);
        assert!((ax.plan(0.1, 0.5, 2.0).total_s() - 2.0 * (0.1f64 / 2.0).sqrt()).abs() < 1e-12);
        assert!((ax.plan(-0.4, 0.5, 2.0).total_s() - (0.25 + 0.8)).abs() < 1e-12);
        assert_eq!(ax.plan(0.0, 0.5, 2.0).total_s(), 0.0);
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

    /// Both axes together: a turn into a straight run ends when the slower
    /// axis's time-optimal profile ends (within one step and 1 %), and the
    /// quicker axis, stretched to end with it, asks the wheels for less.
    #[test]
    fn two_axes_end_together_in_the_slower_ones_optimal_time() {
        let lim = ShaperLimits {
            max_forward_m_s: 0.5,
            max_accel_m_s2: 0.4,
            max_yaw_rate_rad_s: 0.6,
            max_yaw_accel_rad_s2: 0.8,
            max_yaw_jerk_rad_s3: 4.0,
            ..ShaperLimits::default()
        };
        let dt = 1e-3;
        let mut s = ReferenceShaper::new(lim, 0.2, 0.4);
        let nw = JoystickPosition::named("NW").unwrap();
        for _ in 0..5000 {
            s.step(nw, dt);
        }
        let (v0, w0) = s.body_velocity();
        let (v1, w1) = s.demand(JoystickPosition::named("N").unwrap());
        let t_lin = Reference::new(v0, 0.0, v1, lim.max_accel_m_s2, lim.max_jerk_m_s3).duration_s();
        let t_yaw = Reference::new(w0, 0.0, w1, lim.max_yaw_accel_rad_s2, lim.max_yaw_jerk_rad_s3).duration_s();
        let optimal = t_lin.max(t_yaw);
        let (mut k, mut peak_wheel_acc, mut lin_done, mut yaw_done) = (0usize, 0.0f64, None, None);
        while !s.at_rest_at(v1, w1) {
            let r = s.step(JoystickPosition::named("N").unwrap(), dt);
            k += 1;
            peak_wheel_acc = peak_wheel_acc.max(r.domega_rad_s2[0].abs()).max(r.domega_rad_s2[1].abs());
            let (v, w) = s.body_velocity();
            if lin_done.is_none() && v == v1 {
                lin_done = Some(k);
            }
            if yaw_done.is_none() && w == w1 {
                yaw_done = Some(k);
            }
            assert!(k < 10_000);
        }
        let took = k as f64 * dt;
        let unsynced = (lim.max_accel_m_s2 + 0.2 * lim.max_yaw_accel_rad_s2) / 0.2;
        eprintln!(
            "NW → N: {took:.3} s (optimal {optimal:.3} s: linear {t_lin:.3}, yaw {t_yaw:.3}); axes ended at {lin_done:?}, {yaw_done:?} ms; peak wheel acceleration {peak_wheel_acc:.2} rad/s² (both axes at their limits: {unsynced:.2})"
        );
        assert!(took <= optimal * 1.01 + dt, "{took} against {optimal}");
        assert!(lin_done.unwrap().abs_diff(yaw_done.unwrap()) <= 2, "the axes end together");
        assert!(peak_wheel_acc < 0.85 * unsynced, "{peak_wheel_acc}");
    }

    /// The gain (dB) and delay (s) of the tremor filter at `f_hz`, measured:
    /// a sine through it at 1 kHz, fitted over whole periods after 5 s.
    fn tremor_response(cutoff_hz: f64, notch_hz: f64, f_hz: f64) -> (f64, f64) {
        let dt = 1e-3;
        let mut f = TremorFilter::new(cutoff_hz, notch_hz, dt);
        let w = std::f64::consts::TAU * f_hz;
        let settle = (5.0 / dt) as usize;
        let periods = (f_hz * 10.0).ceil().max(1.0);
        let n = (periods / f_hz / dt).round() as usize;
        let (mut ss, mut sc, mut cc, mut ys, mut yc) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for k in 0..settle + n {
            let t = k as f64 * dt;
            let y = f.step(0.5 * (w * t).sin());
            if k >= settle {
                let (sn, cs) = ((w * t).sin(), (w * t).cos());
                ss += sn * sn;
                sc += sn * cs;
                cc += cs * cs;
                ys += y * sn;
                yc += y * cs;
            }
        }
        // Least squares y = A sin + B cos.
        let det = ss * cc - sc * sc;
        let (a, b) = ((ys * cc - yc * sc) / det, (yc * ss - ys * sc) / det);
        let gain = a.hypot(b) / 0.5;
        let phase = b.atan2(a);
        (20.0 * gain.log10(), -phase / w)
    }

    /// Issue 15: the tremor filter takes at least 20 dB off a 5 Hz tremor
    /// and adds no more than 100 ms of delay below 1 Hz, both measured.
    #[test]
    fn tremor_filter_attenuates_5_hz_by_20_db_and_delays_slow_moves_under_100_ms() {
        let (fc, fz) = (3.0, 5.5);
        let (db5, _) = tremor_response(fc, fz, 5.0);
        eprintln!("tremor filter {fc} Hz / zero {fz} Hz: {db5:.1} dB at 5 Hz");
        assert!(db5 <= -20.0, "{db5} dB at 5 Hz");
        for f in [4.0, 6.0, 7.0, 8.0] {
            let (db, _) = tremor_response(fc, fz, f);
            eprintln!("  {db:.1} dB at {f} Hz");
            assert!(db <= -10.0, "{db} dB at {f} Hz");
        }
        for f in [0.1, 0.2, 0.5, 1.0] {
            let (db, delay) = tremor_response(fc, fz, f);
            eprintln!("  {db:+.2} dB, {:.1} ms delay at {f} Hz", delay * 1e3);
            assert!(delay <= 0.100 && delay > 0.0, "{delay} s at {f} Hz");
            assert!(db.abs() < 1.0, "{db} dB at {f} Hz");
        }
        // At rest it passes the stick unchanged.
        let mut flt = TremorFilter::new(fc, fz, 1e-3);
        let mut y = 0.0;
        for _ in 0..10_000 {
            y = flt.step(0.7);
        }
        assert!((y - 0.7).abs() < 1e-9, "{y}");
        assert!(flt.step(f64::NAN).is_finite());
    }

    #[test]
    fn gain_dead_zone_and_curve_condition_the_stick() {
        let lim = ShaperLimits { gain_x: 0.5, curve_expo: 1.0, deadband: 0.1, ..ShaperLimits::default() };
        let s = ReferenceShaper::new(lim, 0.2, 0.4);
        assert_eq!(s.condition(JoystickPosition { x: 0.08, y: -0.09 }), (0.0, 0.0), "inside the dead zone");
        let (x, y) = s.condition(JoystickPosition { x: 1.0, y: 0.55 });
        // x: gain 0.5 → 0.5 → (0.5 − 0.1)/0.9 = 0.444 → cubed.
        assert!((x - (0.4f64 / 0.9).powi(3)).abs() < 1e-12, "{x}");
        assert!((y - (0.45f64 / 0.9).powi(3)).abs() < 1e-12, "{y}");
        assert_eq!(s.condition(JoystickPosition { x: 0.0, y: 1.0 }), (0.0, 1.0), "full deflection stays full");
        let bad = ShaperLimits { curve_expo: 1.5, ..ShaperLimits::default() };
        assert_eq!(bad.validate().unwrap_err().key, "curve_expo");
        let bad = ShaperLimits { tremor_cutoff_hz: 3.0, tremor_notch_hz: 3.1, ..ShaperLimits::default() };
        assert_eq!(bad.validate().unwrap_err().key, "tremor_notch_hz");
        let bad = ShaperLimits { gain_y: 0.0, ..ShaperLimits::default() };
        assert_eq!(bad.validate().unwrap_err().key, "gain_y");
    }

    /// A 6 Hz tremor of ±0.3 on a 0.7 forward stick, with brisk limits
    /// (2 m/s², 50 m/s³: the jerk limit alone already smooths much of it):
    /// the filtered shaper's speed wobbles by under half the unfiltered's.
    #[test]
    fn a_tremor_on_a_drive_barely_moves_the_filtered_reference() {
        let wobble = |cutoff: f64| {
            let lim = ShaperLimits { tremor_cutoff_hz: cutoff, max_accel_m_s2: 2.0, max_jerk_m_s3: 50.0, ..ShaperLimits::default() };
            let mut s = ReferenceShaper::new(lim, 0.2, 0.4);
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            for k in 0..8000 {
                let t = k as f64 * 1e-3;
                let y = 0.7 + 0.3 * (std::f64::consts::TAU * 6.0 * t).sin();
                s.step(JoystickPosition { x: 0.0, y }, 1e-3);
                if t > 5.0 {
                    let v = s.body_velocity().0;
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
            hi - lo
        };
        let (raw, filtered) = (wobble(0.0), wobble(3.0));
        eprintln!("6 Hz tremor ±0.3: speed wobble {raw:.4} m/s unfiltered, {filtered:.4} m/s filtered");
        assert!(filtered < 0.5 * raw, "{filtered} against {raw}");
    }

    /// Ruckig's (rsruckig, the Rust port of the reference library)
    /// time-optimal velocity-control trajectory from `(v0, a0)` to
    /// `(target, 0)` under `a_max`, `j_max`: its duration and the velocity
    /// it has at time `t`.
    struct Reference(rsruckig::prelude::Trajectory<1>);

    impl Reference {
        fn new(v0: f64, a0: f64, target: f64, a_max: f64, j_max: f64) -> Reference {
            use rsruckig::prelude::*;
            let mut otg = Ruckig::<1, ThrowErrorHandler>::new(None, 0.001);
            let mut input = InputParameter::new(None);
            input.control_interface = ControlInterface::Velocity;
            input.current_velocity[0] = v0;
            input.current_acceleration[0] = a0;
            input.target_velocity[0] = target;
            input.target_acceleration[0] = 0.0;
            input.max_velocity[0] = 100.0;
            input.max_acceleration[0] = a_max;
            input.max_jerk[0] = j_max;
            let mut traj = Trajectory::new(None);
            let r = otg.calculate(&input, &mut traj).expect("ruckig calculates");
            assert!(matches!(r, RuckigResult::Working | RuckigResult::Finished), "ruckig: {r:?}");
            Reference(traj)
        }
        fn duration_s(&self) -> f64 {
            self.0.get_duration()
        }
        fn velocity(&self, t: f64) -> f64 {
            let mut v = rsruckig::prelude::DataArrayOrVec::<f64, 1>::new(None, 0.0);
            self.0.at_time(t, &mut None, &mut Some(&mut v), &mut None, &mut None, &mut None);
            v[0]
        }
    }

    /// Steps `ax` toward `target` until it lands; returns the time, s, and
    /// the largest gap to the reference's velocity on the way.
    fn reach(ax: &mut Axis, target: f64, a_max: f64, j_max: f64, dt: f64) -> (f64, f64) {
        let reference = Reference::new(ax.value, ax.rate, target, a_max, j_max);
        let mut gap = 0.0f64;
        for k in 1..200_000 {
            let prev = ax.rate;
            ax.track(target, a_max, j_max, dt);
            assert!((ax.rate - prev).abs() <= j_max * dt * (1.0 + 1e-9), "jerk over the limit");
            assert!(ax.rate.abs() <= a_max * (1.0 + 1e-12));
            let t = k as f64 * dt;
            gap = gap.max((ax.value - reference.velocity(t.min(reference.duration_s()))).abs());
            if ax.value == target && ax.rate == 0.0 {
                return (t, gap);
            }
        }
        panic!("never reached {target}");
    }

    /// Issue 15: every transition of the shaped speed within 1 % of the
    /// time-optimal jerk-limited profile under the same limits (Ruckig's):
    /// from rest, a new target mid-profile (higher, lower, one that must be
    /// passed), a reversal, a stop from full speed; both axes' limits.
    #[test]
    fn transitions_are_time_optimal_against_ruckig() {
        let dt = 1e-3;
        let lim = ShaperLimits::default();
        let lin = (lim.max_accel_m_s2, lim.max_jerk_m_s3);
        let yaw = (lim.max_yaw_accel_rad_s2, lim.max_yaw_jerk_rad_s3);
        // (axis limits, start target, when the target changes (s), new target)
        let cases: [((f64, f64), f64, f64, f64); 10] = [
            (lin, 0.8, 1e9, 0.8),  // full forward from rest
            (lin, 0.4, 1e9, 0.4),  // half
            (lin, 0.8, 0.3, 0.6),  // lower target while the rate still rises
            (lin, 0.8, 0.9, 0.3),  // lower target, one it must pass
            (lin, 0.3, 0.4, 0.8),  // higher target mid-profile
            (lin, 0.8, 0.5, -0.4), // reversal mid-profile
            (lin, 0.8, 2.5, -0.4), // reversal from full speed
            (lin, 0.8, 2.5, 0.0),  // stop from full speed
            (yaw, 0.8, 0.2, -0.8), // spin one way, then the other
            (yaw, 0.2, 1e9, 0.2),  // a small turn (the rate limit not reached)
        ];
        for ((a, j), first, switch_s, second) in cases {
            let mut ax = Axis::default();
            let mut t = 0.0;
            if switch_s < 1e8 {
                while t < switch_s - 1e-12 {
                    ax.track(first, a, j, dt);
                    t += dt;
                }
            }
            let target = if switch_s < 1e8 { second } else { first };
            let optimal = Reference::new(ax.value, ax.rate, target, a, j).duration_s();
            let (took, gap) = reach(&mut ax, target, a, j, dt);
            let over = (took - optimal) / optimal;
            eprintln!(
                "{first:5.2} → {second:5.2} at {switch_s:>5.1} s: reached in {took:.4} s, optimal {optimal:.4} s ({:+.3} %), {gap:.1e} off Ruckig's profile",
                over * 100.0
            );
            assert!(took <= optimal * 1.01 + dt, "{first} → {second} at {switch_s} s: {took:.4} s against the optimal {optimal:.4} s");
            assert!(gap < 1e-6, "{first} → {second}: {gap} off Ruckig's profile");
            assert!(over > -1e-9 - dt / optimal, "faster than optimal? {took} {optimal}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// From wherever a run of targets left the axis, the next target is
        /// reached within 1 % (and one step) of Ruckig's optimum, and the
        /// value never leaves the range of the targets given.
        #[test]
        fn any_transition_is_time_optimal(run in proptest::collection::vec((-0.4f64..0.8, 1usize..1500), 1..6), last in -0.4f64..0.8) {
            let (a, j, dt) = (0.5, 2.0, 1e-3);
            let mut ax = Axis::default();
            let (mut lo, mut hi) = (0.0f64, 0.0f64);
            for (target, n) in run {
                lo = lo.min(target);
                hi = hi.max(target);
                for _ in 0..n {
                    ax.track(target, a, j, dt);
                    prop_assert!(ax.value >= lo - 1e-9 && ax.value <= hi + 1e-9, "{} outside [{lo}, {hi}]", ax.value);
                }
            }
            let optimal = Reference::new(ax.value, ax.rate, last, a, j).duration_s();
            let (took, _) = reach(&mut ax, last, a, j, dt);
            prop_assert!(took <= optimal * 1.01 + dt, "{took} s against {optimal} s");
        }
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
