//! The contract's E2E is AUTOSAR E2E Profile 1, held to an implementation
//! no one here wrote: PyPI's `autosar-e2e` (module `e2e`; `cargo xtask
//! test` installs it in `target/py` beside cantools, `EPW_PYTHON` names
//! another Python). For every protected message of the table and every
//! counter 0 … 14: what can-proto writes passes `e2e_p01_check`; what
//! `e2e_p01_protect` writes passes can-proto's check with that counter;
//! and a frame with one bit flipped fails both.

use can_proto::{defs, e2e};
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
}

/// A frame's payload for case `k`: every byte but the CRC drawn, the
/// counter in byte 1's low nibble.
fn payload(def: &defs::MessageDef, k: u32, counter: u8) -> [u8; 8] {
    let mut x = 0x9E37_79B9u32 ^ (def.id as u32).wrapping_mul(0x85EB_CA6B) ^ k.wrapping_mul(0xC2B2_AE35);
    let mut d = [0u8; 8];
    for b in d.iter_mut().take(def.dlc as usize) {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        *b = x as u8;
    }
    d[1] = (d[1] & 0xF0) | counter;
    d
}

#[test]
fn every_protected_message_and_counter_is_profile_1_both_ways() {
    let protected: Vec<&defs::MessageDef> = defs::ALL.iter().filter(|d| d.data_id.is_some()).collect();
    assert!(protected.len() >= 11, "{}", protected.len());
    let (mut check, mut protect, mut expect) = (Vec::new(), Vec::new(), Vec::new());
    for def in &protected {
        let id = def.data_id.unwrap();
        let n = def.dlc as usize;
        for counter in 0..=14u8 {
            for k in 0..4 {
                let mut ours = payload(def, k, counter);
                e2e::protect(def, &mut ours, counter);
                check.push(serde_json::json!({"id": def.id, "data_id": id, "data": hex(&ours[..n])}));
                expect.push(true);
                // One bit flipped (in the data, then in the CRC): refused by both.
                let mut bad = ours;
                bad[1 + (k as usize % (n - 1))] ^= 1 << (counter % 8);
                check.push(serde_json::json!({"id": def.id, "data_id": id, "data": hex(&bad[..n])}));
                expect.push(false);
                assert!(e2e::check(def, &bad[..n]).is_err(), "{}: a flipped bit passed can-proto", def.name);
                let theirs = payload(def, k + 100, counter);
                protect.push((def, counter, serde_json::json!({"id": def.id, "data_id": id, "data": hex(&theirs[..n])})));
            }
        }
    }
    let job = serde_json::json!({"check": check, "protect": protect.iter().map(|p| p.2.clone()).collect::<Vec<_>>()});
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/e2e_p01_check.py");
    let venv = concat!(env!("CARGO_MANIFEST_DIR"), "/../target/py/bin/python3");
    let python = std::env::var("EPW_PYTHON").unwrap_or_else(|_| if Path::new(venv).exists() { venv.to_string() } else { "python3".into() });
    let mut child = Command::new(&python)
        .arg(script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{python} is needed for the E2E check ({e}): `cargo xtask test` makes target/py with autosar-e2e"));
    child.stdin.take().unwrap().write_all(job.to_string().as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "the autosar-e2e check with {python} failed (`cargo xtask test` installs autosar-e2e in target/py): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let checked: Vec<bool> = v["checked"].as_array().unwrap().iter().map(|b| b.as_bool().unwrap()).collect();
    assert_eq!(checked.len(), expect.len());
    for (i, (got, want)) in checked.iter().zip(&expect).enumerate() {
        assert_eq!(got, want, "e2e_p01_check of {} is {got}, want {want}", check[i]);
    }
    let theirs = v["protected"].as_array().unwrap();
    assert_eq!(theirs.len(), protect.len());
    for ((def, counter, job), t) in protect.iter().zip(theirs) {
        let data = unhex(t.as_str().unwrap());
        assert_eq!(e2e::check(def, &data), Ok(*counter), "{}: autosar-e2e wrote {t} for {job}", def.name);
    }
    eprintln!(
        "E2E Profile 1: {} protected messages x 15 counters x 4 payloads: {} frames written by can-proto pass e2e_p01_check, {} written by e2e_p01_protect pass can-proto, {} with a bit flipped fail both",
        protected.len(),
        expect.iter().filter(|e| **e).count(),
        protect.len(),
        expect.iter().filter(|e| !**e).count()
    );
}
