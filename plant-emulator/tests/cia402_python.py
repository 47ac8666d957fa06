"""python-canopen (a CANopen master and SDO client no one here wrote)
against epw-plant's emulated CiA 402 drives, run by epw-cia402-bench.

argv: the bench binary, the EDS. The bench's stdin/stdout carry `ID#HEX`
frames; a python-can virtual bus joins them to a canopen.Network. Prints
one JSON summary line on success; any failed check raises (exit 1)."""

import json
import logging
import os
import queue
import subprocess
import sys
import threading
import time

import can
import canopen
from canopen.profiles.p402 import BaseNode402
from canopen.sdo.exceptions import SdoAbortedError

BENCH, EDS = sys.argv[1], sys.argv[2]
# python-canopen warns as it falls back to SDO for the mode objects (not
# mapped here) and as this script encodes values past HighLimit on purpose.
logging.getLogger("canopen").setLevel(logging.ERROR)
NODES = (2, 3)
RATED_CURRENT_A = 20.0
RATED_TORQUE_NM = 57.8
K_NM_PER_A = 2.89
COUNTS_PER_REV = 4096
# Objects the drive itself writes as it runs: their value is not the EDS
# default once it has booted and sensed its wheel.
LIVE = {0x1001, 0x603F, 0x6041, 0x6061, 0x6064, 0x606C, 0x6077, 0x6078, 0x6079}

channel = f"epw-cia402-{os.getpid()}"
network = canopen.Network()
network.connect(interface="virtual", channel=channel)
bridge = can.Bus(interface="virtual", channel=channel)
bench = subprocess.Popen([BENCH], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
write_lock = threading.Lock()
truths = queue.Queue()
booted = set()
stop = threading.Event()


def tell(line):
    with write_lock:
        bench.stdin.write(line + "\n")
        bench.stdin.flush()


def to_bench():
    while not stop.is_set():
        m = bridge.recv(0.05)
        if m is not None:
            tell(f"{m.arbitration_id:03X}#{m.data.hex().upper()}")


def from_bench():
    for line in bench.stdout:
        line = line.strip()
        if "#" in line:
            ident, data = line.split("#")
            ident, data = int(ident, 16), bytes.fromhex(data)
            if ident & 0x780 == 0x700 and data == b"\x00":
                booted.add(ident & 0x7F)
            bridge.send(can.Message(arbitration_id=ident, data=data, is_extended_id=False))
        elif line.startswith("truth"):
            _, node, omega, current, position, supply = line.split()
            truths.put((int(node), float(omega), float(current), float(position), float(supply)))
        elif line == "paused":
            truths.put("paused")


def until(what, cond, timeout=10.0):
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


def paused_truth():
    """Freeze the bench after a period that sent every PDO; the truth it
    sensed then, per node, once python-canopen has taken the last PDOs."""
    while not truths.empty():
        truths.get_nowait()
    tell("pause")
    assert truths.get(timeout=10) == "paused"
    t = {}
    for _ in NODES:
        node, *rest = truths.get(timeout=10)
        t[node] = rest
    time.sleep(0.3)
    return t


threading.Thread(target=from_bench, daemon=True).start()
threading.Thread(target=to_bench, daemon=True).start()
summary = {"sdo_reads": 0, "sdo_writes": 0, "sdo_aborts": 0, "pdo_values": 0}
try:
    nodes = {}
    for n in NODES:
        node = BaseNode402(n, EDS)
        # Generous for a loaded CI machine; the drive answers in a period.
        node.TIMEOUT_SWITCH_STATE_FINAL = 10.0
        node.TIMEOUT_SWITCH_STATE_SINGLE = 5.0
        node.TIMEOUT_CHECK_TPDO = 5.0
        node.TIMEOUT_SWITCH_OP_MODE = 5.0
        node.TIMEOUT_RESET_FAULT = 0.2
        node.sdo.RESPONSE_TIMEOUT = 5.0
        network.add_node(node)
        nodes[n] = node
    until("both boot-ups", lambda: booted >= set(NODES))

    # --- SDO: every object of the EDS, as the EDS says -------------------
    for n, node in nodes.items():
        od = canopen.import_od(EDS, node_id=n)
        variables = []
        for obj in od.values():
            if isinstance(obj, canopen.objectdictionary.ODVariable):
                variables.append(obj)
            else:
                variables.extend(obj.subindices.values())
        for var in variables:
            where = f"node {n} {var.index:#06x}:{var.subindex} {var.name}"
            raw = node.sdo.upload(var.index, var.subindex)
            summary["sdo_reads"] += 1
            assert len(raw) == len(var.encode_raw(var.default if var.default is not None else 0)), f"{where}: {len(raw)} bytes"
            value = var.decode_raw(raw)
            if var.index not in LIVE:
                assert value == var.default, f"{where}: read {value!r}, the EDS says {var.default!r}"
            if var.access_type in ("ro", "const"):
                try:
                    node.sdo.download(var.index, var.subindex, raw)
                    raise AssertionError(f"{where}: a {var.access_type} object took a write")
                except SdoAbortedError as e:
                    assert e.code == 0x06010002, f"{where}: abort {e.code:#010x}"
                    summary["sdo_aborts"] += 1
                continue
            mapping = 0x1600 <= var.index < 0x1800 or 0x1A00 <= var.index < 0x1C00
            if mapping or var.index in (0x6040, 0x6060):
                continue  # their rules are checked below, through the PDO and 402 APIs
            node.sdo.download(var.index, var.subindex, raw)
            summary["sdo_writes"] += 1
            if var.max is not None and var.max != value and var.index != 0x1017:
                node.sdo.download(var.index, var.subindex, var.encode_raw(var.max))
                assert var.decode_raw(node.sdo.upload(var.index, var.subindex)) == var.max, where
                if var.max < (1 << (8 * len(raw) - (1 if var.data_type in canopen.objectdictionary.SIGNED_TYPES else 0))) - 1:
                    try:
                        node.sdo.download(var.index, var.subindex, var.encode_raw(var.max + 1))
                        raise AssertionError(f"{where}: {var.max + 1} past HighLimit taken")
                    except SdoAbortedError as e:
                        assert e.code == 0x06090031, f"{where}: abort {e.code:#010x}"
                        summary["sdo_aborts"] += 1
                node.sdo.download(var.index, var.subindex, raw)
                summary["sdo_writes"] += 2
        try:
            node.sdo.upload(0x2000, 0)
            raise AssertionError("an object not in the EDS was read")
        except SdoAbortedError as e:
            assert e.code == 0x06020000, f"{e.code:#010x}"

    # --- PDO remap by python-canopen's own save(), then back -------------
    node = nodes[2]
    node.tpdo.read()
    node.rpdo.read()
    node.tpdo[2].clear()
    node.tpdo[2].add_variable(0x6078)
    node.tpdo[2].add_variable(0x6064)
    node.tpdo[2].trans_type = 10
    node.tpdo[2].enabled = True
    node.tpdo[2].save()
    assert node.sdo[0x1A01][0].raw == 2 and node.sdo[0x1A01][1].raw == 0x60780010, "remapped TPDO2"
    node.tpdo.read()
    summary["remapped"] = [hex(v.index) for v in node.tpdo[2]]

    # --- BaseNode402: Operation enabled, torque, truth, quick stop, fault --
    for n, node in nodes.items():
        node.nmt.state = "PRE-OPERATIONAL"
        node.setup_402_state_machine()
    tell("sync on")
    for n, node in nodes.items():
        node.nmt.state = "OPERATIONAL"
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
        assert node.sdo[0x6061].raw == 10, f"node {n} mode display"
        node.state = "OPERATION ENABLED"
        assert node.state == "OPERATION ENABLED", f"node {n}: {node.state}"
        node.rpdo[1][0x6071].raw = 150 if n == 2 else -100
        node.rpdo[1].transmit()
    time.sleep(0.5)
    truth = paused_truth()
    for n, node in nodes.items():
        omega, current, position, supply = truth[n]
        got = {i: node.tpdo_values[i] for i in node.tpdo_values}
        want = {
            0x606C: round(omega * 1000),
            0x6078: round(current / RATED_CURRENT_A * 1000),
            0x6064: round(position / (2 * 3.141592653589793) * COUNTS_PER_REV),
            0x6077: round(K_NM_PER_A * current / RATED_TORQUE_NM * 1000),
            0x6079: round(supply * 1000),
            0x603F: 0,
        }
        for index, value in want.items():
            if index in got:
                assert got[index] == value, f"node {n} {index:#06x}: TPDO {got[index]}, truth {value}"
                summary["pdo_values"] += 1
        assert abs(omega) > 0.5 and (omega > 0) == (n == 2), f"node {n} turns by its torque: {omega} rad/s"
        assert node.state == "OPERATION ENABLED"
    tell("resume")
    for n, node in nodes.items():
        node.state = "QUICK STOP ACTIVE"
    until("both drives stopped by quick stop", lambda: all(nd.state == "SWITCH ON DISABLED" for nd in nodes.values()))
    truth = paused_truth()
    for n in NODES:
        assert abs(truth[n][0]) < 0.05, f"node {n} at rest after quick stop: {truth[n][0]} rad/s"
    tell("resume")
    for n, node in nodes.items():
        node.state = "OPERATION ENABLED"
    tell("supply 12")
    until("under-voltage faults", lambda: all(nd.state == "FAULT" for nd in nodes.values()))
    until("their EMCYs", lambda: all(any(e.code == 0x3220 for e in nd.emcy.active) for nd in nodes.values()))
    summary["emcy"] = [str(nodes[n].emcy.active[-1]) for n in NODES]
    tell("supply 24")
    for n, node in nodes.items():
        node.reset_from_fault()
        assert node.state == "OPERATION ENABLED", f"node {n} after fault reset: {node.state}"
        until(f"node {n}'s reset EMCY", lambda: not node.emcy.active)
    print(json.dumps(summary))
finally:
    stop.set()
    try:
        tell("quit")
    except Exception:
        pass
    bench.wait(timeout=10)
    network.disconnect()
    bridge.shutdown()
