//! `cargo xtask deb`: the Debian package `epwd_<version>_<arch>.deb`,
//! staged file by file from `debian/` and the build, and packed with
//! `dpkg-deb`, then checked by lintian.
//!
//! Why not `cargo deb` or a debhelper `debian/` tree: cargo-deb would be
//! one more tool compiled in every fresh gate (minutes on 2 cores, and a
//! crate graph of its own to audit), and debhelper wants a source package
//! (`dpkg-buildpackage`, a `debian/rules`) for what is here a copy of a
//! dozen files. Staging them by hand keeps every path of the package in
//! one list ([`stage`]) a reviewer can read against the README's install
//! block, which the systemd guest's test checks it replaces. What debhelper
//! would add is done here: stripped binaries, man pages gzipped with `-9n`,
//! `md5sums`, `Installed-Size`, the libc version the binaries need (from
//! their symbol versions, as dpkg-shlibdeps reads them), every mtime at
//! the commit's time (`SOURCE_DATE_EPOCH`) so the package is reproducible.

use crate::{cargo, root, run};
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace's version (the package's).
fn version() -> Result<String> {
    let text = std::fs::read_to_string(root().join("Cargo.toml"))?;
    let section = text.split("[workspace.package]").nth(1).context("Cargo.toml has no [workspace.package]")?;
    section
        .lines()
        .take_while(|l| !l.starts_with('['))
        .find_map(|l| l.strip_prefix("version = \"").and_then(|v| v.split('"').next()))
        .map(str::to_string)
        .context("Cargo.toml's [workspace.package] has no version")
}

fn output(what: &str, cmd: &mut Command) -> Result<String> {
    let out = cmd.output().with_context(|| format!("cannot run {what}"))?;
    if !out.status.success() {
        bail!("{what} failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

fn copy(from: &Path, to: &Path, mode: u32) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::create_dir_all(to.parent().unwrap())?;
    std::fs::copy(from, to).with_context(|| format!("cannot copy {} to {}", from.display(), to.display()))?;
    std::fs::set_permissions(to, std::fs::Permissions::from_mode(mode))?;
    Ok(())
}

fn write(to: &Path, bytes: &[u8], mode: u32) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::create_dir_all(to.parent().unwrap())?;
    std::fs::write(to, bytes).with_context(|| format!("cannot write {}", to.display()))?;
    std::fs::set_permissions(to, std::fs::Permissions::from_mode(mode))?;
    Ok(())
}

/// `gzip -9n` of a file into `to` (no name, no time in the header).
fn gzip(from: &Path, to: &Path) -> Result<()> {
    let out = Command::new("gzip").args(["-9n", "-c"]).arg(from).output().context("cannot run gzip")?;
    if !out.status.success() {
        bail!("gzip {} failed", from.display());
    }
    write(to, &out.stdout, 0o644)
}

/// The highest GLIBC_x.y symbol version the binaries need: their
/// dependency `libc6 (>= x.y)`.
fn glibc_needed(bins: &[PathBuf]) -> Result<String> {
    let mut best = (2u32, 17u32);
    for b in bins {
        let text = output("objdump -T", Command::new("objdump").arg("-T").arg(b))?;
        for word in text.split_whitespace() {
            if let Some(v) = word.strip_prefix("GLIBC_").or_else(|| word.strip_prefix("(GLIBC_").map(|w| w.trim_end_matches(')'))) {
                let mut it = v.split('.').map(|x| x.parse::<u32>().unwrap_or(0));
                let ver = (it.next().unwrap_or(0), it.next().unwrap_or(0));
                best = best.max(ver);
            }
        }
    }
    Ok(format!("{}.{}", best.0, best.1))
}

/// Whether a binary links libgcc_s (Rust's unwinder on glibc).
fn links_libgcc(bin: &Path) -> Result<bool> {
    Ok(output("objdump -p", Command::new("objdump").arg("-p").arg(bin))?.lines().any(|l| l.contains("NEEDED") && l.contains("libgcc_s")))
}

/// Stages the package's tree under `dir` from the release build.
fn stage(dir: &Path, version: &str, arch: &str) -> Result<()> {
    let r = root();
    let rel = r.join("target/release");
    let bins = ["epwd", "epw", "epw-plant"];
    let mut staged = Vec::new();
    for b in bins {
        let to = dir.join("usr/bin").join(b);
        copy(&rel.join(b), &to, 0o755)?;
        // As dh_strip: debug symbols and notes off.
        run(
            &format!("strip {b}"),
            Command::new("strip").args(["--strip-unneeded", "--remove-section=.comment", "--remove-section=.note"]).arg(&to),
        )?;
        staged.push(to);
    }
    // The service and what systemd makes for it.
    copy(&r.join("systemd/epwd@.service"), &dir.join("usr/lib/systemd/system/epwd@.service"), 0o644)?;
    copy(&r.join("systemd/epwd.sysusers"), &dir.join("usr/lib/sysusers.d/epwd.conf"), 0o644)?;
    copy(&r.join("systemd/epwd.tmpfiles"), &dir.join("usr/lib/tmpfiles.d/epwd.conf"), 0o644)?;
    copy(&r.join("systemd/epwd.catalog"), &dir.join("usr/lib/systemd/catalog/epwd.catalog"), 0o644)?;
    copy(&r.join("config/epwd.toml"), &dir.join("etc/epwd/epwd.toml"), 0o644)?;
    // Documentation: where the unit's Documentation= points.
    let doc = dir.join("usr/share/doc/epwd");
    copy(&r.join("README.md"), &doc.join("README.md"), 0o644)?;
    for e in std::fs::read_dir(r.join("docs"))? {
        let p = e?.path();
        if p.extension().is_some_and(|x| x == "md") {
            copy(&p, &doc.join("docs").join(p.file_name().unwrap()), 0o644)?;
        }
    }
    std::fs::create_dir_all(doc.join("docs"))?;
    run("cp -r docs/img", Command::new("cp").arg("-r").arg(r.join("docs/img")).arg(doc.join("docs/img")))?;
    run("chmod the figures", Command::new("find").arg(doc.join("docs/img")).args(["-type", "f", "-exec", "chmod", "0644", "{}", "+"]))?;
    copy(&r.join("systemd/80-can0.network"), &doc.join("examples/80-can0.network"), 0o644)?;
    copy(&r.join("debian/copyright"), &doc.join("copyright"), 0o644)?;
    gzip(&r.join("debian/changelog"), &doc.join("changelog.gz"))?;
    copy(&r.join("debian/lintian-overrides"), &dir.join("usr/share/lintian/overrides/epwd"), 0o644)?;
    // Man pages and completions, from the clap definitions.
    let man_src = r.join("target/deb/man");
    let _ = std::fs::remove_dir_all(&man_src);
    run("epw manpages", Command::new(rel.join("epw")).arg("manpages").arg("--out").arg(&man_src))?;
    for e in std::fs::read_dir(&man_src)? {
        let p = e?.path();
        gzip(&p, &dir.join("usr/share/man/man1").join(format!("{}.gz", p.file_name().unwrap().to_string_lossy())))?;
    }
    for b in bins {
        for (shell, path) in [
            ("bash", format!("usr/share/bash-completion/completions/{b}")),
            ("zsh", format!("usr/share/zsh/vendor-completions/_{b}")),
            ("fish", format!("usr/share/fish/vendor_completions.d/{b}.fish")),
        ] {
            let script = Command::new(rel.join("epw")).args(["completions", shell, "--bin", b]).output()?;
            if !script.status.success() {
                bail!("epw completions {shell} --bin {b} failed");
            }
            write(&dir.join(path), &script.stdout, 0o644)?;
        }
    }
    // The control files.
    let mut depends = format!("libc6 (>= {})", glibc_needed(&staged)?);
    if links_libgcc(&staged[0])? {
        depends.push_str(", libgcc-s1 (>= 4.2)");
    }
    // systemd runs it (sysusers, tmpfiles, the unit). (init-system-helpers,
    // whose deb-systemd-invoke the prerm stops it with, is essential.)
    depends.push_str(", systemd");
    let size_kb = output("du", Command::new("du").args(["-sk", "--apparent-size"]).arg(dir))?;
    let size_kb = size_kb.split_whitespace().next().unwrap_or("0").to_string();
    let control = std::fs::read_to_string(r.join("debian/control"))?
        .replace("@VERSION@", version)
        .replace("@ARCH@", arch)
        .replace("@INSTALLED_SIZE@", &size_kb)
        .replace("@DEPENDS@", &depends);
    let ctl = dir.join("DEBIAN");
    write(&ctl.join("control"), control.as_bytes(), 0o644)?;
    copy(&r.join("debian/conffiles"), &ctl.join("conffiles"), 0o644)?;
    for s in ["postinst", "prerm", "postrm"] {
        copy(&r.join("debian").join(s), &ctl.join(s), 0o755)?;
    }
    let sums = output(
        "md5sums",
        Command::new("sh")
            .arg("-c")
            .arg("find . -type f ! -path './DEBIAN/*' ! -path './etc/*' -printf '%P\\0' | LC_ALL=C sort -z | xargs -0 md5sum")
            .current_dir(dir),
    )?;
    write(&ctl.join("md5sums"), sums.as_bytes(), 0o644)?;
    Ok(())
}

/// Builds the package into `target/deb/`; returns its path.
pub fn build() -> Result<PathBuf> {
    let r = root();
    let version = version()?;
    let changelog = std::fs::read_to_string(r.join("debian/changelog"))?;
    if !changelog.starts_with(&format!("epwd ({version})")) {
        bail!("debian/changelog's first entry is not version {version} (Cargo.toml's)");
    }
    run("cargo build --release -p epwd -p epw-tools", cargo().args(["build", "--release", "-p", "epwd", "-p", "epw-tools"]))?;
    let arch = output("dpkg --print-architecture", Command::new("dpkg").arg("--print-architecture"))?.trim().to_string();
    let out = r.join("target/deb");
    let tree = out.join("root");
    if tree.exists() {
        std::fs::remove_dir_all(&tree)?;
    }
    std::fs::create_dir_all(&tree)?;
    stage(&tree, &version, &arch)?;
    // 0755 directories whatever the umask.
    run("chmod the directories", Command::new("find").arg(&tree).args(["-type", "d", "-exec", "chmod", "0755", "{}", "+"]))?;
    let epoch =
        output("git log -1 --format=%ct", Command::new("git").args(["log", "-1", "--format=%ct"]).current_dir(&r))?.trim().to_string();
    run(
        "touch the tree at the commit's time",
        Command::new("find").arg(&tree).args(["-exec", "touch", "-h", "-d", &format!("@{epoch}"), "{}", "+"]),
    )?;
    let deb = out.join(format!("epwd_{version}_{arch}.deb"));
    run(
        "dpkg-deb --build",
        Command::new("dpkg-deb").args(["--root-owner-group", "-Zxz", "--build"]).arg(&tree).arg(&deb).env("SOURCE_DATE_EPOCH", &epoch),
    )?;
    eprintln!("xtask: built {}", deb.display());
    Ok(deb)
}

/// lintian on the package: every tag printed; any warning or error not in
/// `debian/lintian-overrides` (each kept one explained there) fails.
pub fn lint(deb: &Path) -> Result<()> {
    if !crate::vm::have("lintian") {
        crate::apt_install(&["lintian"])?;
    }
    run(
        "lintian (fails on a warning or an error)",
        Command::new("lintian")
            .args(["--fail-on", "error,warning", "--display-info", "--show-overrides", "--tag-display-limit", "0"])
            .arg(deb),
    )
}
