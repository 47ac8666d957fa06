//! The PREEMPT_RT guest bench: a small virtual machine with a kernel that has
//! vcan, built from Debian packages and booted under `qemu-system-x86_64
//! -accel tcg`, in which the vcan tests, `epwd`, `epw-plant` and `candump`
//! run against a real kernel CAN stack where the host has none.
//!
//! - packages (the newest `linux-image-*-rt-amd64` that apt offers: 6.12 in
//!   Debian 13 and Debian 12's security updates, else 6.1; `busybox-static`,
//!   `can-utils`, `rt-tests`) are fetched with `apt-get download` into
//!   `target/vm/debs` and unpacked with `dpkg -x`;
//! - the initramfs holds busybox, can-utils, cyclictest, the host's glibc
//!   and loader, the kernel modules (CAN, virtio, 9p, in the order
//!   `modinfo -F depends` gives) and an `/init` that mounts the checkout over
//!   9p at the same absolute path, makes `vcan0`, runs the job and prints
//!   `EPW-GUEST-EXIT=<status>`;
//! - a job is a shell script in `target/vm/`; its exit status is the guest's;
//! - the guest runs on virtual time, one vCPU ([`ICOUNT_SHIFT`]).

use anyhow::{Context, Result, bail};
use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// What every bench job does first in the guest: large socket buffers for
/// candump, no address-space randomisation (one source of run-to-run
/// difference fewer), and the binaries copied from the 9p share into the
/// guest's RAM (`$B`, `/tmp/epw-bin`). The last matters on virtual time:
/// a page of a program first touched mid-run would be read over 9p from
/// the host, and while the guest waits for the host, idle, its clock jumps
/// to the next timer, so the wait lasts in guest time what the host took:
/// a stall that depends on the host's load. No warm-up run: TCG's
/// translation costs host time only, which the guest does not see.
pub const GUEST_PREAMBLE: &str = r#"echo 16777216 > /proc/sys/net/core/rmem_max
echo 16777216 > /proc/sys/net/core/rmem_default
echo 0 > /proc/sys/kernel/randomize_va_space
B=/tmp/epw-bin
mkdir -p $B
cp target/release/epwd target/release/epw target/release/epw-plant $B/
[ -e target/release/vcan-demo ] && cp target/release/vcan-demo $B/
[ -e target/release/epw-ros2 ] && cp target/release/epw-ros2 $B/
[ -e target/release/ros2_peer ] && cp target/release/ros2_peer $B/
"#;

/// The guest runs on virtual time: `-icount shift=N,sleep=off` makes each
/// emulated instruction last 2^N ns of guest time, and an idle guest jumps
/// to its next timer, so the guest's clocks follow the instructions it
/// executes and not the host's: a stall of the host (another process, a
/// full disk cache, the browser of the live test) is invisible inside.
/// The guest is then a machine of 2^-N G instructions per second of its own
/// time. N = 1 (500 M/s): the vcan suite with epwd, the emulator, candump
/// and the test runner on one vCPU keeps every deadline with room (N = 2,
/// 250 M/s, is faster in wall time but leaves less CPU per guest second),
/// and a guest second costs about one host second (measured in
/// docs/daemon.md, "The guest bench"). The figures the guest shows are
/// this virtual CPU's, never epwd's real-time performance (that comes from
/// the host's kernel: `cargo bench -p epw-tests --bench rt_latency`).
///
/// One vCPU: with `-icount` QEMU runs every vCPU in one host thread in
/// turn, and two vCPUs did not reach the init's ready line (measured in
/// docs/daemon.md). Both processes share it by their SCHED_FIFO priorities
/// (epwd 80 over the emulator's 70), as on a one-core chair computer.
pub const ICOUNT_SHIFT: u32 = 1;

/// A prepared guest.
pub struct Guest {
    /// The workspace root, mounted in the guest at the same path.
    pub root: PathBuf,
    /// `target/vm`.
    pub dir: PathBuf,
    kernel: PathBuf,
    initrd: PathBuf,
    /// More kernel command line (the systemd guest's).
    append: String,
}

/// Whether `cmd` is on PATH.
pub(crate) fn have(cmd: &str) -> bool {
    Command::new("sh").args(["-c", &format!("command -v {cmd} >/dev/null 2>&1")]).status().map(|s| s.success()).unwrap_or(false)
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
    eprintln!("xtask vm: this host has no vcan of its own; the guest needs {}", missing.join(" "));
    crate::apt_install(&missing)
}

/// The version part of a Debian RT kernel image package name
/// (`linux-image-6.1.0-50-rt-amd64` → `6.1.0-50`,
/// `linux-image-6.12.48+deb13-rt-amd64` → `6.12.48+deb13`); `None` for the
/// meta-packages (`linux-image-6.12-rt-amd64`, `linux-image-rt-amd64`), which
/// carry no kernel.
pub fn rt_kernel_version(package: &str) -> Option<&str> {
    let v = package.strip_prefix("linux-image-")?.strip_suffix("-rt-amd64")?;
    let numbers = v.split(|c: char| !c.is_ascii_digit()).filter(|n| !n.is_empty()).count();
    let starts_with_digit = v.chars().next().is_some_and(|c| c.is_ascii_digit());
    (starts_with_digit && numbers >= 3 && !v.contains("unsigned") && !v.contains("dbg")).then_some(v)
}

/// Orders kernel versions as `sort -V` does: digit runs by value, the rest
/// by bytes.
pub fn version_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    fn chunks(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let b = s.as_bytes();
        for i in 1..=b.len() {
            if i == b.len() || b[i].is_ascii_digit() != b[start].is_ascii_digit() {
                out.push((b[start].is_ascii_digit(), &s[start..i]));
                start = i;
            }
        }
        out
    }
    let (ca, cb) = (chunks(a), chunks(b));
    for (x, y) in ca.iter().zip(&cb) {
        let o = match (x, y) {
            ((true, x), (true, y)) => x
                .trim_start_matches('0')
                .len()
                .cmp(&y.trim_start_matches('0').len())
                .then(x.trim_start_matches('0').cmp(y.trim_start_matches('0'))),
            ((_, x), (_, y)) => x.cmp(y),
        };
        if o.is_ne() {
            return o;
        }
    }
    ca.len().cmp(&cb.len())
}

/// The newest PREEMPT_RT kernel image that this host's apt offers (Debian
/// 12 has `linux-image-6.1.0-N-rt-amd64` and, from its security updates,
/// `linux-image-6.12.N+deb12-rt-amd64`; Debian 13 has the 6.12 ones).
fn newest_rt_kernel() -> Result<String> {
    let search = || output(Command::new("apt-cache").args(["search", "--names-only", "^linux-image-.*-rt-amd64$"]));
    let mut list = search()?;
    if list.lines().filter_map(|l| l.split_whitespace().next()).all(|n| rt_kernel_version(n).is_none()) {
        sh("apt-get update", Command::new("apt-get").args(["update", "-qq"]))?;
        list = search()?;
    }
    let mut names: Vec<&str> =
        list.lines().filter_map(|l| l.split_whitespace().next()).filter(|n| rt_kernel_version(n).is_some()).collect();
    names.sort_by(|a, b| version_cmp(rt_kernel_version(a).unwrap(), rt_kernel_version(b).unwrap()));
    names.pop().map(str::to_string).context(
        "apt offers no PREEMPT_RT kernel image (linux-image-<version>-rt-amd64): the vcan bench needs Debian's (Debian 12 or 13, amd64, main archive in the apt sources)",
    )
}

fn download(debs: &Path) -> Result<()> {
    std::fs::create_dir_all(debs)?;
    let have_kernel =
        std::fs::read_dir(debs)?.flatten().any(|e| e.file_name().to_string_lossy().split('_').next().and_then(rt_kernel_version).is_some());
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
    apt_download(debs, &wanted)
}

/// `apt-get download` of `packages` into `debs`, after an `apt-get update`
/// if the first try fails (a fresh machine's lists may be stale).
pub fn apt_download<S: AsRef<std::ffi::OsStr> + std::fmt::Display>(debs: &Path, packages: &[S]) -> Result<()> {
    let names: Vec<String> = packages.iter().map(|p| p.to_string()).collect();
    eprintln!("xtask vm: apt-get download {}", names.join(" "));
    let ok = Command::new("apt-get").arg("download").args(packages).current_dir(debs).status()?.success();
    if !ok {
        sh("apt-get update", Command::new("apt-get").args(["update", "-qq"]))?;
        sh("apt-get download", Command::new("apt-get").arg("download").args(packages).current_dir(debs))?;
    }
    Ok(())
}

fn norm(m: &str) -> String {
    m.replace('-', "_")
}

/// A module's name from its file (`can-raw.ko`, `can-raw.ko.xz` → `can_raw`).
fn module_name(file: &str) -> Option<String> {
    let stem = file.strip_suffix(".ko").or_else(|| file.strip_suffix(".ko.xz")).or_else(|| file.strip_suffix(".ko.zst"))?;
    Some(norm(stem))
}

/// The modules to load, dependencies first. Modules built into the kernel
/// (its `modules.builtin`) are left out; 6.12's Debian kernels build some
/// of the 6.1 modules in and compress the rest (`.ko.xz`).
fn module_order(moddir: &Path, wanted: &[&str]) -> Result<Vec<PathBuf>> {
    let mut files = BTreeMap::new();
    for e in walk(moddir)? {
        let name = e.file_name().unwrap_or_default().to_string_lossy().to_string();
        if let Some(m) = module_name(&name) {
            files.insert(m, e.clone());
        }
    }
    let builtin: BTreeSet<String> = std::fs::read_to_string(moddir.join("modules.builtin"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.rsplit('/').next().and_then(module_name))
        .collect();
    let mut order = Vec::new();
    let mut done = BTreeSet::new();
    fn visit(
        m: &str,
        files: &BTreeMap<String, PathBuf>,
        builtin: &BTreeSet<String>,
        done: &mut BTreeSet<String>,
        order: &mut Vec<PathBuf>,
        depth: u32,
    ) -> Result<()> {
        let m = norm(m);
        if done.contains(&m) || builtin.contains(&m) {
            return Ok(());
        }
        if depth > 32 {
            bail!("module dependency loop at {m}");
        }
        let f = files.get(&m).with_context(|| format!("kernel module {m} is neither in the package nor built in"))?;
        let deps = output(Command::new("modinfo").args(["-F", "depends"]).arg(f))?;
        for d in deps.trim().split(',').filter(|d| !d.is_empty()) {
            visit(d, files, builtin, done, order, depth + 1)?;
        }
        done.insert(m);
        order.push(f.clone());
        Ok(())
    }
    for m in wanted {
        visit(m, &files, &builtin, &mut done, &mut order, 0)?;
    }
    Ok(order)
}

/// Copies a module into the initramfs as a plain `.ko` (busybox's insmod
/// reads no compressed modules); returns its new file name.
fn copy_module(f: &Path, into: &Path) -> Result<String> {
    let name = f.file_name().unwrap().to_string_lossy().to_string();
    let (plain, tool) = if let Some(s) = name.strip_suffix(".xz") {
        (s.to_string(), Some("xz"))
    } else if let Some(s) = name.strip_suffix(".zst") {
        (s.to_string(), Some("zstd"))
    } else {
        (name.clone(), None)
    };
    match tool {
        None => {
            std::fs::copy(f, into.join(&plain))?;
        }
        Some(tool) => {
            let out = Command::new(tool).arg("-dc").arg(f).output().with_context(|| format!("{tool} (to unpack {name})"))?;
            if !out.status.success() {
                bail!("{tool} -dc {} failed", f.display());
            }
            std::fs::write(into.join(&plain), out.stdout)?;
        }
    }
    Ok(plain)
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
    for b in ["candump", "cansend", "cangen", "canbusload", "canplayer"] {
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
        let n = copy_module(f, &tree.join("modules"))?;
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
    Ok(Guest { root: root.to_path_buf(), dir, kernel, initrd, append: String::new() })
}

impl Guest {
    /// The same kernel with another initramfs and more command line.
    pub fn with_initrd(self, initrd: PathBuf, append: &str) -> Guest {
        Guest { initrd, append: append.to_string(), ..self }
    }

    /// Runs `script` (shell) in the guest, streaming its console to stderr
    /// and returning its exit status.
    pub fn run(&self, script: &str, timeout_s: u64) -> Result<i32> {
        self.run_capture(script, timeout_s).map(|(c, _)| c)
    }

    /// As [`Guest::run`], also returning the console's lines.
    pub fn run_capture(&self, script: &str, timeout_s: u64) -> Result<(i32, Vec<String>)> {
        self.run_full(script, timeout_s, None)
    }

    /// The QEMU options of the guest's CPU and clock: one vCPU on virtual
    /// time (see [`ICOUNT_SHIFT`]), unless `EPW_GUEST_ICOUNT` (`off` or a
    /// shift) and `EPW_GUEST_SMP` say otherwise, for measurements only.
    pub fn cpu_args() -> Vec<String> {
        let smp = std::env::var("EPW_GUEST_SMP").ok().and_then(|s| s.parse::<u32>().ok()).unwrap_or(1);
        let mut args = vec!["-smp".to_string(), smp.to_string()];
        match std::env::var("EPW_GUEST_ICOUNT").ok().as_deref() {
            Some("off") => {}
            Some(shift) => args.extend(["-icount".to_string(), format!("shift={shift},sleep=off")]),
            None => args.extend(["-icount".to_string(), format!("shift={ICOUNT_SHIFT},sleep=off")]),
        }
        args
    }

    /// As [`Guest::run_capture`], with host port `forward` (on 127.0.0.1)
    /// forwarded to the guest's port 8080 through QEMU's user networking;
    /// `restrict=on` leaves the guest no other way out.
    pub fn run_full(&self, script: &str, timeout_s: u64, forward: Option<u16>) -> Result<(i32, Vec<String>)> {
        let job = self.dir.join("job.sh");
        std::fs::write(&job, script)?;
        let append = format!(
            "console=ttyS0 quiet loglevel=3 panic=-1 tsc=reliable mitigations=off epw_root={} epw_job={} {}",
            self.root.display(),
            job.display(),
            self.append
        );
        let mut child = Command::new("timeout")
            .arg(format!("{timeout_s}"))
            .arg("qemu-system-x86_64")
            .args(["-accel", "tcg", "-m", "2048", "-nographic", "-no-reboot", "-nodefaults", "-serial", "stdio"])
            .args(Self::cpu_args())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rt_kernel_packages_are_recognised_and_ordered() {
        assert_eq!(rt_kernel_version("linux-image-6.1.0-50-rt-amd64"), Some("6.1.0-50"));
        assert_eq!(rt_kernel_version("linux-image-6.12.48+deb13-rt-amd64"), Some("6.12.48+deb13"));
        assert_eq!(rt_kernel_version("linux-image-6.12-rt-amd64"), None, "a meta-package");
        assert_eq!(rt_kernel_version("linux-image-rt-amd64"), None);
        assert_eq!(rt_kernel_version("linux-image-6.1.0-50-rt-amd64-unsigned"), None);
        assert_eq!(rt_kernel_version("linux-image-6.1.0-50-amd64"), None);
        let mut v = vec!["6.12.9+deb13", "6.1.0-50", "6.12.117+deb12", "6.1.0-9", "6.12.118+deb12"];
        v.sort_by(|a, b| version_cmp(a, b));
        assert_eq!(v, ["6.1.0-9", "6.1.0-50", "6.12.9+deb13", "6.12.117+deb12", "6.12.118+deb12"]);
    }

    #[test]
    fn module_names_from_files() {
        assert_eq!(module_name("can-raw.ko").as_deref(), Some("can_raw"));
        assert_eq!(module_name("vcan.ko.xz").as_deref(), Some("vcan"));
        assert_eq!(module_name("9pnet_virtio.ko.zst").as_deref(), Some("9pnet_virtio"));
        assert_eq!(module_name("modules.dep"), None);
    }
}
