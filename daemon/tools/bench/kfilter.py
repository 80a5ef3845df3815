"""Kernel receive filters, checked functionally on real SocketCAN (never timed).

The host kernel has no AF_CAN; the check runs in the project's User-Mode-Linux guest
(``daemon.tools.bench.uml``; from a wheel, without the guest, the check reports
``skipped: ...``), where timing means nothing (a UML kernel is an ordinary process),
so only *what arrives* is checked: the daemon's bus, opened by ``drivers.can.bus.open_bus`` with
the receiver's identifiers exactly as the service opens it, reads the raw socket below
python-can's software filtering, while a second socket sends foreign frames, the chair's
frames and garbage on the chair's identifiers. Expected: no foreign frame reaches the socket
(the kernel dropped them: no per-frame cost at all in the daemon), every frame on the
daemon's identifiers does (filters select by identifier, so garbage there must be handled by
the E2E checks), and an unfiltered socket sees everything (the frames were really sent).
"""

from __future__ import annotations

import json
import sys
from typing import Any

from daemon.tools.bench import uml

FOREIGN = 150
OWN = 50
GARBAGE = 30
COUNTS = ("foreign_received", "own_received", "own_sent", "unfiltered_received", "sent")

GUEST = r"""
import json, random, socket, struct
import can
from daemon.protocol.framed import CHAIR_MESSAGES
from drivers.can.bus import open_bus
from drivers.can.busconfig import BusConfig
from drivers.can.codec import Codec

codec = Codec.from_dbc()
own_ids = sorted(codec.arbitration_id(n) for n in CHAIR_MESSAGES)
cfg = BusConfig(interface="socketcan", channel="vcan0")
daemon = open_bus(cfg, receive_ids=own_ids)
plain = can.Bus(interface="socketcan", channel="vcan0")
for bus in (daemon, plain):  # room for every frame: a full receive buffer drops silently
    bus.socket.setsockopt(socket.SOL_SOCKET, 33, 1 << 20)  # SO_RCVBUFFORCE (root)
tx = can.Bus(interface="socketcan", channel="vcan0")
rng = random.Random(1)
foreign_ids = [i for i in range(0x400, 0x700, 7)]
sent = []
for i in range(%(foreign)d):
    sent.append((foreign_ids[i %% len(foreign_ids)], "foreign"))
for i in range(%(own)d):
    sent.append((own_ids[i %% len(own_ids)], "own"))
for i in range(%(garbage)d):
    sent.append((own_ids[i %% len(own_ids)], "garbage"))
rng.shuffle(sent)
for arb, kind in sent:
    if kind == "own":
        name = next(n for n in CHAIR_MESSAGES if codec.arbitration_id(n) == arb)
        data = codec.encode(name, {k: 0 for k in codec.layouts[name].payload}, 0)
    else:
        data = rng.randbytes(8)
    tx.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))

def drain(bus):
    bus.socket.settimeout(0.5)
    ids = []
    while True:
        try:
            frame = bus.socket.recv(72)
        except (socket.timeout, TimeoutError):
            return ids
        ids.append(struct.unpack_from("=I", frame)[0] & socket.CAN_SFF_MASK)

got = drain(daemon)
everything = drain(plain)
print(json.dumps({
    "foreign_received": sum(1 for i in got if i not in own_ids),
    "own_received": sum(1 for i in got if i in own_ids),
    "own_sent": sum(1 for _, k in sent if k != "foreign"),
    "unfiltered_received": len(everything),
    "sent": len(sent),
}))
"""


def run(timeout_s: float = 90.0) -> dict[str, Any]:
    """``result``: "pass", "fail..." or "skipped: why"; the counts (None unless the guest
    reported them)."""
    found = _run(timeout_s)
    return {"result": found.pop("result"), **{k: found.get(k) for k in COUNTS}}


def _run(timeout_s: float) -> dict[str, Any]:
    ok, why = uml.uml_available()
    if not ok:
        return {"result": f"skipped: {why}"}
    script = GUEST % {"foreign": FOREIGN, "own": OWN, "garbage": GARBAGE}
    proc = uml.run_in_uml([sys.executable, "-c", script], timeout_s=timeout_s)
    if proc.returncode != 0:
        tail = (proc.stderr or "").strip().splitlines()[-3:]
        return {"result": f"fail: guest exit {proc.returncode}: {' | '.join(tail)}"}
    try:
        counts = json.loads(proc.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return {"result": f"fail: unreadable guest output {proc.stdout[-200:]!r}"}
    passed = (
        counts["foreign_received"] == 0
        and counts["own_received"] == OWN + GARBAGE
        and counts["unfiltered_received"] == FOREIGN + OWN + GARBAGE
    )
    return {"result": "pass" if passed else "fail", **counts}
