//! `epw sweep` and `epw sweep merge`: the sweep engine's command line.

use epw_tools::args::SweepAction;
use epw_tools::sim;
use epwd::cli::CliError;
use std::path::PathBuf;
use std::process::ExitCode;

/// What a whole sweep is held to, and where its counts are written.
pub struct Expectation {
    /// `--expect`.
    pub expect: Option<PathBuf>,
    /// `--write-expected`.
    pub write: Option<PathBuf>,
    /// `--mcap` (with `--case`): the case's traces as CSV and MCAP.
    pub mcap: bool,
}

pub fn sweep(
    action: Option<SweepAction>,
    spec: Option<PathBuf>,
    out: Option<PathBuf>,
    shard: Option<sim::sweep::Shard>,
    case: Option<u64>,
    quiet: bool,
    expectation: Expectation,
) -> Result<ExitCode, CliError> {
    let bad = CliError::input;
    let load = |p: &std::path::Path| sim::sweep::Spec::load(p).map_err(|e| format!("{e:#}"));
    // Read before the sweep runs: a bad file is a bad flag, not a late surprise.
    let expected = match &expectation.expect {
        Some(p) => Some(sim::sweep::Expected::load(p).map_err(|e| bad(format!("--expect: {e:#}")))?),
        None => None,
    };
    let report = |s: &sim::sweep::Summary, out: &std::path::Path| {
        println!("sweep {}: {} cases ({} of the spec's {}), {} errors", s.name, s.cases, s.shard, s.cases_in_spec, s.errors);
        for (k, n) in &s.violations {
            println!("  {k:<26} {n}");
        }
        for (c, x) in &s.by_controller {
            println!(
                "  {c:<13} {} cases, RMS error median {:.5} p95 {:.5} max {:.5} rad/s, roll-back max {:.4} m, {} violations",
                x.cases, x.rms_error_median_rad_s, x.rms_error_p95_rad_s, x.rms_error_max_rad_s, x.roll_back_max_m, x.violations
            );
        }
        println!("  first faults: {:?}", s.first_faults);
        if let Some(n) = s.beyond_envelope.get("stop_beyond_distance") {
            println!(
                "  beyond the envelope (reported, not counted): {n} EmergencyStops past the flat's stopping bound, the longest {:.3} m",
                s.beyond_envelope_stop_max_m
            );
        }
        println!("  cases with violations: {} (first: {:?}); files in {}", s.cases_with_violations, s.violating_cases, out.display());
        if let Some(p) = &expectation.write {
            let text = sim::sweep::Expected::from_summary(s).to_toml();
            std::fs::write(p, text).map_err(|e| bad(format!("--write-expected: cannot write {}: {e}", p.display())))?;
            println!("  counts written to {}", p.display());
        }
        if let (Some(e), Some(p)) = (&expected, &expectation.expect) {
            let d = e.differences(s);
            if d.is_empty() {
                println!("  as expected ({})", p.display());
                return Ok(ExitCode::SUCCESS);
            }
            println!("  NOT as expected ({}): {} differences", p.display(), d.len());
            for line in d {
                println!("    {line}");
            }
            return Ok(ExitCode::FAILURE);
        }
        Ok(if s.cases_with_violations > 0 || s.errors > 0 { ExitCode::FAILURE } else { ExitCode::SUCCESS })
    };
    match action {
        Some(SweepAction::Merge { spec, out, shards }) => {
            let spec = match load(&spec) {
                Ok(s) => s,
                Err(e) => return Err(bad(e)),
            };
            match sim::sweep::merge(&spec, &shards, &out) {
                Ok(s) => report(&s, &out),
                Err(e) => Err(bad(format!("{e:#}"))),
            }
        }
        None => {
            let Some(spec_path) = spec else { return Err(bad("--spec is required".into())) };
            let spec = match load(&spec_path) {
                Ok(s) => s,
                Err(e) => return Err(bad(e)),
            };
            if let Some(i) = case {
                if i >= spec.cases {
                    return Err(bad(format!("--case {i}: the spec has {} cases", spec.cases)));
                }
                println!("{}", sim::sweep::header(&spec));
                let line = sim::sweep::row(&spec, i);
                println!("{line}");
                if let Some(out) = out {
                    match spec.case(i) {
                        Ok(c) => {
                            let p = out.join(format!("case-{i}.toml"));
                            if let Err(e) = std::fs::create_dir_all(&out).and_then(|_| std::fs::write(&p, &c.text)) {
                                return Err(bad(format!("cannot write {}: {e}", p.display())));
                            }
                            if expectation.mcap {
                                let sha = epwd::provenance::sha256_hex(c.text.as_bytes());
                                let provenance = epwd::provenance::block(&[("case_scenario", &sha)]);
                                let r =
                                    sim::simulate_to_dir(&c.scenario, &[c.kind], &out, None, &provenance, true, |l| eprintln!("epw: {l}"))
                                        .map_err(|e| CliError::failed(format!("{e:#}")))?;
                                for f in r.files {
                                    eprintln!("epw: wrote {}", f.display());
                                }
                            } else {
                                eprintln!(
                                    "epw: again with traces: epw simulate --scenario {} --controller {} --out <dir> (or --mcap here)",
                                    p.display(),
                                    c.kind.name()
                                );
                            }
                        }
                        Err(e) => return Err(bad(format!("{e:#}"))),
                    }
                }
                let violated = line.rsplit(',').next().is_some_and(|v| v != "0");
                return Ok(if violated { ExitCode::FAILURE } else { ExitCode::SUCCESS });
            }
            let Some(out) = out else { return Err(bad("--out is required".into())) };
            let t0 = std::time::Instant::now();
            match sim::sweep::run(&spec, &out, shard, !quiet && std::io::IsTerminal::is_terminal(&std::io::stderr())) {
                Ok(s) => {
                    eprintln!("epw: {} cases in {:.1} s on {} threads", s.cases, t0.elapsed().as_secs_f64(), rayon::current_num_threads());
                    report(&s, &out)
                }
                Err(e) => Err(bad(format!("{e:#}"))),
            }
        }
    }
}
