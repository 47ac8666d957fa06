//! `epw decode` on a CANopen session (issue 25): two emulated CiA 402
//! drives brought up by a small master here (NMT, SDO configuration,
//! controlword walk, SYNC, torque targets), run, quick-stopped, faulted by
//! an under-voltage and reset, written as a candump log and decoded by
//! can-proto's decoder, the one `epw decode` runs. Every frame is named
//! and none is flagged.

use can_proto::Frame;
use can_proto::canopen::ds402::*;
use can_proto::canopen::epw402::{NODE_L, NODE_R};
use can_proto::canopen::sdo::SdoRequest;
use can_proto::canopen::{NmtCommand, cob, nmt};
use can_proto::pretty::{Decoder, format_record};
use epw_plant::cia402::stand::Stand;

#[test]
fn a_canopen_session_decodes_clean_and_every_kind_is_named() {
    let mut stands = [Stand::new(NODE_R), Stand::new(NODE_L)];
    let mut log = String::new();
    let mut t = 0.0;
    let bus = |stands: &mut [Stand; 2], log: &mut String, t: f64, from_master: Option<Frame>| {
        let mut frames: Vec<Frame> = from_master.into_iter().collect();
        for s in stands.iter_mut() {
            if let Some(f) = frames.first() {
                s.hear(f, t);
            }
            frames.append(&mut s.drive.outbox);
        }
        for f in &frames {
            can_proto::log::write_line(log, t, "can0", f).unwrap();
            log.push('\n');
        }
    };
    let period = |stands: &mut [Stand; 2], log: &mut String, t: &mut f64, sync: bool| {
        let mut frames = Vec::new();
        if sync {
            frames.push(nmt::sync());
            for s in stands.iter_mut() {
                s.hear(&nmt::sync(), *t);
            }
        }
        for s in stands.iter_mut() {
            s.period(*t, 1e-3);
            frames.append(&mut s.drive.outbox);
        }
        for f in &frames {
            can_proto::log::write_line(log, *t, "can0", f).unwrap();
            log.push('\n');
        }
        *t += 1e-3;
    };
    period(&mut stands, &mut log, &mut t, false);
    for node in [NODE_R, NODE_L] {
        for (index, sub, value, len) in [(MODES_OF_OPERATION, 0, 10, 1), (0x1017, 0, 10, 2), (0x1016, 1, (1 << 16) | 50, 4)] {
            bus(&mut stands, &mut log, t, Some(SdoRequest::write(index, sub, value, len).encode(node)));
        }
        bus(&mut stands, &mut log, t, Some(SdoRequest::Upload { index: 0x6041, sub: 0 }.encode(node)));
        bus(&mut stands, &mut log, t, Some(SdoRequest::write(0x6041, 0, 0, 2).encode(node)));
    }
    bus(&mut stands, &mut log, t, Some(NmtCommand::Start.encode(0)));
    for cw in [0x06u16, 0x07, 0x0F] {
        for node in [NODE_R, NODE_L] {
            bus(&mut stands, &mut log, t, Some(Frame::new(cob::rpdo(2, node), &cw.to_le_bytes()).unwrap()));
        }
        period(&mut stands, &mut log, &mut t, true);
    }
    for k in 0..300 {
        if k % 10 == 0 {
            bus(&mut stands, &mut log, t, Some(nmt::heartbeat(1, can_proto::NmtState::Operational)));
        }
        for node in [NODE_R, NODE_L] {
            bus(&mut stands, &mut log, t, Some(Frame::new(cob::rpdo(1, node), &200i16.to_le_bytes()).unwrap()));
        }
        period(&mut stands, &mut log, &mut t, true);
    }
    for node in [NODE_R, NODE_L] {
        bus(&mut stands, &mut log, t, Some(Frame::new(cob::rpdo(2, node), &0x0002u16.to_le_bytes()).unwrap()));
    }
    for k in 0..300 {
        if k % 10 == 0 {
            bus(&mut stands, &mut log, t, Some(nmt::heartbeat(1, can_proto::NmtState::Operational)));
        }
        period(&mut stands, &mut log, &mut t, true);
    }
    assert!(stands.iter().all(|s| s.drive.state == State402::SwitchOnDisabled), "quick stop ended");
    for cw in [0x06u16, 0x07, 0x0F] {
        for node in [NODE_R, NODE_L] {
            bus(&mut stands, &mut log, t, Some(Frame::new(cob::rpdo(2, node), &cw.to_le_bytes()).unwrap()));
        }
        period(&mut stands, &mut log, &mut t, true);
    }
    stands.iter_mut().for_each(|s| s.supply_v = 12.0);
    period(&mut stands, &mut log, &mut t, true);
    assert!(stands.iter().all(|s| s.drive.state == State402::Fault));
    stands.iter_mut().for_each(|s| s.supply_v = 24.0);
    for cw in [0x00u16, 0x80] {
        for node in [NODE_R, NODE_L] {
            bus(&mut stands, &mut log, t, Some(Frame::new(cob::rpdo(2, node), &cw.to_le_bytes()).unwrap()));
        }
    }
    bus(&mut stands, &mut log, t, Some(NmtCommand::ResetNode.encode(NODE_L)));
    period(&mut stands, &mut log, &mut t, true);

    let mut d = Decoder::new();
    let mut text = String::new();
    for (k, line) in log.lines().enumerate() {
        let rec = d.feed(k as u64 + 1, line).unwrap_or_else(|e| panic!("line {}: {line}: {e:?}", k + 1)).expect("a frame");
        let shown = format_record(&rec);
        assert!(rec.is_clean(), "line {}: {line} decodes as {shown}", k + 1);
        text.push_str(&shown);
        text.push('\n');
    }
    let s = d.stats;
    assert!(!s.has_errors(), "{s:?}");
    assert_eq!(s.valid, s.frames, "{s:?}");
    assert!(s.canopen > 1000, "{s:?}");
    for kind in [
        "NMT Start all nodes",
        "NMT ResetNode node 3",
        "SYNC",
        "SDO write node 2 0x6060:0 = 10",
        "SDO read node 3 0x6041:0",
        "attempt to write a read-only object",
        "EMCY node 2 ErrorCode=0x3220",
        "EMCY node 3 ErrorCode=0x0000",
        "RPDO1 node 2 TargetTorque=200",
        "RPDO2 node 3 Controlword=0x2",
        "TPDO1 node 2 Statusword=0x",
        "(OPERATION ENABLED)",
        "(QUICK STOP ACTIVE)",
        "TPDO2 node 3 PositionActual=",
        "TPDO3 node 2 DcLinkVoltage=0x5DC0",
    ] {
        assert!(text.contains(kind), "`{kind}` not in the decoded session:\n{}", &text[..text.len().min(4000)]);
    }
}
