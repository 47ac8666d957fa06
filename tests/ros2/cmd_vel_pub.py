"""A ROS 2 /cmd_vel publisher on Cyclone DDS (no ROS installation): the
ROS 2 type name and QoS (reliable, volatile, keep-last 10), 20 Hz. It
drives 8 s straight at 0.5 m/s, then a 1.6 m circle (10.05 m) at 0.5 m/s
for 26 s, then is killed (SIGKILL: no goodbye to DDS), as a crashed
navigation stack would be."""
import math, os, signal, sys, time
from cyclonedds.domain import DomainParticipant
from cyclonedds.topic import Topic
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Qos, Policy
from cyclonedds.util import duration
from ros2_types import Twist, Vector3

domain = int(sys.argv[1])
dp = DomainParticipant(domain)
qos = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.Durability.Volatile, Policy.History.KeepLast(10))
w = DataWriter(dp, Topic(dp, "rt/cmd_vel", Twist, qos=qos), qos=qos)
start = time.monotonic()
k = 0
while True:
    t = k * 0.05
    if t >= 34.0:
        sys.stdout.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    yaw = 0.0 if t < 8.0 else 0.5 / 1.6
    w.write(Twist(linear=Vector3(0.5, 0.0, 0.0), angular=Vector3(0.0, 0.0, yaw)))
    k += 1
    time.sleep(max(0.0, start + k * 0.05 - time.monotonic()))
