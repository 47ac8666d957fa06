#!/usr/bin/env python3
"""AUTOSAR E2E Profile 1 by PyPI's autosar-e2e (module e2e), an
implementation no one here wrote, against can-proto's frames.

Reads JSON from stdin: {"check": [{"id", "data_id", "data": hex}],
"protect": [{"id", "data_id", "data": hex}]}. Prints JSON: {"checked":
[bool, ...] (e2e_p01_check of each), "protected": [hex, ...]
(e2e_p01_protect of each with its counter as given)}. Run by
can-proto/tests/e2e_p01.rs.
"""
import json
import sys

try:
    import e2e.p01 as p01
except ImportError:
    print("autosar-e2e is not installed: `python3 -m pip install autosar-e2e` (cargo xtask test does this)", file=sys.stderr)
    sys.exit(3)

job = json.load(sys.stdin)
checked = []
for f in job["check"]:
    data = bytearray.fromhex(f["data"])
    checked.append(bool(p01.e2e_p01_check(data, f["data_id"], data_id_mode=p01.E2E_P01_DATAID_BOTH)))
protected = []
for f in job["protect"]:
    data = bytearray.fromhex(f["data"])
    p01.e2e_p01_protect(data, f["data_id"], data_id_mode=p01.E2E_P01_DATAID_BOTH, increment_counter=False)
    protected.append(data.hex())
json.dump({"checked": checked, "protected": protected}, sys.stdout)
