//! One source of truth: `can-proto/epw.dbc` is generated from the tables in
//! `src/defs.rs`; these tests fail when the committed file is stale, and
//! parse it back (can-dbc) to prove every message's identifier, length,
//! sender, cycle time and data ID and every signal's start bit, length,
//! byte order, signedness, scale, offset, range and unit equal the Rust
//! definitions the codecs use.

use can_dbc::{AttributeValue, ByteOrder, Dbc, MessageId, NumericValue, ValueType};
use can_proto::defs;

const DBC_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/epw.dbc");

fn committed() -> String {
    std::fs::read_to_string(DBC_PATH).expect("can-proto/epw.dbc exists")
}

#[test]
fn committed_dbc_is_the_generated_one() {
    assert!(
        committed() == can_proto::dbc::generate(),
        "can-proto/epw.dbc is stale: run `cargo run -p can-proto --example gen-dbc > can-proto/epw.dbc`"
    );
}

fn num(v: &NumericValue) -> f64 {
    match *v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

fn attr(v: Option<&AttributeValue>) -> Option<f64> {
    match v? {
        AttributeValue::Uint(u) => Some(*u as f64),
        AttributeValue::Int(i) => Some(*i as f64),
        AttributeValue::Double(d) => Some(*d),
        AttributeValue::String(_) => None,
    }
}

#[test]
fn parsed_dbc_equals_the_rust_definitions() {
    let text = committed();
    let dbc = Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("epw.dbc does not parse: {e:?}"));
    assert_eq!(dbc.messages.len(), defs::ALL.len(), "one BO_ per message");
    let node_names: Vec<&str> = dbc.nodes.iter().map(|n| n.0.as_str()).collect();
    for n in defs::Node::ALL {
        assert!(node_names.contains(&n.dbc_name()), "BU_ lists {}", n.dbc_name());
    }
    for def in defs::ALL.iter() {
        let id = MessageId::Standard(def.id);
        let m = dbc.messages.iter().find(|m| m.id == id).unwrap_or_else(|| panic!("{} missing", def.name));
        assert_eq!(m.name, def.name);
        assert_eq!(m.size, def.dlc as u64, "{}", def.name);
        assert_eq!(m.transmitter.as_deref(), Some(def.sender.dbc_name()), "{}", def.name);
        assert_eq!(m.signals.len(), def.signals.len(), "{}", def.name);
        for (s, d) in m.signals.iter().zip(def.signals) {
            let ctx = format!("{}.{}", def.name, d.name);
            assert_eq!(s.name, d.name, "{ctx}");
            assert_eq!(s.start_bit, d.start_bit as u64, "{ctx} start bit");
            assert_eq!(s.size, d.len as u64, "{ctx} length");
            assert_eq!(s.byte_order, ByteOrder::LittleEndian, "{ctx} byte order");
            assert_eq!(s.value_type, if d.signed { ValueType::Signed } else { ValueType::Unsigned }, "{ctx} signedness");
            assert_eq!(s.factor, d.scale, "{ctx} scale");
            assert_eq!(s.offset, d.offset, "{ctx} offset");
            assert_eq!(num(&s.min), d.min, "{ctx} min");
            assert_eq!(num(&s.max), d.max, "{ctx} max");
            assert_eq!(s.unit, d.unit, "{ctx} unit");
            // can-dbc reads the "no receiver" placeholder Vector__XXX as none.
            let rx: Vec<&str> = def.receivers.iter().map(|n| n.dbc_name()).collect();
            assert_eq!(s.receivers, rx, "{ctx} receivers");
        }
        assert_eq!(attr(dbc.message_attribute(id, "GenMsgCycleTime")), Some(def.cycle_ms as f64), "{} cycle time", def.name);
        match def.data_id {
            Some(d) => assert_eq!(attr(dbc.message_attribute(id, "E2EDataID")), Some(d as f64), "{} data ID", def.name),
            None => assert!(dbc.message_attribute(id, "E2EDataID").is_none()),
        }
        if !def.other_senders.is_empty() {
            let tx = dbc.message_transmitters.iter().find(|t| t.message_id == id).expect("BO_TX_BU_");
            for n in def.other_senders {
                assert!(tx.transmitter.iter().any(|t| t == n.dbc_name()), "{} may be sent by {}", def.name, n.dbc_name());
            }
        }
    }
    for (msg, sig, values) in defs::VALUE_TABLES {
        let def = defs::by_name(msg).unwrap();
        let vd = dbc.value_descriptions_for_signal(MessageId::Standard(def.id), sig).expect("VAL_");
        assert_eq!(vd.len(), values.len());
        for (v, (raw, label)) in vd.iter().zip(values) {
            assert_eq!((v.id, v.description.as_str()), (*raw as i64, *label));
        }
    }
}

/// The receive filters come from the table: epwd consumes exactly the
/// sixteen messages it decodes, the emulator the four its devices act on.
#[test]
fn the_receive_filters_follow_the_table() {
    use can_proto::defs::{self, Node};
    let epwd: Vec<u16> = defs::consumed_by(&[Node::Epwd]).map(|m| m.id).collect();
    let want = [
        defs::EMERGENCY_STOP.id,
        defs::JOYSTICK.id,
        defs::DRIVE_INHIBIT.id,
        defs::AUTONOMY_COMMAND.id,
        defs::SPEED_SCALE.id,
        defs::ATTENDANT_JOYSTICK.id,
        defs::SWITCH_INPUT.id,
        defs::SIP_PUFF_INPUT.id,
        defs::HEAD_ARRAY_INPUT.id,
        defs::SEAT_REQUEST.id,
        defs::MOTOR_FEEDBACK_R.id,
        defs::MOTOR_FEEDBACK_L.id,
        defs::DRIVE_SUPPLY_R.id,
        defs::DRIVE_SUPPLY_L.id,
        defs::INCLINOMETER.id,
        defs::SEAT_STATUS.id,
    ];
    assert_eq!(epwd, want);
    static PLANT: [Node; 6] = [Node::DriveR, Node::DriveL, Node::Joystick, Node::Inclinometer, Node::Plant, Node::Seat];
    let plant: Vec<u16> = defs::consumed_by(&PLANT).map(|m| m.id).collect();
    assert_eq!(plant, [defs::VOLTAGE_COMMAND.id, defs::SEAT_COMMAND.id, defs::DAEMON_STATUS.id, defs::DRIVE_REFERENCE.id]);
    // The ROS 2 bridge: the odometry, and what its /joint_states,
    // /battery_state and /diagnostics say.
    let bridge: Vec<u16> = defs::consumed_by(&[Node::Ros2Bridge]).map(|m| m.id).collect();
    assert_eq!(
        bridge,
        [
            defs::MOTOR_FEEDBACK_R.id,
            defs::MOTOR_FEEDBACK_L.id,
            defs::DRIVE_SUPPLY_R.id,
            defs::DRIVE_SUPPLY_L.id,
            defs::DAEMON_STATUS.id,
            defs::ODOMETRY_POSE.id,
            defs::ODOMETRY_TWIST.id
        ]
    );
}
