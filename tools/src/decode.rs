//! `epw decode`: a candump log for people. Every line is read; a malformed
//! one is reported with its number on stderr and skipped, never fatal.

use anyhow::{Context, Result};
use can_proto::pretty::{self, Decoder, Stats};
use std::collections::HashMap;
use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::path::Path;

/// Decodes `file` (or stdin for `-`) to stdout; with `csv_dir`, also one
/// CSV per message. Returns the counts.
pub fn run(file: &Path, csv_dir: Option<&Path>, quiet: bool) -> Result<Stats> {
    let input: Box<dyn BufRead> = if file.as_os_str() == "-" {
        Box::new(BufReader::new(io::stdin()))
    } else {
        Box::new(BufReader::new(File::open(file).with_context(|| format!("cannot open {}", file.display()))?))
    };
    if let Some(dir) = csv_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let stdout = io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let stats = decode_stream(input, &mut out, csv_dir, quiet, |n, e| eprintln!("line {n}: {e}"))?;
    out.flush()?;
    let s = &stats;
    eprintln!(
        "{} lines, {} frames: {} valid; {} malformed lines, {} not in contract, {} unknown id, {} CANopen ({} malformed), {} wrong length, {} CRC errors, {} out of range, \
         {} repeated, {} lost, {} counter jumps; {} error frames ({} bus-off)",
        s.lines,
        s.frames,
        s.valid,
        s.malformed_lines,
        s.not_contract,
        s.unknown_id,
        s.canopen,
        s.canopen_malformed,
        s.protection.wrong_length,
        s.protection.crc_errors,
        s.protection.out_of_range,
        s.protection.counter_repeated,
        s.protection.counter_lost,
        s.protection.counter_jumps,
        s.error_frames,
        s.bus_off
    );
    Ok(stats)
}

/// The decoding loop over any reader and writer (tested directly).
pub fn decode_stream(
    input: impl BufRead,
    out: &mut impl Write,
    csv_dir: Option<&Path>,
    quiet: bool,
    mut on_bad_line: impl FnMut(u64, &dyn std::fmt::Display),
) -> Result<Stats> {
    let mut decoder = Decoder::new();
    let mut csvs: HashMap<u16, BufWriter<File>> = HashMap::new();
    for (n, line) in input.split(b'\n').enumerate() {
        let line_no = n as u64 + 1;
        let bytes = line.context("read error")?;
        let text = String::from_utf8_lossy(&bytes);
        match decoder.feed(line_no, &text) {
            Ok(Some(rec)) => {
                if !quiet {
                    writeln!(out, "{}", pretty::format_record(&rec))?;
                }
                if let (Some(dir), Some(def)) = (csv_dir, rec.def) {
                    let w = match csvs.entry(def.id) {
                        std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                        std::collections::hash_map::Entry::Vacant(v) => {
                            let path = dir.join(format!("{}.csv", def.name));
                            let mut w = BufWriter::new(File::create(&path).with_context(|| format!("cannot write {}", path.display()))?);
                            writeln!(w, "{}", pretty::csv_header(def))?;
                            v.insert(w)
                        }
                    };
                    writeln!(w, "{}", pretty::csv_row(&rec, def))?;
                }
            }
            Ok(None) => {}
            Err(e) => on_bad_line(line_no, &e),
        }
    }
    for (_, mut w) in csvs {
        w.flush()?;
    }
    Ok(decoder.stats)
}
