#!/usr/bin/env python3
"""Reads an epw run's MCAP with the mcap and mcap-ros2-support readers (no
one here wrote them) and holds every channel's values to the run's CSV and
candump log.

Usage: mcap_check.py RUN.mcap [--csv RUN.csv] [--candump LOG]
[--replay-csv DIFFERENCES.csv]. Prints one line per channel with its
message count; exits 1 on a mismatch (each printed, the first ten), 3 when
the readers are missing. Run by tools/tests/mcap.rs.
"""
import argparse
import csv
import math
import sys

try:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
except ImportError:
    print("mcap and mcap-ros2-support are not installed: `pip install mcap mcap-ros2-support` (cargo xtask test does this)", file=sys.stderr)
    sys.exit(3)

ap = argparse.ArgumentParser()
ap.add_argument("mcap")
ap.add_argument("--csv")
ap.add_argument("--candump")
# The candump log's clock less the MCAP's (a live recording: candump's
# stamps are the wall clock's, the rows' the emulator's).
ap.add_argument("--can-offset", type=float, default=0.0)
ap.add_argument("--replay-csv")
args = ap.parse_args()
mcap_path, candump = args.mcap, args.candump
rows = list(csv.DictReader(open(args.csv))) if args.csv else None
by_topic = {}
with open(mcap_path, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    header = reader.get_header()
    assert header.profile == "ros2", header.profile
    for schema, channel, message, decoded in reader.iter_decoded_messages():
        by_topic.setdefault(channel.topic, []).append((schema.name, message.log_time, decoded))

bad = 0


def near(a, b, what):
    """a (exact, from the MCAP) against b, a number as the CSV or the log
    prints it: equal to within half its last printed digit."""
    global bad
    text = str(b)
    digits = len(text.split(".")[1]) if "." in text else 0
    if abs(a - float(b)) > 0.5 * 10.0 ** -digits + 1e-12:
        if bad < 10:
            print(f"{what}: MCAP {a!r}, CSV {b!r}")
        bad += 1


def stamp(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


for topic in ["/odom", "/joint_states", "/wheel_command"] if rows is not None else []:
    msgs = by_topic.get(topic, [])
    if len(msgs) != len(rows):
        print(f"{topic}: {len(msgs)} messages for {len(rows)} CSV rows")
        bad += 1
        continue
    for i, ((schema, log_time, m), r) in enumerate(zip(msgs, rows)):
        near(log_time * 1e-9, r["t_s"], f"{topic}[{i}] log time")
        near(stamp(m.header), r["t_s"], f"{topic}[{i}] stamp")
        if topic == "/odom":
            assert schema == "nav_msgs/msg/Odometry", schema
            p = m.pose.pose
            near(p.position.x, r["x_m"], f"odom[{i}].x")
            near(p.position.y, r["y_m"], f"odom[{i}].y")
            near(p.position.z, r["z_m"], f"odom[{i}].z")
            yaw = 2.0 * math.atan2(p.orientation.z, p.orientation.w)
            h = float(r["heading_rad"])
            near(h + math.remainder(yaw - h, 2 * math.pi), r["heading_rad"], f"odom[{i}].yaw")
            near(m.twist.twist.linear.x, r["v_m_s"], f"odom[{i}].v")
            near(m.twist.twist.angular.z, r["phidot_rad_s"], f"odom[{i}].yaw rate")
        elif topic == "/joint_states":
            assert schema == "sensor_msgs/msg/JointState", schema
            assert list(m.name) == ["wheel_right", "wheel_left"], m.name
            near(m.velocity[0], r["omega_r_rad_s"], f"joint[{i}].velocity R")
            near(m.velocity[1], r["omega_l_rad_s"], f"joint[{i}].velocity L")
            near(m.effort[0], r["torque_r_nm"], f"joint[{i}].effort R")
            near(m.effort[1], r["torque_l_nm"], f"joint[{i}].effort L")
        else:
            assert schema == "epw_msgs/msg/WheelCommand", schema
            near(m.voltage_r_v, r["voltage_r_v"], f"cmd[{i}].voltage R")
            near(m.voltage_l_v, r["voltage_l_v"], f"cmd[{i}].voltage L")
            near(m.yref_r_rad_s, r["yref_r_rad_s"], f"cmd[{i}].yref R")
            near(m.yref_l_rad_s, r["yref_l_rad_s"], f"cmd[{i}].yref L")
    print(f"{topic}: {len(msgs)} messages, each the CSV's row")

if candump:
    lines = [l for l in open(candump) if l.startswith("(")]
    msgs = by_topic.get("/can", [])
    if len(msgs) != len(lines):
        print(f"/can: {len(msgs)} messages for {len(lines)} candump lines")
        bad += 1
    for i, ((schema, log_time, m), l) in enumerate(zip(msgs, lines)):
        assert schema == "can_msgs/msg/Frame", schema
        ts, _iface, frame = l.split()[:3]
        ident, data = frame.split("#")
        near(stamp(m.header) + args.can_offset, ts.strip("()"), f"can[{i}] stamp")
        near(log_time * 1e-9 + args.can_offset, ts.strip("()"), f"can[{i}] log time")
        if m.id != int(ident, 16) or bytes(m.data[: m.dlc]).hex().upper() != data.upper():
            if bad < 10:
                print(f"can[{i}]: MCAP {m.id:03X}#{bytes(m.data[:m.dlc]).hex()} vs candump {frame}")
            bad += 1
    if rows and msgs:
        # On the rows' timeline: the bus's frames within the run's span.
        t0, t1 = float(rows[0]["t_s"]), float(rows[-1]["t_s"])
        inside = sum(1 for (_, lt, _) in msgs if t0 - 0.01 <= lt * 1e-9 <= t1 + 0.01)
        if inside < 0.99 * len(msgs):
            print(f"/can: only {inside} of {len(msgs)} frames on the rows' timeline [{t0}, {t1}] s")
            bad += 1
    print(f"/can: {len(msgs)} frames, each the candump log's")

if args.replay_csv:
    diffs = list(csv.DictReader(open(args.replay_csv)))
    msgs = by_topic.get("/replay/difference", [])
    if len(msgs) != len(diffs):
        print(f"/replay/difference: {len(msgs)} messages for {len(diffs)} CSV rows")
        bad += 1
    for i, ((schema, log_time, m), r) in enumerate(zip(msgs, diffs)):
        assert schema == "epw_msgs/msg/ReplayDifference", schema
        near(stamp(m.header), r["t_s"], f"difference[{i}] stamp")
        if m.cycle != int(r["cycle"]) or int(m.recorded_enable) != int(r["recorded_enable"]) or int(m.replayed_enable) != int(r["replayed_enable"]):
            print(f"difference[{i}]: cycle or Enable differs: {m} vs {r}")
            bad += 1
        for k in ["recorded_r_v", "recorded_l_v", "replayed_r_v", "replayed_l_v"]:
            near(getattr(m, k), r[k], f"difference[{i}].{k}")
    print(f"/replay/difference: {len(msgs)} messages, each the CSV's row")

unknown = set(by_topic) - {"/odom", "/joint_states", "/wheel_command", "/can", "/replay/difference"}
if unknown:
    print(f"channels not checked: {sorted(unknown)}")
    bad += 1
sys.exit(1 if bad else 0)
