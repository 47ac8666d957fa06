//! epwd's CANopen start-up configuration applied to python-canopen's
//! `LocalNode` (an SDO server no one here wrote) loaded from the drive's
//! shipped EDS (issue 25): the master runs as in the cycle, its SDO
//! requests answered by the LocalNode; afterwards the LocalNode's
//! dictionary holds every value the master meant to write, and the two
//! values the master reads (rated current and torque) came from the EDS.
//! The script is tests/cia402_localnode.py; `cargo xtask test` installs
//! canopen into `target/py`, `EPW_PYTHON` names another Python.

use can_proto::Frame;
use can_proto::canopen::epw402::NODE_R;
use can_proto::canopen::{CobKind, NmtCommand, classify, nmt};
use epw_cycle::cia402::startup::Transfer;
use epw_cycle::cia402::{Cia402Master, MasterCommand, MasterConfig, Outbox, Phase};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};

fn hex(f: &Frame) -> String {
    let mut s = String::new();
    can_proto::encode::write_cansend(&mut s, f).unwrap();
    s
}

fn unhex(s: &str) -> Frame {
    can_proto::log::parse_cansend(s).ok().and_then(|f| f.to_frame()).unwrap_or_else(|| panic!("not ID#HEX: {s}"))
}

#[test]
fn the_masters_start_up_configures_python_canopens_local_node_from_the_eds() {
    let venv = concat!(env!("CARGO_MANIFEST_DIR"), "/../target/py/bin/python3");
    let python = std::env::var("EPW_PYTHON").unwrap_or_else(|_| if Path::new(venv).exists() { venv.to_string() } else { "python3".into() });
    let mut child = Command::new(&python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/cia402_localnode.py"))
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/../plant-emulator/eds/epw-drive.eds"))
        .arg(NODE_R.to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{python} is needed for the LocalNode check ({e}): `cargo xtask test` makes target/py with canopen"));
    let mut to = child.stdin.take().unwrap();
    let mut from = BufReader::new(child.stdout.take().unwrap());
    let mut ask = |line: &str| -> String {
        writeln!(to, "{line}").unwrap();
        to.flush().unwrap();
        let mut answer = String::new();
        from.read_line(&mut answer).unwrap();
        assert!(!answer.is_empty(), "the LocalNode script ended (is canopen installed in {python}?)");
        answer.trim().to_string()
    };

    // The master for the right drive only (the left is left out of the
    // bus: its link waits for a boot-up that never comes).
    let mut master = Cia402Master::new(MasterConfig::default());
    let mut out = Outbox::default();
    let mut t = 0.0;
    let mut answered = 0;
    let cmd = MasterCommand::default();
    for period in 0..2000 {
        master.step(t, &cmd, &mut out);
        for f in out.frames() {
            match classify(f.id) {
                // The reset: the LocalNode's NMT slave does not send a
                // boot-up of its own here; the bench gives the master one.
                Some(CobKind::Nmt) if NmtCommand::decode(f) == Some((NmtCommand::ResetCommunication, NODE_R)) => {
                    master.hear(&nmt::heartbeat(NODE_R, can_proto::NmtState::BootUp), t);
                }
                Some(CobKind::SdoRx(n)) if n == NODE_R => {
                    let answer = ask(&hex(f));
                    assert_ne!(answer, "none", "no answer to {}", hex(f));
                    master.hear(&unhex(&answer), t);
                    answered += 1;
                }
                _ => {}
            }
        }
        // Its heartbeat, as the configured producer would send it.
        if period % 10 == 0 {
            master.hear(&nmt::heartbeat(NODE_R, can_proto::NmtState::PreOperational), t);
        }
        t += 1e-3;
        if master.links[0].phase == Phase::Running {
            break;
        }
    }
    assert_eq!(master.links[0].phase, Phase::Running, "start-up finished: {:?}", master.links[0]);
    assert_eq!(master.links[0].fault, None, "no transfer refused");
    let transfers = master.startup(0).to_vec();
    assert_eq!(answered, transfers.len());
    let mut last = BTreeMap::new();
    for x in &transfers {
        if let Transfer::Write { index, sub, value, .. } = *x {
            last.insert((index, sub), value);
        }
    }
    for ((index, sub), value) in &last {
        let got = ask(&format!("get {index:04X} {sub}"));
        assert_eq!(got, value.to_string(), "LocalNode {index:#06x}:{sub} holds {got}, the master wrote {value}");
    }
    assert_eq!((master.links[0].rated_current_a, master.links[0].rated_torque_nm), (20.0, 57.8), "read from the EDS's defaults");
    let missing = ask("get 2000 0");
    assert_eq!(missing, "abort 0x06020000", "an object not in the EDS");
    writeln!(to, "quit").unwrap();
    drop(to);
    assert!(child.wait().unwrap().success());
    eprintln!("LocalNode: {} transfers answered, {} objects hold what the master wrote", answered, last.len());
}
