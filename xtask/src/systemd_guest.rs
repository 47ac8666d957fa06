//! The second guest: the same PREEMPT_RT kernel and vcan, with Debian's
//! systemd as PID 1, so the bench installs epwd as the README says (the
//! unit, sysusers, tmpfiles, the config, a `.netdev` that makes vcan0 in
//! place of can0) and tests it under a real service manager
//! (`tests/tests/systemd.rs`).
//!
//! - packages: systemd, udev, mount and the libraries they link (the list
//!   [`PACKAGES`]; a check below fails the build, naming the library, if a
//!   Debian update adds one), fetched with `apt-get download` into
//!   `target/vm/systemd-debs`, unpacked with `dpkg -x` and merged into one
//!   `/usr` (Debian 12's packages still ship `/lib` and `/bin`);
//! - no maintainer script runs: what they would do is done here (the root
//!   user, a fixed machine id, `default.target`), the rest by systemd at
//!   boot (systemd-sysusers makes the system users from `sysusers.d`);
//! - a first stage in busybox loads the kernel modules (the same list and
//!   order as the vcan guest), copies the tree into a tmpfs and
//!   `switch_root`s to `/usr/lib/systemd/systemd`: systemd's sandboxing
//!   (ProtectSystem=, PrivateTmp=) needs a real mount as `/`, which the
//!   initramfs is not;
//! - `epw-bench.service` mounts the checkout over 9p at its host path,
//!   runs the job and prints `EPW-GUEST-EXIT=<status>` on the serial
//!   console, as the other guest's init does, then powers off.

use crate::vm::{self, Guest};
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// What the systemd guest unpacks, beyond the vcan guest's kernel,
/// busybox and can-utils: systemd and udev with what they link.
pub const PACKAGES: &[&str] = &[
    "systemd",
    "libsystemd-shared",
    "libsystemd0",
    "udev",
    "libudev1",
    "mount",
    "coreutils",
    "libattr1",
    "libgmp10",
    "libacl1",
    "libapparmor1",
    "libaudit1",
    "libaudit-common",
    "libblkid1",
    "libc6",
    "libgcc-s1",
    "gcc-12-base",
    "libcap-ng0",
    "libcap2",
    "libcrypt1",
    "libgcrypt20",
    "libgpg-error0",
    "libip4tc2",
    "libkmod2",
    "liblz4-1",
    "liblzma5",
    "libmount1",
    "libpam0g",
    "libpcre2-8-0",
    "libseccomp2",
    "libselinux1",
    "libssl3",
    "libzstd1",
    "libsmartcols1",
    "libuuid1",
    "zlib1g",
    // dpkg, to install epwd's package as a chair's computer would (dpkg -i),
    // and what it runs: GNU tar (dpkg-deb's control archive), ldconfig.
    "dpkg",
    "tar",
    "libmd0",
    "libbz2-1.0",
    "libc-bin",
    // The node exporter whose textfile collector reads epwd's metrics.
    "prometheus-node-exporter",
];

/// The programs whose libraries must all be in the guest.
const CHECKED: &[&str] = &[
    "usr/lib/systemd/systemd",
    "usr/lib/systemd/systemd-journald",
    "usr/lib/systemd/systemd-udevd",
    "usr/lib/systemd/systemd-networkd",
    "usr/lib/systemd/systemd-shutdown",
    "usr/bin/systemctl",
    "usr/bin/journalctl",
    "usr/bin/systemd-sysusers",
    "usr/bin/systemd-tmpfiles",
    "usr/bin/systemd-analyze",
    "usr/bin/udevadm",
    "usr/bin/mount",
    "usr/bin/install",
    "usr/bin/dpkg",
    "usr/bin/dpkg-deb",
    "usr/bin/tar",
    "usr/bin/prometheus-node-exporter",
];

/// Units the guest has no use for, masked (no logins, no getty on the
/// serial console the bench reads, no ldconfig or hwdb rebuild).
const MASKED: &[&str] = &[
    "getty@.service",
    "serial-getty@.service",
    "console-getty.service",
    "systemd-logind.service",
    "systemd-firstboot.service",
    "ldconfig.service",
    "systemd-hwdb-update.service",
    "systemd-journal-catalog-update.service",
    "systemd-update-done.service",
    "systemd-pstore.service",
    "systemd-networkd-wait-online.service",
    "getty-static.service",
    "proc-sys-fs-binfmt_misc.automount",
];

const STAGE1_INIT: &str = r#"#!/bin/busybox sh
/bin/busybox mkdir -p /proc /sys /dev /newroot
/bin/busybox mount -t proc proc /proc
/bin/busybox mount -t devtmpfs dev /dev
for m in $(/bin/busybox cat /modules.order); do /bin/busybox insmod /modules/$m || echo "insmod $m failed"; done
/bin/busybox mount -t tmpfs -o mode=0755,size=1200m root /newroot
/bin/busybox cp -a /sysroot/. /newroot/
/bin/busybox umount /proc
exec /bin/busybox switch_root /newroot /usr/lib/systemd/systemd
"#;

const BENCH_UNIT: &str = r#"[Unit]
Description=epw bench job (the systemd guest)
After=basic.target systemd-journald.service systemd-udev-trigger.service
Wants=systemd-udev-trigger.service

[Service]
Type=simple
ExecStart=/bin/sh /usr/lib/epw-bench/bench.sh
StandardOutput=tty
StandardError=tty
TTYPath=/dev/ttyS0
TimeoutStartSec=infinity

[Install]
WantedBy=multi-user.target
"#;

const BENCH_SH: &str = r#"#!/bin/sh
# The bench job under systemd: the checkout over 9p at its host path, then
# the job; its status on the serial console, then power off.
export PATH=/usr/bin:/usr/sbin
for a in $(cat /proc/cmdline); do
  case "$a" in epw_root=*) epw_root=${a#epw_root=} ;; epw_job=*) epw_job=${a#epw_job=} ;; esac
done
mkdir -p "$epw_root"
mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000,cache=none host0 "$epw_root" || echo "EPW-GUEST: 9p mount failed"
export HOME=/root TMPDIR=/tmp EPW_GUEST=1 EPW_SYSTEMD_GUEST=1
cd "$epw_root"
echo "EPW-GUEST-READY"
sh "$epw_job"
rc=$?
sync
echo "EPW-GUEST-EXIT=$rc"
busybox poweroff -f
"#;

fn sh(what: &str, cmd: &mut Command) -> Result<()> {
    let st = cmd.status().with_context(|| format!("cannot run {what}"))?;
    if !st.success() {
        bail!("{what} failed ({st})");
    }
    Ok(())
}

/// [`PACKAGES`] and everything they depend on (`apt-cache depends
/// --recurse`, Depends and Pre-Depends, every alternative): dpkg checks its
/// whole database at each install, so the guest holds the closure, each
/// package in it recorded as installed ([`dpkg_database`]). The node
/// exporter is unpacked beside dpkg, not in its database.
fn closure() -> Result<Vec<String>> {
    let roots: Vec<&str> = PACKAGES.iter().copied().filter(|p| *p != OUTSIDE_DPKG).collect();
    let ask = || {
        Command::new("apt-cache")
            .args([
                "depends",
                "--recurse",
                "--no-recommends",
                "--no-suggests",
                "--no-conflicts",
                "--no-breaks",
                "--no-replaces",
                "--no-enhances",
            ])
            .args(&roots)
            .output()
    };
    let mut out = ask().context("apt-cache depends")?;
    if !out.status.success() || out.stdout.is_empty() {
        sh("apt-get update", Command::new("apt-get").args(["update", "-qq"]))?;
        out = ask()?;
    }
    let mut all: std::collections::BTreeSet<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| !l.starts_with(' ') && !l.starts_with('<'))
        .map(|l| l.trim().to_string())
        .collect();
    all.insert(OUTSIDE_DPKG.to_string());
    Ok(all.into_iter().filter(|p| !p.is_empty()).collect())
}

/// The one package unpacked beside dpkg's database.
const OUTSIDE_DPKG: &str = "prometheus-node-exporter";

fn download(debs: &Path) -> Result<()> {
    std::fs::create_dir_all(debs)?;
    let have: Vec<String> = std::fs::read_dir(debs)?.flatten().map(|e| e.file_name().to_string_lossy().to_string()).collect();
    let all = closure()?;
    let wanted: Vec<&str> = all.iter().map(String::as_str).filter(|p| !have.iter().any(|f| f.starts_with(&format!("{p}_")))).collect();
    if wanted.is_empty() {
        return Ok(());
    }
    vm::apt_download(debs, &wanted)
}

/// Moves `/bin`, `/sbin`, `/lib`, `/lib64` into `/usr` and leaves symlinks,
/// as Debian's merged `/usr` has them.
fn merge_usr(tree: &Path) -> Result<()> {
    for d in ["bin", "sbin", "lib", "lib64"] {
        let top = tree.join(d);
        let usr = tree.join("usr").join(d);
        std::fs::create_dir_all(&usr)?;
        if top.is_dir() && !top.is_symlink() {
            sh("cp -a", Command::new("cp").arg("-a").arg(format!("{}/.", top.display())).arg(&usr))?;
            std::fs::remove_dir_all(&top)?;
        }
        if !top.exists() {
            std::os::unix::fs::symlink(format!("usr/{d}"), &top)?;
        }
    }
    Ok(())
}

/// Fails, naming the library, if a checked program links one that the tree
/// does not hold (the host's loader resolves them with the tree's
/// directories first; one found elsewhere is missing in the guest).
fn check_libraries(tree: &Path) -> Result<()> {
    let dirs = [tree.join("usr/lib/x86_64-linux-gnu"), tree.join("usr/lib/x86_64-linux-gnu/systemd"), tree.join("usr/lib/systemd")];
    let path = dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(":");
    let mut missing = Vec::new();
    for p in CHECKED {
        let bin = resolve_in(tree, &tree.join(p));
        if !bin.exists() {
            bail!("the systemd guest has no {p}: a package of systemd_guest::PACKAGES moved it");
        }
        let out = Command::new("ldd").arg(&bin).env("LD_LIBRARY_PATH", &path).output()?;
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            let lib = line.split_whitespace().next().unwrap_or("");
            let resolved = line.split("=>").nth(1).and_then(|r| r.split_whitespace().next()).unwrap_or("");
            if line.contains("not found") || (resolved.starts_with('/') && !resolved.starts_with(&tree.display().to_string())) {
                missing.push(format!("{p}: {lib}"));
            }
        }
    }
    if !missing.is_empty() {
        bail!("the systemd guest lacks libraries (add their packages to systemd_guest::PACKAGES): {}", missing.join("; "));
    }
    Ok(())
}

/// `path` with its symbolic links followed inside `tree` (an absolute
/// target is the tree's, not the host's).
fn resolve_in(tree: &Path, path: &Path) -> PathBuf {
    let mut p = path.to_path_buf();
    for _ in 0..16 {
        match std::fs::read_link(&p) {
            Ok(t) if t.is_absolute() => p = tree.join(t.strip_prefix("/").unwrap_or(&t)),
            Ok(t) => p = p.parent().map(|d| d.join(&t)).unwrap_or(t),
            Err(_) => break,
        }
    }
    p
}

fn write(tree: &Path, path: &str, text: &str) -> Result<()> {
    let p = tree.join(path);
    std::fs::create_dir_all(p.parent().unwrap())?;
    std::fs::write(&p, text).with_context(|| format!("write {}", p.display()))
}

fn link(tree: &Path, path: &str, to: &str) -> Result<()> {
    let p = tree.join(path);
    std::fs::create_dir_all(p.parent().unwrap())?;
    let _ = std::fs::remove_file(&p);
    std::os::unix::fs::symlink(to, &p).with_context(|| format!("symlink {}", p.display()))
}

/// dpkg's database as the installer would have left it: every unpacked
/// package `install ok installed` (its control stanza from the .deb), with
/// its file list, so that `dpkg -i` of epwd's package checks its
/// dependencies against what the guest really holds.
fn dpkg_database(tree: &Path, debs: &Path) -> Result<()> {
    let db = tree.join("var/lib/dpkg");
    for d in ["info", "updates", "triggers", "alternatives"] {
        std::fs::create_dir_all(db.join(d))?;
    }
    std::fs::write(db.join("available"), "")?;
    let mut status = String::new();
    let mut names: Vec<PathBuf> =
        std::fs::read_dir(debs)?.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "deb")).collect();
    names.sort();
    for deb in names {
        let out = Command::new("dpkg-deb").arg("-f").arg(&deb).output().context("dpkg-deb -f")?;
        if !out.status.success() {
            bail!("dpkg-deb -f {} failed", deb.display());
        }
        let fields = String::from_utf8_lossy(&out.stdout).to_string();
        let package = fields.lines().find_map(|l| l.strip_prefix("Package: ")).context("a .deb without Package")?.trim().to_string();
        // The node exporter is unpacked for the test beside dpkg's back (its
        // own Pre-Depends, init-system-helpers, needs perl): not in the
        // database, which dpkg checks whole at every install.
        if package == OUTSIDE_DPKG {
            continue;
        }
        let arch = fields.lines().find_map(|l| l.strip_prefix("Architecture: ")).unwrap_or("all").trim().to_string();
        let mut stanza = String::new();
        for l in fields.lines() {
            stanza.push_str(l);
            stanza.push('\n');
            if l.starts_with("Package: ") {
                stanza.push_str("Status: install ok installed\n");
            }
        }
        status.push_str(&stanza);
        status.push('\n');
        let list = Command::new("dpkg-deb").arg("--fsys-tarfile").arg(&deb).output()?;
        let files =
            Command::new("tar").arg("-t").stdin(std::process::Stdio::piped()).stdout(std::process::Stdio::piped()).spawn().and_then(
                |mut c| {
                    use std::io::Write;
                    c.stdin.take().unwrap().write_all(&list.stdout)?;
                    c.wait_with_output()
                },
            )?;
        let mut paths = String::new();
        for f in String::from_utf8_lossy(&files.stdout).lines() {
            let f = f.trim_start_matches('.').trim_end_matches('/');
            paths.push_str(if f.is_empty() { "/." } else { f });
            paths.push('\n');
        }
        let key = if arch == "all" { package } else { format!("{package}:{arch}") };
        // dpkg names a Multi-Arch: same package's files with its arch, others without.
        let same = fields.lines().any(|l| l.trim() == "Multi-Arch: same");
        let base = if same { key } else { key.split(':').next().unwrap_or(&key).to_string() };
        std::fs::write(db.join("info").join(format!("{base}.list")), paths)?;
    }
    std::fs::write(db.join("status"), status)?;
    Ok(())
}

/// Fetches, unpacks and builds the systemd guest (cached under `target/vm`).
pub fn prepare(root: &Path) -> Result<Guest> {
    // The kernel, busybox and can-utils: the vcan guest's.
    let base = vm::prepare(root)?;
    let dir = root.join("target/vm");
    let debs = dir.join("systemd-debs");
    download(&debs)?;
    let work = dir.join("systemd-initramfs");
    if work.exists() {
        std::fs::remove_dir_all(&work)?;
    }
    let tree = work.join("sysroot");
    std::fs::create_dir_all(&tree)?;
    for e in std::fs::read_dir(&debs)?.flatten() {
        sh("dpkg -x", Command::new("dpkg").arg("-x").arg(e.path()).arg(&tree))?;
    }
    merge_usr(&tree)?;
    dpkg_database(&tree, &debs)?;
    let x = dir.join("root");
    std::fs::copy(x.join("bin/busybox"), tree.join("usr/bin/busybox"))?;
    // busybox for what systemd's packages do not bring (sh, cp, sleep,
    // install, ...); systemd's own programs keep their names.
    let applets = Command::new(tree.join("usr/bin/busybox")).arg("--list").output()?;
    for a in String::from_utf8_lossy(&applets.stdout).lines() {
        let (bin, sbin) = (tree.join("usr/bin").join(a), tree.join("usr/sbin").join(a));
        if !bin.exists() && !bin.is_symlink() && !sbin.exists() && !sbin.is_symlink() {
            std::os::unix::fs::symlink("busybox", &bin)?;
        }
    }
    for b in ["candump", "cansend", "cangen", "canbusload", "canplayer"] {
        std::fs::copy(x.join(format!("usr/bin/{b}")), tree.join(format!("usr/bin/{b}")))?;
    }
    check_libraries(&tree)?;

    // What the maintainer scripts and the installer would have left.
    write(&tree, "etc/passwd", "root:x:0:0:root:/root:/bin/sh\nnobody:x:65534:65534:nobody:/nonexistent:/usr/sbin/nologin\n")?;
    // udev's postinst adds these system groups, which its rules name.
    write(&tree, "etc/group", "root:x:0:\nkvm:x:994:\nrender:x:993:\nsgx:x:992:\ninput:x:995:\nnogroup:x:65534:\n")?;
    write(&tree, "etc/shadow", "root:*:19000:0:99999:7:::\nnobody:*:19000:0:99999:7:::\n")?;
    write(&tree, "etc/gshadow", "root:*::\nkvm:!::\nrender:!::\nsgx:!::\ninput:!::\nnogroup:*::\n")?;
    write(&tree, "etc/machine-id", "e9c7d1a3b5f24c6d8e0f1a2b3c4d5e6f\n")?;
    write(&tree, "etc/hostname", "epw-guest\n")?;
    write(
        &tree,
        "etc/os-release",
        "PRETTY_NAME=\"epw bench guest (Debian 12 packages)\"\nNAME=\"Debian GNU/Linux\"\nID=debian\nVERSION_ID=\"12\"\n",
    )?;
    write(&tree, "etc/fstab", "")?;
    std::fs::create_dir_all(tree.join("root"))?;
    std::fs::create_dir_all(tree.join("tmp"))?;
    std::fs::create_dir_all(tree.join("var/tmp"))?;
    link(&tree, "etc/systemd/system/default.target", "/usr/lib/systemd/system/multi-user.target")?;
    for u in MASKED {
        link(&tree, &format!("etc/systemd/system/{u}"), "/dev/null")?;
    }
    write(&tree, "etc/systemd/system/epw-bench.service", BENCH_UNIT)?;
    link(&tree, "etc/systemd/system/multi-user.target.wants/epw-bench.service", "/etc/systemd/system/epw-bench.service")?;
    write(&tree, "usr/lib/epw-bench/bench.sh", BENCH_SH)?;

    // The first stage: modules, then the tree into a tmpfs, then systemd.
    for d in ["bin", "modules"] {
        std::fs::create_dir_all(work.join(d))?;
    }
    std::fs::copy(x.join("bin/busybox"), work.join("bin/busybox"))?;
    let modules = dir.join("initramfs/modules");
    for e in std::fs::read_dir(&modules)?.flatten() {
        std::fs::copy(e.path(), work.join("modules").join(e.file_name()))?;
    }
    std::fs::copy(dir.join("initramfs/modules.order"), work.join("modules.order"))?;
    let init = work.join("init");
    std::fs::write(&init, STAGE1_INIT)?;
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&init, std::fs::Permissions::from_mode(0o755))?;
    let initrd = dir.join("systemd-initramfs.cpio");
    sh(
        "cpio (the systemd guest)",
        Command::new("sh").arg("-c").arg(format!("find . -print | cpio -o -H newc --quiet > {}", initrd.display())).current_dir(&work),
    )?;
    Ok(base.with_initrd(initrd, "systemd.show_status=error systemd.log_level=info"))
}
