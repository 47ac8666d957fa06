//! The torque balances (a wheel on blocks, the chassis on the floor)
//! through one low-pass filter, and the correction for noise in the
//! regressors (SIMEX).

use super::*;

/// A second-order section `b(z⁻¹)/a(z⁻¹)`, direct form I.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Biquad {
    pub(crate) b: [f64; 3],
    pub(crate) a: [f64; 2],
    pub(crate) x: [f64; 2],
    pub(crate) y: [f64; 2],
}

impl Biquad {
    pub(crate) fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.b[1] * self.x[0] + self.b[2] * self.x[1] - self.a[0] * self.y[0] - self.a[1] * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        y
    }
}

/// `λ²/(s+λ)²` times `1`, `s`, `s²` (order 0, 1, 2), discretised by the
/// bilinear transform at period `t`: the three share their poles, so the
/// filtered torque balance holds as the continuous one does.
pub(crate) fn filter(order: usize, lambda: f64, t: f64) -> Biquad {
    let c = 2.0 / t;
    let (a, b) = (c + lambda, c - lambda);
    let a2 = a * a;
    let num: [f64; 3] = match order {
        0 => [1.0, 2.0, 1.0],
        1 => [c, 0.0, -c],
        _ => [c * c, -2.0 * c * c, c * c],
    };
    let l2 = lambda * lambda;
    Biquad { b: num.map(|n| n * l2 / a2), a: [-2.0 * a * b / a2, b * b / a2], x: [0.0; 2], y: [0.0; 2] }
}

/// The filter's corner on blocks, rad/s: a wheel alone, driven by voltage
/// steps, its response fast.
pub(crate) const BLOCKS_LAMBDA_RAD_S: f64 = 20.0;
/// The filter's corner on the floor, rad/s. Slower: the chassis' ramps and
/// manoeuvre change over seconds, and the encoder's quantisation reaches
/// the filtered acceleration as `λ²` (a 12-bit encoder's count at 1 kHz is
/// 0.15 rad/s² of it through λ = 20). Over the commissioning sweep's 76
/// chairs of 12-14 bits, λ = 20 left the mass up to 19 % off, λ = 10 1.2 %,
/// λ = 5 0.9 % (and no chair of 15 bits or more worse: 0.18 %); λ = 4 was
/// worse again (the yaw inertia 2.7 %: too little of the manoeuvre passes).
pub(crate) const FLOOR_LAMBDA_RAD_S: f64 = 5.0;
/// How long the filter's start-up is discarded, in units of `1/λ` (0.4 s at
/// λ = 20, 1.6 s at 5).
pub(crate) const WARMUP_PER_LAMBDA: f64 = 8.0;

/// The filtered signals of one record: per sample, per wheel,
/// `(G0 i, G1 θ, G2 θ, G0 sgn ω)`, and `G0 sin(pitch)`, with whether the
/// sample may be used (brakes open, continuous, past the warm-up).
pub(crate) struct Filtered {
    pub(crate) wheel: Vec<[[f64; 4]; 2]>,
    pub(crate) sin_pitch: Vec<f64>,
    pub(crate) usable: Vec<bool>,
}

/// Below this speed a wheel may stick (Coulomb friction holds it, and its
/// torque is whatever balances, not `τ sgn ω`): samples whose filter
/// memory saw either wheel this slow are not fitted, rad/s.
pub(crate) const MOVING_RAD_S: f64 = 0.05;
/// Half-width of the centred difference that gives the speed for the
/// friction's sign, samples (offline: the log's future is known): at
/// least this, and wide enough that one encoder count moves that speed by
/// a third of [`MOVING_RAD_S`] (`sign_half_width`).
pub(crate) const SIGN_HALF_WIDTH: usize = 5;

/// The half-width for an encoder of `quantum_rad` at period `t`: on a
/// 12-bit encoder at 1 kHz one count over ten periods is 0.15 rad/s, three
/// times the speed below which a wheel may stick, so a slow wheel read as
/// still or as moving by the count it happened to cross (46 periods there;
/// 5 from 15 bits up).
pub(crate) fn sign_half_width(quantum_rad: f64, t: f64) -> usize {
    let h = (3.0 * quantum_rad / (2.0 * t * MOVING_RAD_S)).ceil();
    if h.is_finite() { (h as usize).clamp(SIGN_HALF_WIDTH, 200) } else { SIGN_HALF_WIDTH }
}

/// The armature equations the mechanical fits take as known, per motor:
/// `(Ra, La, k, current offset)`.
pub(crate) type Armatures = [(f64, f64, f64, f64); 2];

pub(crate) fn armatures(el: &[Electrical]) -> Armatures {
    [0, 1].map(|w| (el[w].ra_ohm.value, el[w].la_h.value, el[w].k_nm_per_a.value, el[w].current_offset_a.value))
}

/// The mean current over period `n` (ending at sample `n`) from the
/// armature equation integrated over it, `(u T − k Δθ − La Δi) / (Ra T)`:
/// exact for the held voltage, where the samples alias the armature's
/// transient (its time constant can be under a period: a torque impulse
/// error of up to 0.4 % of each voltage step's, measured); the measured
/// current where the bridge was off (its voltage unknown).
pub(crate) fn mean_current(s: &[Sample], n: usize, w: usize, arm: (f64, f64, f64, f64), t: f64) -> f64 {
    let (ra, la, k, off) = arm;
    if n == 0 || !s[n].continuous || !s[n].enabled {
        return s[n].current_a[w] - off;
    }
    (s[n].voltage_v[w] * t - k * (s[n].theta_rad[w] - s[n - 1].theta_rad[w]) - la * (s[n].current_a[w] - s[n - 1].current_a[w])) / (ra * t)
}

/// The record through the filter of corner `lam` (rad/s).
pub(crate) fn filtered(rec: &Record, arm: Armatures, eps_rad_s: f64, lam: f64) -> Filtered {
    let t = rec.period_s;
    let new = || [[filter(0, lam, t), filter(1, lam, t), filter(2, lam, t), filter(0, lam, t)]; 2];
    let mut f = new();
    let mut fp = filter(0, lam, t);
    let mut good_s = 0.0f64;
    let mut out = Filtered { wheel: Vec::with_capacity(rec.samples.len()), sin_pitch: Vec::new(), usable: Vec::new() };
    let s = &rec.samples;
    let h = sign_half_width(rec.quantum_rad, t);
    let mut run_start = 0;
    for n in 0..s.len() {
        if !s[n].continuous {
            f = new();
            fp = filter(0, lam, t);
            good_s = 0.0;
            run_start = n;
        }
        // The centred speed, within this run.
        let run_end = (n..s.len()).take(h + 1).take_while(|&m| m == n || s[m].continuous).last().unwrap_or(n);
        let (a, b) = (n.saturating_sub(h).max(run_start), run_end);
        let omega_c = |w: usize| if b > a { (s[b].theta_rad[w] - s[a].theta_rad[w]) / ((b - a) as f64 * t) } else { 0.0 };
        let omega = [omega_c(0), omega_c(1)];
        let moving = omega.iter().all(|w| w.abs() > MOVING_RAD_S);
        good_s = if s[n].enabled && s[n].release_brake && moving { good_s + t } else { 0.0 };
        let mut row = [[0.0; 4]; 2];
        for w in 0..2 {
            // θ relative to the log's first sample (the filters start at rest).
            row[w] = [
                // The current at sample n: the mean over the two periods about it.
                f[w][0].step(if n + 1 < s.len() && s[n + 1].continuous {
                    0.5 * (mean_current(s, n, w, arm[w], t) + mean_current(s, n + 1, w, arm[w], t))
                } else {
                    s[n].current_a[w] - arm[w].3
                }),
                f[w][1].step(s[n].theta_rad[w] - s[0].theta_rad[w]),
                f[w][2].step(s[n].theta_rad[w] - s[0].theta_rad[w]),
                f[w][3].step(epw_model::friction_sign(omega[w], eps_rad_s)),
            ];
        }
        out.sin_pitch.push(fp.step(s[n].pitch_rad.sin()));
        out.wheel.push(row);
        out.usable.push(good_s > WARMUP_PER_LAMBDA / lam);
    }
    out
}

/// One wheel on blocks.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Wheel {
    /// `J + I_w`, the inertia a motor turns on blocks, kg·m².
    pub inertia_kg_m2: Estimate,
    /// `B + μv`, N·m·s/rad.
    pub viscous_nm_s_per_rad: Estimate,
    /// A Coulomb torque in the gearbox, N·m (the model has none: expect 0).
    pub coulomb_nm: Estimate,
    /// The fit's RMS error, N·m.
    pub residual_rms_nm: f64,
    /// The fraction of the torque's variance explained.
    pub r2: f64,
}

pub(crate) fn blocks_fit(fl: &Filtered, w: usize, k: f64) -> Option<Fit> {
    let rows = (0..fl.wheel.len()).filter(|&n| fl.usable[n]).map(|n| {
        let [gi, g1, g2, gs] = fl.wheel[n][w];
        (vec![g2, g1, gs], k * gi)
    });
    least_squares(3, rows)
}

/// The chassis on the floor.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Chassis {
    /// Total mass `m`, kg.
    pub mass_kg: Estimate,
    /// Yaw inertia `I` about P0, kg·m².
    pub yaw_inertia_kg_m2: Estimate,
    /// Coulomb rolling torque per wheel `τc = r/2 μc m g`, N·m.
    pub coulomb_nm: Estimate,
    /// `μc`.
    pub mu_coulomb: Estimate,
    /// The fit's RMS error, N·m.
    pub residual_rms_nm: f64,
    /// The fraction of the torque's variance explained.
    pub r2: f64,
}

/// Known quantities the floor fit takes from the blocks fits.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FloorKnown {
    pub(crate) k: f64,
    pub(crate) inertia: f64,
    pub(crate) viscous: f64,
    pub(crate) arm: Armatures,
}

pub(crate) fn floor_fit(rec: &Record, p: &Params, kn: FloorKnown) -> Option<Fit> {
    let fl = filtered(rec, kn.arm, p.coulomb_eps_rad_s, FLOOR_LAMBDA_RAD_S);
    let r = p.wheel_radius_m;
    let r2_4 = r * r / 4.0;
    let d2 = p.half_track_m().powi(2);
    let g = p.gravity_m_s2;
    let rows = (0..fl.wheel.len()).filter(|&n| fl.usable[n]).flat_map(move |n| {
        let [wr, wl] = fl.wheel[n];
        let sp = fl.sin_pitch[n];
        let y = |x: [f64; 4]| kn.k * x[0] - kn.inertia * x[2] - kn.viscous * x[1];
        let lin = r2_4 * (wr[2] + wl[2]) + 0.5 * r * g * sp;
        [(vec![lin, r2_4 * (wr[2] - wl[2]) / d2, wr[3]], y(wr)), (vec![lin, r2_4 * (wl[2] - wr[2]) / d2, wl[3]], y(wl))]
    });
    least_squares(3, rows)
}

/// The measurement noise the fits' regressors carry: the encoder's
/// quantum (rad) and the current's noise (A, from the armature fit's
/// residual: `e[n] − a e[n−1]` has `√(1+a²)` times the noise).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Noise {
    pub(crate) quantum_rad: f64,
    pub(crate) current_a: [f64; 2],
}

/// A copy of `rec` with as much noise again: each angle dithered by a
/// uniform quantum, each current by its noise. Fitting it shows how the
/// noise moves a fit (errors in variables: a filtered regressor carries
/// the encoder's quantisation and the regression shrinks towards zero);
/// SIMEX (Cook and Stefanski 1994) extrapolates from the two back to no
/// noise.
pub(crate) fn with_noise_again(rec: &Record, noise: Noise, seed: u64) -> Record {
    let mut rng = epw_plant::rng::SplitMix64::new(seed);
    let mut r = rec.clone();
    for s in &mut r.samples {
        for w in 0..2 {
            s.theta_rad[w] += noise.quantum_rad * (rng.uniform() - 0.5);
            s.current_a[w] += noise.current_a[w] * rng.gaussian();
        }
    }
    r
}

/// Draws of the noise SIMEX averages over.
pub(crate) const SIMEX_DRAWS: u64 = 4;

/// A fit corrected for its regressors' noise by SIMEX: `2 θ − mean θ*`
/// over copies with the noise doubled; the correction's own spread goes
/// into the covariance, and so does half the correction (how far the
/// extrapolation is trusted).
pub(crate) fn simex(rec: &Record, noise: Noise, fit: impl Fn(&Record) -> Option<Fit>) -> Option<Fit> {
    let base = fit(rec)?;
    let p = base.theta.len();
    let draws: Vec<DVector<f64>> =
        (0..SIMEX_DRAWS).filter_map(|k| fit(&with_noise_again(rec, noise, 0x5EED + k)).map(|f| f.theta)).collect();
    if draws.is_empty() {
        return Some(base);
    }
    let n = draws.len() as f64;
    let mean = draws.iter().fold(DVector::zeros(p), |a, d| a + d) / n;
    let mut out = base.clone();
    out.theta = &base.theta * 2.0 - &mean;
    for i in 0..p {
        let spread = draws.iter().map(|d| (d[i] - mean[i]).powi(2)).sum::<f64>() / (n - 1.0).max(1.0) / n;
        out.cov[(i, i)] += spread + (0.5 * (base.theta[i] - mean[i])).powi(2);
    }
    Some(out)
}
