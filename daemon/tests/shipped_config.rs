//! The shipped `config/epwd.toml` is valid, names every key the daemon has,
//! and its values are the defaults (so the comments document the truth).

use epwd::service::DaemonConfig;
use std::path::PathBuf;
use std::process::Command;

#[test]
fn shipped_config_is_complete_valid_and_the_defaults() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/epwd.toml");
    let loaded = DaemonConfig::load_with_env(Some(&path), Some(Default::default())).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(loaded, DaemonConfig::default(), "config/epwd.toml shows the defaults");
    let text: toml::Table = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let defaults: toml::Table = toml::from_str(&toml::to_string(&DaemonConfig::default()).unwrap()).unwrap();
    for (section, keys) in &defaults {
        if keys.is_array() {
            // The profiles: a list, the same as the defaults' (checked above).
            assert!(text.get(section).is_some_and(|v| v.is_array()), "[[{section}]] missing");
            continue;
        }
        let shipped = text.get(section).and_then(|v| v.as_table()).unwrap_or_else(|| panic!("[{section}] missing"));
        for key in keys.as_table().unwrap().keys() {
            assert!(shipped.contains_key(key), "config/epwd.toml lacks {section}.{key}");
        }
    }
}

#[test]
fn check_config_prints_the_effective_configuration() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/epwd.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_epwd")).arg("check-config").arg(&path).output().unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("valid") && s.contains("feedback_timeout_ms = 5.0"), "{s}");
    let bad = std::env::temp_dir().join(format!("epwd-bad-{}.toml", std::process::id()));
    std::fs::write(&bad, "[supervisor]\nfeedback_timeout_ms = 0.1\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_epwd")).arg("check-config").arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("supervisor.feedback_timeout_ms") && e.contains(&bad.display().to_string()), "{e}");
}

/// A reader that closes the pipe early ends the one-shot commands quietly
/// (SIGPIPE, as cat), never with a panic's backtrace.
#[test]
fn a_closed_stdout_pipe_is_not_a_panic() {
    use std::io::Read;
    use std::process::Stdio;
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/epwd.toml");
    let mut child =
        Command::new(env!("CARGO_BIN_EXE_epwd")).args(["check-config", cfg]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    let _ = child.wait().unwrap();
    assert!(!err.contains("panicked"), "{err}");
}

/// Issue 13: the reproduced unstable pair (5 ms, observer 600 rad/s) is
/// refused by `epwd check-config` with the key and the loop's figure.
#[test]
fn the_reproduced_unstable_pair_is_refused_by_check_config() {
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/epwd.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_epwd"))
        .args(["check-config", cfg])
        .env("EPWD_CYCLE__PERIOD_MS", "5")
        .env("EPWD_CLF__OBSERVER_BANDWIDTH_RAD_S", "600")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("clf.observer_bandwidth_rad_s") && err.contains("L·T = 3.000"), "{err}");
    // The shipped configuration passes and says its margins.
    let o = Command::new(env!("CARGO_BIN_EXE_epwd")).args(["check-config", cfg]).output().unwrap();
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("CLF 0.025, observer 0.025"), "{out}");
}

/// `[drives]`: the shipped section is the default, and every bad value is
/// refused naming its key (CiA 402 with open loop too).
#[test]
fn drives_section_refuses_what_a_chair_cannot_run() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/epwd.toml");
    let shipped = DaemonConfig::load_with_env(Some(&path), Some(Default::default())).unwrap();
    assert_eq!(shipped.drives, epw_cycle::cia402::DrivesConfig::default());
    let dir = std::env::temp_dir().join(format!("epwd-drives-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (text, key) in [
        ("[drives]\nprotocol = \"canopen\"\n", "protocol"),
        ("[drives]\nprotocol = \"cia402\"\n[cycle]\ncontroller = \"open-loop\"\n", "drives.protocol"),
        ("[drives]\nheartbeat_consumer_ms = 30\n", "drives.heartbeat_consumer_ms"),
        ("[drives]\nmax_torque_per_mille = 0\n", "drives.max_torque_per_mille"),
        ("[drives]\ngear_ratio = -1.0\n", "drives.gear_ratio"),
        ("[drives]\nnode_ids = [2, 3]\n", "node_ids"),
    ] {
        let f = dir.join("bad.toml");
        std::fs::write(&f, text).unwrap();
        let e = DaemonConfig::load_with_env(Some(&f), Some(Default::default())).unwrap_err().to_string();
        assert!(e.contains(key), "{text:?}: {e}");
    }
    let f = dir.join("ok.toml");
    std::fs::write(&f, "[drives]\nprotocol = \"cia402\"\n").unwrap();
    assert_eq!(
        DaemonConfig::load_with_env(Some(&f), Some(Default::default())).unwrap().drives.protocol,
        epw_cycle::cia402::DriveProtocol::Cia402
    );
    let _ = std::fs::remove_dir_all(&dir);
}
