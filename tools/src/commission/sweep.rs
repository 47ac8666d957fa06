//! Commissioning as a sweep (issue 24, "Knowing the chair"): random chairs
//! unlike Table 1, each put through the test program on blocks and on the
//! floor in the lockstep simulator and identified as `epw identify` does,
//! each ending in a `[params]` file; per key, the identified value's error
//! against the world's truth (median and worst) and how often its 99 %
//! interval holds the truth.
//!
//! Why a sweep: one emulated chair (chair-b) was identified within 0.1 %;
//! a chair unlike it (other directions of error, a coarser encoder,
//! noisier currents, a battery with internal resistance) was 1–3 % off,
//! and 4 of its 6 intervals of "99 %" missed the truth. An interval is a
//! claim about many chairs, so it is checked over many.
//!
//! Each chair `i` is drawn from (the sweep's seed, `i`) alone, as a sweep's
//! case is: every identified Table 1 key uniform in ±`spread` of Table 1,
//! the encoder 12–19 bits per wheel revolution, current noise to 0.1 A RMS
//! and offset to ±0.1 A, the battery's internal resistance 0–0.3 Ω and its
//! charge 30–100 %, the feedback's jitter to 1 ms.

use super::identify::{self, Estimate, Identified};
use super::{Limits, Phase, Stage};
use crate::sim::Scenario;
use crate::sim::lockstep::DaemonSetup;
use anyhow::{Context, Result, bail};
use epw_control::ControllerKind;
use epw_model::Params;
use epw_plant::rng::SplitMix64;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The identified keys, in the report's order.
pub const KEYS: [&str; 8] = ["ra_ohm", "la_h", "k_nm_per_a", "J + I_w", "B + μv", "mass_kg", "yaw_inertia_kg_m2", "mu_coulomb"];

/// One drawn chair: its world and its sensors.
#[derive(Debug, Clone)]
pub struct Chair {
    /// Its index in the sweep.
    pub index: u64,
    /// The world's parameters (the truth).
    pub world: Params,
    /// Encoder counts per wheel revolution.
    pub counts_per_rev: u32,
    /// The scenario the emulator runs.
    pub scenario_toml: String,
}

/// What one chair's commissioning gave.
#[derive(Debug, Clone)]
pub struct ChairResult {
    /// The chair.
    pub chair: Chair,
    /// Per key (`KEYS`' order): the identified value and interval, and the truth.
    pub keys: Vec<(Estimate, f64)>,
    /// Where its `[params]` file was written.
    pub params_path: PathBuf,
}

/// What the sweep draws from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Space {
    /// How far each identified key is drawn from Table 1 (0.4: ±40 %).
    pub spread: f64,
    /// The feedback's jitter is drawn up to this, ms.
    pub max_jitter_ms: f64,
}

impl Space {
    /// Checks the space and a chair count; says what is wrong.
    pub fn check(&self, chairs: u64) -> Result<()> {
        let spread_ok = self.spread.is_finite() && self.spread > 0.0 && self.spread < 1.0;
        if chairs == 0 || !spread_ok || !(self.max_jitter_ms.is_finite() && self.max_jitter_ms >= 0.0) {
            bail!(
                "chairs must be at least 1, the spread in (0, 1) and the jitter at least 0 ms (got {chairs}, {}, {} ms)",
                self.spread,
                self.max_jitter_ms
            );
        }
        Ok(())
    }
}

impl Default for Space {
    fn default() -> Self {
        Space { spread: 0.4, max_jitter_ms: 1.0 }
    }
}

/// Draws chair `i` of the sweep seeded `seed` from `space`.
pub fn draw(seed: u64, i: u64, space: Space) -> Chair {
    let spread = space.spread;
    let mut rng = SplitMix64::new(crate::sim::sweep::case_seed(seed, i));
    let mut f = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
    let t = Params::TABLE_1;
    let mut w = t;
    let factors: Vec<f64> = (0..9).map(|_| f(1.0 - spread, 1.0 + spread)).collect();
    w.ra_ohm = t.ra_ohm * factors[0];
    w.la_h = t.la_h * factors[1];
    w.k_nm_per_a = t.k_nm_per_a * factors[2];
    w.j_kg_m2 = t.j_kg_m2 * factors[3];
    w.b_nm_s_per_rad = t.b_nm_s_per_rad * factors[4];
    w.mu_viscous_nm_s_per_rad = t.mu_viscous_nm_s_per_rad * factors[5];
    w.mass_kg = t.mass_kg * factors[6];
    w.yaw_inertia_kg_m2 = t.yaw_inertia_kg_m2 * factors[7];
    w.mu_coulomb = t.mu_coulomb * factors[8];
    let bits = f(12.0, 20.0).floor().min(19.0) as u32;
    let counts_per_rev = 1u32 << bits;
    let noise_a = f(0.0, 0.1);
    let offset_a = f(-0.1, 0.1);
    let r_batt = f(0.0, 0.3);
    let soc = f(0.3, 1.0);
    let jitter_ms = f(0.0, 1.0) * space.max_jitter_ms;
    let plant_seed = rng.next_u64() >> 1;
    let scenario_toml = format!(
        "name = \"commission-chair-{i}\"\ndescription = \"a random chair for the commissioning sweep\"\nduration_s = 60.0\n\
         control_rate_hz = 1000.0\nsubsteps = 10\n[ground]\nslope_deg = 0.0\n[plant]\n\
         ra_ohm = {}\nla_h = {}\nk_nm_per_a = {}\nj_kg_m2 = {}\nb_nm_s_per_rad = {}\nmu_viscous_nm_s_per_rad = {}\n\
         mass_kg = {}\nyaw_inertia_kg_m2 = {}\nmu_coulomb = {}\ncounts_per_rev = {counts_per_rev}\n\
         current_noise_a = {noise_a}\ncurrent_offset_a = {offset_a}\nbattery_internal_resistance_ohm = {r_batt}\n\
         battery_state_of_charge = {soc}\nfeedback_jitter_ms = {jitter_ms}\nseed = {plant_seed}\n",
        w.ra_ohm,
        w.la_h,
        w.k_nm_per_a,
        w.j_kg_m2,
        w.b_nm_s_per_rad,
        w.mu_viscous_nm_s_per_rad,
        w.mass_kg,
        w.yaw_inertia_kg_m2,
        w.mu_coulomb
    );
    Chair { index: i, world: w, counts_per_rev, scenario_toml }
}

/// Commissions one chair: both stages' logs, identified, its `[params]`
/// file, all in `dir`.
pub fn run_chair(chair: Chair, dir: &Path) -> Result<ChairResult> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // The chair as a scenario: `epw commission --simulate` runs it again.
    let sc = dir.join("chair.toml");
    std::fs::write(&sc, &chair.scenario_toml).with_context(|| format!("cannot write {}", sc.display()))?;
    let base = Scenario::parse(&chair.scenario_toml).map_err(|e| anyhow::anyhow!("chair {}: {e}", chair.index))?;
    let mut records = Vec::new();
    for stage in [Stage::Blocks, Stage::Floor] {
        let mut s = base.clone();
        s.plant.on_blocks = Some(stage == Stage::Blocks);
        let mut setup = DaemonSetup::for_scenario(&s, ControllerKind::ClfObserver);
        setup.cycle.counts_per_rev = chair.counts_per_rev;
        let (log, phase) = super::run_lockstep(&s, setup, epw_plant::PlantConfig::default(), stage, Limits::for_stage(stage))
            .map_err(|e| anyhow::anyhow!("chair {} {}: {e}", chair.index, stage.name()))?;
        if phase != Phase::Done {
            bail!("chair {}: the {} stage ended {phase:?}", chair.index, stage.name());
        }
        let p = dir.join(format!("{}.log", stage.name()));
        std::fs::write(&p, log).with_context(|| format!("cannot write {}", p.display()))?;
        records.push(identify::read_log(&p, stage, chair.counts_per_rev)?);
    }
    let id = identify::identify(&records[..1], &records[1..], &Params::TABLE_1, chair.counts_per_rev)
        .with_context(|| format!("chair {}: identify", chair.index))?;
    let params_path = dir.join("params.toml");
    std::fs::write(&params_path, identify::params_toml(&id)).with_context(|| format!("cannot write {}", params_path.display()))?;
    let keys = key_rows(&id, &chair.world).with_context(|| format!("chair {}", chair.index))?;
    Ok(ChairResult { chair, keys, params_path })
}

/// Each key's estimate and truth, in `KEYS`' order.
fn key_rows(id: &Identified, t: &Params) -> Result<Vec<(Estimate, f64)>> {
    let c = id.chassis.as_ref().context("the floor log gave no chassis")?;
    Ok(vec![
        (id.ra_ohm, t.ra_ohm),
        (id.la_h, t.la_h),
        (id.k_nm_per_a, t.k_nm_per_a),
        (id.inertia_kg_m2, t.j_kg_m2 + t.wheel_inertia_kg_m2),
        (id.viscous_nm_s_per_rad, t.b_nm_s_per_rad + t.mu_viscous_nm_s_per_rad),
        (c.mass_kg, t.mass_kg),
        (c.yaw_inertia_kg_m2, t.yaw_inertia_kg_m2),
        (c.mu_coulomb, t.mu_coulomb),
    ])
}

/// Commissions `chairs` chairs (on every core), each in `out/chair-<i>`:
/// each chair's result, or why it could not be commissioned.
pub fn run(seed: u64, chairs: u64, space: Space, out: &Path) -> Result<Vec<Result<ChairResult, String>>> {
    use rayon::prelude::*;
    space.check(chairs)?;
    Ok((0..chairs)
        .into_par_iter()
        .map(|i| run_chair(draw(seed, i, space), &out.join(format!("chair-{i}"))).map_err(|e| format!("{e:#}")))
        .collect())
}

/// Per key: the error's median and worst (%), and the share of chairs whose
/// interval held the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct KeySummary {
    /// The key.
    pub key: &'static str,
    /// Median of |error|, %.
    pub median_abs_error_pct: f64,
    /// Worst |error|, %.
    pub worst_abs_error_pct: f64,
    /// The worst error's sign kept, %.
    pub worst_error_pct: f64,
    /// Median signed error, % (a bias shows here).
    pub median_error_pct: f64,
    /// The share of chairs whose 99 % interval holds the truth.
    pub coverage: f64,
}

/// The summary over the chairs.
pub fn summarize(results: &[ChairResult]) -> Vec<KeySummary> {
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n == 0 {
            f64::NAN
        } else if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    };
    KEYS.iter()
        .enumerate()
        .map(|(k, key)| {
            let errs: Vec<f64> = results.iter().map(|r| (r.keys[k].0.value / r.keys[k].1 - 1.0) * 100.0).collect();
            let worst = errs.iter().copied().fold(0.0f64, |a, e| if e.abs() > a.abs() { e } else { a });
            let held = results.iter().filter(|r| r.keys[k].0.contains(r.keys[k].1)).count();
            KeySummary {
                key,
                median_abs_error_pct: median(errs.iter().map(|e| e.abs()).collect()),
                worst_abs_error_pct: worst.abs(),
                worst_error_pct: worst,
                median_error_pct: median(errs.clone()),
                coverage: held as f64 / results.len().max(1) as f64,
            }
        })
        .collect()
}

/// The report as a table, after the chairs that could not be commissioned.
pub fn report(results: &[ChairResult], failed: &[String], summary: &[KeySummary]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "commissioning sweep: {} chairs identified, {} not", results.len(), failed.len());
    for f in failed.iter().take(10) {
        let _ = writeln!(s, "  not identified: {f}");
    }
    let _ = writeln!(s, "{:<18} {:>12} {:>12} {:>12} {:>10}", "key", "median |e| %", "median e %", "worst e %", "99 % held");
    for k in summary {
        let _ = writeln!(
            s,
            "{:<18} {:>12.3} {:>+12.3} {:>+12.3} {:>9.1}%",
            k.key,
            k.median_abs_error_pct,
            k.median_error_pct,
            k.worst_error_pct,
            100.0 * k.coverage
        );
    }
    s
}

/// The rows as CSV: one per chair, each key's truth, value, half width.
pub fn csv(results: &[ChairResult]) -> String {
    let mut s = String::from("chair,counts_per_rev");
    for k in KEYS {
        let _ = write!(s, ",{k} true,{k} value,{k} half_width");
    }
    s.push('\n');
    for r in results {
        let _ = write!(s, "{},{}", r.chair.index, r.chair.counts_per_rev);
        for (e, t) in &r.keys {
            let _ = write!(s, ",{t},{},{}", e.value, e.half_width);
        }
        s.push('\n');
    }
    s
}
