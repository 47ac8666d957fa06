//! The DBC file, generated from [`crate::defs`]. `can-proto/epw.dbc` is this
//! output, committed; a test fails when the two differ and another parses the
//! file back and compares every field with the tables.
//!
//! Regenerate with `cargo run -p can-proto --example gen-dbc > can-proto/epw.dbc`.

use crate::defs::{self, Node, VALUE_TABLES};
use std::fmt::Write;

fn receivers(def: &defs::MessageDef) -> String {
    if def.receivers.is_empty() {
        "Vector__XXX".to_string()
    } else {
        def.receivers.iter().map(|n| n.dbc_name()).collect::<Vec<_>>().join(",")
    }
}

/// The whole DBC text.
pub fn generate() -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "VERSION \"epw can-proto {}\"", env!("CARGO_PKG_VERSION"));
    let _ = writeln!(w);
    let _ = writeln!(w, "NS_ :\n    CM_\n    BA_DEF_\n    BA_\n    VAL_\n    BA_DEF_DEF_\n    BO_TX_BU_\n");
    let _ = writeln!(w, "BS_:\n");
    let nodes: Vec<&str> = Node::ALL.iter().map(|n| n.dbc_name()).collect();
    let _ = writeln!(w, "BU_: {}\n", nodes.join(" "));
    for def in defs::ALL.iter() {
        let _ = writeln!(w, "BO_ {} {}: {} {}", def.id, def.name, def.dlc, def.sender.dbc_name());
        let rx = receivers(def);
        for sig in def.signals {
            let _ = writeln!(
                w,
                " SG_ {} : {}|{}@1{} ({},{}) [{}|{}] \"{}\" {}",
                sig.name,
                sig.start_bit,
                sig.len,
                if sig.signed { '-' } else { '+' },
                sig.scale,
                sig.offset,
                sig.min,
                sig.max,
                sig.unit,
                rx
            );
        }
        let _ = writeln!(w);
    }
    for def in defs::ALL.iter().filter(|d| !d.other_senders.is_empty()) {
        let mut tx: Vec<&str> = vec![def.sender.dbc_name()];
        tx.extend(def.other_senders.iter().map(|n| n.dbc_name()));
        let _ = writeln!(w, "BO_TX_BU_ {} : {};", def.id, tx.join(","));
    }
    let _ = writeln!(w);
    let _ = writeln!(
        w,
        "CM_ \"epw wheelchair bus: classic CAN 2.0A at 1 Mbit/s. Generated from can-proto/src/defs.rs; do not edit by hand.\";"
    );
    for def in defs::ALL.iter() {
        let _ = writeln!(w, "CM_ BO_ {} \"{}\";", def.id, def.comment);
        for sig in def.signals.iter().filter(|s| !s.comment.is_empty()) {
            let _ = writeln!(w, "CM_ SG_ {} {} \"{}\";", def.id, sig.name, sig.comment);
        }
    }
    let _ = writeln!(w);
    let _ = writeln!(w, "BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 10000;");
    let _ = writeln!(w, "BA_DEF_ BO_ \"E2EDataID\" INT 0 65535;");
    let _ = writeln!(w, "BA_DEF_DEF_ \"GenMsgCycleTime\" 0;");
    let _ = writeln!(w, "BA_DEF_DEF_ \"E2EDataID\" 0;");
    for def in defs::ALL.iter() {
        let _ = writeln!(w, "BA_ \"GenMsgCycleTime\" BO_ {} {};", def.id, def.cycle_ms);
        if let Some(id) = def.data_id {
            let _ = writeln!(w, "BA_ \"E2EDataID\" BO_ {} {};", def.id, id);
        }
    }
    let _ = writeln!(w);
    for (msg, sig, values) in VALUE_TABLES {
        let def = defs::by_name(msg).expect("value table names a message");
        let _ = write!(w, "VAL_ {} {}", def.id, sig);
        for (v, label) in values {
            let _ = write!(w, " {v} \"{label}\"");
        }
        let _ = writeln!(w, " ;");
    }
    s
}

/// The message table and every message's layout, as Markdown, for
/// `docs/can-protocol.md` (a test keeps the two equal).
pub fn markdown_messages() -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "| ID | message | sender | receivers | period | DLC | protection |");
    let _ = writeln!(w, "|---|---|---|---|---|---|---|");
    for d in defs::ALL.iter() {
        let mut tx = d.sender.dbc_name().to_string();
        if !d.other_senders.is_empty() {
            tx.push_str(" (or any node)");
        }
        let rx =
            if d.receivers.is_empty() { "-".to_string() } else { d.receivers.iter().map(|n| n.dbc_name()).collect::<Vec<_>>().join(", ") };
        let period = match d.cycle_ms {
            0 => "event".to_string(),
            1 => "every control cycle (1 ms)".to_string(),
            ms => format!("{ms} ms"),
        };
        let prot = match d.data_id {
            Some(id) => format!("E2E, data ID 0x{id:04X}"),
            None => "none".to_string(),
        };
        let _ = writeln!(w, "| 0x{:03X} | {} | {} | {} | {} | {} | {} |", d.id, d.name, tx, rx, period, d.dlc, prot);
    }
    let _ = writeln!(w);
    let mut seen_heartbeat = false;
    for d in defs::ALL.iter() {
        let heartbeat = d.name.starts_with("Heartbeat_");
        if heartbeat && seen_heartbeat {
            continue;
        }
        seen_heartbeat |= heartbeat;
        let title = if heartbeat { "Heartbeat_<node> (0x700 + node id)".to_string() } else { format!("{} (0x{:03X})", d.name, d.id) };
        let _ = writeln!(w, "### {title}\n\n{}.\n", d.comment);
        let _ = writeln!(w, "| signal | bits | type | scale | offset | range | unit | meaning |");
        let _ = writeln!(w, "|---|---|---|---|---|---|---|---|");
        for sig in d.signals {
            let bits =
                if sig.len == 1 { format!("{}", sig.start_bit) } else { format!("{}–{}", sig.start_bit, sig.start_bit + sig.len - 1) };
            let ty = format!("{}{}", if sig.signed { "i" } else { "u" }, sig.len);
            let _ = writeln!(
                w,
                "| {} | {} | {} | {} | {} | {} … {} | {} | {} |",
                sig.name, bits, ty, sig.scale, sig.offset, sig.min, sig.max, sig.unit, sig.comment
            );
        }
        for (msg, sig, values) in VALUE_TABLES.iter().filter(|(m, _, _)| *m == d.name) {
            let _ = msg;
            let list: Vec<String> = values.iter().map(|(v, l)| format!("{v} {l}")).collect();
            let _ = writeln!(w, "\n`{sig}` values: {}.", list.join(", "));
        }
        let _ = writeln!(w);
    }
    s
}
