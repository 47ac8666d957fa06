"""A ROS 2 observer on Cyclone DDS: publishes /speed_scale (std_msgs
Float32, 1.0 at 20 Hz, as a collision monitor with nothing in the way)
and subscribes /odom, /tf, /joint_states, /battery_state and /diagnostics
(reliable, keep-last 10; /tf 100) until SIGTERM, then writes what it
received (each /odom's stamp and pose; counts and samples of the others)
as JSON to argv[2]."""
import json, math, signal, sys, time
from cyclonedds.domain import DomainParticipant
from cyclonedds.topic import Topic
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.qos import Qos, Policy
from cyclonedds.util import duration
from cyclonedds.internal import InvalidSample
from ros2_types import Odometry, TFMessage, JointState, BatteryState, DiagnosticArray, Float32

domain, out = int(sys.argv[1]), sys.argv[2]
dp = DomainParticipant(domain)
rel = lambda depth: Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.Durability.Volatile, Policy.History.KeepLast(depth))
readers = {
    "odom": DataReader(dp, Topic(dp, "rt/odom", Odometry), qos=rel(10)),
    "tf": DataReader(dp, Topic(dp, "rt/tf", TFMessage), qos=rel(100)),
    "joint_states": DataReader(dp, Topic(dp, "rt/joint_states", JointState), qos=rel(10)),
    "battery_state": DataReader(dp, Topic(dp, "rt/battery_state", BatteryState), qos=rel(10)),
    "diagnostics": DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=rel(10)),
}
scale = DataWriter(dp, Topic(dp, "rt/speed_scale", Float32), qos=rel(10))
got = {k: [] for k in readers}
invalid = {}
running = True
def stop(*_):
    global running
    running = False
signal.signal(signal.SIGTERM, stop)
start = time.monotonic()
k = 0
while running:
    scale.write(Float32(1.0))
    for name, r in readers.items():
        for m in r.take(N=200):
            if isinstance(m, InvalidSample):
                # An instance's state, not data: the bridge's writers going
                # away when ros2_sim ends (NOT_ALIVE_NO_WRITERS). Counted.
                invalid[name] = invalid.get(name, 0) + 1
                continue
            if name == "odom":
                q = m.pose.pose.orientation
                got[name].append([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.pose.pose.position.x, m.pose.pose.position.y,
                                  2.0 * math.atan2(q.z, q.w), m.twist.twist.linear.x, m.twist.twist.angular.z, m.header.frame_id, m.child_frame_id])
            elif name == "tf":
                t = m.transforms[0]
                got[name].append([t.header.stamp.sec + t.header.stamp.nanosec * 1e-9, t.header.frame_id, t.child_frame_id, t.transform.translation.x])
            elif name == "joint_states":
                got[name].append([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, list(m.name), list(m.position), list(m.velocity)])
            elif name == "battery_state":
                got[name].append([m.voltage, m.power_supply_health, m.power_supply_status, m.present])
            else:
                got[name].append([[s.level, s.name, s.message, {kv.key: kv.value for kv in s.values}] for s in m.status])
    k += 1
    time.sleep(max(0.0, start + k * 0.05 - time.monotonic()))
got["invalid_samples"] = invalid
with open(out, "w") as f:
    json.dump(got, f)
