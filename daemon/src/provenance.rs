//! What a result was made by and from: the version and commit of the
//! build (`epwd --version`, `epw --version`), and the SHA-256 of the input
//! files, which every `summary.json` and every black-box record carries, so
//! a figure or a fault can be traced to the code and the configuration that
//! made it (`sha256sum FILE` gives the same hex).

use sha2::{Digest, Sha256};

/// The package version.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
/// The commit built (40 hex digits, `-modified` when the work tree
/// differed from it), or `unknown` (daemon/build.rs).
pub const COMMIT: &str = env!("EPW_COMMIT");
/// `--version`'s text: `0.1.0 (commit <hex>)`.
pub const LONG_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), " (commit ", env!("EPW_COMMIT"), ")");

/// The SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    let mut s = String::with_capacity(64);
    for b in d {
        s.push(char::from_digit((b >> 4) as u32, 16).unwrap_or('0'));
        s.push(char::from_digit((b & 15) as u32, 16).unwrap_or('0'));
    }
    s
}

/// The SHA-256 of a file's bytes, or the error naming it.
pub fn sha256_file(path: &std::path::Path) -> std::io::Result<String> {
    std::fs::read(path).map(|b| sha256_hex(&b)).map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", path.display())))
}

/// The provenance block of a result: version, commit and each input's
/// SHA-256 by its role (`"scenario"`, `"spec"`, `"config"`, …).
pub fn block(inputs: &[(&str, &str)]) -> serde_json::Value {
    let mut m = serde_json::Map::new();
    for (k, v) in inputs {
        m.insert(format!("{k}_sha256"), serde_json::Value::String(v.to_string()));
    }
    serde_json::json!({ "version": VERSION, "commit": COMMIT, "inputs": m })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hash_is_sha256sums() {
        // Against coreutils' sha256sum, an implementation no one here wrote.
        let dir = std::env::temp_dir().join(format!("epw-sha-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (n, text) in [&b""[..], b"abc", &[0x5au8; 1000][..], include_bytes!("../../config/epwd.toml")].iter().enumerate() {
            let p = dir.join(format!("f{n}"));
            std::fs::write(&p, text).unwrap();
            let out = std::process::Command::new("sha256sum").arg(&p).output().expect("sha256sum (coreutils)");
            let theirs = String::from_utf8_lossy(&out.stdout).split_whitespace().next().unwrap_or("").to_string();
            assert_eq!(sha256_file(&p).unwrap(), theirs, "input {n}");
        }
        assert_eq!(sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(sha256_file(&dir.join("none")).unwrap_err().to_string().contains("none"));
    }

    #[test]
    fn the_version_names_the_commit() {
        assert!(LONG_VERSION.starts_with(VERSION));
        let c = COMMIT.trim_end_matches("-modified");
        assert!(c == "unknown" || (c.len() == 40 && c.bytes().all(|b| b.is_ascii_hexdigit())), "{COMMIT}");
        let b = block(&[("config", "ab")]);
        assert_eq!(b["inputs"]["config_sha256"], "ab");
        assert_eq!(b["commit"], COMMIT);
    }
}
