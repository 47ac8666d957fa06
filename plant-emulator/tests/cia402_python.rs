//! python-canopen, a CANopen master and SDO client no one here wrote,
//! against the emulated CiA 402 drives (issue 25): every object of the
//! shipped EDS read and written over SDO as the EDS says (values, lengths,
//! access, HighLimit), a TPDO remapped by python-canopen's own `save()`,
//! `BaseNode402` bringing both drives to Operation enabled in cyclic
//! synchronous torque, every mapped value checked against what the drive
//! sensed, quick stop to rest, an under-voltage fault with its EMCY and a
//! fault reset back to Operation enabled. The script is
//! tests/cia402_python.py; `cargo xtask test` installs canopen (pinned)
//! into `target/py` beside cantools, `EPW_PYTHON` names another Python.

use std::path::Path;
use std::process::Command;

#[test]
fn python_canopen_drives_the_emulated_cia402_drives() {
    let venv = concat!(env!("CARGO_MANIFEST_DIR"), "/../target/py/bin/python3");
    let python = std::env::var("EPW_PYTHON").unwrap_or_else(|_| if Path::new(venv).exists() { venv.to_string() } else { "python3".into() });
    let out = Command::new(&python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/cia402_python.py"))
        .arg(env!("CARGO_BIN_EXE_epw-cia402-bench"))
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/eds/epw-drive.eds"))
        .output()
        .unwrap_or_else(|e| {
            panic!("{python} is needed for the python-canopen check ({e}): `cargo xtask test` makes target/py with canopen")
        });
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "the python-canopen check with {python} failed (`cargo xtask test` installs canopen in target/py):\n{stderr}"
    );
    let summary: serde_json::Value = serde_json::from_slice(out.stdout.trim_ascii()).expect("the script's JSON summary");
    eprintln!("python-canopen: {summary}");
    // Every object of the EDS, both nodes; the numbers fail if the EDS or
    // the script loses objects.
    // (a variable is a section of an index or sub-index with no sub-index
    // sections of its own: `[1000]`, `[1018sub1]`, not `[1018]`).
    let sections: Vec<&str> = include_str!("../eds/epw-drive.eds")
        .lines()
        .filter_map(|l| l.strip_prefix('[')?.strip_suffix(']'))
        .filter(|s| s.as_bytes().first().is_some_and(u8::is_ascii_hexdigit) && u16::from_str_radix(&s[..4.min(s.len())], 16).is_ok())
        .collect();
    let variables = sections.iter().filter(|s| !sections.iter().any(|o| o.starts_with(&format!("{s}sub")))).count();
    assert!(variables > 50, "{variables} variables in the EDS");
    assert_eq!(summary["sdo_reads"].as_u64().unwrap(), 2 * variables as u64, "{summary}: both nodes, every variable");
    assert!(summary["sdo_writes"].as_u64().unwrap() > 20, "{summary}");
    assert!(summary["sdo_aborts"].as_u64().unwrap() > 20, "{summary}");
    assert!(summary["pdo_values"].as_u64().unwrap() >= 10, "{summary}");
    assert_eq!(summary["remapped"], serde_json::json!(["0x6078", "0x6064"]));
    assert!(!stderr.contains("refused:"), "the bench refused a line python-canopen sent:\n{stderr}");
}
