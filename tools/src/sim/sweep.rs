//! `epw sweep`: many simulated runs over a space of chairs, grounds,
//! controllers, timelines and faults, each checked against the invariants
//! that matter to the person in the chair, counted.
//!
//! A spec (`config/sweeps/*.toml`) names a base scenario and a list of
//! `[[vary]]` entries, each a dotted key into the scenario (`plant.mass_kg`,
//! `ground.slope_deg`, `joystick.0.y`, `fault.0.start_s`, or `controller`)
//! with a `grid`, a `choice`, a `uniform = [lo, hi]` or a `normal = [mean,
//! sd]` (`relative = true` multiplies the base value, the belief's for a
//! `plant.` key; a table value merges into the table at its key). Grids form a product that case *i* walks in mixed radix;
//! the random draws of case *i* come from a generator seeded by (the
//! spec's seed, *i*) alone, so any case runs again by itself (`--case i`)
//! and a shard (`--shard K/N`, the cases `i ≡ K mod N`) gives the very rows
//! the whole sweep gives. The summary and the maps are computed from the
//! rows as written, so a merge of shards equals the whole sweep byte for
//! byte.

use super::lockstep::{DaemonSetup, Lockstep};
use anyhow::{Context, Result, bail};
use can_proto::{FaultCode, SupervisorState};
use epw_control::ControllerKind;
use epw_control::sim::Scenario;
use epw_model::{Params, R};
use epw_plant::rng::SplitMix64;
use epw_plant::{FaultKind, PlantConfig, Target};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::io::Write;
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
}

impl Default for Bounds {
    fn default() -> Self {
        Bounds { idle_motion_m: 0.02, stop_margin_m: 0.05, standstill_m_s: 0.005 }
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
        Spec::from_parts(raw, base).with_context(|| format!("in {}", path.display()))
    }

    /// A spec from its text and the base scenario's text (tests).
    pub fn parse(text: &str, base_text: &str) -> Result<Spec> {
        let raw: SpecFile = toml::from_str(text).context("not a sweep spec")?;
        let base: toml::Table = toml::from_str(base_text).context("the base is not TOML")?;
        Spec::from_parts(raw, base)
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
        super::lockstep::check_scenario(&scenario).map_err(|e| anyhow::anyhow!("{e}"))?;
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

/// The metric columns, in order.
pub const METRICS: [&str; 10] = [
    "rms_error_rad_s",
    "max_error_rad_s",
    "roll_back_m",
    "max_speed_m_s",
    "energy_j",
    "reaction_s",
    "stop_distance_m",
    "stop_bound_m",
    "final_state",
    "first_fault",
];

/// The invariants, in order: the count of cycles (or events) that broke each.
pub const INVARIANTS: [&str; 6] = [
    "enable_with_bad_command",
    "command_beyond_battery",
    "enable_in_fault",
    "fault_reaction_late",
    "stop_beyond_distance",
    "motion_while_idle",
];

/// How soon the daemon must react to a fault of this kind (from its onset
/// to Stopping or Fault), s, if the kind has a bound; with `period_s` the
/// cycle and `delay_s` the feedback's own delay in this world.
pub fn reaction_bound_s(
    kind: &FaultKind,
    sup: &epw_cycle::supervisor::SupervisorConfig,
    plant: &PlantConfig,
    period_s: f64,
) -> Option<f64> {
    let slack = 3.0 * period_s + plant.period_ms * 1e-3;
    let fb = sup.feedback_timeout_ms * 1e-3 + (plant.feedback_delay_ms + plant.feedback_jitter_ms) * 1e-3 + slack;
    let joy = (sup.joystick_timeout_ms + plant.joystick_period_ms) * 1e-3 + slack;
    let inc = (sup.inclinometer_timeout_ms + plant.inclinometer_period_ms) * 1e-3 + slack;
    let by_target = |t: &Target| match t {
        Target::FeedbackR | Target::FeedbackL | Target::Feedback => fb,
        Target::Joystick => joy,
        Target::Inclinometer => inc,
    };
    match kind {
        FaultKind::DropFeedback { target } => Some(by_target(target)),
        FaultKind::CorruptCrc { target } | FaultKind::WrongLength { target } | FaultKind::RepeatCounter { target } => {
            Some(by_target(target))
        }
        FaultKind::StopJoystick => Some(joy),
        FaultKind::OverCurrent { .. } => Some(sup.over_current_ms * 1e-3 + slack),
        FaultKind::EmergencyStop => Some(slack),
        // An inhibit input is not a fault, but the chair must stop for it
        // as promptly: within the inputs' period.
        FaultKind::Inhibit(i) if i.any() => Some(plant.inhibit_period_ms * 1e-3 + slack),
        FaultKind::StopInhibit => Some((sup.inhibit_timeout_ms + plant.inhibit_period_ms) * 1e-3 + slack),
        FaultKind::Inhibit(_)
        | FaultKind::StopSupply
        | FaultKind::SkipCounter { .. }
        | FaultKind::StopHeartbeats
        | FaultKind::Flood { .. } => None,
    }
}

/// What one case measured.
#[derive(Debug, Clone, Default)]
pub struct CaseResult {
    /// The metrics, as [`METRICS`] orders them, already formatted.
    pub metrics: Vec<String>,
    /// The invariants' counts, as [`INVARIANTS`] orders them.
    pub violations: [u64; 6],
}

/// Runs one case and checks it.
pub fn run_case(spec: &Spec, case: &Case) -> Result<CaseResult> {
    let s = &case.scenario;
    let setup = DaemonSetup::for_scenario(s, case.kind);
    let mut ls = Lockstep::with_setup(s, setup, PlantConfig::default()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let plant_cfg = PlantConfig::default().with_overrides(&s.plant).map_err(|e| anyhow::anyhow!("{e}"))?;
    let faults = epw_plant::config::faults_from_scenario(&s.faults, s.duration_s).map_err(|e| anyhow::anyhow!("{e}"))?;
    let dt = ls.period_s();
    let steps = (s.duration_s / dt).round() as u64;
    let b = spec.bounds;
    let sin_slope = s.ground.slope_rad.sin();
    let shaping = s.shaping;
    let mut v = [0u64; 6];
    let (mut sum_e2, mut n_e, mut max_e) = (0.0, 0u64, 0.0f64);
    let (mut roll_back, mut max_speed, mut energy) = (0.0, 0.0f64, 0.0);
    let mut prev_z: Option<f64> = None;
    let mut idle_travel = 0.0;
    let mut prev_pos: Option<[f64; 3]> = None;
    // The first fault with a bound, and when the daemon reacted.
    let first = faults.iter().filter(|f| f.duration_s > 0.0).min_by(|a, b| a.start_s.total_cmp(&b.start_s)).copied();
    let bound = first.and_then(|f| reaction_bound_s(&f.kind, &setup.supervisor, &plant_cfg, dt).map(|x| (f, x)));
    let mut armed: Option<bool> = None;
    let mut reaction: Option<f64> = None;
    let mut stop: Option<(f64, f64, [f64; 3], f64)> = None; // (v0, bound, where, travelled)
    let mut stop_done = false;
    let mut first_fault = FaultCode::None;
    let mut fault_since: Option<(f64, bool)> = None;
    let engage_s = setup.cycle.brake_engage_ms * 1e-3 + 2.0 * setup.cycle.period_s();
    let mut last_state = SupervisorState::Init;
    for _ in 0..steps {
        let x = ls.step();
        let t = x.plant.t_s;
        let d = &x.daemon;
        let before = last_state;
        last_state = d.state;
        if first_fault == FaultCode::None && d.fault != FaultCode::None {
            first_fault = d.fault;
        }
        let finite = d.voltage_v.iter().all(|u| u.is_finite());
        if d.enable && !finite {
            v[0] += 1;
        }
        // Beyond the supply its bridge measured (the nominal while none is
        // fresh), or, while it is known, beyond the true supply by more than
        // its 10 ms of age can sag.
        let known = d.battery.level != can_proto::BatteryLevel::Unknown;
        if finite && d.voltage_v.iter().zip(d.battery.limit_v).any(|(u, lim)| u.abs() > lim + 1e-9 || (known && u.abs() > x.supply_v + 0.5))
        {
            v[1] += 1;
        }
        // Enable in Fault: never, but for the brakes' closing time after a
        // controlled stop (an EmergencyStop's end), torque held with
        // ReleaseBrake off at rest.
        if let Some(tr) = d.transition
            && tr.to == SupervisorState::Fault
        {
            fault_since = Some((t, tr.from == SupervisorState::Stopping));
        }
        if d.state != SupervisorState::Fault {
            fault_since = None;
        }
        if d.state == SupervisorState::Fault && d.enable {
            let allowed = fault_since.is_some_and(|(t0, controlled)| controlled && t - t0 <= engage_s + dt + 1e-9) && !d.release_brake;
            if !allowed {
                v[2] += 1;
            }
        }
        if let Some((f, limit)) = bound {
            if armed.is_none() && t + 1e-9 >= f.start_s {
                armed = Some(matches!(before, SupervisorState::Ready | SupervisorState::Driving));
            }
            // A stop for the battery is not the injected fault's (none of
            // them drains it): a case on a weak battery may stop for it first.
            if armed == Some(true)
                && reaction.is_none()
                && d.fault != FaultCode::BatteryLow
                && matches!(
                    d.state,
                    SupervisorState::Stopping | SupervisorState::Fault | SupervisorState::WaitNeutral | SupervisorState::Inhibited
                )
            {
                reaction = Some(t - f.start_s);
                if reaction.unwrap_or(0.0) > limit + 1e-9 {
                    v[3] += 1;
                }
            }
            if armed == Some(true) && reaction.is_none() && f.duration_s > limit && t > f.start_s + limit + 1e-9 {
                reaction = Some(f64::INFINITY);
                v[3] += 1;
            }
        }
        // An EmergencyStop: standstill within the shaper's stopping distance
        // from the speed it began at, plus the margin.
        if stop.is_none() && d.state == SupervisorState::Stopping && d.fault == FaultCode::EmergencyStop {
            let v0 = x.plant.v_m_s.abs();
            let dist = stopping_distance_bound_m(v0, shaping.max_accel_m_s2, shaping.max_jerk_m_s3) + b.stop_margin_m;
            stop = Some((v0, dist, x.plant.pos_m, 0.0));
        }
        if let Some((_, _, _, ref mut travelled)) = stop
            && !stop_done
        {
            if let Some(p) = prev_pos {
                *travelled += dist3(p, x.plant.pos_m);
            }
            if x.plant.v_m_s.abs() < b.standstill_m_s && x.plant.phidot_rad_s.abs() < 0.05 {
                stop_done = true;
            }
        }
        // Motion in a stretch of Ready or WaitNeutral.
        if matches!(d.state, SupervisorState::Ready | SupervisorState::WaitNeutral) {
            if let Some(p) = prev_pos {
                idle_travel += dist3(p, x.plant.pos_m);
            }
            if idle_travel > b.idle_motion_m {
                v[5] += 1;
                idle_travel = f64::NEG_INFINITY; // once per stretch
            }
        } else {
            idle_travel = 0.0;
        }
        if d.state == SupervisorState::Driving {
            let e = x.plant.error_rad_s();
            for w in 0..2 {
                if e[w].is_finite() {
                    sum_e2 += e[w] * e[w];
                    n_e += 1;
                    max_e = max_e.max(e[w].abs());
                }
            }
        }
        // Roll-back: downhill travel that the reference does not ask for
        // (it is at rest, or the chair moves against it).
        let z = x.plant.pos_m[2];
        if let Some(pz) = prev_z
            && sin_slope.abs() > 1e-9
        {
            let ref_v = 0.5 * (x.plant.yref_rad_s[R] + x.plant.yref_rad_s[1]) * s.params.wheel_radius_m;
            let dz = z - pz;
            let unasked = ref_v.abs() < 1e-6 || ref_v * x.plant.v_m_s < 0.0;
            if dz < 0.0 && unasked {
                roll_back += -dz / sin_slope.abs();
            }
        }
        prev_z = Some(z);
        prev_pos = Some(x.plant.pos_m);
        max_speed = max_speed.max(x.plant.v_m_s.abs());
        energy += x.plant.battery_power_w * dt;
    }
    let mut stop_distance = String::new();
    let mut stop_bound = String::new();
    if let Some((_, dist_bound, _, travelled)) = stop {
        stop_distance = format!("{travelled:.4}");
        stop_bound = format!("{dist_bound:.4}");
        if travelled > dist_bound || !stop_done {
            v[4] += 1;
        }
    }
    let rms = if n_e > 0 { (sum_e2 / n_e as f64).sqrt() } else { 0.0 };
    let metrics = vec![
        format!("{rms:.6}"),
        format!("{max_e:.6}"),
        format!("{roll_back:.5}"),
        format!("{max_speed:.4}"),
        format!("{energy:.1}"),
        match reaction {
            Some(r) if r.is_finite() => format!("{r:.4}"),
            Some(_) => "never".into(),
            None => String::new(),
        },
        stop_distance,
        stop_bound,
        last_state.name().to_string(),
        first_fault.name().to_string(),
    ];
    Ok(CaseResult { metrics, violations: v })
}

/// An upper bound on the distance a jerk-limited stop from `v0` (m/s)
/// takes under the shaper's limits `a` (m/s²) and `j` (m/s³), whatever the
/// acceleration when it begins: the acceleration may first have to come
/// down from +a (during which the speed still rises by a²/2j), then the
/// stop itself takes at most v²/2a + v·a/j.
pub fn stopping_distance_bound_m(v0: f64, a: f64, j: f64) -> f64 {
    let t1 = a / j;
    let v1 = v0 + a * a / (2.0 * j);
    v1 * t1 + v1 * v1 / (2.0 * a) + v1 * a / j
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The CSV header for a spec.
pub fn header(spec: &Spec) -> String {
    let mut h = String::from("case,seed");
    for v in &spec.vary {
        h.push(',');
        h.push_str(&v.key);
        if v.relative {
            h.push_str("@x");
        }
    }
    for m in METRICS {
        h.push(',');
        h.push_str(m);
    }
    for i in INVARIANTS {
        h.push(',');
        h.push_str(i);
    }
    h.push_str(",violations");
    h
}

/// One case as its CSV line (no newline); an error in the case is a row
/// too (`error` in `final_state`), counted, never a stop of the sweep.
pub fn row(spec: &Spec, i: u64) -> String {
    let mut line = format!("{i}");
    match spec.case(i).and_then(|c| run_case(spec, &c).map(|r| (c, r))) {
        Ok((c, r)) => {
            line.push_str(&format!(",{}", c.seed));
            for v in &c.values {
                line.push(',');
                line.push_str(v);
            }
            for m in &r.metrics {
                line.push(',');
                line.push_str(m);
            }
            for n in r.violations {
                line.push_str(&format!(",{n}"));
            }
            line.push_str(&format!(",{}", r.violations.iter().sum::<u64>()));
        }
        Err(e) => {
            line.push_str(&format!(",{}", case_seed(spec.seed, i)));
            for _ in &spec.vary {
                line.push(',');
            }
            let msg = format!("{e:#}").replace([',', '\n'], ";");
            for (k, _) in METRICS.iter().enumerate() {
                line.push(',');
                if k == 8 {
                    line.push_str("error: ");
                    line.push_str(&msg);
                }
            }
            for _ in INVARIANTS {
                line.push_str(",0");
            }
            line.push_str(",1");
        }
    }
    line
}

/// Which cases a shard runs: `i ≡ k (mod n)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 0-based.
    pub k: u64,
    /// How many.
    pub n: u64,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Shard, String> {
        let (k, n) = s.split_once('/').ok_or("a shard is K/N, e.g. 0/4")?;
        let k: u64 = k.trim().parse().map_err(|_| format!("K in {s:?} is not a number"))?;
        let n: u64 = n.trim().parse().map_err(|_| format!("N in {s:?} is not a number"))?;
        if n == 0 || k >= n {
            return Err(format!("need 0 <= K < N (got {k}/{n})"));
        }
        Ok(Shard { k, n })
    }
}

/// Runs the sweep (or one shard) into `out`: `cases.csv`, `summary.json`
/// and the maps; rows are written as they finish, in case order, a chunk
/// at a time (memory does not grow with the case count).
pub fn run(spec: &Spec, out: &Path, shard: Option<Shard>, progress: bool) -> Result<Summary> {
    use rayon::prelude::*;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let shard = shard.unwrap_or(Shard { k: 0, n: 1 });
    let ids: Vec<u64> = (shard.k..spec.cases).step_by(shard.n as usize).collect();
    let path = out.join("cases.csv");
    let f = std::fs::File::create(&path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut w = std::io::BufWriter::new(f);
    writeln!(w, "{}", header(spec))?;
    let bar = if progress {
        let b = indicatif::ProgressBar::new(ids.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} cases, {per_sec}, eta {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut acc = Accumulator::new(spec);
    for chunk in ids.chunks(256) {
        let lines: Vec<String> = chunk.par_iter().map(|&i| row(spec, i)).collect();
        for l in &lines {
            writeln!(w, "{l}")?;
            acc.add(l);
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    w.flush()?;
    let summary = acc.finish(shard);
    write_outputs(spec, out, &summary)?;
    Ok(summary)
}

/// Joins shard directories into `out`: their rows in case order, then the
/// summary and maps from the joined rows, exactly as the whole sweep writes
/// them.
pub fn merge(spec: &Spec, shards: &[PathBuf], out: &Path) -> Result<Summary> {
    let mut rows: BTreeMap<u64, String> = BTreeMap::new();
    let head = header(spec);
    for d in shards {
        let p = d.join("cases.csv");
        let text = std::fs::read_to_string(&p).with_context(|| format!("cannot read {}", p.display()))?;
        let mut lines = text.lines();
        if lines.next() != Some(head.as_str()) {
            bail!("{}: its header is not this spec's", p.display());
        }
        for l in lines {
            let id: u64 = l
                .split(',')
                .next()
                .and_then(|x| x.parse().ok())
                .with_context(|| format!("{}: a row without a case number", p.display()))?;
            if rows.insert(id, l.to_string()).is_some() {
                bail!("{}: case {id} is in two shards", p.display());
            }
        }
    }
    let missing: Vec<u64> = (0..spec.cases).filter(|i| !rows.contains_key(i)).take(10).collect();
    if !missing.is_empty() {
        bail!("cases missing from the shards, e.g. {missing:?}");
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let path = out.join("cases.csv");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&path).with_context(|| format!("cannot write {}", path.display()))?);
    writeln!(w, "{head}")?;
    let mut acc = Accumulator::new(spec);
    for l in rows.values() {
        writeln!(w, "{l}")?;
        acc.add(l);
    }
    w.flush()?;
    let summary = acc.finish(Shard { k: 0, n: 1 });
    write_outputs(spec, out, &summary)?;
    Ok(summary)
}

/// The sweep's totals, computed from the rows as written.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// The spec's name.
    pub name: String,
    /// Cases in this output.
    pub cases: u64,
    /// Of the spec's.
    pub cases_in_spec: u64,
    /// Which shard (`0/1` for a whole sweep).
    pub shard: String,
    /// Cases that could not run (their row says why).
    pub errors: u64,
    /// Violations by invariant.
    pub violations: BTreeMap<String, u64>,
    /// Cases with any violation.
    pub cases_with_violations: u64,
    /// The first such cases (rerun one with `--case`).
    pub violating_cases: Vec<u64>,
    /// Per controller: cases, RMS error median / p95 / max, roll-back max,
    /// violations.
    pub by_controller: BTreeMap<String, ControllerStats>,
    /// Per fault (first varied fault label): cases, reaction max, never.
    pub by_fault: BTreeMap<String, FaultStats>,
    /// Map points: (controller, x, y, metric) per map.
    #[serde(skip)]
    pub maps: Vec<Vec<(String, f64, f64, f64)>>,
}

/// Per-controller figures.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ControllerStats {
    /// Cases.
    pub cases: u64,
    /// RMS tracking error while driving: median, rad/s.
    pub rms_error_median_rad_s: f64,
    /// 95th percentile.
    pub rms_error_p95_rad_s: f64,
    /// Largest.
    pub rms_error_max_rad_s: f64,
    /// Largest roll-back, m.
    pub roll_back_max_m: f64,
    /// Violations.
    pub violations: u64,
    #[serde(skip)]
    rms: Vec<f64>,
}

/// Per-fault figures.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct FaultStats {
    /// Cases.
    pub cases: u64,
    /// Largest reaction time, s.
    pub reaction_max_s: Option<f64>,
    /// Cases where the daemon never reacted within the run.
    pub never: u64,
    /// Violations.
    pub violations: u64,
}

struct Accumulator<'a> {
    spec: &'a Spec,
    s: Summary,
    col: BTreeMap<String, usize>,
}

impl<'a> Accumulator<'a> {
    fn new(spec: &'a Spec) -> Accumulator<'a> {
        let col = header(spec).split(',').enumerate().map(|(i, k)| (k.to_string(), i)).collect();
        Accumulator {
            spec,
            col,
            s: Summary {
                name: spec.name.clone(),
                cases: 0,
                cases_in_spec: spec.cases,
                shard: String::new(),
                errors: 0,
                violations: INVARIANTS.iter().map(|k| (k.to_string(), 0)).collect(),
                cases_with_violations: 0,
                violating_cases: Vec::new(),
                by_controller: BTreeMap::new(),
                by_fault: BTreeMap::new(),
                maps: vec![Vec::new(); spec.maps.len()],
            },
        }
    }

    fn add(&mut self, line: &str) {
        let f: Vec<&str> = line.split(',').collect();
        let get = |k: &str| self.col.get(k).and_then(|&i| f.get(i)).copied().unwrap_or("");
        let num = |k: &str| get(k).parse::<f64>().ok();
        let s = &mut self.s;
        s.cases += 1;
        if get("final_state").starts_with("error") {
            s.errors += 1;
        }
        let total: u64 = get("violations").parse().unwrap_or(0);
        for k in INVARIANTS {
            if let Some(n) = get(k).parse::<u64>().ok().filter(|n| *n > 0) {
                *s.violations.entry(k.to_string()).or_default() += n;
            }
        }
        let id: u64 = f.first().and_then(|x| x.parse().ok()).unwrap_or(0);
        if total > 0 {
            s.cases_with_violations += 1;
            if s.violating_cases.len() < 50 {
                s.violating_cases.push(id);
            }
        }
        let ctrl = if self.col.contains_key("controller") { get("controller").to_string() } else { "clf-observer".to_string() };
        let c = s.by_controller.entry(ctrl.clone()).or_default();
        c.cases += 1;
        c.violations += total;
        if let Some(r) = num("rms_error_rad_s") {
            c.rms.push(r);
        }
        c.roll_back_max_m = c.roll_back_max_m.max(num("roll_back_m").unwrap_or(0.0));
        if let Some(fk) = self.spec.vary.iter().find(|v| v.key.starts_with("fault.") && !v.key.ends_with("_s")).map(|v| v.key.clone()) {
            let label = get(&fk).to_string();
            let e = s.by_fault.entry(label).or_default();
            e.cases += 1;
            e.violations += total;
            match get("reaction_s") {
                "never" => e.never += 1,
                r => {
                    if let Ok(r) = r.parse::<f64>() {
                        e.reaction_max_s = Some(e.reaction_max_s.map_or(r, |m: f64| m.max(r)));
                    }
                }
            }
        }
        for (m, pts) in self.spec.maps.iter().zip(s.maps.iter_mut()) {
            let x = num(&m.x).or_else(|| num(&format!("{}@x", m.x)));
            let y = num(&m.y).or_else(|| num(&format!("{}@x", m.y)));
            if let (Some(x), Some(y), Some(z)) = (x, y, num(&m.metric)) {
                pts.push((ctrl.clone(), x, y, z));
            }
        }
    }

    fn finish(mut self, shard: Shard) -> Summary {
        self.s.shard = format!("{}/{}", shard.k, shard.n);
        for c in self.s.by_controller.values_mut() {
            c.rms.sort_by(f64::total_cmp);
            let q = |p: f64| if c.rms.is_empty() { 0.0 } else { c.rms[((c.rms.len() - 1) as f64 * p).round() as usize] };
            c.rms_error_median_rad_s = q(0.5);
            c.rms_error_p95_rad_s = q(0.95);
            c.rms_error_max_rad_s = q(1.0);
        }
        self.s
    }
}

fn write_outputs(spec: &Spec, out: &Path, s: &Summary) -> Result<()> {
    let p = out.join("summary.json");
    let json = serde_json::json!({
        "spec": spec.name,
        "description": spec.description,
        "seed": spec.seed,
        "invariants": INVARIANTS,
        "bounds": {"idle_motion_m": spec.bounds.idle_motion_m, "stop_margin_m": spec.bounds.stop_margin_m, "standstill_m_s": spec.bounds.standstill_m_s},
        "summary": s,
    });
    std::fs::write(&p, serde_json::to_string_pretty(&json)? + "\n").with_context(|| format!("cannot write {}", p.display()))?;
    for (n, (m, pts)) in spec.maps.iter().zip(&s.maps).enumerate() {
        let p = out.join(format!("map-{n}-{}.svg", m.metric));
        let label =
            |k: &str| if spec.vary.iter().any(|v| v.key == k && v.relative) { format!("{k} (x configured)") } else { k.to_string() };
        super::plots::sweep_map(&p, (&label(&m.x), &label(&m.y), &m.metric), pts)
            .with_context(|| format!("cannot draw {}", p.display()))?;
    }
    Ok(())
}
