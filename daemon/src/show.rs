//! What the one-shot commands print for a person: `epwd status` as a
//! table, a fault as one line with its time in ISO 8601, the answers of
//! `reset`, `profile` and `reload` in a sentence. Each is made from the
//! same JSON the `--format json` form prints, so the two cannot disagree.
//! [`Format`] is the one `--format` flag of `epwd` and `epw`'s commands.

use serde_json::Value;
use std::fmt::Write;

/// The one output flag: `text` for a person (the default), `json` for a
/// program; `status` also speaks the metrics formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Format {
    /// For a person: a table or a sentence.
    #[default]
    Text,
    /// JSON (one document, or one record per line for `faults`).
    Json,
    /// The OpenMetrics text format (`status` only).
    Openmetrics,
    /// The Prometheus text format, as node_exporter's textfile collector reads it (`status` only).
    Prometheus,
}

impl Format {
    /// Refuses the metrics formats for a command that is not `status`.
    pub fn text_or_json(self, command: &str) -> Result<Format, crate::cli::CliError> {
        match self {
            Format::Text | Format::Json => Ok(self),
            _ => Err(crate::cli::CliError::input(format!("`{command} --format`: text or json (openmetrics and prometheus are status's)"))),
        }
    }
}

/// A Unix time as ISO 8601 in UTC with its zone, to the millisecond:
/// `2026-12-18T07:04:03.123Z` (the proleptic Gregorian calendar; days
/// from the epoch by Howard Hinnant's `civil_from_days`).
pub fn iso8601(unix_s: f64) -> String {
    if !unix_s.is_finite() {
        return "unknown".into();
    }
    let ms_total = (unix_s * 1000.0).round() as i64;
    let (secs, ms) = (ms_total.div_euclid(1000), ms_total.rem_euclid(1000));
    let (days, sod) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{ms:03}Z", sod / 3600, sod % 3600 / 60, sod % 60)
}

fn f(v: &Value, digits: usize) -> String {
    v.as_f64().map_or_else(|| "unknown".to_string(), |x| format!("{x:.digits$}"))
}

fn s(v: &Value) -> String {
    v.as_str().map_or_else(|| v.to_string(), str::to_string)
}

/// `epwd status` for a person: one row per concern, from the status
/// document.
pub fn status_table(v: &Value) -> String {
    let mut o = String::new();
    let row = |o: &mut String, k: &str, text: String| {
        let _ = writeln!(o, "{k:<16}{text}");
    };
    let p = &v["provenance"];
    row(&mut o, "epwd", format!("{} (commit {})", s(&p["version"]), s(&p["commit"])));
    row(&mut o, "config sha256", if p["config_sha256"].as_str().unwrap_or("").is_empty() { "none".into() } else { s(&p["config_sha256"]) });
    row(&mut o, "state", format!("{}   fault: {}", s(&v["state"]), s(&v["fault"])));
    let names: Vec<String> = v["profiles"].as_array().map(|a| a.iter().map(s).collect()).unwrap_or_default();
    row(&mut o, "profile", format!("{}   (of {})", s(&v["profile"]), names.join(", ")));
    if v.get("control").is_some() {
        row(&mut o, "control", format!("the {}'s joystick drives", s(&v["control"])));
    }
    let inh: Vec<String> = v["inhibit"].as_array().map(|a| a.iter().map(s).collect()).unwrap_or_default();
    row(&mut o, "inhibit", if inh.is_empty() { "none".into() } else { inh.join(", ") });
    let seat = &v["seat"];
    if seat.is_object() {
        let a = &seat["angle_deg"];
        let angles = if a.is_object() {
            format!("tilt {}°, recline {}°, legs {}°, lift {}°", f(&a["tilt"], 1), f(&a["recline"], 1), f(&a["legs"], 1), f(&a["lift"], 1))
        } else {
            "not heard".into()
        };
        let drive = if !seat["implausible"].is_null() {
            format!("inhibited: implausible ({}), reset", s(&seat["implausible"]))
        } else if seat["silent"].as_bool() == Some(true) {
            "inhibited: the seat module is silent".into()
        } else if seat["locked"].as_bool() == Some(true) {
            "locked: above a top band".into()
        } else if seat["speed_cap_m_s"].is_null() {
            "the profile's top speed".into()
        } else {
            format!("at most {} m/s", f(&seat["speed_cap_m_s"], 2))
        };
        row(&mut o, "seat", format!("{angles}; drive {drive}{}", if seat["moving"].as_bool() == Some(true) { "; moving" } else { "" }));
    }
    let b = &v["battery"];
    row(
        &mut o,
        "battery",
        format!(
            "{}   {} V measured, {} V open circuit (filtered {} V), {} Ω; speeds at {} %",
            s(&b["level"]),
            f(&b["voltage_v"], 2),
            f(&b["open_circuit_v"], 2),
            f(&b["filtered_voltage_v"], 2),
            f(&b["resistance_ohm"], 3),
            b["speed_ratio"].as_f64().map_or("?".into(), |r| format!("{:.0}", 100.0 * r))
        ),
    );
    let e = &v["envelope"];
    row(
        &mut o,
        "envelope",
        format!(
            "{}; speed cap {} m/s forward, {} m/s reverse; acceleration cap {} m/s²",
            if e["beyond"] == true { "BEYOND (uphill refused)" } else { "within" },
            f(&e["speed_cap_forward_m_s"], 2),
            f(&e["speed_cap_reverse_m_s"], 2),
            f(&e["accel_cap_m_s2"], 2)
        ),
    );
    let w = &v["windings"];
    let pair = |a: &Value, d: usize| match a.as_array() {
        Some(x) if x.len() == 2 => format!("R {} L {}", f(&x[0], d), f(&x[1], d)),
        _ => "unknown".into(),
    };
    row(&mut o, "windings", format!("{} °C; current limit {} A", pair(&w["temp_c"], 1), pair(&w["current_limit_a"], 1)));
    if let Some(d) = v.get("drives").filter(|d| !d.is_null()) {
        let states = |k: usize| format!("{} ({})", s(&d["state402"][k]), s(&d["nmt"][k]));
        let fault = |f: &Value| {
            if f.is_null() {
                "none".to_string()
            } else {
                let code = f["error_code"].as_u64().map(|c| format!(" 0x{c:04X} ({})", s(&f["meaning"]))).unwrap_or_default();
                format!("{} (node {}): {}{code}", s(&f["wheel"]), f["node"], s(&f["fault"]))
            }
        };
        row(
            &mut o,
            "drives",
            format!("CiA 402: R {} L {}; fault {}; last {}", states(0), states(1), fault(&d["fault"]), fault(&d["last_fault"])),
        );
    }
    row(&mut o, "wheels", format!("{} rad/s (reference {} rad/s)", pair(&v["wheel_speed_rad_s"], 2), pair(&v["reference_rad_s"], 2)));
    row(
        &mut o,
        "command",
        format!("{} V, Enable {}", pair(&v["command"]["voltage_v"], 2), if v["command"]["enable"] == true { "on" } else { "off" }),
    );
    let c = &v["cycle"];
    let hist = |h: &Value| {
        format!("p50 {} p99 {} p99.9 {} max {} µs", f(&h["p50_us"], 0), f(&h["p99_us"], 0), f(&h["p999_us"], 0), f(&h["max_us"], 0))
    };
    row(
        &mut o,
        "cycle",
        format!("{} ms; {} cycles, {} overruns; up {} s", f(&c["period_ms"], 1), c["cycles"], c["overruns"], f(&v["uptime_s"], 1)),
    );
    row(&mut o, "wake-up latency", hist(&c["wakeup_latency_us"]));
    row(&mut o, "execution", hist(&c["execution_time_us"]));
    let rt = &v["realtime"];
    let yn = |b: &Value| if *b == true { "yes" } else { "no" };
    row(
        &mut o,
        "real time",
        format!("SCHED_FIFO {}, memory locked {}, pinned {}", yn(&rt["fifo"]), yn(&rt["memory_locked"]), yn(&rt["pinned"])),
    );
    let k = &v["counters"];
    row(&mut o, "frames", format!("{} received, {} sent, {} rejected", k["frames_rx"], k["tx_frames"], v["rejected_frames"]));
    let raised: Vec<String> =
        v["faults_raised"].as_object().map(|m| m.iter().map(|(k, n)| format!("{k} {n}")).collect()).unwrap_or_default();
    row(&mut o, "faults raised", if raised.is_empty() { "none".into() } else { raised.join(", ") });
    let r = &v["reloads"];
    row(
        &mut o,
        "reloads",
        format!(
            "{} requested, {} applied{}",
            r["requested"],
            r["applied"],
            if v["reload_pending"] == true { " (one pending)" } else { "" }
        ),
    );
    row(&mut o, "access refused", v["access_refused"].to_string());
    o
}

/// One fault record as a line: its time in ISO 8601, the transition, the
/// last cycle, the battery, the profile and what inhibited.
pub fn fault_line(r: &crate::service::blackbox::FaultRecord) -> String {
    let last = r.cycles.last();
    format!(
        "{} (t = {:.3} s): {} -> {} ({}, code {}{}); last cycle: speeds {:?} rad/s, voltages {:?} V, Enable {}; battery {} {}, profile {}{}; {} cycles kept{}",
        iso8601(r.time_unix_s),
        r.t_s,
        r.from,
        r.to,
        r.cause,
        r.fault_code,
        r.drive.as_ref().map(drive_text).unwrap_or_default(),
        last.map(|c| c.omega_rad_s).unwrap_or_default(),
        last.map(|c| c.voltage_v).unwrap_or_default(),
        last.map(|c| c.enable).unwrap_or(false),
        r.battery_v.map(|v| format!("{v:.2} V")).unwrap_or_else(|| "unknown".into()),
        r.battery_level,
        if r.profile.is_empty() { "?" } else { &r.profile },
        if r.inhibit.is_empty() { String::new() } else { format!(", inhibited by {}", r.inhibit.join(",")) },
        r.cycles.len(),
        if r.commit.is_empty() { String::new() } else { format!("; epwd {} ({})", r.version, &r.commit[..r.commit.len().min(12)]) }
    )
}

/// Which CiA 402 drive faulted and why, after the fault's code.
fn drive_text(d: &crate::service::blackbox::DriveFaultRecord) -> String {
    let code = d.error_code.map(|c| format!(" 0x{c:04X} ({})", d.meaning)).unwrap_or_default();
    format!("; drive {} (node {}): {}{code}", d.wheel, d.node, d.fault)
}

/// The answer to `reset`, `profile` or `reload` in a sentence.
pub fn reply_text(command: &str, v: &Value) -> String {
    if let Some(e) = v.get("error") {
        return format!("{command}: refused: {}", s(e));
    }
    match command {
        "reset" => format!("reset requested (state {}, fault {}): {}", s(&v["state"]), s(&v["fault"]), s(&v["note"])),
        "profile" => format!("profile {} (#{}) active", s(&v["profile"]), v["number"]),
        "control" => format!("the {}'s joystick drives", s(&v["control"])),
        "reload" => match v["reload"].as_str() {
            Some("applied") => format!("reload applied (generation {})", v["generation"]),
            Some("pending") => format!("reload pending (generation {}): {}", v["generation"], s(&v["note"])),
            _ => format!("reload: {v}"),
        },
        _ => v.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso8601_against_date() {
        // Against coreutils' date, which no one here wrote.
        for t in [0i64, 951_782_400, 1_766_042_643, 4_102_444_799, 1_709_164_800, -86_400] {
            let out = std::process::Command::new("date").args(["-u", "-d", &format!("@{t}"), "+%Y-%m-%dT%H:%M:%S.000Z"]).output().unwrap();
            assert_eq!(iso8601(t as f64), String::from_utf8_lossy(&out.stdout).trim(), "{t}");
        }
        assert_eq!(iso8601(1_766_042_643.123_4), "2025-12-18T07:24:03.123Z");
        assert_eq!(iso8601(f64::NAN), "unknown");
    }

    #[test]
    fn the_table_has_a_row_per_concern_and_replies_read_as_sentences() {
        let v = serde_json::json!({
            "state": "Driving", "fault": "None", "profile": "indoor", "profiles": ["outdoor", "indoor"], "inhibit": ["charger"],
            "battery": {"level": "Normal", "voltage_v": 24.0, "filtered_voltage_v": 24.1, "open_circuit_v": 24.2, "resistance_ohm": 0.12, "speed_ratio": 1.0},
            "envelope": {"beyond": false, "speed_cap_forward_m_s": 1.2, "speed_cap_reverse_m_s": null, "accel_cap_m_s2": 0.9},
            "windings": {"temp_c": [41.0, 40.5], "current_limit_a": [30.0, 30.0]},
            "uptime_s": 12.0, "faults_raised": {"EmergencyStop": 1}, "counters": {"frames_rx": 10, "tx_frames": 5}, "rejected_frames": 0,
            "cycle": {"period_ms": 1.0, "cycles": 12000, "overruns": 0, "wakeup_latency_us": {"p50_us": 12.0, "p99_us": 30.0, "p999_us": 40.0, "max_us": 55.0},
                      "execution_time_us": {"p50_us": 3.0, "p99_us": 5.0, "p999_us": 6.0, "max_us": 9.0}},
            "realtime": {"fifo": true, "memory_locked": true, "pinned": false}, "command": {"voltage_v": [5.0, 5.1], "enable": true},
            "wheel_speed_rad_s": [2.0, 2.1], "reference_rad_s": [2.0, 2.0], "reloads": {"requested": 1, "applied": 1}, "reload_pending": false,
            "access_refused": 2, "provenance": {"version": "0.1.0", "commit": "abc", "config_sha256": "00ff"},
            "seat": {"angle_deg": {"tilt": 12.0, "recline": 0.0, "legs": 30.0, "lift": 0.0}, "speed_cap_m_s": 0.6, "locked": false,
                     "silent": false, "implausible": null, "moving": false}
        });
        let t = status_table(&v);
        assert!(t.contains("seat            tilt 12.0°, recline 0.0°, legs 30.0°, lift 0.0°; drive at most 0.60 m/s"), "{t}");
        let mut locked = v.clone();
        locked["seat"]["locked"] = serde_json::json!(true);
        assert!(status_table(&locked).contains("; drive locked: above a top band"));
        locked["seat"]["implausible"] = serde_json::json!("jump");
        assert!(status_table(&locked).contains("inhibited: implausible (jump), reset"));
        let mut none = v.clone();
        none["seat"] = serde_json::Value::Null;
        assert!(!status_table(&none).contains("seat "), "no seat module: no row");
        for want in [
            "state           Driving   fault: None",
            "profile         indoor   (of outdoor, indoor)",
            "inhibit         charger",
            "speeds at 100 %",
            "speed cap 1.20 m/s forward, unknown m/s reverse",
            "windings        R 41.0 L 40.5 °C",
            "wake-up latency p50 12 p99 30 p99.9 40 max 55 µs",
            "faults raised   EmergencyStop 1",
            "access refused  2",
            "real time       SCHED_FIFO yes, memory locked yes, pinned no",
            "config sha256   00ff",
        ] {
            assert!(t.contains(want), "{want:?} not in\n{t}");
        }
        assert_eq!(reply_text("reload", &serde_json::json!({"reload": "applied", "generation": 3})), "reload applied (generation 3)");
        assert_eq!(reply_text("reset", &serde_json::json!({"error": "permission denied: x"})), "reset: refused: permission denied: x");
        assert!(Format::Openmetrics.text_or_json("faults").is_err() && Format::Json.text_or_json("faults").is_ok());
    }

    #[test]
    fn a_fault_line_says_when_in_iso_8601_and_which_epwd() {
        use crate::service::blackbox::{CycleSample, FaultRecord};
        let r = FaultRecord {
            time_unix_s: 1_797_580_000.25,
            t_s: 12.5,
            from: "Driving".into(),
            to: "Fault".into(),
            cause: "EmergencyStop".into(),
            fault_code: 3,
            cycles: vec![CycleSample {
                t_s: 12.5,
                state: "Fault".into(),
                enable: false,
                voltage_v: [0.0, 0.0],
                yref_rad_s: [0.0, 0.0],
                omega_rad_s: [1.0, 1.0],
                current_a: [0.0, 0.0],
            }],
            battery_v: Some(24.1),
            battery_level: "Normal".into(),
            profile: "outdoor".into(),
            inhibit: vec![],
            version: "0.1.0".into(),
            commit: "0123456789abcdef0123456789abcdef01234567".into(),
            config_sha256: String::new(),
            drive: None,
        };
        let l = fault_line(&r);
        assert!(l.starts_with("2026-12-18T07:46:40.250Z (t = 12.500 s): Driving -> Fault (EmergencyStop, code 3)"), "{l}");
        assert!(l.ends_with("; epwd 0.1.0 (0123456789ab)"), "{l}");
        // A CiA 402 drive's EMCY: which drive, its code and what it means.
        let f = epw_cycle::cia402::DriveFault::Emcy(0x4310);
        let r = FaultRecord {
            cause: "DriveFault".into(),
            fault_code: 5,
            drive: Some(crate::service::blackbox::DriveFaultRecord::of(0, 2, &f)),
            ..r
        };
        let l = fault_line(&r);
        assert!(l.contains("(DriveFault, code 5; drive R (node 2): EMCY 0x4310 (motor over-temperature)); last cycle"), "{l}");
    }
}
