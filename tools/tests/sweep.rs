//! `epw sweep`: seeded cases, shards that merge to the unsharded output
//! byte for byte, a case rerun alone, bad specs refused, and invariants
//! that do count what they claim (a run that breaks one is caught).

use std::path::{Path, PathBuf};
use std::process::Command;

fn epw() -> Command {
    Command::new(env!("CARGO_BIN_EXE_epw"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("epwd-sweep-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const BASE: &str = "duration_s = 2.5\n[ground]\nslope_deg = 2.0\n[[joystick]]\nt_s = 0.2\nx = 0.0\ny = 1.0\n\
[[fault]]\nkind = \"emergency_stop\"\nstart_s = 1.0\nduration_s = 0.1\n";

fn write_spec(dir: &Path, cases: u64) -> PathBuf {
    std::fs::write(dir.join("base.toml"), BASE).unwrap();
    let s = format!(
        "name = \"small\"\nbase = \"base.toml\"\nseed = 3\ncases = {cases}\n\
[[vary]]\nkey = \"controller\"\ngrid = [\"clf\", \"clf-observer\"]\n\
[[vary]]\nkey = \"fault.0\"\ngrid = [{{ kind = \"emergency_stop\" }}, {{ kind = \"drop_feedback\", target = \"feedback_l\" }}, {{ kind = \"stop_joystick\" }}]\n\
[[vary]]\nkey = \"plant.mass_kg\"\nuniform = [0.8, 1.3]\nrelative = true\n\
[[vary]]\nkey = \"ground.slope_deg\"\nnormal = [0.0, 3.0]\n\
[[map]]\nx = \"plant.mass_kg\"\ny = \"ground.slope_deg\"\nmetric = \"rms_error_rad_s\"\n"
    );
    let p = dir.join("spec.toml");
    std::fs::write(&p, s).unwrap();
    p
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_file()).collect();
    v.sort();
    v.into_iter().map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap())).collect()
}

#[test]
fn shards_merged_equal_the_whole_sweep_byte_for_byte() {
    let d = tmp("shards");
    let spec = write_spec(&d, 24);
    let whole = d.join("whole");
    let st = epw().args(["sweep", "--quiet", "--spec"]).arg(&spec).arg("--out").arg(&whole).status().unwrap();
    assert_eq!(st.code(), Some(0), "the small sweep has no violations");
    let mut shard_dirs = Vec::new();
    for k in 0..3 {
        let o = d.join(format!("shard-{k}"));
        let st = epw().args(["sweep", "--quiet", "--shard", &format!("{k}/3"), "--spec"]).arg(&spec).arg("--out").arg(&o).status().unwrap();
        assert_eq!(st.code(), Some(0));
        let rows = std::fs::read_to_string(o.join("cases.csv")).unwrap().lines().count() - 1;
        assert_eq!(rows, 8, "shard {k}/3 of 24 cases");
        shard_dirs.push(o);
    }
    let merged = d.join("merged");
    let st = epw().args(["sweep", "merge", "--spec"]).arg(&spec).arg("--out").arg(&merged).args(&shard_dirs).status().unwrap();
    assert_eq!(st.code(), Some(0));
    let (a, b) = (files(&whole), files(&merged));
    assert_eq!(a.iter().map(|x| &x.0).collect::<Vec<_>>(), vec!["cases.csv", "map-0-rms_error_rad_s.svg", "summary.json"]);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.0, y.0);
        assert!(x.1 == y.1, "{} differs between the whole sweep and the merged shards", x.0);
    }
    // Issue 22: the summary says what made it and from which spec and
    // base (their SHA-256; cases.csv carries none, so its bytes stay
    // comparable between versions).
    let summary: serde_json::Value = serde_json::from_slice(&a.iter().find(|x| x.0 == "summary.json").unwrap().1).unwrap();
    assert_eq!(summary["provenance"]["commit"], epwd::provenance::COMMIT);
    let spec_text = std::fs::read(&spec).unwrap();
    assert_eq!(summary["provenance"]["inputs"]["spec_sha256"], epwd::provenance::sha256_hex(&spec_text).as_str());
    assert_eq!(summary["provenance"]["inputs"]["base_scenario_sha256"].as_str().map(str::len), Some(64));
    assert!(!String::from_utf8_lossy(&a[0].1).contains(epwd::provenance::COMMIT));
    // A merge missing a shard is refused.
    let st = epw().args(["sweep", "merge", "--spec"]).arg(&spec).arg("--out").arg(d.join("bad")).args(&shard_dirs[..2]).status().unwrap();
    assert_eq!(st.code(), Some(2));
}

#[test]
fn a_case_reruns_alone_with_the_row_the_sweep_wrote() {
    let d = tmp("case");
    let spec = write_spec(&d, 12);
    let out = d.join("out");
    assert!(epw().args(["sweep", "--quiet", "--spec"]).arg(&spec).arg("--out").arg(&out).status().unwrap().success());
    let csv = std::fs::read_to_string(out.join("cases.csv")).unwrap();
    for i in [0usize, 7, 11] {
        let o = epw().args(["sweep", "--case", &i.to_string(), "--spec"]).arg(&spec).arg("--out").arg(d.join("one")).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8(o.stdout).unwrap();
        assert_eq!(text.lines().nth(1), csv.lines().nth(i + 1), "case {i}");
        // Its scenario runs in the simulator.
        let toml = d.join("one").join(format!("case-{i}.toml"));
        assert!(epw_tools::sim::Scenario::load(&toml).is_ok());
    }
    // The draws depend on (seed, case) alone: a bigger sweep has the same first rows.
    let spec2 = write_spec(&d, 30);
    let out2 = d.join("out2");
    assert!(epw().args(["sweep", "--quiet", "--spec"]).arg(&spec2).arg("--out").arg(&out2).status().unwrap().success());
    let csv2 = std::fs::read_to_string(out2.join("cases.csv")).unwrap();
    assert_eq!(csv.lines().collect::<Vec<_>>(), csv2.lines().take(13).collect::<Vec<_>>());
}

#[test]
fn bad_specs_and_flags_are_refused_with_the_reason() {
    let d = tmp("bad");
    std::fs::write(d.join("base.toml"), BASE).unwrap();
    for (body, why) in [
        ("name = \"x\"\nbase = \"base.toml\"\nseed = 1\n[[vary]]\nkey = \"plant.mass_kg\"\n", "exactly one of"),
        ("name = \"x\"\nbase = \"base.toml\"\nseed = 1\n[[vary]]\nkey = \"plant.no_such_key\"\ngrid = [1.0]\n", "no_such_key"),
        ("name = \"x\"\nbase = \"base.toml\"\nseed = 1\n[[vary]]\nkey = \"controller\"\ngrid = [\"pid\"]\n", "controller"),
        ("name = \"x\"\nbase = \"missing.toml\"\nseed = 1\n", "missing.toml"),
        ("name = \"x\"\nbase = \"base.toml\"\nseed = 1\nbogus = 2\n", "bogus"),
    ] {
        let p = d.join("spec.toml");
        std::fs::write(&p, body).unwrap();
        let o = epw().args(["sweep", "--spec"]).arg(&p).arg("--out").arg(d.join("o")).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{body}: {err}");
        assert!(err.contains(why), "{body}: {err}");
    }
    let o = epw().args(["sweep", "--shard", "3/3", "--spec", "x", "--out", "y"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}

/// The invariants can fail: on a chair whose brakes have failed (no
/// holding torque), open loop holds a 6° ramp only with the configured
/// mass's gravity torque, so with the user 50 % heavier than configured it
/// rolls while Ready, which the sweep counts (and exits 1); the observer
/// holds the same chair by its torque.
#[test]
fn an_unsafe_case_is_counted_and_fails_the_sweep() {
    let d = tmp("unsafe");
    std::fs::write(d.join("base.toml"), "duration_s = 3.0\n[ground]\nslope_deg = 6.0\n[plant]\nmass_kg = 225.0\nbrake_torque_nm = 0.0\n")
        .unwrap();
    let p = d.join("spec.toml");
    std::fs::write(
        &p,
        "name = \"u\"\nbase = \"base.toml\"\nseed = 1\n[[vary]]\nkey = \"controller\"\ngrid = [\"open-loop\", \"clf-observer\"]\n",
    )
    .unwrap();
    let o = epw().args(["sweep", "--quiet", "--spec"]).arg(&p).arg("--out").arg(d.join("o")).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stdout));
    let csv = std::fs::read_to_string(d.join("o/cases.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |row: &str, name: &str| {
        let i = header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
        row.split(',').nth(i).unwrap().to_string()
    };
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(
        (col(rows[0], "motion_while_idle"), col(rows[0], "violations")),
        ("1".into(), "1".into()),
        "open loop rolls while Ready: {}",
        rows[0]
    );
    assert_eq!(
        (col(rows[1], "motion_while_idle"), col(rows[1], "violations")),
        ("0".into(), "0".into()),
        "the observer holds: {}",
        rows[1]
    );
}

/// `--expect`: the counts a run wrote (`--write-expected`) hold on the same
/// spec; one changed count fails the run (exit 1) and is named, even where
/// every invariant held; a known violation listed in the file passes; a
/// file that leaves out an invariant or names one that does not exist is
/// refused before the sweep runs (exit 2).
#[test]
fn a_sweep_is_held_to_its_expected_counts() {
    let d = tmp("expect");
    let spec = write_spec(&d, 6);
    let exp = d.join("expected.toml");
    let run = |expect: &Path| {
        epw().args(["sweep", "--quiet", "--spec"]).arg(&spec).arg("--out").arg(d.join("o")).arg("--expect").arg(expect).output().unwrap()
    };
    let o = epw()
        .args(["sweep", "--quiet", "--spec"])
        .arg(&spec)
        .arg("--out")
        .arg(d.join("w"))
        .arg("--write-expected")
        .arg(&exp)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    let text = std::fs::read_to_string(&exp).unwrap();
    assert!(
        text.contains("spec = \"small\"\ncases = 6\n") && text.contains("[first_faults]") && text.contains("roll_back_while_driving = 0"),
        "{text}"
    );
    let o = run(&exp);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    assert!(String::from_utf8_lossy(&o.stdout).contains("as expected"));
    // One count off: the difference named.
    let (key, n) = text.lines().skip_while(|l| *l != "[final_states]").nth(1).and_then(|l| l.split_once(" = ")).unwrap();
    let n: u64 = n.parse().unwrap();
    let off = d.join("off.toml");
    std::fs::write(&off, text.replace(&format!("[final_states]\n{key} = {n}"), &format!("[final_states]\n{key} = {}", n + 1))).unwrap();
    let o = run(&off);
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(out.contains(&format!("final_states.{key}: expected {}, got {n}", n + 1)), "{out}");
    // A known violation the file lists must be there: a count of 2 that
    // the run does not make fails just the same.
    let known = d.join("known.toml");
    std::fs::write(&known, text.replace("motion_while_idle = 0", "motion_while_idle = 2")).unwrap();
    let o = run(&known);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("violations.motion_while_idle: expected 2, got 0"));
    // Bad files: refused with the key, before any case runs.
    for (body, why) in [
        (text.replace("motion_while_idle = 0\n", ""), "lacks motion_while_idle"),
        (text.replace("motion_while_idle = 0\n", "motion_while_idle = 0\nflying = 0\n"), "flying is no invariant"),
        (text.replace("cases = 6", "cases = \"six\""), "cases"),
    ] {
        let p = d.join("bad.toml");
        std::fs::write(&p, body).unwrap();
        let o = run(&p);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(why), "{why}: {err}");
    }
    let o = epw().args(["sweep", "--spec"]).arg(&spec).args(["--out", "x", "--shard", "0/2", "--expect"]).arg(&exp).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "--expect holds a whole sweep, not a shard");
}

/// The inputs' invariants can fail (issue 26): a daemon whose profile is
/// the joystick's while a switch array plays the timeline follows the
/// joystick module's decoy (full right) and `motion_from_inactive_input`
/// counts it; a latched drive on a slope beyond what the chair holds, with
/// no brakes and a heavier user, never comes to rest after its cancel and
/// `input_stop_beyond_distance` counts it. The shipped daemon on the same
/// spec breaks neither on the flat.
#[test]
fn the_inputs_invariants_count_what_breaks_them() {
    use epw_tools::sim::sweep::{INVARIANTS, Spec, run_case, run_case_with};
    let base = "duration_s = 8.0\n[input]\nkind = \"switches\"\nlatched = true\nstop_switch = true\n\
                [[joystick]]\nt_s = 0.3\nx = 0.0\ny = 1.0\n[[joystick]]\nt_s = 3.8\nposition = \"C\"\n";
    let at = |name: &str| INVARIANTS.iter().position(|n| *n == name).unwrap();
    let spec = Spec::parse("name = \"i\"\nbase = \"b.toml\"\nseed = 1\n[[vary]]\nkey = \"controller\"\ngrid = [\"clf-observer\"]\n", base)
        .unwrap();
    let case = spec.case(0).unwrap();
    let shipped = run_case(&spec, &case).unwrap();
    assert_eq!(shipped.violations.iter().sum::<u64>(), 0, "{:?}", shipped.violations);
    // The joystick's profile: the decoy drives.
    let joystick = epw_tools::sim::DaemonSetup::for_scenario(&case.scenario, case.kind)
        .with_profiles(epw_cycle::profiles::ProfileSet::single(case.scenario.shaping));
    let r = run_case_with(&spec, &case, joystick).unwrap();
    assert!(r.violations[at("motion_from_inactive_input")] > 100, "{:?}", r.violations);
    // Beyond the envelope: 14° down, 1.6 times the mass, no brakes.
    let steep = format!("{base}[ground]\nslope_deg = -14.0\n[plant]\nmass_kg = 240.0\nbrake_torque_nm = 0.0\n");
    let spec =
        Spec::parse("name = \"i\"\nbase = \"b.toml\"\nseed = 1\n[[vary]]\nkey = \"controller\"\ngrid = [\"clf-observer\"]\n", &steep)
            .unwrap();
    let r = run_case(&spec, &spec.case(0).unwrap()).unwrap();
    assert_eq!(r.violations[at("input_stop_beyond_distance")], 1, "{:?}", r.violations);
}

/// The seating invariants can fail (issue 26): a daemon whose tilt has no
/// speed bands (judged by the shipped ones) drives a chair tilted 25° at
/// its profile's 0.8 m/s, and `speed_above_seat_band` counts each cycle
/// above the 0.25 m/s band; a tilt actuator running away by itself while
/// the chair drives moves the seat while it moves, and
/// `actuator_moving_while_driving` counts it (the shipped daemon then
/// stops: implausible). The shipped daemon on the tilted seat breaks
/// neither.
#[test]
fn the_seating_invariants_count_what_breaks_them() {
    use epw_tools::sim::sweep::{INVARIANTS, Spec, run_case, run_case_with};
    let base = "duration_s = 6.0\n[seat]\ntilt_deg = 25.0\n[shaping]\nmax_forward_m_s = 0.8\n\
                [[joystick]]\nt_s = 0.3\nx = 0.0\ny = 1.0\n[[joystick]]\nt_s = 4.0\nposition = \"C\"\n";
    let at = |name: &str| INVARIANTS.iter().position(|n| *n == name).unwrap();
    let spec_of = |base: &str| {
        Spec::parse("name = \"s\"\nbase = \"b.toml\"\nseed = 1\n[[vary]]\nkey = \"controller\"\ngrid = [\"clf-observer\"]\n", base).unwrap()
    };
    let spec = spec_of(base);
    let case = spec.case(0).unwrap();
    let shipped = run_case(&spec, &case).unwrap();
    assert_eq!(shipped.violations.iter().sum::<u64>(), 0, "{:?}", shipped.violations);
    // A daemon whose tilt has no bands: blind to the tilt's band.
    let mut seating = epw_cycle::seating::SeatingConfig::default();
    seating.actuators[0].n_bands = 0;
    let blind = epw_tools::sim::DaemonSetup::for_scenario(&case.scenario, case.kind).with_seating(seating);
    let r = run_case_with(&spec, &case, blind).unwrap();
    assert!(r.violations[at("speed_above_seat_band")] > 1000, "{:?}", r.violations);
    let runaway = spec_of(&format!("{base}[[fault]]\nkind = \"seat_runaway\"\nstart_s = 2.0\nduration_s = 1.0\n"));
    let r = run_case(&runaway, &runaway.case(0).unwrap()).unwrap();
    assert!(r.violations[at("actuator_moving_while_driving")] > 100, "{:?}", r.violations);
}

/// `stop_beyond_distance` and `fault_reaction_late` at the envelope's
/// edge (issue 25's fault sweep): within the envelope an EmergencyStop
/// judged against the flat's stopping bound can fail (a daemon braking at
/// a third of the shaper's deceleration is counted); on 14° down, steeper
/// than the chair holds, the shipped daemon's stop runs past that bound
/// and is reported (`beyond_envelope:` before the bound), not counted; and
/// on that slope a joystick glitch shorter than its bound is not late
/// because RollBack stops the chair seconds later.
#[test]
fn an_emergency_stop_beyond_the_envelope_is_reported_apart_and_a_later_roll_back_is_no_late_reaction() {
    use epw_tools::sim::sweep::{INVARIANTS, METRICS, Spec, run_case, run_case_with};
    let at = |name: &str| INVARIANTS.iter().position(|n| *n == name).unwrap();
    let metric = |r: &epw_tools::sim::sweep::CaseResult, name: &str| r.metrics[METRICS.iter().position(|n| *n == name).unwrap()].clone();
    let spec_text = "name = \"e\"\nbase = \"b.toml\"\nseed = 1\n[[vary]]\nkey = \"controller\"\ngrid = [\"clf-observer\"]\n";
    let base = |slope: f64, fault: &str, drives: &str| {
        format!(
            "duration_s = 6.0\n[ground]\nslope_deg = {slope}\n[[joystick]]\nt_s = 0.3\nx = 0.0\ny = 1.0\n[[joystick]]\nt_s = 3.8\nposition = \"C\"\n{fault}[plant]\ndrives = \"{drives}\"\n"
        )
    };
    let e_stop = "[[fault]]\nkind = \"emergency_stop\"\nstart_s = 1.9\nduration_s = 0.05\n";
    // Flat: the shipped daemon within the bound; one braking at a third of
    // the shaper's deceleration counted (native drives: with CiA 402 ones
    // the drive's own quick stop brakes).
    let spec = Spec::parse(spec_text, &base(0.0, e_stop, "epw")).unwrap();
    let case = spec.case(0).unwrap();
    let r = run_case(&spec, &case).unwrap();
    assert_eq!(r.violations.iter().sum::<u64>(), 0, "{:?}", r.violations);
    let soft = epw_control::ShaperLimits { emergency_decel_m_s2: case.scenario.shaping.max_accel_m_s2 / 3.0, ..case.scenario.shaping };
    let weak =
        epw_tools::sim::DaemonSetup::for_scenario(&case.scenario, case.kind).with_profiles(epw_cycle::profiles::ProfileSet::single(soft));
    let r = run_case_with(&spec, &case, weak).unwrap();
    assert_eq!(r.violations[at("stop_beyond_distance")], 1, "{:?} {}", r.violations, metric(&r, "stop_bound_m"));
    // 14° down: past the flat's bound, reported, not counted.
    let spec = Spec::parse(spec_text, &base(-14.0, e_stop, "cia402")).unwrap();
    let r = run_case(&spec, &spec.case(0).unwrap()).unwrap();
    let (dist, bound) = (metric(&r, "stop_distance_m"), metric(&r, "stop_bound_m"));
    eprintln!("an EmergencyStop on 14° down: {dist} m against the flat's bound {bound}");
    let flat_bound: f64 = bound.strip_prefix("beyond_envelope:").expect("reported beyond the envelope").parse().unwrap();
    assert!(dist.parse::<f64>().unwrap() > flat_bound, "{dist} {bound}");
    assert_eq!(r.violations[at("stop_beyond_distance")], 0, "{:?}", r.violations);
    // On the same 14°: a 50 ms joystick glitch at 0.1 s needs no reaction,
    // and RollBack (the slope's, the chair beyond what it holds) stops it
    // seconds later.
    let glitch = "[[fault]]\nkind = \"stop_joystick\"\nstart_s = 0.1\nduration_s = 0.05\n";
    let spec = Spec::parse(spec_text, &base(-14.0, glitch, "cia402")).unwrap();
    let r = run_case(&spec, &spec.case(0).unwrap()).unwrap();
    eprintln!("a joystick glitch on 14°: first fault {}, reaction {:?}", metric(&r, "first_fault"), metric(&r, "reaction_s"));
    assert_eq!(metric(&r, "first_fault"), "RollBack");
    assert_eq!(r.violations[at("fault_reaction_late")], 0, "{:?}", r.violations);
}
