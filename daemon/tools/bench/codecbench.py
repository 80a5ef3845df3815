"""Per-frame decode cost of the hot messages: wheelassist's fast codec against cantools.

The stream is the chair's 100 Hz burst (Joystick, WheelEncoders, WheelSpeeds, ImuGyro,
ImuAccel) with each message's counter stepping by one, 16 bursts long, cycled. Each figure is
the median over ``repeats`` passes of the per-frame mean of one pass over ``frames`` frames
(the thread's CPU clock, ``time.thread_time_ns``, around the pass, so that time the machine
gave to other processes is not counted; the loop overhead is the same for both sides).

- ``decode``: the values alone: ``Codec.decode_values`` (the compiled struct layout) against
  ``cantools.Database.decode_message`` (the baseline's decoder).
- ``receive``: everything each daemon does with a frame before its tick sees it:
  ``Receiver.receive`` (identifier, DLC, CRC, counter, ranges, channels, ``Decoded``) against
  ``BaselineDaemon.check`` (cantools decode plus the same checks).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from daemon.tools.bench.stats import median

HOT = ("Joystick", "WheelEncoders", "WheelSpeeds", "ImuGyro", "ImuAccel")
SAMPLE: dict[str, dict[str, float]] = {
    "Joystick": {"Forward": 0.5, "Side": -0.25, "ForwardInv": -0.5, "SideInv": 0.25, "Buttons": 0},
    "WheelEncoders": {"LeftAngle": 1.2345, "RightAngle": -2.5},
    "WheelSpeeds": {"LeftSpeed": 3.25, "RightSpeed": -1.5},
    "ImuGyro": {"GyroX": 0.01, "GyroY": -0.02, "GyroZ": 0.3},
    "ImuAccel": {"AccelX": 0.1, "AccelY": 0.05, "AccelZ": 9.81},
}


def _per_frame_ns(fn: Callable[[int], object], frames: int, repeats: int) -> float:
    passes = []
    for _ in range(repeats):
        start = time.thread_time_ns()
        for i in range(frames):
            fn(i)
        passes.append((time.thread_time_ns() - start) / frames)
    return median(passes)


def run(frames: int = 4000, repeats: int = 31) -> dict[str, float]:
    from daemon.config.settings import load_config
    from daemon.protocol.framed import CHAIR_MESSAGES
    from daemon.tools.bench.baseline import BaselineDaemon
    from drivers.can.codec import Codec
    from drivers.can.receiver import Receiver

    codec = Codec.from_dbc()
    stream: list[tuple[str, int, bytes]] = []
    for counter in range(16):
        for name in HOT:
            stream.append(
                (name, codec.arbitration_id(name), codec.encode(name, SAMPLE[name], counter))
            )
    n = len(stream)
    messages = [
        can.Message(timestamp=0.0, arbitration_id=arb, data=data, is_extended_id=False)
        for _, arb, data in stream
    ]
    db = codec.database
    receiver = Receiver(codec, accept=CHAIR_MESSAGES)
    baseline = BaselineDaemon(load_config(None, ["recording.enabled=false"]), None)
    for i in range(n):  # both sides accept every frame: references set, nothing rejected
        assert type(receiver.receive(stream[i][1], stream[i][2], i)).__name__ == "Decoded"
        assert type(baseline.check(messages[i], i)).__name__ == "Decoded"

    def fast_decode(i: int) -> object:
        name, _, data = stream[i % n]
        return codec.decode_values(name, data)

    def cantools_decode(i: int) -> object:
        _, arb, data = stream[i % n]
        return db.decode_message(arb, data, decode_choices=False)

    def fast_receive(i: int) -> object:
        _, arb, data = stream[i % n]
        return receiver.receive(arb, data, i)

    def baseline_receive(i: int) -> object:
        return baseline.check(messages[i % n], i)

    frames -= frames % n
    return {
        "decode.wheelassist": _per_frame_ns(fast_decode, frames, repeats),
        "decode.baseline": _per_frame_ns(cantools_decode, frames, repeats),
        "receive.wheelassist": _per_frame_ns(fast_receive, frames, repeats),
        "receive.baseline": _per_frame_ns(baseline_receive, frames, repeats),
    }
