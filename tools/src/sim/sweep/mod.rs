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
//! byte.//!
//! - [`spec`]: the spec and its cases;
//! - [`invariants`]: what each case is checked for, cycle by cycle;
//! - [`summary`]: the totals and maps, from the rows as written;
//! - here: a case's row, the run (or a shard of it) and the merge.

mod invariants;
mod spec;
mod summary;

pub use invariants::{
    CaseResult, INVARIANTS, METRICS, RollBackWorld, reaction_bound_s, roll_back_bound_m, run_case, run_case_with, stopping_distance_bound_m,
};
pub use spec::{Bounds, Case, MapSpec, Spec, Vary, case_seed};
pub use summary::{ControllerStats, Expected, FaultStats, Summary};

use anyhow::{Context, Result, bail};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use summary::{Accumulator, write_outputs};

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
