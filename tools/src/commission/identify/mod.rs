//! `epw identify`: a chair's parameters from its commissioning logs, by
//! least squares (nalgebra), each with a 99 % confidence interval
//! (docs/commissioning.md has the method and its proof on an emulated
//! chair that is not Table 1).
//!
//! - **Electrical** (each motor, from its on-blocks log): the armature
//!   equation `La di/dt = u − Ra i − k ω` discretised exactly for a voltage
//!   held over each period, `i[n] = a i[n−1] + β u[n] + γ ω̄[n] + c` with
//!   `ω̄[n]` the wheel's mean speed over the period (the encoder's over
//!   the period, or on an encoder coarser than 15 bits its mean over 17
//!   periods with the bends the current makes put back:
//!   `electrical::smooth_speed`); then
//!   `Ra = (1−a)/β`, `k = −γ/β`, `La = −Ra T / ln a`, and the current
//!   sensor's offset `c/(1−a)`. The command-to-bridge delay is found, in
//!   whole periods (0–3), as the one whose voltage best explains the
//!   current with a smooth speed, per log (`electrical::command_delay`).
//! - **Mechanical** (each wheel on blocks, then the chassis on the floor):
//!   the torque balance through one low-pass filter `λ²/(s+λ)²` applied to
//!   every signal (so no signal is differentiated raw):
//!   on blocks `k i = (J+I_w) ω̇ + (B+μv) ω + τ₀ sgn ω`; on the floor the
//!   two wheels' Eq. 17–18 with the chassis' `m` and `I` and the Coulomb
//!   rolling torque `τc = r/2 μc m g`, gravity from the inclinometer.
//!
//! What the data cannot separate is reported as such: `J` and `I_w` (only
//! their sum moves a wheel), `B` and `μv` (only their sum brakes it).

mod electrical;
mod fit;
mod log;
mod mechanical;
mod report;

pub use electrical::Electrical;
pub use fit::Estimate;
pub use log::{Record, Sample, read_log};
pub use mechanical::{Chassis, Wheel};
pub use report::{params_toml, plots};

use super::Stage;
use anyhow::{Context, Result, bail};
use can_proto::defs;
use can_proto::{Message, MotorFeedback, VoltageCommand};
use electrical::*;
use epw_model::Params;
use fit::*;
use mechanical::*;
use nalgebra::{DMatrix, DVector};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The confidence level of every interval, and its normal quantile.
pub const CONFIDENCE: f64 = 0.99;
const Z: f64 = 2.5758;

/// Everything identified.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Identified {
    /// Each motor's armature equation `[R, L]`.
    pub electrical: Vec<Electrical>,
    /// The two motors combined.
    pub ra_ohm: Estimate,
    /// The two motors combined.
    pub la_h: Estimate,
    /// The two motors combined.
    pub k_nm_per_a: Estimate,
    /// Each wheel on blocks `[R, L]`.
    pub wheels: Vec<Wheel>,
    /// Combined `J + I_w`.
    pub inertia_kg_m2: Estimate,
    /// Combined `B + μv`.
    pub viscous_nm_s_per_rad: Estimate,
    /// The chassis, when a floor log was given.
    pub chassis: Option<Chassis>,
    /// The parameters to use: the base's, with what was identified.
    #[serde(skip)]
    pub params: Params,
    /// The logs.
    pub logs: Vec<String>,
}

/// Two motors' estimates as one: their mean, its interval wide enough to
/// cover both the statistics and the difference between them.
fn combine(a: Estimate, b: Estimate) -> Estimate {
    let mean = 0.5 * (a.value + b.value);
    let stat = 0.5 * (a.sigma().powi(2) + b.sigma().powi(2)).sqrt();
    Estimate { value: mean, half_width: (Z * stat).max(0.5 * (a.value - b.value).abs() + Z * stat.min(a.sigma().min(b.sigma()))) }
}

/// Identifies from the logs: at least one on blocks; the chassis too when
/// a floor log is given. `base` supplies what is not identified (the
/// wheels' geometry, the CLF's design constant, the battery).
pub fn identify(blocks: &[Record], floor: &[Record], base: &Params, counts_per_rev: u32) -> Result<Identified> {
    let Some(b) = blocks.first() else { bail!("identify needs an on-blocks log (epw commission --stage blocks)") };
    if blocks.len() > 1 || floor.len() > 1 {
        bail!("one log per stage (the first of each is fitted; join repeated runs into one file with cat)");
    }
    // Each log's own command delay, one for both motors.
    let d = command_delay(b).context("too few periods with the bridges on to fit the armature equation")?;
    let el: Vec<Electrical> = (0..2).map(|w| electrical(b, w, d)).collect::<Result<_>>()?;
    let b = &b.with_command_delay(d);
    let floor_rec = floor.first().map(|f| f.with_command_delay(command_delay(f).unwrap_or(0)));
    let floor_rec = floor_rec.as_ref();
    let ra = combine(el[0].ra_ohm, el[1].ra_ohm);
    let la = combine(el[0].la_h, el[1].la_h);
    let k = combine(el[0].k_nm_per_a, el[1].k_nm_per_a);
    let arm = armatures(&el);
    let noise = Noise {
        quantum_rad: std::f64::consts::TAU / counts_per_rev as f64,
        current_a: [0, 1].map(|w| el[w].residual_rms_a / (1.0 + el[w].a.powi(2)).sqrt()),
    };
    let wheels: Vec<Wheel> = (0..2).map(|w| wheel_on_blocks(b, &el, arm, noise, base, w)).collect::<Result<_>>()?;
    let inertia = combine(wheels[0].inertia_kg_m2, wheels[1].inertia_kg_m2);
    let viscous = combine(wheels[0].viscous_nm_s_per_rad, wheels[1].viscous_nm_s_per_rad);
    let mut params = drive_params(base, ra, la, k, inertia, viscous);
    let chassis = match floor_rec {
        None => None,
        Some(f) => {
            let kn = FloorKnown { k: k.value, inertia: inertia.value, viscous: viscous.value, arm };
            let c = chassis_on_floor(f, base, kn, (k, inertia, viscous), noise)?;
            params.mass_kg = c.mass_kg.value;
            params.yaw_inertia_kg_m2 = c.yaw_inertia_kg_m2.value;
            params.mu_coulomb = c.mu_coulomb.value.max(0.0);
            Some(c)
        }
    };
    params.validate().map_err(|e| anyhow::anyhow!("the identified parameters are not valid: {e}"))?;
    let logs = blocks.iter().chain(floor).map(|r| r.path.display().to_string()).collect();
    Ok(Identified {
        electrical: el,
        ra_ohm: ra,
        la_h: la,
        k_nm_per_a: k,
        wheels,
        inertia_kg_m2: inertia,
        viscous_nm_s_per_rad: viscous,
        chassis,
        params,
        logs,
    })
}

/// Wheel `w` on blocks: its inertia, viscous and Coulomb torques, the
/// interval widened by what the fit takes as known (this motor's Ra, La, k
/// and current offset), each moved by its sigma and added in quadrature.
fn wheel_on_blocks(b: &Record, el: &[Electrical], arm: Armatures, noise: Noise, base: &Params, w: usize) -> Result<Wheel> {
    let fl = filtered(b, arm, base.coulomb_eps_rad_s, BLOCKS_LAMBDA_RAD_S);
    let kw = el[w].k_nm_per_a;
    let fit = simex(b, noise, |r| blocks_fit(&filtered(r, arm, base.coulomb_eps_rad_s, BLOCKS_LAMBDA_RAD_S), w, kw.value))
        .with_context(|| format!("wheel {}: too few periods on blocks with the brakes open", ["R", "L"][w]))?;
    let mut extra = [0.0f64; 3];
    let e = &el[w];
    for (j, d) in [e.ra_ohm.sigma(), e.la_h.sigma(), e.k_nm_per_a.sigma(), e.current_offset_a.sigma()].into_iter().enumerate() {
        let mut a2 = arm;
        let x = &mut a2[w];
        match j {
            0 => x.0 += d,
            1 => x.1 += d,
            2 => x.2 += d,
            _ => x.3 += d,
        }
        let fl2 = filtered(b, a2, base.coulomb_eps_rad_s, BLOCKS_LAMBDA_RAD_S);
        if let (Some(g), Some(g0)) = (blocks_fit(&fl2, w, a2[w].2), blocks_fit(&fl, w, kw.value)) {
            for i in 0..3 {
                extra[i] += (g.theta[i] - g0.theta[i]).powi(2);
            }
        }
    }
    let est = |i: usize| Estimate::new(fit.theta[i], (fit.cov[(i, i)] + extra[i]).sqrt());
    Ok(Wheel { inertia_kg_m2: est(0), viscous_nm_s_per_rad: est(1), coulomb_nm: est(2), residual_rms_nm: fit.rms, r2: fit.r2 })
}

/// The base's parameters with the drive's identified: Ra, La, k, and J and
/// B. Only J + I_w and B + μv are seen: the base's I_w and μv are kept and
/// J and B take the rest (docs/commissioning.md).
fn drive_params(base: &Params, ra: Estimate, la: Estimate, k: Estimate, inertia: Estimate, viscous: Estimate) -> Params {
    let mut params = *base;
    params.ra_ohm = ra.value;
    params.la_h = la.value;
    params.k_nm_per_a = k.value;
    if inertia.value > base.wheel_inertia_kg_m2 {
        params.j_kg_m2 = inertia.value - base.wheel_inertia_kg_m2;
    } else {
        params.j_kg_m2 = inertia.value;
        params.wheel_inertia_kg_m2 = 0.0;
    }
    if viscous.value >= base.mu_viscous_nm_s_per_rad {
        params.b_nm_s_per_rad = viscous.value - base.mu_viscous_nm_s_per_rad;
    } else {
        params.b_nm_s_per_rad = viscous.value.max(0.0);
        params.mu_viscous_nm_s_per_rad = 0.0;
    }
    params
}

/// The chassis on the floor: its mass, yaw inertia and rolling friction,
/// the interval widened by what the floor fit takes as known (k, J + I_w,
/// B + μv: `known`), each moved by its sigma.
fn chassis_on_floor(f: &Record, base: &Params, kn: FloorKnown, known: (Estimate, Estimate, Estimate), noise: Noise) -> Result<Chassis> {
    let (k, inertia, viscous) = known;
    let fit = simex(f, noise, |r| floor_fit(r, base, kn)).context("too few periods on the floor with the brakes open")?;
    let plain = floor_fit(f, base, kn).context("too few periods on the floor with the brakes open")?;
    let mut extra = [0.0f64; 3];
    for kn2 in [
        FloorKnown { k: k.value + k.sigma(), ..kn },
        FloorKnown { inertia: inertia.value + inertia.sigma(), ..kn },
        FloorKnown { viscous: viscous.value + viscous.sigma(), ..kn },
    ] {
        if let Some(g) = floor_fit(f, base, kn2) {
            for j in 0..3 {
                extra[j] += (g.theta[j] - plain.theta[j]).powi(2);
            }
        }
    }
    let est = |i: usize| Estimate::new(fit.theta[i], (fit.cov[(i, i)] + extra[i]).sqrt());
    let m = est(0);
    let i_yaw = est(1);
    let tc = est(2);
    let denom = 0.5 * base.wheel_radius_m * m.value * base.gravity_m_s2;
    let mu = Estimate {
        value: tc.value / denom,
        half_width: (tc.value / denom).abs() * ((tc.sigma() / tc.value).powi(2) + (m.sigma() / m.value).powi(2)).sqrt() * Z,
    };
    Ok(Chassis { mass_kg: m, yaw_inertia_kg_m2: i_yaw, coulomb_nm: tc, mu_coulomb: mu, residual_rms_nm: fit.rms, r2: fit.r2 })
}
