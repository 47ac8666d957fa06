#!/usr/bin/env python3
"""Decodes frames encoded by can-proto with cantools and the committed DBC.

Reads JSON from stdin: {"dbc": path, "frames": [{"id": int, "data": hex,
"expected": {signal: physical}, "names": {signal: value-table name}}]}. Prints one line per mismatch and exits 1
if any; exits 0 with a count otherwise. Run by can-proto/tests/cantools.rs.
"""
import json
import sys

try:
    import cantools
except ImportError:
    print("cantools is not installed: `python3 -m pip install cantools` (cargo xtask test does this)", file=sys.stderr)
    sys.exit(3)

job = json.load(sys.stdin)
db = cantools.database.load_file(job["dbc"])
bad = 0
for f in job["frames"]:
    msg = db.get_message_by_frame_id(f["id"])
    values = msg.decode(bytes.fromhex(f["data"]), decode_choices=False, scaling=True)
    for name, want in f["expected"].items():
        got = values[name]
        if abs(got - want) > 1e-6 * max(1.0, abs(want)):
            print(f"{msg.name}.{name}: cantools {got!r}, can-proto {want!r}")
            bad += 1
    # The value tables: cantools names each coded value as can-proto does.
    named = msg.decode(bytes.fromhex(f["data"]), decode_choices=True, scaling=True)
    for name, want in f.get("names", {}).items():
        got = named[name]
        label = getattr(got, "name", None)
        if label != want:
            print(f"{msg.name}.{name}: cantools names it {label!r} ({got!r}), can-proto {want!r}")
            bad += 1
    for sig in msg.signals:
        if sig.choices and sig.name not in f.get("names", {}):
            print(f"{msg.name}.{sig.name}: the DBC has a value table that can-proto does not")
            bad += 1
    # And cantools' own encoding of those values gives the same bytes.
    again = msg.encode(values, scaling=True, strict=False)
    if again.hex() != f["data"]:
        print(f"{msg.name}: cantools re-encodes {again.hex()} from {f['data']}")
        bad += 1
print(f"cantools checked {len(job['frames'])} frames, {bad} mismatches")
sys.exit(1 if bad else 0)
