//! A sweep's totals and maps, computed from the rows as written (so a
//! merge of shards equals the whole sweep byte for byte), and its files.

use super::{INVARIANTS, Shard, Spec, header};
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::path::Path;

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
    /// Cases by the first fault the daemon raised (`None`: never faulted).
    pub first_faults: BTreeMap<String, u64>,
    /// Cases by the supervisor's state at the end.
    pub final_states: BTreeMap<String, u64>,
    /// Beyond the envelope, reported and not counted as violations: the
    /// cases whose EmergencyStop on a slope the daemon found beyond its
    /// envelope ran past the flat's stopping bound (`stop_beyond_distance`).
    pub beyond_envelope: BTreeMap<String, u64>,
    /// The longest of those stops, m.
    pub beyond_envelope_stop_max_m: f64,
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

pub(super) struct Accumulator<'a> {
    spec: &'a Spec,
    s: Summary,
    col: BTreeMap<String, usize>,
}

impl<'a> Accumulator<'a> {
    pub(super) fn new(spec: &'a Spec) -> Accumulator<'a> {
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
                first_faults: BTreeMap::new(),
                final_states: BTreeMap::new(),
                beyond_envelope: BTreeMap::new(),
                beyond_envelope_stop_max_m: 0.0,
                maps: vec![Vec::new(); spec.maps.len()],
            },
        }
    }

    pub(super) fn add(&mut self, line: &str) {
        let f: Vec<&str> = line.split(',').collect();
        let get = |k: &str| self.col.get(k).and_then(|&i| f.get(i)).copied().unwrap_or("");
        let num = |k: &str| get(k).parse::<f64>().ok();
        let s = &mut self.s;
        s.cases += 1;
        if get("final_state").starts_with("error") {
            s.errors += 1;
        } else {
            *s.final_states.entry(get("final_state").to_string()).or_default() += 1;
            *s.first_faults.entry(get("first_fault").to_string()).or_default() += 1;
        }
        if get("stop_bound_m").starts_with("beyond_envelope") {
            *s.beyond_envelope.entry("stop_beyond_distance".to_string()).or_default() += 1;
            s.beyond_envelope_stop_max_m = s.beyond_envelope_stop_max_m.max(num("stop_distance_m").unwrap_or(0.0));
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

    pub(super) fn finish(mut self, shard: Shard) -> Summary {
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

pub(super) fn write_outputs(spec: &Spec, out: &Path, s: &Summary) -> Result<()> {
    let p = out.join("summary.json");
    let json = serde_json::json!({
        "spec": spec.name,
        "description": spec.description,
        "seed": spec.seed,
        "invariants": INVARIANTS,
        "bounds": {"idle_motion_m": spec.bounds.idle_motion_m, "stop_margin_m": spec.bounds.stop_margin_m, "standstill_m_s": spec.bounds.standstill_m_s},
        "summary": s,
        "provenance": epwd::provenance::block(&[("spec", &spec.sha256.0), ("base_scenario", &spec.sha256.1)]),
    });
    std::fs::write(&p, serde_json::to_string_pretty(&json)? + "\n").with_context(|| format!("cannot write {}", p.display()))?;
    for (n, (m, pts)) in spec.maps.iter().zip(&s.maps).enumerate() {
        let p = out.join(format!("map-{n}-{}.svg", m.metric));
        let label =
            |k: &str| if spec.vary.iter().any(|v| v.key == k && v.relative) { format!("{k} (x configured)") } else { k.to_string() };
        crate::sim::plots::sweep_map(&p, (&label(&m.x), &label(&m.y), &m.metric), pts)
            .with_context(|| format!("cannot draw {}", p.display()))?;
    }
    Ok(())
}

/// The counts a sweep must reproduce (`config/sweeps/expected/*.toml`, the
/// figures docs/robustness.md quotes): the gate runs each shipped sweep
/// whole and holds it to them, so a change that moves a count cannot land
/// unseen.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expected {
    /// The spec's name.
    pub spec: String,
    /// Its cases.
    pub cases: u64,
    /// Violations by invariant (every invariant: 0 unless a known finding).
    pub violations: BTreeMap<String, u64>,
    /// Cases by first fault.
    pub first_faults: BTreeMap<String, u64>,
    /// Cases by final state.
    pub final_states: BTreeMap<String, u64>,
    /// Beyond the envelope, counted apart (absent: none).
    #[serde(default)]
    pub beyond_envelope: BTreeMap<String, u64>,
}

impl Expected {
    /// Reads and checks an expectation file: every invariant named.
    pub fn load(path: &Path) -> Result<Expected> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let e: Expected = toml::from_str(&text).with_context(|| format!("{}", path.display()))?;
        for k in INVARIANTS {
            if !e.violations.contains_key(k) {
                anyhow::bail!("{}: [violations] lacks {k} (every invariant is expected)", path.display());
            }
        }
        if let Some(k) = e.violations.keys().find(|k| !INVARIANTS.contains(&k.as_str())) {
            anyhow::bail!("{}: [violations] {k} is no invariant (known: {})", path.display(), INVARIANTS.join(", "));
        }
        Ok(e)
    }

    /// Every difference between this and a summary, one line each (none:
    /// it holds).
    pub fn differences(&self, s: &Summary) -> Vec<String> {
        let mut d = Vec::new();
        if self.spec != s.name {
            d.push(format!("spec: expected {}, ran {}", self.spec, s.name));
        }
        if self.cases != s.cases {
            d.push(format!("cases: expected {}, ran {}", self.cases, s.cases));
        }
        if s.errors > 0 {
            d.push(format!("errors: {} cases could not run", s.errors));
        }
        let mut cmp = |what: &str, want: &BTreeMap<String, u64>, got: &BTreeMap<String, u64>| {
            for k in want.keys().chain(got.keys().filter(|k| !want.contains_key(*k))) {
                let (w, g) = (want.get(k).copied().unwrap_or(0), got.get(k).copied().unwrap_or(0));
                if w != g {
                    d.push(format!("{what}.{k}: expected {w}, got {g}"));
                }
            }
        };
        cmp("violations", &self.violations, &s.violations);
        cmp("first_faults", &self.first_faults, &s.first_faults);
        cmp("final_states", &self.final_states, &s.final_states);
        cmp("beyond_envelope", &self.beyond_envelope, &s.beyond_envelope);
        d
    }

    /// The expectation a summary would make: what `--write-expected`
    /// writes after a change that is meant to move the counts.
    pub fn from_summary(s: &Summary) -> Expected {
        Expected {
            spec: s.name.clone(),
            cases: s.cases,
            violations: s.violations.clone(),
            first_faults: s.first_faults.clone(),
            final_states: s.final_states.clone(),
            beyond_envelope: s.beyond_envelope.clone(),
        }
    }

    /// As TOML.
    pub fn to_toml(&self) -> String {
        let mut o = format!(
            "# The counts `epw sweep --spec config/sweeps/{0}.toml` must reproduce (the gate\n# checks them: `epw sweep --expect`); docs/robustness.md quotes them.\n# After a change meant to move them: `epw sweep --spec config/sweeps/{0}.toml\n# --out DIR --write-expected config/sweeps/expected/{0}.toml`, and say why.\nspec = \"{0}\"\ncases = {1}\n",
            self.spec, self.cases
        );
        for (t, m) in [
            ("violations", &self.violations),
            ("first_faults", &self.first_faults),
            ("final_states", &self.final_states),
            ("beyond_envelope", &self.beyond_envelope),
        ] {
            if t == "beyond_envelope" && m.is_empty() {
                continue;
            }
            o.push_str(&format!("\n[{t}]\n"));
            for (k, n) in m {
                o.push_str(&format!("{k} = {n}\n"));
            }
        }
        o
    }
}
