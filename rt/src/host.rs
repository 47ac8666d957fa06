//! What the host offers a real-time cycle, read once at start (never in the
//! cycle): the kernel's preemption model, the CPUs kept free of other work
//! (`isolcpus`, `nohz_full`), and the CAN interface's transmit queue and
//! interrupt threads. epwd logs it beside what its own set-up achieved
//! ([`crate::RtReport`]), so a chair's computer that lacks one of these says
//! so in its journal instead of only running late (docs/realtime.md has why
//! each matters and how to set it).
//!
//! The parsers take the files' text and are pure; [`HostReport::read`] is
//! the one place that reads `/sys` and `/proc`. A file that is not there
//! (another kernel, a sandbox's `ProtectProc=invisible`) reads as unknown,
//! never as an error: the report informs, the set-up decides.

use serde::Serialize;
use std::path::Path;

/// One kernel thread that serves the interface's interrupts.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct IrqThread {
    /// Its name (`irq/45-can0`).
    pub name: String,
    /// Its scheduling policy as the kernel numbers it (1 = SCHED_FIFO).
    pub policy: u32,
    /// Its real-time priority (0 under SCHED_OTHER).
    pub priority: u32,
}

/// What the host offers a real-time cycle.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct HostReport {
    /// The kernel is PREEMPT_RT (`/sys/kernel/realtime`, else `uname -v`).
    pub preempt_rt: bool,
    /// The CPUs online.
    pub online_cpus: Vec<u32>,
    /// CPUs isolated from the scheduler's balancing (`isolcpus=`).
    pub isolated_cpus: Vec<u32>,
    /// CPUs without the periodic tick (`nohz_full=`).
    pub nohz_full_cpus: Vec<u32>,
    /// The interface's transmit queue length, frames (`None`: no such interface).
    pub tx_queue_len: Option<u32>,
    /// The IRQ lines `/proc/interrupts` names the interface on (none for
    /// vcan; `None`: not readable here, as under the unit's `ProcSubset=pid`).
    pub irqs: Option<Vec<u32>>,
    /// Their threads as far as they can be seen (`ProtectProc=` hides them).
    pub irq_threads: Vec<IrqThread>,
}

/// Below this transmit queue (on an interface that has one) a burst of two
/// periods' frames (epwd sends up to four a period) can find it full.
pub const MIN_TX_QUEUE_LEN: u32 = 8;

impl HostReport {
    /// Reads the host's files for `interface`.
    pub fn read(interface: &str) -> HostReport {
        let text = |p: &str| std::fs::read_to_string(p).ok();
        let preempt_rt = match text("/sys/kernel/realtime") {
            Some(t) => t.trim() == "1",
            None => is_preempt_rt_version(&uname_version()),
        };
        let cpus = |p: &str| text(p).and_then(|t| parse_cpu_list(&t)).unwrap_or_default();
        let tx_queue_len = if is_interface_name(interface) {
            text(&format!("/sys/class/net/{interface}/tx_queue_len")).and_then(|t| t.trim().parse().ok())
        } else {
            None
        };
        let irqs = text("/proc/interrupts").map(|t| irqs_of(&t, interface));
        let irq_threads = match &irqs {
            Some(lines) if !lines.is_empty() => irq_threads(Path::new("/proc"), lines),
            _ => Vec::new(),
        };
        HostReport {
            preempt_rt,
            online_cpus: cpus("/sys/devices/system/cpu/online"),
            isolated_cpus: cpus("/sys/devices/system/cpu/isolated"),
            nohz_full_cpus: cpus("/sys/devices/system/cpu/nohz_full"),
            tx_queue_len,
            irqs,
            irq_threads,
        }
    }

    /// What a real-time cycle on `cpu` (−1: not pinned) at FIFO `priority`
    /// lacks here, one line each (empty: nothing found wanting).
    pub fn wanting(&self, cpu: i32, priority: u8) -> Vec<String> {
        let mut w = Vec::new();
        if !self.preempt_rt {
            w.push("the kernel is not PREEMPT_RT (its worst-case latency is not bounded)".to_string());
        }
        // One CPU has nothing to pin to or isolate: FIFO alone keeps the
        // cycle on time there.
        let many = self.online_cpus.len() > 1;
        if many && cpu < 0 {
            w.push("the cycle is not pinned to a CPU ([realtime] cpu = -1)".to_string());
        } else if many {
            let c = cpu as u32;
            if !self.isolated_cpus.contains(&c) {
                w.push(format!("the cycle's CPU {c} is not isolated (isolcpus= or the unit's CPUAffinity= for the rest)"));
            }
            if !self.nohz_full_cpus.contains(&c) {
                w.push(format!("the cycle's CPU {c} keeps the periodic tick (nohz_full=)"));
            }
        }
        // 0 is a virtual interface's (vcan): it sends at once, no queue.
        if let Some(q) = self.tx_queue_len
            && q > 0
            && q < MIN_TX_QUEUE_LEN
        {
            w.push(format!("the interface's txqueuelen is {q}, below {MIN_TX_QUEUE_LEN}"));
        }
        for t in &self.irq_threads {
            if t.policy != 1 || t.priority <= u32::from(priority) {
                w.push(format!(
                    "{} runs at {} {}, not above the cycle's FIFO {priority} (chrt -f -p {} <pid>)",
                    t.name,
                    if t.policy == 1 { "FIFO" } else { "policy" },
                    if t.policy == 1 { t.priority } else { t.policy },
                    u32::from(priority) + 5
                ));
            }
        }
        w
    }

    /// One line for the journal: what was found.
    pub fn summary(&self) -> String {
        let list = |v: &[u32]| if v.is_empty() { "none".to_string() } else { format_cpu_list(v) };
        let rt = if self.preempt_rt { "yes" } else { "no" };
        let txq = self.tx_queue_len.map_or("unknown".to_string(), |q| q.to_string());
        let irq = match &self.irqs {
            None => "not visible here (/proc/interrupts)".to_string(),
            Some(lines) if lines.is_empty() => "none named".to_string(),
            Some(lines) if self.irq_threads.is_empty() => format!("lines {lines:?}, their threads not visible"),
            Some(_) => self
                .irq_threads
                .iter()
                .map(|t| format!("{} {}", t.name, if t.policy == 1 { format!("FIFO {}", t.priority) } else { "not FIFO".to_string() }))
                .collect::<Vec<_>>()
                .join(", "),
        };
        format!(
            "PREEMPT_RT: {rt}; isolated CPUs: {}; nohz_full: {}; txqueuelen: {txq}; IRQ: {irq}",
            list(&self.isolated_cpus),
            list(&self.nohz_full_cpus)
        )
    }
}

/// The kernel's version string (`uname -v`), from uname(2): no file, so
/// a sandbox that hides `/proc/sys` does not hide it.
fn uname_version() -> String {
    // SAFETY: uname fills the utsname we own; its fields are NUL-terminated.
    unsafe {
        let mut u: libc::utsname = std::mem::zeroed();
        if libc::uname(&mut u) != 0 {
            return String::new();
        }
        std::ffi::CStr::from_ptr(u.version.as_ptr()).to_string_lossy().into_owned()
    }
}

/// A kernel version string (`uname -v`) of a PREEMPT_RT kernel.
pub fn is_preempt_rt_version(v: &str) -> bool {
    v.split_whitespace().any(|w| w == "PREEMPT_RT")
}

/// A kernel CPU list (`0-2,5`, `(null)` or empty for none); `None` if malformed.
pub fn parse_cpu_list(text: &str) -> Option<Vec<u32>> {
    let t = text.trim();
    if t.is_empty() || t == "(null)" {
        return Some(Vec::new());
    }
    let mut cpus = Vec::new();
    for part in t.split(',') {
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim().parse::<u32>().ok()?, b.trim().parse::<u32>().ok()?),
            None => {
                let a = part.trim().parse::<u32>().ok()?;
                (a, a)
            }
        };
        if b < a || b - a > 4096 {
            return None;
        }
        cpus.extend(a..=b);
    }
    cpus.sort_unstable();
    cpus.dedup();
    Some(cpus)
}

/// `0-2,5` from `[0, 1, 2, 5]`.
pub fn format_cpu_list(cpus: &[u32]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let mut j = i;
        while j + 1 < cpus.len() && cpus[j + 1] == cpus[j] + 1 {
            j += 1;
        }
        out.push(if j == i { cpus[i].to_string() } else { format!("{}-{}", cpus[i], cpus[j]) });
        i = j + 1;
    }
    out.join(",")
}

/// The IRQ lines of `/proc/interrupts` whose device names include
/// `interface` as a whole word (`can0`, not `can01`).
pub fn irqs_of(interrupts: &str, interface: &str) -> Vec<u32> {
    if interface.is_empty() {
        return Vec::new();
    }
    interrupts
        .lines()
        .filter_map(|l| {
            let (n, rest) = l.trim_start().split_once(':')?;
            let n: u32 = n.trim().parse().ok()?;
            let named = rest
                .split(|c: char| c.is_whitespace() || c == ',')
                .any(|w| w == interface || w.strip_prefix(interface).is_some_and(|s| s.starts_with('-') || s.starts_with('@')));
            named.then_some(n)
        })
        .collect()
}

/// `irq/<n>-…` threads under `proc` (a `/proc`), their policy and priority
/// from `stat` (fields 40 and 41).
pub fn irq_threads(proc: &Path, irqs: &[u32]) -> Vec<IrqThread> {
    let Ok(dir) = std::fs::read_dir(proc) else { return Vec::new() };
    let mut found = Vec::new();
    for e in dir.flatten() {
        let name = e.file_name();
        if !name.to_str().is_some_and(|n| n.bytes().all(|b| b.is_ascii_digit())) {
            continue;
        }
        let Ok(comm) = std::fs::read_to_string(e.path().join("comm")) else { continue };
        let comm = comm.trim();
        let Some(n) = comm.strip_prefix("irq/").and_then(|r| r.split('-').next()).and_then(|n| n.parse::<u32>().ok()) else {
            continue;
        };
        if !irqs.contains(&n) {
            continue;
        }
        if let Some((priority, policy)) = std::fs::read_to_string(e.path().join("stat")).ok().and_then(|s| stat_priority(&s)) {
            found.push(IrqThread { name: comm.to_string(), policy, priority });
        }
    }
    found.sort_by(|a, b| a.name.cmp(&b.name));
    found
}

/// `(rt_priority, policy)` from a `/proc/<pid>/stat` line (fields 40 and
/// 41, counted after the parenthesised name, which may hold spaces).
pub fn stat_priority(stat: &str) -> Option<(u32, u32)> {
    let after = &stat[stat.rfind(')')? + 1..];
    let f: Vec<&str> = after.split_whitespace().collect();
    // `after` starts at field 3 (state): field k is f[k - 3].
    Some((f.get(37)?.parse().ok()?, f.get(38)?.parse().ok()?))
}

/// A name the kernel could give an interface (no path in it).
fn is_interface_name(s: &str) -> bool {
    !s.is_empty() && s.len() < 16 && !s.contains('/') && s != "." && s != ".."
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_read_as_the_kernel_writes_them_and_bad_ones_are_refused() {
        assert_eq!(parse_cpu_list("2-3,5\n"), Some(vec![2, 3, 5]));
        assert_eq!(parse_cpu_list("(null)\n"), Some(vec![]));
        assert_eq!(parse_cpu_list("\n"), Some(vec![]));
        assert_eq!(parse_cpu_list("7"), Some(vec![7]));
        for bad in ["3-1", "a", "1,,2", "0-99999", "-1"] {
            assert_eq!(parse_cpu_list(bad), None, "{bad}");
        }
        assert_eq!(format_cpu_list(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(parse_cpu_list(&format_cpu_list(&[1, 3, 4, 5])), Some(vec![1, 3, 4, 5]));
    }

    #[test]
    fn the_interfaces_irq_lines_are_found_by_whole_name() {
        let interrupts = "           CPU0       CPU1\n\
             16:          0          0   IO-APIC   16-fasteoi   can0\n\
             17:          5          0   IO-APIC   17-fasteoi   can01\n\
             45:        100          3   PCI-MSI 524288-edge      can1, can0\n\
             46:          0          0   PCI-MSI 1-edge      can0-rx\n\
            NMI:          0          0   Non-maskable interrupts\n";
        assert_eq!(irqs_of(interrupts, "can0"), vec![16, 45, 46]);
        assert_eq!(irqs_of(interrupts, "can1"), vec![45]);
        assert_eq!(irqs_of(interrupts, "vcan0"), Vec::<u32>::new());
        assert_eq!(irqs_of(interrupts, ""), Vec::<u32>::new());
    }

    #[test]
    fn a_threads_priority_and_policy_are_read_past_a_name_with_spaces() {
        // A real irq thread's stat (SCHED_FIFO 50), its name with a space added.
        let stat = "123 (irq/45-can 0) S 2 0 0 0 -1 2129984 0 0 0 0 0 15 0 0 -51 0 1 0 30 0 0 18446744073709551615 0 0 0 0 0 0 0 2147483647 0 0 0 0 17 1 50 1 0 0 0 0 0 0 0 0 0 0 0";
        assert_eq!(stat_priority(stat), Some((50, 1)));
        assert_eq!(stat_priority("1 (init) S 0"), None);
        assert_eq!(stat_priority("no parenthesis"), None);
    }

    #[test]
    fn what_a_cycle_lacks_is_said_one_line_each() {
        let good = HostReport {
            preempt_rt: true,
            online_cpus: vec![0, 1, 2, 3],
            isolated_cpus: vec![3],
            nohz_full_cpus: vec![3],
            tx_queue_len: Some(100),
            irqs: Some(vec![45]),
            irq_threads: vec![IrqThread { name: "irq/45-can0".into(), policy: 1, priority: 85 }],
        };
        assert!(good.wanting(3, 80).is_empty(), "{:?}", good.wanting(3, 80));
        let w = good.wanting(2, 80);
        assert!(w.iter().any(|l| l.contains("CPU 2 is not isolated")) && w.iter().any(|l| l.contains("nohz_full")), "{w:?}");
        assert!(good.wanting(-1, 80).iter().any(|l| l.contains("not pinned")));
        let one = HostReport { online_cpus: vec![0], isolated_cpus: vec![], nohz_full_cpus: vec![], ..good.clone() };
        assert!(one.wanting(-1, 80).is_empty(), "one CPU: nothing to pin to: {:?}", one.wanting(-1, 80));
        let low = HostReport {
            preempt_rt: false,
            tx_queue_len: Some(4),
            irq_threads: vec![IrqThread { name: "irq/45-can0".into(), policy: 1, priority: 50 }],
            ..good.clone()
        };
        let w = low.wanting(3, 80);
        assert_eq!(w.len(), 3, "{w:?}");
        assert!(w[0].contains("not PREEMPT_RT") && w[1].contains("txqueuelen is 4") && w[2].contains("FIFO 50"), "{w:?}");
        // What cannot be seen is said as such, not as wanting.
        assert!(HostReport { tx_queue_len: Some(0), ..good.clone() }.wanting(3, 80).is_empty(), "vcan has no queue");
        let hidden = HostReport { irqs: None, irq_threads: vec![], ..good.clone() };
        assert!(hidden.wanting(3, 80).is_empty());
        assert!(hidden.summary().ends_with("IRQ: not visible here (/proc/interrupts)"), "{}", hidden.summary());
        let threads_hidden = HostReport { irq_threads: vec![], ..good.clone() };
        assert!(threads_hidden.summary().ends_with("IRQ: lines [45], their threads not visible"), "{}", threads_hidden.summary());
        assert_eq!(good.summary(), "PREEMPT_RT: yes; isolated CPUs: 3; nohz_full: 3; txqueuelen: 100; IRQ: irq/45-can0 FIFO 85");
    }

    /// This host's own files, read as `HostReport::read` reads them: the
    /// loopback's queue (every Linux has `lo`) and the kernel's model.
    #[test]
    fn this_hosts_report_agrees_with_its_files() {
        let r = HostReport::read("lo");
        let q: u32 = std::fs::read_to_string("/sys/class/net/lo/tx_queue_len").unwrap().trim().parse().unwrap();
        assert_eq!(r.tx_queue_len, Some(q));
        // The kernel's version as /proc has it, against uname(2)'s.
        let version = std::fs::read_to_string("/proc/sys/kernel/version").unwrap();
        assert_eq!(uname_version().trim(), version.trim());
        let rt = std::fs::read_to_string("/sys/kernel/realtime").map(|t| t.trim() == "1").unwrap_or(is_preempt_rt_version(&version));
        assert_eq!(r.preempt_rt, rt);
        assert!(r.irqs.is_some(), "/proc/interrupts is readable outside a sandbox");
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert!(r.online_cpus.len() >= n, "{:?} online, {n} available", r.online_cpus);
        assert!(HostReport::read("no-such-if0").tx_queue_len.is_none());
        // The kernel's own FIFO thread, read as an IRQ thread is: each CPU
        // of an SMP kernel has a stopper thread `migration/<n>` at FIFO 99
        // (`chrt -p` says the same).
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        if cpus > 1 {
            let found = std::fs::read_dir("/proc").unwrap().flatten().find_map(|e| {
                let comm = std::fs::read_to_string(e.path().join("comm")).ok()?;
                (comm.trim() == "migration/0").then(|| std::fs::read_to_string(e.path().join("stat")).ok()).flatten()
            });
            let stat = found.expect("an SMP kernel has migration/0");
            assert_eq!(stat_priority(&stat), Some((99, 1)), "{stat}");
        }
        assert!(HostReport::read("../../etc").tx_queue_len.is_none(), "a path is not an interface");
    }
}
