//! Bus load of the default schedule at 1 Mbit/s, counting worst-case bit
//! stuffing.
//!
//! A classic base-format data frame of `n` bytes is `47 + 8n` bits on the
//! wire (SOF, 11-bit ID, RTR, IDE, r0, DLC, data, 15-bit CRC, CRC and ACK
//! delimiters, ACK slot, 7-bit EOF, 3-bit intermission). Stuffing applies
//! from SOF to the end of the CRC, `34 + 8n` bits, and adds at most one bit
//! per four after the first: `⌊(34 + 8n − 1)/4⌋`. An 8-byte frame is 111
//! bits nominal and up to 135 stuffed.

use crate::defs::{self, MessageDef};

/// The bit rate, bit/s.
pub const BITRATE_BPS: f64 = 1_000_000.0;

/// Nominal bits of a base-format data frame with `dlc` bytes.
pub const fn nominal_bits(dlc: u8) -> u32 {
    47 + 8 * dlc as u32
}

/// Worst-case bits with stuffing.
pub const fn stuffed_bits(dlc: u8) -> u32 {
    let stuffable = 34 + 8 * dlc as u32;
    nominal_bits(dlc) + (stuffable - 1) / 4
}

/// One message's share of the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadRow {
    /// The message.
    pub def: &'static MessageDef,
    /// Frames per second in the schedule.
    pub frames_per_s: f64,
    /// Bits per frame, nominal.
    pub nominal_bits: u32,
    /// Bits per frame, worst-case stuffed.
    pub stuffed_bits: u32,
}

impl LoadRow {
    /// Load fraction, nominal.
    pub fn load_nominal(&self) -> f64 {
        self.frames_per_s * self.nominal_bits as f64 / BITRATE_BPS
    }
    /// Load fraction, worst-case stuffed.
    pub fn load_stuffed(&self) -> f64 {
        self.frames_per_s * self.stuffed_bits as f64 / BITRATE_BPS
    }
}

/// The default schedule for a control rate (messages sent every control
/// cycle follow it; the others their own cycle time). Event-driven
/// messages count zero.
pub fn schedule(control_rate_hz: f64) -> [LoadRow; defs::ALL.len()] {
    core::array::from_fn(|i| {
        let def = &defs::ALL[i];
        let frames_per_s = match def.cycle_ms {
            0 => 0.0,
            1 => control_rate_hz,
            ms => 1000.0 / ms as f64,
        };
        LoadRow { def, frames_per_s, nominal_bits: nominal_bits(def.dlc), stuffed_bits: stuffed_bits(def.dlc) }
    })
}

/// Total load `(nominal, stuffed)` of a chair's schedule: every message,
/// except that of the alternative input modules ([`defs::ALTERNATIVE_INPUTS`]: a
/// chair fits one beside its joystick) only the busiest module's count,
/// and none of the emulator's test telemetry (PlantTruth and its
/// heartbeat: never on a real chair).
pub fn total(rows: &[LoadRow]) -> (f64, f64) {
    let sum = |f: &dyn Fn(&LoadRow) -> bool| {
        rows.iter().filter(|r| f(r)).fold((0.0, 0.0), |(a, b), r| (a + r.load_nominal(), b + r.load_stuffed()))
    };
    let (n, s) = sum(&|r| !defs::ALTERNATIVE_INPUTS.contains(&r.def.sender) && r.def.sender != defs::Node::Plant);
    let (an, as_) = defs::ALTERNATIVE_INPUTS
        .iter()
        .map(|node| sum(&|r| r.def.sender == *node))
        .fold((0.0f64, 0.0f64), |(a, b), (x, y)| (a.max(x), b.max(y)));
    (n + an, s + as_)
}

/// The table as Markdown.
#[cfg(feature = "std")]
pub fn markdown_table(control_rate_hz: f64) -> String {
    use std::fmt::Write;
    let rows = schedule(control_rate_hz);
    let mut s = String::new();
    let _ = writeln!(s, "| message | ID | DLC | frames/s | bits nominal | bits stuffed (worst) | load nominal | load stuffed |");
    let _ = writeln!(s, "|---|---|---|---:|---:|---:|---:|---:|");
    for r in &rows {
        let _ = writeln!(
            s,
            "| {} | 0x{:03X} | {} | {} | {} | {} | {:.2} % | {:.2} % |",
            r.def.name,
            r.def.id,
            r.def.dlc,
            if r.frames_per_s == 0.0 { "event".to_string() } else { format!("{:.0}", r.frames_per_s) },
            r.nominal_bits,
            r.stuffed_bits,
            100.0 * r.load_nominal(),
            100.0 * r.load_stuffed()
        );
    }
    let (n, st) = total(&rows);
    let _ = writeln!(
        s,
        "| **total** (one alternative input module: the busiest; no test telemetry) | | | | | | **{:.2} %** | **{:.2} %** |",
        100.0 * n,
        100.0 * st
    );
    s
}

/// Whether a message is one of the native drive contract's, which CANopen
/// drives replace: the command to the boards and what the boards send,
/// except their heartbeats (a CANopen drive sends the same frame).
pub fn is_native_drive_traffic(def: &MessageDef) -> bool {
    (def.name == "VoltageCommand" || matches!(def.sender, defs::Node::DriveR | defs::Node::DriveL)) && def.id & 0x780 != 0x700
}

/// The chair's load with CiA 402 drives `(nominal, stuffed)`: the default
/// schedule without the native drive traffic, plus the SYNC every cycle and
/// each drive's PDOs of [`crate::canopen::epw402::PDOS`] (a synchronous PDO
/// every `transmission_type`-th SYNC; the controlword's event-driven RPDO
/// counted at its refresh, every tenth cycle), and the drives' heartbeats
/// every `drive_heartbeat_ms` (the master's default 20 ms, where the native
/// boards send theirs every 100 ms).
pub fn cia402_total(control_rate_hz: f64, drive_heartbeat_ms: f64) -> (f64, f64) {
    let rows = schedule(control_rate_hz);
    let native =
        rows.iter().filter(|r| is_native_drive_traffic(r.def)).fold((0.0, 0.0), |(a, b), r| (a + r.load_nominal(), b + r.load_stuffed()));
    let (n, st) = total(&rows);
    let mut canopen = (control_rate_hz * nominal_bits(0) as f64 / BITRATE_BPS, control_rate_hz * stuffed_bits(0) as f64 / BITRATE_BPS);
    let extra_heartbeats_per_s = 2.0 * (1000.0 / drive_heartbeat_ms - 1000.0 / 100.0);
    canopen.0 += extra_heartbeats_per_s * nominal_bits(1) as f64 / BITRATE_BPS;
    canopen.1 += extra_heartbeats_per_s * stuffed_bits(1) as f64 / BITRATE_BPS;
    for p in &crate::canopen::epw402::PDOS {
        let every = if (1..=240).contains(&p.transmission_type) { p.transmission_type as f64 } else { 10.0 };
        let dlc = p.mapping().len_bytes();
        let frames_per_s = 2.0 * control_rate_hz / every;
        canopen.0 += frames_per_s * nominal_bits(dlc) as f64 / BITRATE_BPS;
        canopen.1 += frames_per_s * stuffed_bits(dlc) as f64 / BITRATE_BPS;
    }
    (n - native.0 + canopen.0, st - native.1 + canopen.1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_bits() {
        assert_eq!(nominal_bits(8), 111);
        assert_eq!(stuffed_bits(8), 135);
        assert_eq!(nominal_bits(0), 47);
        assert_eq!(stuffed_bits(0), 55);
    }

    #[test]
    fn default_schedule_stays_under_half_the_bus() {
        let rows = schedule(1000.0);
        let (nominal, stuffed) = total(&rows);
        assert!(stuffed <= 0.50, "worst-case load {:.1} %", 100.0 * stuffed);
        assert!(nominal < stuffed);
        // One alternative input module counts, the busiest.
        let all: f64 = rows.iter().map(|r| r.load_stuffed()).sum();
        let module = |n| rows.iter().filter(|r| r.def.sender == n).map(|r| r.load_stuffed()).sum::<f64>();
        let [a, b, c] = defs::ALTERNATIVE_INPUTS.map(module);
        assert!(a > 0.0 && b > 0.0 && c > 0.0);
        let plant: f64 = rows.iter().filter(|r| r.def.sender == defs::Node::Plant).map(|r| r.load_stuffed()).sum();
        assert!(plant > 0.0);
        assert!((all - plant - a - b - c + a.max(b).max(c) - stuffed).abs() < 1e-12);
        // The three per-cycle frames dominate.
        let per_cycle: f64 = rows.iter().filter(|r| r.def.cycle_ms == 1).map(|r| r.load_stuffed()).sum();
        assert!((per_cycle - (115.0 + 2.0 * 135.0) / 1000.0).abs() < 1e-12);
        #[cfg(feature = "std")]
        println!("{}", markdown_table(1000.0));
    }

    #[test]
    fn cia402_drives_cost_more_of_the_bus_than_the_native_contract() {
        // What the CiA 402 drives replace: the command and the boards'
        // feedback and supply messages, not their heartbeats.
        let rows = schedule(1000.0);
        let replaced: Vec<&str> = rows.iter().filter(|r| is_native_drive_traffic(r.def)).map(|r| r.def.name).collect();
        assert_eq!(replaced, ["VoltageCommand", "MotorFeedbackR", "MotorFeedbackL", "DriveSupplyR", "DriveSupplyL"]);
        let (native_n, native_s) = total(&rows);
        let (n, s) = cia402_total(1000.0, 20.0);
        // By hand at 1 kHz, stuffed: SYNC 55, two RPDO1 (2 bytes) 2·75,
        // two TPDO1 (6 bytes) 2·115 bits per cycle; a tenth of two RPDO2
        // (75), two TPDO2 (8 bytes, 135) and two TPDO3 (115): 65 bits; in
        // place of the native 115 + 2·135 per cycle and the supplies; and
        // 2 × 40 more heartbeats a second (65 bits each).
        let supplies: f64 = rows.iter().filter(|r| r.def.name.starts_with("DriveSupply")).map(|r| r.load_stuffed()).sum();
        let by_hand = native_s - (115.0 + 270.0) / 1000.0 - supplies + (55.0 + 150.0 + 230.0 + 65.0) / 1000.0 + 80.0 * 65.0 / 1e6;
        assert!((s - by_hand).abs() < 1e-12, "{s} vs {by_hand}");
        assert!(s > native_s && n > native_n);
        assert!(s < 0.65, "CiA 402 at 1 kHz: {:.1} % worst case", 100.0 * s);
        let (_, s500) = cia402_total(500.0, 20.0);
        assert!(s500 < native_s, "at 500 Hz: {:.1} %", 100.0 * s500);
        #[cfg(feature = "std")]
        println!(
            "CiA 402 at 1 kHz: {:.1} % nominal, {:.1} % stuffed (native {:.1} %, {:.1} %); at 500 Hz {:.1} % stuffed",
            100.0 * n,
            100.0 * s,
            100.0 * native_n,
            100.0 * native_s,
            100.0 * s500
        );
    }
}
