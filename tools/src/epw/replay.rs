//! `epw replay`: a recorded bus through the real scan cycle, compared
//! command by command.

use epwd::cli::CliError;
use epwd::service::DaemonConfig;
use epwd::show::Format;
use std::process::ExitCode;

/// `epw replay`: the report on stdout (`--format json`: the whole report
/// with its provenance, the log's and the config's SHA-256), the verdict
/// on stderr.
pub fn replay(
    log: &std::path::Path,
    config: Option<&std::path::Path>,
    csv: Option<&std::path::Path>,
    mcap: Option<&std::path::Path>,
    format: Format,
) -> Result<ExitCode, CliError> {
    let format = format.text_or_json("replay")?;
    use std::io::Write;
    let bad = CliError::input;
    let cfg = match DaemonConfig::load(config) {
        Ok(c) => c,
        Err(e) => return Err(bad(e.to_string())),
    };
    let text = match std::fs::read_to_string(log) {
        Ok(t) => t,
        Err(e) => return Err(bad(format!("cannot read {}: {e}", log.display()))),
    };
    let mut out = match csv.map(std::fs::File::create).transpose() {
        Ok(f) => f.map(std::io::BufWriter::new),
        Err(e) => return Err(bad(format!("cannot write the CSV: {e}"))),
    };
    if let Some(o) = out.as_mut() {
        let _ = writeln!(o, "t_s,cycle,recorded_r_v,recorded_l_v,replayed_r_v,replayed_l_v,recorded_enable,replayed_enable");
    }
    let mut differences = Vec::new();
    let r = epw_tools::replay::replay(&text, &cfg, |d| {
        if mcap.is_some() {
            differences.push(epw_mcap::Difference {
                t_s: d.t_s,
                cycle: d.cycle,
                recorded_v: d.recorded_v,
                replayed_v: d.replayed_v,
                enable: d.enable,
            });
        }
        if let Some(o) = out.as_mut() {
            let _ = writeln!(
                o,
                "{:.6},{},{},{},{},{},{},{}",
                d.t_s, d.cycle, d.recorded_v[0], d.recorded_v[1], d.replayed_v[0], d.replayed_v[1], d.enable[0] as u8, d.enable[1] as u8
            );
        }
    });
    let r = match r {
        Ok(r) => r,
        Err(e) => return Err(bad(format!("{}: {e:#}", log.display()))),
    };
    if let Some(mut o) = out
        && o.flush().is_err()
    {
        eprintln!("error: cannot write the CSV");
    }
    if let Some(p) = mcap {
        epw_mcap::write_bus(p, &text, &differences).map_err(|e| CliError::failed(format!("{e:#}")))?;
    }
    if format == Format::Json {
        let mut v = serde_json::to_value(&r).unwrap_or_default();
        let log_sha = epwd::provenance::sha256_hex(text.as_bytes());
        let cfg_sha = config.and_then(|p| epwd::provenance::sha256_file(p).ok()).unwrap_or_default();
        v["provenance"] = epwd::provenance::block(&[("log", &log_sha), ("config", &cfg_sha)]);
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    } else {
        println!(
            "{} commands replayed: {} identical, {} differing ({} with another Enable); largest difference R {:.3} V, L {:.3} V; RMS R {:.3} V, L {:.3} V; {} inbound frames fed",
            r.cycles,
            r.identical,
            r.differing,
            r.enable_differs,
            r.max_abs_difference_v[0],
            r.max_abs_difference_v[1],
            r.rms_difference_v[0],
            r.rms_difference_v[1],
            r.inbound_frames
        );
    }
    if !r.from_start {
        eprintln!("epw: the log begins after epwd started: the replay starts cold, so the first cycles may differ");
    }
    if r.close_to_reading > 0 {
        eprintln!(
            "epw: {} inbound frames were logged within 50 µs before a command: which cycle read them is uncertain",
            r.close_to_reading
        );
    }
    if r.differing == 0 {
        eprintln!("epw: all {} commands identical", r.cycles);
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "epw: {} of {} commands differ, from {:.3} s; largest difference R {:.3} V, L {:.3} V",
            r.differing,
            r.cycles,
            r.first_difference_s.unwrap_or(0.0),
            r.max_abs_difference_v[0],
            r.max_abs_difference_v[1]
        );
        Ok(ExitCode::FAILURE)
    }
}
