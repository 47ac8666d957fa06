//! The ROS 2 bridge against a DDS implementation no one here wrote
//! (issue 27): Eclipse Cyclone DDS's Python binding (PyPI `cyclonedds`, in
//! `target/py`, which `cargo xtask test` makes) publishes `/cmd_vel` and
//! `/speed_scale` and subscribes `/odom`, `/tf`, `/joint_states`,
//! `/battery_state` and `/diagnostics` with the ROS 2 type names and QoS;
//! the bridge (`epw-ros2`'s core and node) runs in `ros2_sim` beside the
//! daemon's scan cycle and the plant emulator in lockstep, paced on the
//! wall clock. All three processes run in a network namespace of their own
//! whose only interface is loopback (multicast on), so discovery and data
//! never leave this host.
//!
//! What it proves (docs/ros2.md): a 0.5 m/s, 20 Hz command is followed
//! within the shaper's bound; the stick preempts in the cycle it is heard;
//! killing the publisher (SIGKILL) stops the chair, the stop beginning
//! within 0.5 s of the last command; `/odom` over a loop of more than 10 m
//! stays within 1 % of the distance of PlantTruth; `/odom` and `/tf` at
//! 50 Hz; every topic decodes in Cyclone; nothing was refused anywhere.

use epw_control::ShaperLimits;
use epw_control::shaping::Axis;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn python() -> PathBuf {
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/py/bin/python3");
    std::env::var_os("EPW_PYTHON").map(PathBuf::from).unwrap_or(venv)
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {v}"))
}

#[test]
fn a_cyclone_dds_peer_drives_the_chair_through_the_bridge() {
    let py = python();
    let probe = Command::new(&py).args(["-c", "import cyclonedds.domain"]).output();
    assert!(
        probe.as_ref().is_ok_and(|o| o.status.success()),
        "{} has no cyclonedds: `cargo xtask test` installs it into target/py ({probe:?})",
        py.display()
    );
    let dir = std::env::temp_dir().join(format!("epw-ros2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("ros2");
    let sim = env!("CARGO_BIN_EXE_ros2_sim");
    // The namespace: loopback up with multicast (SPDP's 239.255.0.1 routed
    // to it), Cyclone told to use it. Domain 42: nobody else's.
    let script = format!(
        r#"set -e
ip link set lo up
ip link set lo multicast on
ip route add 224.0.0.0/4 dev lo
export CYCLONEDDS_URI='<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="lo" multicast="true"/></Interfaces></General></Domain></CycloneDDS>'
cd {scripts}
{sim} --out {d}/sim.json --domain 42 --max-s 100 > {d}/sim.log 2>&1 &
SIM=$!
{py} observer.py 42 {d}/observer.json > {d}/observer.log 2>&1 &
OBS=$!
{py} cmd_vel_pub.py 42 > {d}/publisher.log 2>&1 &
PUB=$!
rc=0
wait $SIM || rc=$?
kill -TERM $OBS
wait $OBS || rc=$?
prc=0
wait $PUB || prc=$?
echo "publisher exit $prc"
exit $rc
"#,
        scripts = scripts.display(),
        d = dir.display(),
        py = py.display(),
    );
    let out = Command::new("unshare").args(["--map-root-user", "--net", "sh", "-c", &script]).output().expect("unshare (util-linux)");
    let log = |n: &str| std::fs::read_to_string(dir.join(n)).unwrap_or_default();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the run failed ({}):\n{stdout}{}\nsim: {}\nobserver: {}\npublisher: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr),
        log("sim.log"),
        log("observer.log"),
        log("publisher.log")
    );
    assert!(stdout.contains("publisher exit 137"), "the publisher was not killed by SIGKILL: {stdout}");
    let sim: Value = serde_json::from_str(&log("sim.json")).unwrap();
    let obs: Value = serde_json::from_str(&log("observer.json")).unwrap();

    // Nothing refused on any side.
    let (e, b, n) = (&sim["epwd"], &sim["bridge"], &sim["node"]);
    assert_eq!((f(e, "rejected"), f(b, "rejected"), f(b, "counter_errors"), f(b, "odometry_implausible")), (0.0, 0.0, 0.0, 0.0), "{sim:#}");
    assert_eq!((f(n, "take_errors"), f(n, "publish_errors")), (0.0, 0.0), "{n}");
    // 34 s at 20 Hz from the publisher: every one crossed (a few may
    // share a 20 ms slot: merged, never lost as a stop).
    assert!(f(e, "valid_autonomy") >= 600.0 && f(e, "valid_autonomy") == f(b, "autonomy_frames"), "{e} {b}");
    assert!(f(e, "valid_speed_scale") > 500.0, "/speed_scale did not cross: {e}");

    // The hand-over, and the following of 0.5 m/s within the shaper's
    // time for the step (and the brakes' 150 ms).
    let l = ShaperLimits::default();
    let ramp_s = Axis::default().plan(0.5, l.max_accel_m_s2, l.max_jerk_m_s3).total_s();
    let follow_s = f(&sim, "reached_0_49_at_s") - f(&sim, "engaged_at_s");
    eprintln!("followed 0.5 m/s in {follow_s:.3} s (the shaper's step: {ramp_s:.3} s)");
    assert!(follow_s <= ramp_s + 0.25, "{follow_s} s to follow 0.5 m/s");
    assert!(f(&sim, "engaged_at_s") - f(&sim, "t0_s") < 0.5, "{sim:#}");

    // The stick preempts in the cycle it is heard.
    let p = &sim["preempt"];
    assert_eq!((p["was_engaged"].as_bool(), p["engaged"].as_bool()), (Some(true), Some(false)), "{p}");
    assert!(f(p, "reference_accel") < 0.0, "the reference did not turn toward the stick: {p}");
    assert_eq!(f(e, "preempted"), 1.0);
    assert_eq!(f(e, "engaged"), 2.0, "handed over twice (before and after the preemption)");

    // Killed: the stop begins within 0.5 s of the last command, and ends
    // within the shaper's stop.
    let begin = f(&sim, "stop_begin_s") - f(&sim, "last_command_s");
    let rest = f(&sim, "rest_at_s") - f(&sim, "stop_begin_s");
    eprintln!("publisher killed: the stop began {begin:.3} s after the last command, at rest {rest:.3} s later");
    assert!(begin <= 0.5 && begin > 0.3, "the stop began {begin} s after the last command");
    assert!(rest <= ramp_s + 0.1, "{rest} s to rest");
    assert_eq!(f(e, "stale"), 1.0);
    assert_eq!(sim["ready"].as_bool(), Some(true), "{}", sim["state"]);

    // /odom against PlantTruth: interpolated at each stamp, the position
    // error within 1 % of the distance travelled (+5 mm: the bus's 1 mm
    // and the stamp's one cycle), over more than 10 m.
    let truth: Vec<[f64; 5]> = sim["truth"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let r = r.as_array().unwrap();
            [0, 1, 2, 3, 4].map(|i| r[i].as_f64().unwrap())
        })
        .collect();
    let at = |t: f64| -> [f64; 5] {
        let k = truth.partition_point(|r| r[0] < t).clamp(1, truth.len() - 1);
        let (a, b) = (truth[k - 1], truth[k]);
        let s = ((t - a[0]) / (b[0] - a[0])).clamp(0.0, 1.0);
        [0, 1, 2, 3, 4].map(|i| a[i] + s * (b[i] - a[i]))
    };
    let odom = obs["odom"].as_array().unwrap();
    let mut worst = 0.0f64;
    let mut travelled = 0.0;
    for o in odom {
        let o = o.as_array().unwrap();
        assert_eq!((o[6].as_str(), o[7].as_str()), (Some("odom"), Some("base_link")));
        let (t, x, y) = (o[0].as_f64().unwrap(), o[1].as_f64().unwrap(), o[2].as_f64().unwrap());
        let tr = at(t);
        let err = (x - tr[1]).hypot(y - tr[2]);
        travelled = tr[4];
        assert!(
            err <= 0.01 * tr[4] + 0.005,
            "t {t:.3}: /odom ({x:.4}, {y:.4}), truth ({:.4}, {:.4}): {err:.4} m after {:.2} m",
            tr[1],
            tr[2],
            tr[4]
        );
        worst = worst.max(err / tr[4].max(1.0));
    }
    eprintln!("/odom: {} poses over {travelled:.2} m, the worst error {:.3} % of the distance", odom.len(), 100.0 * worst);
    assert!(travelled > 10.0, "only {travelled} m");

    // Rates: /odom and /tf at 50 Hz (their stamps), every topic decoded.
    let rate = |k: &str| {
        let v = obs[k].as_array().unwrap();
        let (a, b) = (v[0][0].as_f64().unwrap(), v[v.len() - 1][0].as_f64().unwrap());
        (v.len() - 1) as f64 / (b - a)
    };
    let (ro, rt) = (rate("odom"), rate("tf"));
    eprintln!("/odom at {ro:.2} Hz, /tf at {rt:.2} Hz, /joint_states {} messages", obs["joint_states"].as_array().unwrap().len());
    assert!(ro >= 49.5 && rt >= 49.5, "/odom {ro} Hz, /tf {rt} Hz");
    let tf = &obs["tf"][0];
    assert_eq!((tf[1].as_str(), tf[2].as_str()), (Some("odom"), Some("base_link")));
    let js = obs["joint_states"].as_array().unwrap();
    assert!(js.len() > 1000 && js.iter().all(|j| j[1] == serde_json::json!(["wheel_right_joint", "wheel_left_joint"])));
    let bat = obs["battery_state"].as_array().unwrap();
    assert!(bat.len() >= 20, "{} /battery_state", bat.len());
    let last = bat.last().unwrap();
    assert!((last[0].as_f64().unwrap() - 24.0).abs() < 1.5 && last[3].as_bool() == Some(true), "{last}");
    let diag = obs["diagnostics"].as_array().unwrap();
    eprintln!("Cyclone's invalid samples (instance states, not data): {}", obs["invalid_samples"]);
    // Every one after epwd's first DaemonStatus (one sent at the very start
    // says STALE, and reaches the observer when discovery was quick): epwd's
    // supervisor OK (Ready or Driving) and the bridge's; among them the
    // autonomy driving.
    for d in diag.iter().skip_while(|d| d[0][0].as_i64() == Some(3)) {
        assert_eq!(
            (d[0][1].as_str(), d[0][0].as_i64(), d[1][1].as_str(), d[1][0].as_i64()),
            (Some("epwd: supervisor"), Some(0), Some("epw-ros2: bridge"), Some(0)),
            "{d}"
        );
    }
    let driving =
        diag.iter().filter(|d| d[0][2].as_str() == Some("Driving") && d[0][3]["autonomy_engaged"].as_str() == Some("true")).count();
    assert!(driving >= 10, "{driving} /diagnostics with the autonomy driving");
    let _ = std::fs::remove_dir_all(&dir);
}
