"""MAVLink framing cost: pymavlink's parser and packer beside mavlink_bridge.wire, for the
messages a flight streams.

    python bench/wire_bench.py [--n N]

Prints ``case=<parse|pack> message=<NAME> pymavlink_us=<p> wire_us=<w>``: microseconds a
message, the best of five runs of N each.
"""

from __future__ import annotations

import argparse
import timeit

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge import wire

MESSAGES = {
    "GLOBAL_POSITION_INT": mavlink.MAVLink_global_position_int_message(
        1234, 473977420, 85455940, 500000, 12000, 100, -200, 3, 9000),
    "ATTITUDE": mavlink.MAVLink_attitude_message(1234, 0.1, 0.02, 1.3, 0.01, 0.0, 0.03),
    "SET_POSITION_TARGET_GLOBAL_INT": mavlink.MAVLink_set_position_target_global_int_message(
        1234, 1, 1, 6, 0xDC0, 473977420, 85455940, 500.0, 20.0, 1.0, 0.0, 0, 0, 0, 0.3, 0),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    n = ap.parse_args().n
    mav = mavlink.MAVLink(None, 1, 1)
    parser = mavlink.MAVLink(None, 255, 190)
    parser.robust_parsing = True

    def pymavlink_parse(data: bytes) -> list:
        parser.buf, parser.buf_index = bytearray(), 0  # a datagram is whole (as Channel)
        parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        return parser.parse_buffer(data)

    def best(fn) -> float:
        return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6

    for name, msg in MESSAGES.items():
        data = msg.pack(mav)
        assert wire.parse(data) is not None and wire.pack(msg, 0, 1, 1) is not None
        ours = best(lambda d=data: wire.parse(d))
        theirs = best(lambda d=data: pymavlink_parse(d))
        print(f"case=parse message={name} pymavlink_us={theirs:.2f} wire_us={ours:.2f}",
              flush=True)
        ours = best(lambda m=msg: wire.pack(m, 0, 1, 1))
        theirs = best(lambda m=msg: m.pack(mav))
        print(f"case=pack message={name} pymavlink_us={theirs:.2f} wire_us={ours:.2f}",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
