//! `epw-plant run` refuses bad files before touching the bus: the file, the
//! key and the reason, exit status 2.

use std::process::Command;

#[test]
fn bad_config_and_scenario_files_exit_2_with_file_and_key() {
    let dir = std::env::temp_dir().join(format!("epw-plant-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("--config", "bad-config.toml", "period_ms = 50.0\n", "`period_ms`"),
        ("--config", "unknown.toml", "pace = true\n", "`pace`"),
        ("--scenario", "bad-fault.toml", "duration_s = 5.0\n[[fault]]\nkind = \"melt\"\nstart_s = 1.0\nduration_s = 1.0\n", "fault[0]"),
        ("--scenario", "bad-slope.toml", "duration_s = 5.0\n[ground]\nslope_deg = 95.0\n", "`ground.slope_deg`"),
    ];
    for (flag, name, text, key) in cases {
        let f = dir.join(name);
        std::fs::write(&f, text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_epw-plant")).args(["run", "--interface", "vcan-none", flag]).arg(&f).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(&f.display().to_string()) && err.contains(key), "{name}: {err}");
    }
}
