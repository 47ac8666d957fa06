//! epwd's state in the OpenMetrics text format (`epwd status --format
//! openmetrics`) and in the Prometheus text format (`--format prometheus`,
//! and the textfile a node exporter's textfile collector reads: `[service]
//! metrics_textfile`; that collector's parser refuses OpenMetrics), for
//! clinics and manufacturers watching many chairs. One exposition is
//! written, the OpenMetrics one; the Prometheus one is made from it
//! ([`prometheus`]). Off the real-time path: built from the snapshot the
//! cycle publishes.
//!
//! Families (all prefixed `epwd_`): `state` (one sample per supervisor
//! state, 1 for the current one), `fault` (likewise per fault code),
//! `faults_raised` (counter per code), `cycles`, `overruns`, `frames` (counter
//! per kind: received, valid per message, sent), `protection_errors` (counter
//! per kind: CRC, length, range, repeated, lost, jumps), `bus_errors`
//! (error frames, receive and send errors), `uptime_seconds`,
//! `bus_load_schedule_ratio` (the contract's schedule against 1 Mbit/s),
//! `frames_per_second` (measured, as epwd sees the bus), and the scan
//! cycle's `wakeup_latency_seconds` and `execution_time_seconds` as
//! histograms; the battery: `battery_voltage_volts` (the lower drive's
//! measured voltage, NaN while none is fresh), `battery_filtered_voltage_volts`
//! (the open-circuit estimate filtered: what the level is judged on),
//! `battery_open_circuit_voltage_volts` and `battery_resistance_ohms` (the
//! online fit), `battery_level` (one sample per level, 1
//! for the current one), `battery_speed_ratio` (the derating); the drive
//! profile (`profile`, 1 for the active one, by name) and `inhibit` (one
//! sample per input, 1 while it inhibits); `access_refused` (commands
//! refused on the status socket for their caller's credentials).

use crate::runner::{CycleSnapshot, Histogram};
use can_proto::{FaultCode, SupervisorState};
use std::fmt::Write;

/// Histogram bucket edges, µs (the cycle's histograms have 1 µs buckets
/// to 512 µs, then 64 µs).
const EDGES_US: [f64; 14] = [5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 300.0, 500.0, 1000.0, 2000.0, 5000.0, 10_000.0, 20_000.0, 50_000.0];
/// The same edges in seconds, as written.
const EDGES_S: [&str; 14] = [
    "0.000005", "0.00001", "0.00002", "0.00005", "0.0001", "0.0002", "0.0003", "0.0005", "0.001", "0.002", "0.005", "0.01", "0.02", "0.05",
];

/// A float as OpenMetrics writes it (`NaN`, `+Inf`, `-Inf`).
fn om_float(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v.is_infinite() {
        if v > 0.0 { "+Inf".into() } else { "-Inf".into() }
    } else {
        format!("{v}")
    }
}

fn family(out: &mut String, name: &str, kind: &str, unit: Option<&str>, help: &str) {
    let _ = writeln!(out, "# TYPE epwd_{name} {kind}");
    if let Some(u) = unit {
        let _ = writeln!(out, "# UNIT epwd_{name} {u}");
    }
    let _ = writeln!(out, "# HELP epwd_{name} {help}");
}

fn histogram(out: &mut String, name: &str, help: &str, h: &Histogram) {
    // (No UNIT line: the name says it; openmetrics-parser refuses units on histograms.)
    family(out, name, "histogram", None, help);
    for (e, c) in EDGES_S.iter().zip(h.cumulative_at(&EDGES_US)) {
        let _ = writeln!(out, "epwd_{name}_bucket{{le=\"{e}\"}} {c}");
    }
    let _ = writeln!(out, "epwd_{name}_bucket{{le=\"+Inf\"}} {}", h.total);
    let _ = writeln!(out, "epwd_{name}_sum {}", h.sum_us * 1e-6);
    let _ = writeln!(out, "epwd_{name}_count {}", h.total);
}

/// The exposition, ending with `# EOF`, with the profiles' names.
pub fn openmetrics(s: &CycleSnapshot, period_ms: f64, profile_names: &[String], access_refused: u64) -> String {
    let mut o = String::with_capacity(8192);
    family(&mut o, "state", "gauge", None, "Supervisor state: 1 for the current one.");
    for st in SupervisorState::ALL {
        let _ = writeln!(o, "epwd_state{{state=\"{}\"}} {}", st.name(), (*st == s.state) as u8);
    }
    family(&mut o, "fault", "gauge", None, "The active or latched fault: 1 for the current one (None when there is none).");
    for f in FaultCode::ALL {
        let _ = writeln!(o, "epwd_fault{{code=\"{}\"}} {}", f.name(), (*f == s.fault) as u8);
    }
    family(&mut o, "faults_raised", "counter", None, "Faults raised since start, by code.");
    for f in FaultCode::ALL.iter().filter(|f| **f != FaultCode::None) {
        let _ = writeln!(o, "epwd_faults_raised_total{{code=\"{}\"}} {}", f.name(), s.fault_counts[f.code() as usize]);
    }
    family(
        &mut o,
        "battery_voltage_volts",
        "gauge",
        Some("volts"),
        "The battery at the drives' bridges (the lower of the two), measured; NaN while none is fresh.",
    );
    let _ = writeln!(o, "epwd_battery_voltage_volts {}", om_float(s.battery_v));
    family(
        &mut o,
        "battery_filtered_voltage_volts",
        "gauge",
        Some("volts"),
        "The battery's open-circuit voltage estimated and filtered: what the level is judged on.",
    );
    let _ = writeln!(o, "epwd_battery_filtered_voltage_volts {}", om_float(s.battery_filtered_v));
    family(
        &mut o,
        "battery_open_circuit_voltage_volts",
        "gauge",
        Some("volts"),
        "The battery's open-circuit voltage, estimated online from the supply and the current; NaN while unknown.",
    );
    let _ = writeln!(o, "epwd_battery_open_circuit_voltage_volts {}", om_float(s.battery_ocv_v));
    family(
        &mut o,
        "battery_resistance_ohms",
        "gauge",
        Some("ohms"),
        "The battery's internal resistance, estimated online; NaN while unknown.",
    );
    let _ = writeln!(o, "epwd_battery_resistance_ohms {}", om_float(s.battery_resistance_ohm));
    family(&mut o, "battery_level", "gauge", None, "The battery's level against the thresholds: 1 for the current one.");
    for l in can_proto::BatteryLevel::ALL {
        let _ = writeln!(o, "epwd_battery_level{{level=\"{}\"}} {}", l.name(), (*l == s.battery_level) as u8);
    }
    family(
        &mut o,
        "battery_speed_ratio",
        "gauge",
        Some("ratio"),
        "The fraction of the profile's speeds the battery allows (1: no derating).",
    );
    let _ = writeln!(o, "epwd_battery_speed_ratio {}", om_float(s.speed_fraction));
    family(
        &mut o,
        "envelope_beyond",
        "gauge",
        None,
        "1 while the measured slope is beyond what the chair can climb (uphill driving refused).",
    );
    let _ = writeln!(o, "epwd_envelope_beyond {}", s.envelope.beyond as u8);
    family(&mut o, "profile", "gauge", None, "The drive profile: 1 for the active one.");
    for (i, n) in profile_names.iter().enumerate() {
        let _ = writeln!(o, "epwd_profile{{profile=\"{n}\"}} {}", (i == s.profile) as u8);
    }
    family(&mut o, "inhibit", "gauge", None, "The drive inhibit inputs: 1 while one inhibits driving.");
    let i = s.inhibit;
    for (k, v) in [("charger", i.charger), ("seat_raised", i.seat_raised), ("external", i.external), ("silent", i.silent)] {
        let _ = writeln!(o, "epwd_inhibit{{input=\"{k}\"}} {}", v as u8);
    }
    let c = &s.counters;
    family(&mut o, "uptime_seconds", "gauge", Some("seconds"), "Time since the scan cycle started.");
    let _ = writeln!(o, "epwd_uptime_seconds {}", s.t_s);
    family(&mut o, "cycles", "counter", None, "Scan cycles run.");
    let _ = writeln!(o, "epwd_cycles_total {}", c.cycles);
    family(&mut o, "overruns", "counter", None, "Scan cycles that overran their period.");
    let _ = writeln!(o, "epwd_overruns_total {}", s.overruns);
    family(&mut o, "frames", "counter", None, "Frames by kind: received, valid per message, ignored, sent.");
    for (k, v) in [
        ("received", c.frames_rx),
        ("feedback_r", c.valid_feedback_r),
        ("feedback_l", c.valid_feedback_l),
        ("joystick", c.valid_joystick),
        ("inclinometer", c.valid_inclinometer),
        ("emergency_stop", c.valid_emergency_stop),
        ("supply", c.valid_supply),
        ("inhibit", c.valid_inhibit),
        ("autonomy", c.valid_autonomy),
        ("speed_scale", c.valid_speed_scale),
        ("ignored", c.ignored),
        ("foreign", c.foreign),
        ("foreign_command", c.foreign_commands),
        ("sent", c.tx_frames),
    ] {
        let _ = writeln!(o, "epwd_frames_total{{kind=\"{k}\"}} {v}");
    }
    family(
        &mut o,
        "autonomy_events",
        "counter",
        None,
        "Shared control: hand-overs to the autonomy, refused presses, the stick's preemptions, stale commands.",
    );
    for (k, v) in
        [("engaged", c.autonomy_engaged), ("refused", c.autonomy_refused), ("preempted", c.autonomy_preempted), ("stale", c.autonomy_stale)]
    {
        let _ = writeln!(o, "epwd_autonomy_events_total{{event=\"{k}\"}} {v}");
    }
    family(
        &mut o,
        "seat_events",
        "counter",
        None,
        "Seating: requests granted and refused (each once), memory positions landed, the seat found implausible.",
    );
    for (k, v) in
        [("moved", c.seat_moves), ("refused", c.seat_refused), ("memory_landed", c.seat_memory_landed), ("implausible", c.seat_implausible)]
    {
        let _ = writeln!(o, "epwd_seat_events_total{{event=\"{k}\"}} {v}");
    }
    if let Some(a) = s.seat.and_then(|r| r.sense.angle_deg) {
        family(&mut o, "seat_angle_degrees", "gauge", Some("degrees"), "Each seat actuator's angle as its sensor reads it.");
        for (k, v) in ["tilt", "recline", "legs", "lift"].iter().zip(a) {
            let _ = writeln!(o, "epwd_seat_angle_degrees{{actuator=\"{k}\"}} {v}");
        }
    }
    family(&mut o, "protection_errors", "counter", None, "Frames refused by the end-to-end protection or the contract, by kind.");
    for (k, v) in [
        ("crc", c.protection.crc_errors),
        ("wrong_length", c.protection.wrong_length),
        ("out_of_range", c.protection.out_of_range),
        ("counter_repeated", c.protection.counter_repeated),
        ("counter_lost", c.protection.counter_lost),
        ("counter_jump", c.protection.counter_jumps),
    ] {
        let _ = writeln!(o, "epwd_protection_errors_total{{kind=\"{k}\"}} {v}");
    }
    family(&mut o, "bus_errors", "counter", None, "The CAN interface's errors, by kind.");
    for (k, v) in [("error_frames", c.error_frames), ("receive", c.rx_errors), ("send", c.tx_errors), ("send_queue_full", c.tx_queue_full)]
    {
        let _ = writeln!(o, "epwd_bus_errors_total{{kind=\"{k}\"}} {v}");
    }
    family(
        &mut o,
        "bus_load_schedule_ratio",
        "gauge",
        Some("ratio"),
        "The contract's frames at their periods at this control rate, nominal bits, against 1 Mbit/s.",
    );
    let _ = writeln!(
        o,
        "epwd_bus_load_schedule_ratio {}",
        can_proto::busload::total(&can_proto::busload::schedule(1000.0 / period_ms.max(1e-3))).0
    );
    family(
        &mut o,
        "frames_per_second",
        "gauge",
        None,
        "Frames received and sent per second since start (the bus's measured traffic as epwd sees it).",
    );
    let rate = if s.t_s > 0.0 { (c.frames_rx + c.tx_frames) as f64 / s.t_s } else { 0.0 };
    let _ = writeln!(o, "epwd_frames_per_second {rate}");
    histogram(&mut o, "wakeup_latency_seconds", "The scan cycle's wake-up latency after its deadline.", &s.latency);
    histogram(&mut o, "execution_time_seconds", "The scan cycle's own work per period.", &s.exec);
    family(&mut o, "access_refused", "counter", None, "Status-socket commands refused for the caller's credentials.");
    let _ = writeln!(o, "epwd_access_refused_total {access_refused}");
    o.push_str("# EOF\n");
    o
}

/// The same exposition in the Prometheus text format (0.0.4), which
/// node_exporter's textfile collector reads: a counter's `TYPE` and `HELP`
/// name the sample (`epwd_cycles_total`, where OpenMetrics names the
/// family `epwd_cycles`), no `UNIT` lines, no `# EOF`.
pub fn prometheus(s: &CycleSnapshot, period_ms: f64, profile_names: &[String], access_refused: u64) -> String {
    to_prometheus(&openmetrics(s, period_ms, profile_names, access_refused))
}

/// OpenMetrics text (as [`openmetrics`] writes it) to the Prometheus text format.
pub fn to_prometheus(om: &str) -> String {
    let mut counters = std::collections::BTreeSet::new();
    for l in om.lines() {
        if let Some(rest) = l.strip_prefix("# TYPE ")
            && let Some((name, "counter")) = rest.split_once(' ')
        {
            counters.insert(name.to_string());
        }
    }
    let mut out = String::with_capacity(om.len());
    for l in om.lines() {
        if l.starts_with("# UNIT ") || l == "# EOF" {
            continue;
        }
        let meta = l.strip_prefix("# TYPE ").map(|r| ("# TYPE ", r)).or_else(|| l.strip_prefix("# HELP ").map(|r| ("# HELP ", r)));
        match meta {
            Some((tag, rest)) => {
                let (name, tail) = rest.split_once(' ').unwrap_or((rest, ""));
                let name = if counters.contains(name) { format!("{name}_total") } else { name.to_string() };
                let _ = writeln!(out, "{tag}{name} {tail}");
            }
            None => {
                out.push_str(l);
                out.push('\n');
            }
        }
    }
    out
}

/// Writes the exposition to `path` for a textfile collector: to a
/// temporary file beside it (ending `.tmp`, which the collector skips),
/// made readable by all (`0644`: the unit's `UMask=0077` would hide it from
/// node_exporter's user), then renamed over it (a reader never sees half a
/// file).
pub fn write_textfile(path: &std::path::Path, text: &str) -> std::io::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::PermissionsExt;
    let tmp = path.with_extension("prom.tmp");
    let mut f = std::fs::File::create(&tmp)?;
    f.set_permissions(std::fs::Permissions::from_mode(0o644))?;
    f.write_all(text.as_bytes())?;
    drop(f);
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_exposition_parses_as_openmetrics_with_every_family() {
        let mut s = CycleSnapshot { state: SupervisorState::Fault, fault: FaultCode::FeedbackTimeout, ..CycleSnapshot::default() };
        s.fault_counts[FaultCode::FeedbackTimeout.code() as usize] = 2;
        s.counters.protection.crc_errors = 3;
        s.counters.cycles = 1000;
        for us in [3.0, 7.0, 40.0, 800.0, 9000.0] {
            s.latency.record(us);
            s.exec.record(us / 10.0);
        }
        s.battery_v = 22.5;
        s.battery_filtered_v = 22.61;
        s.battery_ocv_v = 22.6;
        s.battery_resistance_ohm = 0.12;
        s.battery_level = can_proto::BatteryLevel::Derated;
        s.speed_fraction = 0.85;
        s.profile = 1;
        s.inhibit.charger = true;
        let names = ["outdoor".to_string(), "indoor".to_string()];
        let text = openmetrics(&s, 1.0, &names, 4);
        assert!(text.contains("epwd_access_refused_total 4"));
        let exp = openmetrics_parser::openmetrics::parse_openmetrics(&text).unwrap_or_else(|e| panic!("{e:?}\n{text}"));
        for f in [
            "epwd_state",
            "epwd_fault",
            "epwd_faults_raised",
            "epwd_cycles",
            "epwd_frames",
            "epwd_protection_errors",
            "epwd_bus_errors",
            "epwd_bus_load_schedule_ratio",
            "epwd_frames_per_second",
            "epwd_wakeup_latency_seconds",
            "epwd_execution_time_seconds",
            "epwd_battery_voltage_volts",
            "epwd_battery_filtered_voltage_volts",
            "epwd_battery_open_circuit_voltage_volts",
            "epwd_battery_resistance_ohms",
            "epwd_battery_level",
            "epwd_battery_speed_ratio",
            "epwd_envelope_beyond",
            "epwd_profile",
            "epwd_inhibit",
            "epwd_access_refused",
        ] {
            assert!(exp.families.contains_key(f), "{f} missing:\n{text}");
        }
        assert!(text.contains("epwd_state{state=\"Fault\"} 1") && text.contains("epwd_state{state=\"Ready\"} 0"));
        assert!(text.contains("epwd_faults_raised_total{code=\"FeedbackTimeout\"} 2"));
        assert!(text.contains("epwd_protection_errors_total{kind=\"crc\"} 3"));
        assert!(text.contains("epwd_wakeup_latency_seconds_bucket{le=\"0.00001\"} 2"), "{text}");
        assert!(text.contains("epwd_wakeup_latency_seconds_bucket{le=\"+Inf\"} 5") && text.contains("epwd_wakeup_latency_seconds_count 5"));
        assert!(text.contains("epwd_battery_voltage_volts 22.5") && text.contains("epwd_battery_level{level=\"Derated\"} 1"));
        assert!(text.contains("epwd_profile{profile=\"indoor\"} 1") && text.contains("epwd_profile{profile=\"outdoor\"} 0"));
        assert!(text.contains("epwd_inhibit{input=\"charger\"} 1") && text.contains("epwd_inhibit{input=\"silent\"} 0"));
        assert!(text.ends_with("# EOF\n"));
        // Unknown battery: NaN, which parses too.
        let text = openmetrics(&CycleSnapshot::default(), 1.0, &names, 0);
        assert!(text.contains("epwd_battery_voltage_volts NaN"), "{text}");
        openmetrics_parser::openmetrics::parse_openmetrics(&text).unwrap_or_else(|e| panic!("{e:?}\n{text}"));
    }

    #[test]
    fn the_prometheus_form_names_counters_by_their_samples_and_has_no_openmetrics_lines() {
        let mut s = CycleSnapshot::default();
        s.counters.cycles = 7;
        let names = ["outdoor".to_string()];
        let om = openmetrics(&s, 1.0, &names, 2);
        let p = prometheus(&s, 1.0, &names, 2);
        assert!(!p.contains("# UNIT") && !p.contains("# EOF"), "{p}");
        assert!(p.contains("# TYPE epwd_cycles_total counter\n# HELP epwd_cycles_total Scan cycles run.\nepwd_cycles_total 7\n"), "{p}");
        assert!(p.contains("# TYPE epwd_state gauge\n"), "{p}");
        assert!(p.contains("# TYPE epwd_wakeup_latency_seconds histogram\n"), "{p}");
        // Every sample line is kept, in order.
        let samples = |t: &str| t.lines().filter(|l| !l.starts_with('#')).map(str::to_string).collect::<Vec<_>>();
        assert_eq!(samples(&om), samples(&p));
        // Each TYPE names the samples that follow it (the Prometheus rule).
        let mut current = String::new();
        for l in p.lines() {
            if let Some(r) = l.strip_prefix("# TYPE ") {
                current = r.split(' ').next().unwrap().to_string();
            } else if !l.starts_with('#') {
                let name = l.split(['{', ' ']).next().unwrap();
                let base = name.trim_end_matches("_bucket").trim_end_matches("_sum").trim_end_matches("_count");
                assert!(name == current || base == current, "{name} under TYPE {current}");
            }
        }
    }
}
