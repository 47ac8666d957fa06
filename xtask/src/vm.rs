//! The PREEMPT_RT guest bench: a small virtual machine with a kernel that has
//! vcan, built from Debian packages and booted under `qemu-system-x86_64
//! -accel tcg`, in which the vcan tests, `epwd`, `epw-plant` and `candump`
//! run against a real kernel CAN stack where the host has none.
//!
//! - packages (`linux-image-6.1.0-*-rt-amd64`, the newest; `busybox-static`,
//!   `can-utils`, `rt-tests`) are fetched with `apt-get download` into
//!   `target/vm/debs` and unpacked with `dpkg -x`;
//! - the initramfs holds busybox, can-utils, cyclictest, the host's glibc
//!   and loader, the kernel modules (CAN, virtio, 9p, in the order
//!   `modinfo -F depends` gives) and an `/init` that mounts the checkout over
//!   9p at the same absolute path, makes `vcan0`, runs the job and prints
//!   `EPW-GUEST-EXIT=<status>`;
//! - a job is a shell script in `target/vm/`; its exit status is the guest's.

use anyhow::{Context, Result, bail};
use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// What every bench job does first in the guest: large socket buffers for
/// candump, no address-space randomisation (so TCG's translated code stays
/// valid from one process to the next), and a short warm-up run of both
/// binaries, so the first test does not pay TCG's translation stalls.
pub const GUEST_PREAMBLE: &str = r#"echo 16777216 > /proc/sys/net/core/rmem_max
echo 16777216 > /proc/sys/net/core/rmem_default
echo 0 > /proc/sys/kernel/randomize_va_space
B=$(pwd)/target/release
mkdir -p /tmp/warm
taskset -c 1 $B/epw-plant run --interface vcan0 --duration-s 3 --config config/guest/plant.toml --control-socket /tmp/warm/p.sock >/dev/null 2>&1 &
sleep 0.3
EPWD_SERVICE__STATUS_SOCKET=/tmp/warm/d.sock taskset -c 0 $B/epwd run --config config/guest/epwd.toml >/dev/null 2>&1 &
W=$!
sleep 2
$B/epw-plant ctl --socket /tmp/warm/p.sock '{"cmd":"joystick","x":0.0,"y":1.0}' >/dev/null 2>&1
sleep 1
kill -TERM $W; wait
"#;

/// A prepared guest.
pub struct Guest {
    /// The workspace root, mounted in the guest at the same path.
    pub root: PathBuf,
    /// `target/vm`.
    pub dir: PathBuf,
    kernel: PathBuf,
    initrd: PathBuf,
}

fn have(cmd: &str) -> bool {
    Command::new("sh").args(["-c", &format!("command -v {cmd} >/dev/null 2>&1")]).status().map(|s| s.success()).unwrap_or(false)
}

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc_geteuid() == 0 }
}

unsafe extern "C" {
    #[link_name = "geteuid"]
    fn libc_geteuid() -> u32;
}

fn sh(what: &str, cmd: &mut Command) -> Result<()> {
    let st = cmd.status().with_context(|| format!("cannot run: {what}"))?;
    if !st.success() {
        bail!("{what} failed ({st})");
    }
    Ok(())
}

fn output(cmd: &mut Command) -> Result<String> {
    let out = cmd.output()?;
    if !out.status.success() {
        bail!("{:?} failed: {}", cmd, String::from_utf8_lossy(&out.stderr));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Installs the host tools the bench needs, or says what to install.
pub fn ensure_host_tools() -> Result<()> {
    let missing: Vec<&str> =
        [("qemu-system-x86_64", "qemu-system-x86"), ("cpio", "cpio"), ("modinfo", "kmod"), ("dpkg", "dpkg"), ("apt-get", "apt")]
            .iter()
            .filter(|(c, _)| !have(c))
            .map(|(_, p)| *p)
            .collect();
    if missing.is_empty() {
        return Ok(());
    }
    if !is_root() || !have("apt-get") {
        bail!(
            "the vcan bench needs these Debian packages, and this host has no vcan of its own: {}\n  install them with: sudo apt-get install -y {}",
            missing.join(" "),
            missing.join(" ")
        );
    }
    eprintln!("xtask vm: installing {}", missing.join(" "));
    sh("apt-get update", Command::new("apt-get").args(["update", "-qq"]))?;
    sh("apt-get install", Command::new("apt-get").args(["install", "-y", "-qq"]).args(&missing).env("DEBIAN_FRONTEND", "noninteractive"))
}

fn newest_rt_kernel() -> Result<String> {
    let search = |_: ()| output(Command::new("apt-cache").args(["search", "--names-only", "^linux-image-6\\.1\\.0-[0-9]+-rt-amd64$"]));
    let mut list = search(())?;
    if list.trim().is_empty() {
        sh("apt-get update", Command::new("apt-get").args(["update", "-qq"]))?;
        list = search(())?;
    }
    let mut names: Vec<(u32, String)> = list
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter_map(|n| {
            n.strip_prefix("linux-image-6.1.0-")
                .and_then(|r| r.strip_suffix("-rt-amd64"))
                .and_then(|v| v.parse().ok())
                .map(|v| (v, n.to_string()))
        })
        .collect();
    names.sort();
    names.pop().map(|(_, n)| n).context("no linux-image-6.1.0-*-rt-amd64 package found by apt-cache search")
}

fn download(debs: &Path) -> Result<()> {
    std::fs::create_dir_all(debs)?;
    let have_kernel = std::fs::read_dir(debs)?.flatten().any(|e| e.file_name().to_string_lossy().starts_with("linux-image-6.1.0-"));
    let mut wanted: Vec<String> = ["busybox-static", "can-utils", "rt-tests"]
        .iter()
        .filter(|p| {
            !std::fs::read_dir(debs)
                .map(|d| d.flatten().any(|e| e.file_name().to_string_lossy().starts_with(&format!("{p}_"))))
                .unwrap_or(false)
        })
        .map(|s| s.to_string())
        .collect();
    if !have_kernel {
        wanted.push(newest_rt_kernel()?);
    }
    if wanted.is_empty() {
        return Ok(());
    }
    eprintln!("xtask vm: apt-get download {}", wanted.join(" "));
    let ok = Command::new("apt-get").arg("download").args(&wanted).current_dir(debs).status()?.success();
    if !ok {
        sh("apt-get update", Command::new("apt-get").args(["update", "-qq"]))?;
        sh("apt-get download", Command::new("apt-get").arg("download").args(&wanted).current_dir(debs))?;
    }
    Ok(())
}

fn norm(m: &str) -> String {
    m.replace('-', "_")
}

/// The modules to load, dependencies first.
fn module_order(moddir: &Path, wanted: &[&str]) -> Result<Vec<PathBuf>> {
    let mut files = BTreeMap::new();
    for e in walk(moddir)? {
        let name = e.file_name().unwrap_or_default().to_string_lossy().to_string();
        if let Some(stem) = name.strip_suffix(".ko") {
            files.insert(norm(stem), e.clone());
        }
    }
    let mut order = Vec::new();
    let mut done = BTreeSet::new();
    fn visit(m: &str, files: &BTreeMap<String, PathBuf>, done: &mut BTreeSet<String>, order: &mut Vec<PathBuf>, depth: u32) -> Result<()> {
        let m = norm(m);
        if done.contains(&m) {
            return Ok(());
        }
        if depth > 32 {
            bail!("module dependency loop at {m}");
        }
        let f = files.get(&m).with_context(|| format!("kernel module {m} not found in the package"))?;
        let deps = output(Command::new("modinfo").args(["-F", "depends"]).arg(f))?;
        for d in deps.trim().split(',').filter(|d| !d.is_empty()) {
            visit(d, files, done, order, depth + 1)?;
        }
        done.insert(m);
        order.push(f.clone());
        Ok(())
    }
    for m in wanted {
        visit(m, &files, &mut done, &mut order, 0)?;
    }
    Ok(order)
}

fn walk(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d)?.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    Ok(out)
}

fn copy_with_libs(bin: &Path, into: &Path, dest: &str) -> Result<()> {
    let d = into.join(dest.trim_start_matches('/'));
    std::fs::create_dir_all(d.parent().unwrap())?;
    std::fs::copy(bin, &d).with_context(|| format!("copy {}", bin.display()))?;
    let ldd = Command::new("ldd").arg(bin).output()?;
    let text = String::from_utf8_lossy(&ldd.stdout);
    for line in text.lines() {
        if line.contains("not found") {
            bail!("{}: a shared library is missing on the host: {line}", bin.display());
        }
        let path = line.split("=>").nth(1).unwrap_or(line).split_whitespace().next().unwrap_or("");
        if path.starts_with('/') {
            let target = into.join(path.trim_start_matches('/'));
            if !target.exists() {
                std::fs::create_dir_all(target.parent().unwrap())?;
                std::fs::copy(path, &target).with_context(|| format!("copy {path}"))?;
            }
        }
    }
    Ok(())
}

const INIT: &str = r#"#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin:/usr/bin:/sbin
mkdir -p /proc /sys /dev /tmp /run
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
mkdir -p /dev/pts /dev/shm
mount -t tmpfs tmp /tmp
mount -t tmpfs run /run
for m in $(cat /modules.order); do insmod /modules/$m || echo "insmod $m failed"; done
mkdir -p "$epw_root"
mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000,cache=none host0 "$epw_root" || echo "EPW-GUEST: 9p mount failed"
ip link set lo up
ip link add dev vcan0 type vcan && ip link set up vcan0
if [ -e /sys/class/net/eth0 ]; then ip link set eth0 up && ip addr add 10.0.2.15/24 dev eth0; fi
export HOME=/tmp TMPDIR=/tmp EPW_GUEST=1
cd "$epw_root"
echo "EPW-GUEST-READY"
sh "$epw_job"
rc=$?
sync
echo "EPW-GUEST-EXIT=$rc"
poweroff -f
"#;

/// Fetches, unpacks and builds the guest (cached under `target/vm`).
pub fn prepare(root: &Path) -> Result<Guest> {
    ensure_host_tools()?;
    let dir = root.join("target/vm");
    let debs = dir.join("debs");
    download(&debs)?;
    let x = dir.join("root");
    if !x.join("boot").exists() {
        std::fs::create_dir_all(&x)?;
        for e in std::fs::read_dir(&debs)?.flatten() {
            sh("dpkg -x", Command::new("dpkg").arg("-x").arg(e.path()).arg(&x))?;
        }
    }
    let kver = std::fs::read_dir(x.join("lib/modules"))?
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .max()
        .context("no kernel modules unpacked")?;
    let kernel = x.join(format!("boot/vmlinuz-{kver}"));
    let initrd = dir.join("initramfs.cpio");
    let tree = dir.join("initramfs");
    if tree.exists() {
        std::fs::remove_dir_all(&tree)?;
    }
    for d in ["bin", "usr/bin", "modules", "lib64", "lib/x86_64-linux-gnu", "etc"] {
        std::fs::create_dir_all(tree.join(d))?;
    }
    std::fs::copy(x.join("bin/busybox"), tree.join("bin/busybox"))?;
    for b in ["candump", "cansend", "cangen", "canbusload"] {
        copy_with_libs(&x.join(format!("usr/bin/{b}")), &tree, &format!("usr/bin/{b}"))?;
    }
    copy_with_libs(&x.join("usr/bin/cyclictest"), &tree, "usr/bin/cyclictest")?;
    // What Rust binaries need (they run from the 9p mount).
    for lib in ["libc.so.6", "libm.so.6", "libgcc_s.so.1", "libpthread.so.0", "libdl.so.2", "librt.so.1"] {
        let p = Path::new("/lib/x86_64-linux-gnu").join(lib);
        if p.exists() {
            std::fs::copy(&p, tree.join("lib/x86_64-linux-gnu").join(lib))?;
        }
    }
    std::fs::copy("/lib64/ld-linux-x86-64.so.2", tree.join("lib64/ld-linux-x86-64.so.2")).context("the host's loader")?;
    // virtio_net: a network card for the console's live test (QEMU user
    // networking, host port forwarded to the guest's console only); virtio
    // rather than an emulated e1000, whose register traps cost the vCPUs
    // far more under TCG.
    let wanted = ["virtio_pci", "9pnet_virtio", "9p", "can_dev", "can", "can_raw", "can_bcm", "vcan", "virtio_net"];
    let order = module_order(&x.join(format!("lib/modules/{kver}")), &wanted)?;
    let mut names = String::new();
    for f in &order {
        let n = f.file_name().unwrap().to_string_lossy().to_string();
        std::fs::copy(f, tree.join("modules").join(&n))?;
        names.push_str(&n);
        names.push('\n');
    }
    std::fs::write(tree.join("modules.order"), names)?;
    std::fs::write(tree.join("etc/passwd"), "root:x:0:0:root:/tmp:/bin/sh\n")?;
    let init = tree.join("init");
    std::fs::write(&init, INIT)?;
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&init, std::fs::Permissions::from_mode(0o755))?;
    let list = output(Command::new("sh").arg("-c").arg("find . -print").current_dir(&tree))?;
    let mut cpio = Command::new("cpio")
        .args(["-o", "-H", "newc", "--quiet"])
        .current_dir(&tree)
        .stdin(Stdio::piped())
        .stdout(std::fs::File::create(&initrd)?)
        .spawn()?;
    cpio.stdin.take().unwrap().write_all(list.as_bytes())?;
    if !cpio.wait()?.success() {
        bail!("cpio failed");
    }
    Ok(Guest { root: root.to_path_buf(), dir, kernel, initrd })
}

impl Guest {
    /// Runs `script` (shell) in the guest, streaming its console to stderr
    /// and returning its exit status. `smp` vCPUs; the job should pin
    /// real-time processes to one vCPU when `smp > 1`.
    pub fn run(&self, script: &str, smp: u32, timeout_s: u64) -> Result<i32> {
        self.run_capture(script, smp, timeout_s).map(|(c, _)| c)
    }

    /// As [`Guest::run`], also returning the console's lines.
    pub fn run_capture(&self, script: &str, smp: u32, timeout_s: u64) -> Result<(i32, Vec<String>)> {
        self.run_full(script, smp, timeout_s, None)
    }

    /// As [`Guest::run_capture`], with host port `forward` (on 127.0.0.1)
    /// forwarded to the guest's port 8080 through QEMU's user networking;
    /// `restrict=on` leaves the guest no other way out.
    pub fn run_full(&self, script: &str, smp: u32, timeout_s: u64, forward: Option<u16>) -> Result<(i32, Vec<String>)> {
        let job = self.dir.join("job.sh");
        std::fs::write(&job, script)?;
        let append = format!(
            "console=ttyS0 quiet loglevel=3 panic=-1 tsc=reliable mitigations=off epw_root={} epw_job={}",
            self.root.display(),
            job.display()
        );
        let mut child = Command::new("timeout")
            .arg(format!("{timeout_s}"))
            .arg("qemu-system-x86_64")
            .args(["-accel", "tcg", "-m", "2048", "-smp", &smp.to_string(), "-nographic", "-no-reboot", "-nodefaults", "-serial", "stdio"])
            .arg("-kernel")
            .arg(&self.kernel)
            .arg("-initrd")
            .arg(&self.initrd)
            .arg("-append")
            .arg(append)
            .arg("-virtfs")
            .arg(format!("local,path={},mount_tag=host0,security_model=none", self.root.display()))
            .args(match forward {
                Some(port) => vec![
                    "-netdev".to_string(),
                    format!("user,id=n0,restrict=on,hostfwd=tcp:127.0.0.1:{port}-10.0.2.15:8080"),
                    "-device".to_string(),
                    "virtio-net-pci,netdev=n0".to_string(),
                ],
                None => Vec::new(),
            })
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .context("cannot start qemu-system-x86_64")?;
        let out = child.stdout.take().unwrap();
        let mut code = None;
        let mut lines = Vec::new();
        for line in BufReader::new(out).lines() {
            let line = line.unwrap_or_default();
            let line = line.trim_end_matches('\r').to_string();
            if let Some(c) = line.strip_prefix("EPW-GUEST-EXIT=") {
                code = c.trim().parse().ok();
            }
            eprintln!("guest| {line}");
            lines.push(line);
        }
        let st = child.wait()?;
        match code {
            Some(c) => Ok((c, lines)),
            None => bail!("the guest ended without an exit status ({st}); its console is above"),
        }
    }
}
