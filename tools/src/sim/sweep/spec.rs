//! A sweep's spec (`config/sweeps/*.toml`): the base scenario, the
//! `[[vary]]` entries and the bounds, and case *i* drawn from it (grids in
//! mixed radix, random draws from a generator seeded by the spec's seed and
//! *i* alone).

use super::METRICS;
use anyhow::{Context, Result, bail};
use epw_control::ControllerKind;
use epw_model::Params;
use epw_plant::PlantConfig;
use epw_plant::rng::SplitMix64;
use epw_plant::scenario::Scenario;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// One `[[vary]]` entry.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vary {
    /// The dotted key (`controller` for the control law).
    pub key: String,
    /// Every value in turn (a product with the other grids).
    pub grid: Option<Vec<toml::Value>>,
    /// One value drawn at random per case.
    pub choice: Option<Vec<toml::Value>>,
    /// Uniform in `[lo, hi]`.
    pub uniform: Option<[f64; 2]>,
    /// Normal `[mean, sd]`.
    pub normal: Option<[f64; 2]>,
    /// The number drawn multiplies the base value at the key.
    #[serde(default)]
    pub relative: bool,
}

/// A robustness map: `metric` over `x` × `y`, one panel per controller.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapSpec {
    /// A varied key for the x axis.
    pub x: String,
    /// A varied key for the y axis.
    pub y: String,
    /// A metric column (`rms_error_rad_s`, `roll_back_m`, …).
    pub metric: String,
}

/// The bounds the invariants check against.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Bounds {
    /// Travel allowed in one stretch of Ready or WaitNeutral, m.
    pub idle_motion_m: f64,
    /// Allowance beyond the shaper's stopping distance after an
    /// EmergencyStop, m.
    pub stop_margin_m: f64,
    /// Speed below which the chair counts as stopped, m/s.
    pub standstill_m_s: f64,
    /// How far the chair may exceed its seat band's speed, m/s (the law's
    /// tracking about the capped reference).
    pub band_margin_m_s: f64,
}

impl Default for Bounds {
    fn default() -> Self {
        Bounds { idle_motion_m: 0.02, stop_margin_m: 0.05, standstill_m_s: 0.005, band_margin_m_s: 0.05 }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    name: String,
    #[serde(default)]
    description: String,
    base: PathBuf,
    seed: u64,
    cases: Option<u64>,
    #[serde(default)]
    vary: Vec<Vary>,
    #[serde(default)]
    map: Vec<MapSpec>,
    #[serde(default)]
    bounds: Bounds,
}

/// A checked sweep spec.
#[derive(Debug, Clone)]
pub struct Spec {
    /// Its name.
    pub name: String,
    /// What it explores.
    pub description: String,
    /// The base scenario's TOML.
    pub base: toml::Table,
    /// The seed.
    pub seed: u64,
    /// How many cases.
    pub cases: u64,
    /// What varies.
    pub vary: Vec<Vary>,
    /// The maps to draw.
    pub maps: Vec<MapSpec>,
    /// The invariants' bounds.
    pub bounds: Bounds,
    /// The SHA-256 of the spec's text and of its base scenario's
    /// (summary.json's provenance).
    pub sha256: (String, String),
    grid_sizes: Vec<u64>,
}

/// The seed of case `i`: a function of the spec's seed and `i` only.
pub fn case_seed(seed: u64, i: u64) -> u64 {
    let x = SplitMix64::new(seed ^ 0xD1B5_4A32_D192_ED03).next_u64();
    SplitMix64::new(x ^ i.wrapping_mul(0xA24B_AED4_963E_E407)).next_u64()
}

impl Spec {
    /// Reads a spec; its `base` is relative to the spec's folder.
    pub fn load(path: &Path) -> Result<Spec> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let raw: SpecFile = toml::from_str(&text).with_context(|| format!("{}: not a sweep spec", path.display()))?;
        let base_path = path.parent().unwrap_or(Path::new(".")).join(&raw.base);
        let base_text =
            std::fs::read_to_string(&base_path).with_context(|| format!("{}: cannot read base {}", path.display(), base_path.display()))?;
        let base: toml::Table = toml::from_str(&base_text).with_context(|| format!("{}: not TOML", base_path.display()))?;
        let mut spec = Spec::from_parts(raw, base).with_context(|| format!("in {}", path.display()))?;
        spec.sha256 = (epwd::provenance::sha256_hex(text.as_bytes()), epwd::provenance::sha256_hex(base_text.as_bytes()));
        Ok(spec)
    }

    /// A spec from its text and the base scenario's text (tests).
    pub fn parse(text: &str, base_text: &str) -> Result<Spec> {
        let raw: SpecFile = toml::from_str(text).context("not a sweep spec")?;
        let base: toml::Table = toml::from_str(base_text).context("the base is not TOML")?;
        let mut spec = Spec::from_parts(raw, base)?;
        spec.sha256 = (epwd::provenance::sha256_hex(text.as_bytes()), epwd::provenance::sha256_hex(base_text.as_bytes()));
        Ok(spec)
    }

    fn from_parts(raw: SpecFile, base: toml::Table) -> Result<Spec> {
        let mut grid_sizes = Vec::new();
        for (n, v) in raw.vary.iter().enumerate() {
            let kinds = [v.grid.is_some(), v.choice.is_some(), v.uniform.is_some(), v.normal.is_some()].iter().filter(|x| **x).count();
            if kinds != 1 {
                bail!("vary[{n}] ({}): give exactly one of grid, choice, uniform, normal", v.key);
            }
            if let Some(g) = &v.grid {
                if g.is_empty() {
                    bail!("vary[{n}] ({}): an empty grid", v.key);
                }
                grid_sizes.push(g.len() as u64);
            }
            if v.choice.as_ref().is_some_and(|c| c.is_empty()) {
                bail!("vary[{n}] ({}): an empty choice", v.key);
            }
            for [a, b] in [v.uniform, v.normal].into_iter().flatten().map(|x| [x[0], x[1]]) {
                if !(a.is_finite() && b.is_finite()) {
                    bail!("vary[{n}] ({}): bounds must be finite", v.key);
                }
            }
            if let Some([lo, hi]) = v.uniform
                && lo > hi
            {
                bail!("vary[{n}] ({}): uniform needs lo <= hi", v.key);
            }
        }
        let product: u64 = grid_sizes.iter().product();
        let cases = raw.cases.unwrap_or(product);
        if cases == 0 || cases > 10_000_000 {
            bail!("cases must be in [1, 10000000] (got {cases})");
        }
        for m in &raw.map {
            for k in [&m.x, &m.y] {
                if !raw.vary.iter().any(|v| &v.key == k) {
                    bail!("map axis {k} is not a varied key");
                }
            }
            if !METRICS.contains(&m.metric.as_str()) {
                bail!("map metric {} is not one of {}", m.metric, METRICS.join(", "));
            }
        }
        let spec = Spec {
            name: raw.name,
            description: raw.description,
            base,
            seed: raw.seed,
            cases,
            vary: raw.vary,
            maps: raw.map,
            bounds: raw.bounds,
            sha256: (String::new(), String::new()),
            grid_sizes,
        };
        // Every case's scenario must be valid: check the first of each grid
        // line and a few random ones now, so a bad key fails at once.
        for i in [0, cases / 2, cases - 1] {
            spec.case(i).with_context(|| format!("case {i}"))?;
        }
        Ok(spec)
    }

    /// The values case `i` takes, in `vary` order, and its scenario.
    pub fn case(&self, i: u64) -> Result<Case> {
        let seed = case_seed(self.seed, i);
        // The emulator's generator: one SplitMix64 in the project, the same
        // stream the sweep always drew (cases.csv unchanged byte for byte).
        let mut rng = SplitMix64::new(seed);
        let mut table = self.base.clone();
        let mut kind = ControllerKind::ClfObserver;
        let mut values = Vec::with_capacity(self.vary.len());
        let mut g = i % self.grid_sizes.iter().product::<u64>().max(1);
        let mut grid_n = 0;
        for v in &self.vary {
            let value = if let Some(grid) = &v.grid {
                let size = self.grid_sizes[grid_n];
                grid_n += 1;
                let k = g % size;
                g /= size;
                grid[k as usize].clone()
            } else if let Some(c) = &v.choice {
                c[(rng.next_u64() % c.len() as u64) as usize].clone()
            } else if let Some([lo, hi]) = v.uniform {
                toml::Value::Float(lo + (hi - lo) * rng.uniform())
            } else if let Some([m, sd]) = v.normal {
                // Box–Muller's cosine half only, as the sweep always drew
                // (SplitMix64::gaussian keeps the sine half for its next call).
                let (u1, u2) = (rng.uniform(), rng.uniform());
                toml::Value::Float(m + sd * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos())
            } else {
                bail!("vary {}: no distribution", v.key);
            };
            values.push(label(&value));
            if v.key == "controller" {
                let name = value.as_str().unwrap_or_default();
                kind = ControllerKind::ALL
                    .into_iter()
                    .find(|k| k.name() == name)
                    .with_context(|| format!("controller {name:?} is not one of open-loop, clf, clf-observer"))?;
                continue;
            }
            let value = if v.relative {
                let factor = value.as_float().or_else(|| value.as_integer().map(|x| x as f64)).context("relative needs a number")?;
                toml::Value::Float(factor * base_number(&table, &v.key)?)
            } else {
                value
            };
            set_path(&mut table, &v.key, value).with_context(|| format!("vary {}", v.key))?;
        }
        // Each case has its own sensor noise unless the spec sets the seed.
        if get_path(&table, "plant.seed").is_none() {
            set_path(&mut table, "plant.seed", toml::Value::Integer((seed >> 1) as i64))?;
        }
        let text = toml::to_string(&table).context("the case does not serialise")?;
        let scenario = Scenario::parse(&text).map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(Case { index: i, seed, values, kind, scenario, text })
    }
}

/// One case: what it drew and the scenario that results.
#[derive(Debug, Clone)]
pub struct Case {
    /// Its index.
    pub index: u64,
    /// Its seed.
    pub seed: u64,
    /// The drawn values as written in the CSV, in `vary` order.
    pub values: Vec<String>,
    /// The controller.
    pub kind: ControllerKind,
    /// The scenario.
    pub scenario: Scenario,
    /// The scenario as TOML (`epw simulate --scenario` runs it again).
    pub text: String,
}

/// A value as a CSV cell: numbers and strings plainly, a table as its
/// values joined by `/` (`drop_feedback/feedback_r`).
fn label(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Float(x) => format!("{x:.6}"),
        toml::Value::Table(t) => t.values().map(label).collect::<Vec<_>>().join("/"),
        toml::Value::Array(a) => a.iter().map(label).collect::<Vec<_>>().join("/"),
        other => other.to_string(),
    }
    .replace(',', ";")
}

fn get_path<'a>(t: &'a toml::Table, path: &str) -> Option<&'a toml::Value> {
    let mut parts = path.split('.');
    let mut cur = t.get(parts.next()?)?;
    for p in parts {
        cur = match (cur, p.parse::<usize>()) {
            (toml::Value::Array(a), Ok(i)) => a.get(i)?,
            (toml::Value::Table(t), _) => t.get(p)?,
            _ => return None,
        };
    }
    Some(cur)
}

/// The base number at `key` for a relative entry: the scenario's value, or
/// for `plant.X` the belief's `params.X`, or Table 1's, or the emulator's
/// default.
fn base_number(t: &toml::Table, key: &str) -> Result<f64> {
    let num = |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|x| x as f64));
    if let Some(v) = get_path(t, key).and_then(num) {
        return Ok(v);
    }
    if let Some(rest) = key.strip_prefix("plant.") {
        if let Some(v) = get_path(t, &format!("params.{rest}")).and_then(num) {
            return Ok(v);
        }
        if let Ok(toml::Value::Table(p)) = toml::Value::try_from(Params::default())
            && let Some(v) = p.get(rest).and_then(num)
        {
            return Ok(v);
        }
        if let Ok(toml::Value::Table(p)) = toml::Value::try_from(PlantConfig::default())
            && let Some(v) = p.get(rest).and_then(num)
        {
            return Ok(v);
        }
    }
    if let Some(rest) = key.strip_prefix("params.")
        && let Ok(toml::Value::Table(p)) = toml::Value::try_from(Params::default())
        && let Some(v) = p.get(rest).and_then(num)
    {
        return Ok(v);
    }
    bail!("{key}: no base value to scale")
}

fn set_path(t: &mut toml::Table, path: &str, value: toml::Value) -> Result<()> {
    let parts: Vec<&str> = path.split('.').collect();
    let (last, init) = parts.split_last().context("an empty key")?;
    let mut cur: &mut toml::Value =
        t.entry(init.first().copied().unwrap_or(last).to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if init.is_empty() {
        *cur = value;
        return Ok(());
    }
    for p in &init[1..] {
        cur = step(cur, p)?;
    }
    match (cur, last.parse::<usize>()) {
        (toml::Value::Array(a), Ok(i)) => {
            let n = a.len();
            if i < n {
                match (&mut a[i], value) {
                    (toml::Value::Table(old), toml::Value::Table(new)) => {
                        for (k, v) in new {
                            old.insert(k, v);
                        }
                    }
                    (slot, value) => *slot = value,
                }
            } else if i == n {
                a.push(value);
            } else {
                bail!("{path}: index {i} beyond the array's {n} entries");
            }
        }
        (toml::Value::Table(tb), _) => match (tb.get_mut(*last), value) {
            // A table merges into the table there (a fault's kind and
            // target replace the base's, its onset and duration stay).
            (Some(toml::Value::Table(old)), toml::Value::Table(new)) => {
                for (k, v) in new {
                    old.insert(k, v);
                }
            }
            (_, value) => {
                tb.insert(last.to_string(), value);
            }
        },
        _ => bail!("{path}: not a table or array there"),
    }
    Ok(())
}

fn step<'a>(cur: &'a mut toml::Value, p: &str) -> Result<&'a mut toml::Value> {
    Ok(match (cur, p.parse::<usize>()) {
        (toml::Value::Array(a), Ok(i)) => {
            let n = a.len();
            a.get_mut(i).with_context(|| format!("index {i} beyond the array's {n} entries"))?
        }
        (toml::Value::Table(t), _) => t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new())),
        _ => bail!("{p}: not a table or array"),
    })
}
