//! `cargo xtask slurm`: the sweeps' promise to run on a batch system, kept
//! on a real one. A one-node Slurm on this host (Debian's `slurmctld`,
//! `slurmd`, `slurm-client` and `munge`, installed when missing, started
//! here as root with their state in `target/slurm`, stopped at the end)
//! runs `contrib/slurm/submit.sh`: a 4-way array of `faults.toml`'s shards
//! and the merge after it; the merged output must be byte for byte the
//! whole sweep's (`target/sweeps/faults`, which the gate's shipped sweeps
//! wrote just before).

use crate::{root, run};
use anyhow::{Context, Result, bail};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How many array tasks.
const SHARDS: u32 = 4;

/// The daemons started here, killed when dropped (a failed step leaves
/// nothing running).
struct Daemons(Vec<Child>, Option<u32>);

impl Drop for Daemons {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
        if let Some(pid) = self.1 {
            let _ = Command::new("kill").arg(pid.to_string()).status();
        }
    }
}

fn output(cmd: &mut Command) -> Result<String> {
    let out = cmd.output()?;
    Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn ensure_packages() -> Result<()> {
    let missing = ["slurmctld", "slurmd", "sbatch", "sinfo", "munged", "mungekey"].iter().any(|b| !crate::vm::have(b));
    if missing { crate::apt_install(&["slurmctld", "slurmd", "slurm-client", "munge"]) } else { Ok(()) }
}

/// Runs the array and the merge on a one-node Slurm; compares with the whole sweep.
pub fn test() -> Result<()> {
    let r = root();
    let whole = r.join("target/sweeps/faults");
    if !whole.join("cases.csv").exists() {
        bail!("{} has no whole faults sweep: the shipped sweeps run first", whole.display());
    }
    ensure_packages()?;
    let dir = r.join("target/slurm");
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    for d in ["munge", "state", "spool", "out"] {
        std::fs::create_dir_all(dir.join(d))?;
    }
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(dir.join("munge"), std::fs::Permissions::from_mode(0o700))?;
    let key = dir.join("munge/munge.key");
    let socket = dir.join("munge/munge.socket");
    run("mungekey --create", Command::new("mungekey").arg("--create").arg("--keyfile").arg(&key))?;
    // munged daemonises; its pid file says whom to stop.
    run(
        "munged",
        Command::new("munged")
            .arg("--force")
            .arg("--key-file")
            .arg(&key)
            .arg("--socket")
            .arg(&socket)
            .arg("--pid-file")
            .arg(dir.join("munge/munged.pid"))
            .arg("--log-file")
            .arg(dir.join("munge/munged.log"))
            .arg("--seed-file")
            .arg(dir.join("munge/munged.seed")),
    )?;
    let munged_pid = std::fs::read_to_string(dir.join("munge/munged.pid")).ok().and_then(|p| p.trim().parse().ok());
    let mut daemons = Daemons(Vec::new(), munged_pid);
    let host = output(Command::new("hostname").arg("-s"))?;
    let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let d = dir.display();
    let conf = format!(
        "# A one-node Slurm for the gate (xtask/src/slurm.rs).\n\
         ClusterName=epw-bench\nSlurmctldHost={host}(127.0.0.1)\nSlurmUser=root\nSlurmdUser=root\n\
         AuthType=auth/munge\nCredType=cred/munge\nAuthInfo=socket={sock}\n\
         SlurmctldPort=16817\nSlurmdPort=16818\n\
         StateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\n\
         SlurmctldPidFile={d}/slurmctld.pid\nSlurmdPidFile={d}/slurmd.pid\n\
         SlurmctldLogFile={d}/slurmctld.log\nSlurmdLogFile={d}/slurmd.log\n\
         ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nMpiDefault=none\n\
         SelectType=select/cons_tres\nSelectTypeParameters=CR_CPU\nSchedulerType=sched/backfill\n\
         ReturnToService=2\nJobAcctGatherType=jobacct_gather/none\nAccountingStorageType=accounting_storage/none\n\
         NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} State=UNKNOWN\n\
         PartitionName=bench Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
        sock = socket.display()
    );
    let conf_path = dir.join("slurm.conf");
    std::fs::write(&conf_path, conf)?;
    let log = |name: &str| -> Result<std::fs::File> { Ok(std::fs::File::create(dir.join(name))?) };
    daemons.0.push(
        Command::new("slurmctld")
            .args(["-D", "-c", "-f"])
            .arg(&conf_path)
            .stdout(Stdio::null())
            .stderr(log("slurmctld.err")?)
            .spawn()
            .context("slurmctld")?,
    );
    daemons.0.push(
        Command::new("slurmd")
            .args(["-D", "-N", &host, "-f"])
            .arg(&conf_path)
            .stdout(Stdio::null())
            .stderr(log("slurmd.err")?)
            .spawn()
            .context("slurmd")?,
    );
    let t0 = Instant::now();
    loop {
        let state = output(Command::new("sinfo").args(["-h", "-N", "-o", "%T"]).env("SLURM_CONF", &conf_path))?;
        if state == "idle" {
            break;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            let ctld = std::fs::read_to_string(dir.join("slurmctld.log")).unwrap_or_default();
            let sd = std::fs::read_to_string(dir.join("slurmd.log")).unwrap_or_default();
            bail!("the one-node Slurm did not come up (node {state:?}):\nslurmctld:\n{ctld}\nslurmd:\n{sd}");
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    eprintln!("xtask: a one-node Slurm is up ({host}, {cpus} CPUs): {}", output(Command::new("sinfo").env("SLURM_CONF", &conf_path))?);
    let out = dir.join("out");
    let t1 = Instant::now();
    let st = Command::new("bash")
        .arg(r.join("contrib/slurm/submit.sh"))
        .arg(r.join("config/sweeps/faults.toml"))
        .arg(&out)
        .arg(SHARDS.to_string())
        .arg("--wait")
        .env("SLURM_CONF", &conf_path)
        .env("EPW", r.join("target/release/epw"))
        .status()
        .context("contrib/slurm/submit.sh")?;
    let wall = t1.elapsed().as_secs_f64();
    if !st.success() {
        let mut logs = String::new();
        for e in std::fs::read_dir(&out)?.flatten() {
            if e.path().extension().is_some_and(|x| x == "out") {
                logs.push_str(&format!("--- {}\n{}\n", e.path().display(), std::fs::read_to_string(e.path()).unwrap_or_default()));
            }
        }
        bail!("the Slurm array and merge failed ({st}):\n{logs}");
    }
    compare(&whole, &out.join("merged"))?;
    let accounting = output(Command::new("squeue").args(["-h"]).env("SLURM_CONF", &conf_path))?;
    if !accounting.is_empty() {
        bail!("jobs left in the queue: {accounting}");
    }
    eprintln!(
        "xtask: Slurm: a {SHARDS}-way array of faults.toml and its merge ran in {wall:.0} s; the merged output is byte for byte the whole sweep's"
    );
    drop(daemons);
    Ok(())
}

/// The same files with the same bytes.
fn compare(whole: &Path, merged: &Path) -> Result<()> {
    let list = |d: &Path| -> Result<Vec<String>> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .with_context(|| format!("cannot list {}", d.display()))?
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        Ok(v)
    };
    let (a, b) = (list(whole)?, list(merged)?);
    if a != b {
        bail!("the merged sweep's files {b:?} are not the whole sweep's {a:?}");
    }
    for f in &a {
        let (x, y) = (std::fs::read(whole.join(f))?, std::fs::read(merged.join(f))?);
        if x != y {
            bail!("{f} differs between the whole sweep ({} bytes) and the Slurm array's merge ({} bytes)", x.len(), y.len());
        }
    }
    eprintln!("xtask: {} files identical: {}", a.len(), a.join(", "));
    Ok(())
}
