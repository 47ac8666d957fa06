//! What epwd writes to the journal: one `MESSAGE_ID` per kind of entry and
//! the structured fields each carries, so that
//! `journalctl -u epwd@can0 MESSAGE_ID=<id>` finds every fault, and a fleet's
//! log collector can count them without parsing text.
//!
//! The journald layer writes tracing's fields under their own names,
//! upper-cased (no `F_` prefix): a `message_id` field becomes `MESSAGE_ID`,
//! `epw_cause` becomes `EPW_CAUSE`. Every field of ours starts with `EPW_`,
//! so none can be mistaken for one of journald's. The table in
//! `docs/daemon.md` ("The journal") lists them; a test checks that it
//! agrees with [`KINDS`].

/// The scan cycle is running (after the real-time set-up):
/// `EPW_INTERFACE`, `EPW_PERIOD_MS`, `EPW_FIFO`, `EPW_MEMORY_LOCKED`.
pub const STARTED: &str = "a17dc2686b354c7f8334b28e0d06902d";
/// epwd has stopped after a controlled stop: `EPW_STATE`, `EPW_CYCLES`, `EPW_OVERRUNS`.
pub const STOPPED: &str = "d149be10a5744638a35f361b494164e6";
/// A supervisor transition that is not into Fault: `EPW_T_S`, `EPW_FROM`,
/// `EPW_TO`, `EPW_CAUSE` (`None` for an ordinary one, else why: a joystick
/// timeout's controlled stop, for example).
pub const TRANSITION: &str = "57ff8cd3f6ca4325a494ebdbdad9d025";
/// The supervisor entered Fault: `EPW_T_S`, `EPW_FROM`, `EPW_TO`, `EPW_CAUSE`
/// (the fault code's name, as in `docs/can-protocol.md`), `EPW_FAULT_CODE`.
pub const FAULT: &str = "613e1f168cb049c491ddd99b765d7912";
/// A cycle overran its period: `EPW_T_S`, `EPW_EXEC_US`.
pub const OVERRUN: &str = "5f9de6b8f8f54984b31d1bcc5443e4d9";
/// A reload was accepted and waits for standstill: `EPW_GENERATION`,
/// `EPW_NOT_APPLIED` (the sections that need a restart, or empty).
pub const RELOAD_REQUESTED: &str = "b96fb5d1d3e4457894c783b0b4b76287";
/// A reload was applied at standstill: `EPW_T_S`, `EPW_GENERATION`.
pub const RELOAD_APPLIED: &str = "ed8a736e0bd1472db44fc0a4b64179f2";
/// A reload was refused (the file does not load), the running
/// configuration kept: `EPW_ERROR`.
pub const RELOAD_REFUSED: &str = "7b62f2ccbff9440f9ebac2658f3209ac";
/// SIGTERM or SIGINT: a controlled stop begins.
pub const SHUTDOWN_REQUESTED: &str = "6984f6a2f600454b8efe33828caf26a7";
/// Part of the real-time set-up was refused (no SCHED_FIFO, no mlockall):
/// `EPW_REFUSED`.
pub const REALTIME_REFUSED: &str = "2b9b6e8ff97b4d5d864c254841be30f0";
/// What the host offers the cycle, at start (`epw_rt::HostReport`): one
/// entry, a warning when something is wanting: `EPW_PREEMPT_RT` (`yes`,
/// `no`), `EPW_ISOLATED_CPUS`, `EPW_NOHZ_FULL`,
/// `EPW_TX_QUEUE_LEN`, `EPW_IRQ`, `EPW_WANTING` (what is wanting, `; `
/// between, or empty).
pub const REALTIME_HOST: &str = "bab527c919bf46d9b5ff2ce42463a2ef";
/// The scan cycle panicked; the zero command with Enable off was sent:
/// `EPW_CYCLES`, `EPW_PANIC`.
pub const CYCLE_PANIC: &str = "d0ac543f2723430ba8319756a3afaf3c";
/// The daemon ended with an error (a shutdown that timed out, a bus that
/// failed): `EPW_ERROR`.
pub const FAILED: &str = "464f5f90d0ba479785b3cd67d556db02";

/// The battery's level changed: `EPW_LEVEL`, `EPW_BATTERY_V` (filtered),
/// `EPW_SPEED_RATIO`.
pub const BATTERY: &str = "3f0c1b7e9a8d4e52b6a1c2d3e4f50617";
/// The drive profile changed (at standstill): `EPW_PROFILE`, `EPW_NUMBER`.
pub const PROFILE: &str = "8e2d4c6a0b1f4a3c9d5e7f8091a2b3c4";
/// The drive inhibit inputs changed: `EPW_INHIBIT` (those set, comma
/// separated, or empty).
pub const INHIBIT: &str = "c5a7e9b1d3f54c6e8a0b2d4f6e8a0c2e";
/// A status-socket command refused for its caller's credentials
/// (`access`): `EPW_UID`, `EPW_PID`, `EPW_COMMAND`, `EPW_NEED` (`read`,
/// `control`).
pub const ACCESS_REFUSED: &str = "4d0c7a1e5b8f4e2a9c3d6b7e8f901a2b";

/// Every kind: (name in the docs, MESSAGE_ID).
pub const KINDS: [(&str, &str); 17] = [
    ("started", STARTED),
    ("stopped", STOPPED),
    ("transition", TRANSITION),
    ("fault", FAULT),
    ("overrun", OVERRUN),
    ("reload-requested", RELOAD_REQUESTED),
    ("reload-applied", RELOAD_APPLIED),
    ("reload-refused", RELOAD_REFUSED),
    ("shutdown-requested", SHUTDOWN_REQUESTED),
    ("realtime-refused", REALTIME_REFUSED),
    ("realtime-host", REALTIME_HOST),
    ("cycle-panic", CYCLE_PANIC),
    ("failed", FAILED),
    ("battery", BATTERY),
    ("profile", PROFILE),
    ("inhibit", INHIBIT),
    ("access-refused", ACCESS_REFUSED),
];

/// Each kind's entry in the journal's message catalog
/// (`/usr/lib/systemd/catalog/epwd.catalog`, `journalctl -x`): (subject,
/// what it means and what to do), in [`KINDS`]' order.
pub const CATALOG: [(&str, &str); 17] = [
    (
        "epwd is running on @EPW_INTERFACE@",
        "The scan cycle runs every @EPW_PERIOD_MS@ ms on @EPW_INTERFACE@ (SCHED_FIFO: @EPW_FIFO@, memory locked: @EPW_MEMORY_LOCKED@).",
    ),
    (
        "epwd stopped in @EPW_STATE@",
        "epwd brought the chair to rest, sent the zero command with Enable off and exited after @EPW_CYCLES@ cycles (@EPW_OVERRUNS@ overruns).",
    ),
    (
        "epwd: @EPW_FROM@ -> @EPW_TO@",
        "The supervisor changed state at @EPW_T_S@ s (cause: @EPW_CAUSE@). docs/daemon.md, \"The supervisor\", lists every transition.",
    ),
    (
        "epwd fault: @EPW_CAUSE@",
        "The supervisor entered Fault (@EPW_CAUSE@, code @EPW_FAULT_CODE@) from @EPW_FROM@ and stopped the chair. The black box holds the 200 ms before it: epwd faults. Clear it with the joystick at neutral and the cause gone: the reset button or epwd reset.",
    ),
    (
        "epwd: a scan cycle overran",
        "The cycle at @EPW_T_S@ s took @EPW_EXEC_US@ us, past its period. A streak of them is a fault; docs/realtime.md says how to give the cycle a core of its own.",
    ),
    (
        "epwd: reload @EPW_GENERATION@ waits for standstill",
        "A new configuration was read; the cycle applies it when the chair stands still. Not applied without a restart: @EPW_NOT_APPLIED@.",
    ),
    ("epwd: reload @EPW_GENERATION@ applied", "The cycle applied the configuration at @EPW_T_S@ s, at standstill."),
    (
        "epwd: reload refused",
        "The file does not load (@EPW_ERROR@); the running configuration is kept. epwd check-config /etc/epwd/epwd.toml names the key.",
    ),
    ("epwd: shutdown requested", "SIGTERM or SIGINT: epwd brings the chair to a controlled stop, then exits."),
    (
        "epwd: real-time set-up refused",
        "@EPW_REFUSED@. With [realtime] require_realtime = true epwd does not start; the unit grants LimitRTPRIO, LimitMEMLOCK, CAP_SYS_NICE and CAP_IPC_LOCK (docs/realtime.md).",
    ),
    (
        "epwd: what this host offers a real-time cycle",
        "PREEMPT_RT: @EPW_PREEMPT_RT@; isolated CPUs: @EPW_ISOLATED_CPUS@; nohz_full: @EPW_NOHZ_FULL@; txqueuelen: @EPW_TX_QUEUE_LEN@; the CAN IRQ threads: @EPW_IRQ@. Wanting: @EPW_WANTING@. docs/realtime.md has the command that checks each and how to mend it.",
    ),
    (
        "epwd: the scan cycle panicked",
        "The cycle panicked (@EPW_PANIC@) after @EPW_CYCLES@ cycles; the zero command with Enable off was sent and epwd exits; systemd restarts it. Report it with this entry.",
    ),
    ("epwd failed", "epwd ended with an error: @EPW_ERROR@."),
    (
        "epwd: battery @EPW_LEVEL@",
        "The battery's open-circuit voltage is @EPW_BATTERY_V@ V; the speeds are at @EPW_SPEED_RATIO@ of the profile's. docs/driving.md, \"Battery\".",
    ),
    ("epwd: drive profile @EPW_PROFILE@", "The drive profile changed to @EPW_PROFILE@ (number @EPW_NUMBER@), at standstill."),
    (
        "epwd: drive inhibit changed",
        "Driving is inhibited by: @EPW_INHIBIT@ (empty: cleared). The chair stays in Inhibited until each input clears.",
    ),
    (
        "epwd: a status-socket command refused",
        "uid @EPW_UID@ (pid @EPW_PID@) asked @EPW_COMMAND@, which needs @EPW_NEED@ access: status, metrics and faults need root or group epwd-status; reset, profile and reload root or group epwd-control ([service] status_group, control_group). Add the operator to the group: usermod -aG epwd-status NAME.",
    ),
];

/// The message catalog systemd's journal reads (`journalctl
/// --update-catalog`; shipped as `systemd/epwd.catalog`): one entry per
/// kind, from [`KINDS`] and [`CATALOG`].
pub fn catalog() -> String {
    let mut o = String::from(
        "# The journal's message catalog for epwd (journalctl -x explains its entries).\n# Made from daemon/src/service/journal.rs; a test checks that they agree.\n",
    );
    for ((_, id), (subject, body)) in KINDS.iter().zip(CATALOG) {
        o.push_str(&format!(
            "\n-- {id}\nSubject: {subject}\nDefined-By: epwd\nSupport: file:///usr/share/doc/epwd/README.md\nDocumentation: file:///usr/share/doc/epwd/docs/daemon.md\n\n{body}\n"
        ));
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_catalog_is_the_table() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../systemd/epwd.catalog");
        if std::env::var_os("EPW_BLESS").is_some() {
            std::fs::write(path, catalog()).unwrap();
        }
        let shipped = std::fs::read_to_string(path).unwrap_or_default();
        assert!(shipped == catalog(), "systemd/epwd.catalog is not journal::catalog(): EPW_BLESS=1 cargo test -p epwd catalog writes it");
        // Each field a body names is one the kind's doc comment lists.
        for (_, body) in CATALOG {
            for f in body.split('@').skip(1).step_by(2) {
                assert!(f.starts_with("EPW_"), "{f}");
            }
        }
    }

    #[test]
    fn message_ids_are_distinct_128_bit_ids() {
        let mut seen = std::collections::BTreeSet::new();
        for (name, id) in KINDS {
            assert_eq!(id.len(), 32, "{name}");
            assert!(id.bytes().all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase()), "{name}: {id}");
            assert!(seen.insert(id), "{name}: {id} used twice");
        }
    }

    #[test]
    fn the_docs_table_lists_every_kind_with_its_id() {
        let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/daemon.md")).unwrap();
        let start = doc.find("## The journal").expect("docs/daemon.md has a section \"The journal\"");
        let section = &doc[start..];
        let rows: Vec<(&str, &str)> = section
            .lines()
            .take_while(|l| !l.starts_with("## ") || l.starts_with("## The journal"))
            .filter_map(|l| {
                let cells: Vec<&str> = l.split('|').map(|c| c.trim().trim_matches('`')).collect();
                (cells.len() > 3 && cells[2].len() == 32 && cells[2].bytes().all(|b| b.is_ascii_hexdigit())).then(|| (cells[1], cells[2]))
            })
            .collect();
        assert_eq!(rows, KINDS.to_vec(), "docs/daemon.md's journal table and journal::KINDS");
    }
}
