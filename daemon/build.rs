//! Stamps the build with the commit it was built from (`EPW_COMMIT`):
//! `epwd --version`, the black box's records and the tools' `summary.json`
//! carry it. From the environment when set (a package built from a
//! tarball), else from git (`-modified` when the work tree differs from
//! it), else `unknown`.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new("git").arg("-C").arg(&root).args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    println!("cargo:rerun-if-env-changed=EPW_COMMIT");
    let commit = match std::env::var("EPW_COMMIT") {
        Ok(c) if !c.trim().is_empty() => c.trim().to_string(),
        _ => match git(&["rev-parse", "HEAD"]) {
            Some(head) if head.len() == 40 => {
                // Re-run when HEAD moves or the index changes.
                if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
                    for f in ["HEAD", "index"] {
                        println!("cargo:rerun-if-changed={dir}/{f}");
                    }
                    if let Some(r) = git(&["symbolic-ref", "-q", "HEAD"]) {
                        println!("cargo:rerun-if-changed={dir}/{r}");
                    }
                }
                let clean = Command::new("git")
                    .arg("-C")
                    .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
                    .args(["diff", "--quiet", "HEAD", "--"])
                    .status()
                    .map(|s| s.success())
                    .unwrap_or(true);
                if clean { head } else { format!("{head}-modified") }
            }
            _ => "unknown".to_string(),
        },
    };
    println!("cargo:rustc-env=EPW_COMMIT={commit}");
}
