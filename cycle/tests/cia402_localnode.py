"""python-canopen's LocalNode (an SDO server no one here wrote), loaded
from the drive's EDS, as the drive epwd's CANopen master configures.

argv: the EDS, the node id. stdin: `ID#HEX` (a request: the answer, or
`none` after 2 s, goes to stdout), `get INDEX SUB` (the LocalNode's value,
as unsigned little-endian, or `abort CODE`), `quit`."""

import logging
import sys

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError

logging.getLogger("canopen").setLevel(logging.ERROR)
EDS, NODE = sys.argv[1], int(sys.argv[2])
channel = f"epw-localnode-{NODE}-{id(sys)}"
network = canopen.Network()
network.connect(interface="virtual", channel=channel)
node = canopen.LocalNode(NODE, EDS)
network.add_node(node)
bus = can.Bus(interface="virtual", channel=channel)
try:
    for line in sys.stdin:
        line = line.strip()
        if line == "quit":
            break
        if line.startswith("get "):
            _, index, sub = line.split()
            try:
                raw = node.get_data(int(index, 16), int(sub))
                print(int.from_bytes(raw, "little"), flush=True)
            except SdoAbortedError as e:
                print(f"abort {e.code:#010x}", flush=True)
            continue
        ident, data = line.split("#")
        bus.send(can.Message(arbitration_id=int(ident, 16), data=bytes.fromhex(data), is_extended_id=False))
        answer = None
        while True:
            m = bus.recv(2.0)
            if m is None:
                break
            if m.arbitration_id == 0x580 + NODE:
                answer = m
                break
        if answer is None:
            print("none", flush=True)
        else:
            print(f"{answer.arbitration_id:03X}#{answer.data.hex().upper()}", flush=True)
finally:
    network.disconnect()
    bus.shutdown()
