//! Issue 27, part 2: a run as MCAP, read by the `mcap` and
//! `mcap-ros2-support` Python readers (no one here wrote them; `cargo xtask
//! test` installs them in `target/py`, `EPW_PYTHON` names another Python):
//! every channel decodes with its ROS 2 schema and its values are the
//! CSV's and the candump log's (`tools/tests/mcap_check.py`).

use std::path::{Path, PathBuf};
use std::process::Command;

const SCENARIO: &str = "duration_s = 2.0\n[ground]\nslope_deg = 4.0\n[[joystick]]\nt_s = 0.2\nposition = \"NE\"\n[[disturbance]]\nmotor = \"L\"\ntorque_nm = 1.0\nstart_s = 1.0\nduration_s = 0.5\n";

fn python() -> String {
    let venv = concat!(env!("CARGO_MANIFEST_DIR"), "/../target/py/bin/python3");
    std::env::var("EPW_PYTHON").unwrap_or_else(|_| if Path::new(venv).exists() { venv.to_string() } else { "python3".into() })
}

#[test]
fn a_simulated_run_as_mcap_decodes_in_the_mcap_readers_to_the_csvs_values() {
    let dir = std::env::temp_dir().join(format!("epw-mcap-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("s.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let out: PathBuf = dir.join("out");
    let st = Command::new(env!("CARGO_BIN_EXE_epw"))
        .args(["simulate", "--controller", "clf", "--mcap", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .arg("--candump")
        .arg(dir.join("bus.log"))
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let py = python();
    let check = Command::new(&py)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/mcap_check.py"))
        .arg(out.join("clf.mcap"))
        .arg("--csv")
        .arg(out.join("clf.csv"))
        .arg("--candump")
        .arg(dir.join("bus.log"))
        .output()
        .unwrap_or_else(|e| panic!("{py}: {e} (`cargo xtask test` makes target/py with mcap and mcap-ros2-support)"));
    let text = format!("{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));
    eprintln!("{text}");
    assert!(check.status.success(), "the MCAP readers disagree with the CSV:\n{text}");
    for topic in ["/odom: 2000 messages", "/joint_states: 2000 messages", "/wheel_command: 2000 messages", "/can: "] {
        assert!(text.contains(topic), "{topic} not in\n{text}");
    }
    // The console's live recording: candump on the wall clock (since the
    // epoch), the rows on the emulator's. Aligned by the offset the
    // console measures, /can shares the rows' timeline.
    let epoch = 1_765_000_000.0;
    let shifted: String = std::fs::read_to_string(dir.join("bus.log"))
        .unwrap()
        .lines()
        .map(|l| match l.strip_prefix('(').and_then(|r| r.split_once(')')) {
            Some((ts, rest)) => format!("({:.6}){rest}\n", ts.parse::<f64>().unwrap() + epoch),
            None => format!("{l}\n"),
        })
        .collect();
    std::fs::write(dir.join("bus-wall.log"), shifted).unwrap();
    let rows = epw_mcap::rows_from_csv(&std::fs::read_to_string(out.join("clf.csv")).unwrap()).unwrap();
    epw_mcap::write_run_aligned(&dir.join("live.mcap"), &rows, Some(&dir.join("bus-wall.log")), epoch).unwrap();
    let check = Command::new(&py)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/mcap_check.py"))
        .arg(dir.join("live.mcap"))
        .arg("--csv")
        .arg(out.join("clf.csv"))
        .arg("--candump")
        .arg(dir.join("bus-wall.log"))
        .args(["--can-offset", &format!("{epoch}")])
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));
    eprintln!("aligned (live): {text}");
    assert!(check.status.success() && text.contains("/can: "), "{text}");
    // One case of a shipped sweep again, with its traces: the CSV and the MCAP beside it.
    let case = dir.join("case");
    let st = Command::new(env!("CARGO_BIN_EXE_epw"))
        .args(["sweep", "--spec", concat!(env!("CARGO_MANIFEST_DIR"), "/../config/sweeps/faults.toml"), "--case", "7", "--mcap", "--out"])
        .arg(&case)
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let kind = if case.join("clf.mcap").exists() { "clf" } else { "clf-observer" };
    let check = Command::new(&py)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/mcap_check.py"))
        .arg(case.join(format!("{kind}.mcap")))
        .arg("--csv")
        .arg(case.join(format!("{kind}.csv")))
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));
    eprintln!("sweep --case 7 --mcap: {text}");
    assert!(check.status.success() && text.contains("/odom: 6000 messages"), "{text}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(case.join("summary.json")).unwrap()).unwrap();
    let toml = std::fs::read(case.join("case-7.toml")).unwrap();
    assert_eq!(summary["provenance"]["inputs"]["case_scenario_sha256"], epwd::provenance::sha256_hex(&toml).as_str());
    // Commissioning's recorded bus, then that recording replayed with
    // another configuration: the bus as /can, each differing cycle as
    // /replay/difference, the replay's CSV row for row.
    let comm = dir.join("comm");
    std::fs::create_dir_all(&comm).unwrap();
    std::fs::write(comm.join("c.toml"), "[cycle]\ncounts_per_rev = 65536\n").unwrap();
    let st = Command::new(env!("CARGO_BIN_EXE_epw"))
        .args(["commission", "--stage", "blocks", "--yes", "--mcap", "--simulate"])
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/commission/chair-b.toml"))
        .arg("--config")
        .arg(comm.join("c.toml"))
        .arg("--out")
        .arg(&comm)
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let log = comm.join("commission-blocks.log");
    let st = Command::new(env!("CARGO_BIN_EXE_epw"))
        .arg("replay")
        .arg(&log)
        .arg("--csv")
        .arg(comm.join("diff.csv"))
        .arg("--mcap")
        .arg(comm.join("replay.mcap"))
        .output()
        .unwrap();
    assert_eq!(
        st.status.code(),
        Some(1),
        "the defaults differ from the recording's configuration: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    for (mcap, extra) in [("commission-blocks.mcap", None), ("replay.mcap", Some(comm.join("diff.csv")))] {
        let mut c = Command::new(&py);
        c.arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/mcap_check.py")).arg(comm.join(mcap)).arg("--candump").arg(&log);
        if let Some(d) = &extra {
            c.arg("--replay-csv").arg(d);
        }
        let check = c.output().unwrap();
        let text = format!("{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));
        eprintln!("{mcap}: {text}");
        assert!(check.status.success() && text.contains("/can: ") && (extra.is_none() || text.contains("/replay/difference: ")), "{text}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
