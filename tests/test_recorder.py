"""The MCAP recorder and the Rerun view's pieces, in this process: a round trip, an
interrupt in mid-record, the limit lines' names."""

from __future__ import annotations

import signal

import pytest

from logs.reader import LogReader
from logs.recorder import Recorder


def test_write_read_round_trip(tmp_path):
    path = tmp_path / "rt.mcap"
    sent = []
    with Recorder(path) as rec:
        for k in range(500):
            msg = {"t": k * 0.1, "x": float(k), "name": f"n{k % 7}", "nested": {"a": [k, k]}}
            topic = f"/topic/{k % 3}"
            rec.write(topic, "test.Msg", {"type": "object"}, k * 100_000_000, msg)
            sent.append((topic, k * 100_000_000, msg))
        rec.close()  # safe twice
    log = LogReader(path)
    assert log.complete
    assert sorted(log.messages(), key=lambda m: (m[1], m[0])) == sorted(
        sent, key=lambda m: (m[1], m[0]))
    s = log.summary()
    assert s.messages == 500 and s.topics["/topic/1"] == ("test.Msg", 167)


def test_rerun_limit_lines_are_named_by_whose_limit_and_north_is_up():
    import numpy as np

    from logs.rerun_view import limit_lines, top
    from mission.loader import load

    class Fake:
        def __init__(self) -> None:
            self.names: dict[str, str] = {}

        def log(self, path, archetype, static=False) -> None:
            names = [b for b in archetype.as_component_batches()
                     if "name" in str(b.component_descriptor()).lower()]
            self.names[path] = str(names[0].as_arrow_array()[0]) if names else ""

        def send_columns(self, *a, **k) -> None:
            pass

    fake = Fake()
    limit_lines(fake, load("paper").to_dict(), np.array([0.0, 10.0]))
    assert fake.names["/speed/limit_max/U1"] == "U1-U4 speed max (115 m/s)"
    assert fake.names["/speed/limit_max/phantom"] == "phantom speed max (440 m/s)"
    assert any(p.startswith("/turn_rate/limit_bound/") for p in fake.names)
    # the top-down view draws north up: R2, south of R1, is drawn below it
    assert top([[0.0, -4000.0]])[0, 1] > top([[0.0, 0.0]])[0, 1]


def test_an_interrupt_in_mid_record_waits_for_the_record(tmp_path, monkeypatch):
    """Ctrl-C lands wherever the main thread is, often inside a write: the record being
    written is finished first, then KeyboardInterrupt, and the log reads back whole."""
    from logs import recorder as R

    previous = signal.signal(signal.SIGINT, R.interrupt)
    path = tmp_path / "i.mcap"
    try:
        rec = R.Recorder(path)
        write = rec._file.write

        def interrupted_write(data):
            signal.raise_signal(signal.SIGINT)  # the handler runs here, mid-chunk
            return write(data)

        rec.write("/a", "t.A", {"type": "object"}, 0, {"k": 0})
        rec.write("/a", "t.A", {"type": "object"}, 1, {"k": 1})
        monkeypatch.setattr(rec._file, "write", interrupted_write)
        with pytest.raises(KeyboardInterrupt):
            rec.flush()  # the chunk is written whole, then the interrupt
        monkeypatch.setattr(rec._file, "write", write)
        rec.close()
    finally:
        signal.signal(signal.SIGINT, previous)
    log = LogReader(path)
    assert log.complete and [m["k"] for _, _, m in log.messages(["/a"])] == [0, 1]


def test_a_plans_samples_packed_in_arrays_are_the_codecs_own_bytes(tmp_path):
    """``Codec.pack_rows`` is ``pack`` row by row, bit for bit (zeros, negative zero,
    infinities, NaN, extremes too); a horizon's samples written through it decode to the
    plan's values, each heading wrapped into (-pi, pi] as ``math`` wraps it."""
    import math

    import numpy as np

    from logs.topics import SAMPLE, UAV_SAMPLE, PlanWriter
    from planner.engine import Horizon

    rng = np.random.default_rng(7)
    values = rng.normal(0.0, 1e4, (3, 2, 5, 10))
    values.flat[:6] = [0.0, -0.0, math.inf, -math.inf, math.nan, 1e308]
    data = SAMPLE.pack_rows(values)
    rows = values.reshape(-1, 10).tolist()
    assert data == b"".join(SAMPLE.pack(*r) for r in rows)
    assert SAMPLE.row_size * len(rows) == len(data)

    k, n = 4, 3  # a horizon of 4 steps for 3 UAVs, headings far outside (-pi, pi]
    states = rng.normal(0.0, 20.0, (k + 1, 5, 2, n))
    ids = ("U1", "U2", "U3")
    h = Horizon(t=0.0, dt=0.5, alpha=1.0, votes=dict.fromkeys(ids, "goal"),
                failures=dict.fromkeys(ids), margins=np.ones((5, 2, n)),
                times=np.arange(k + 1) * 0.5, states=states,
                rates=rng.normal(0.0, 1.0, (k + 1, 5, 2, n)),
                alts=rng.normal(500.0, 10.0, (k + 1, 2, n)),
                climbs=rng.normal(0.0, 1.0, (k + 1, 2, n)), copy_spread=0.0, waypoint=0)
    path = tmp_path / "plan.mcap"
    with Recorder(path) as rec:
        w = PlanWriter(rec, ids, ("R1", "R2", "R3"))
        w.horizon(h)
        w.finish(None)
    got = {(topic, t): m for topic, t, m in LogReader(path).messages(
        ["/plan/phantom", "/plan/uav/U2"])}
    from planner.plan import columns

    cols = columns(h.states, h.rates, h.alts, h.climbs)
    for j, t in enumerate(h.times.tolist()):
        for topic, row, name in (("/plan/phantom", cols[j, 0, 0], None),
                                 ("/plan/uav/U2", cols[j, 1, 1], "R2")):
            m = got[(topic, round(t * 1e9))]
            want = row.tolist()
            want[2] = math.pi - (math.pi - want[2]) % (2.0 * math.pi)
            assert [m[f] for f in ("x", "y", "heading", "speed", "turn_rate", "force",
                                   "torque", "alt", "climb_rate")] == want
            assert m["t"] == t and m.get("radar") == name
    assert UAV_SAMPLE.row_size == SAMPLE.row_size


def test_raw_link_traffic_batched_and_as_older_logs_held_it_reads_alike(tmp_path):
    """``/mavlink/<id>/raw`` messages of several datagrams (each with its time), of one
    (no ``times``), and of one as logs before the batching held it (``data`` a single
    bytes field, in the file's own schema) give the same datagrams at the same times to
    the tlog export's reader; a message whose times and datagrams do not pair is damage."""
    from logs.codec import Codec, Field
    from logs.flight import FlightWriter, datagrams
    from logs.tlog import raw_frames

    grams = [bytes([0xFD, 1, 0, 0, k, 1, 1, 0, 0, 0, k, 0, 0]) for k in range(5)]
    path = tmp_path / "raw.mcap"
    # the older layout (its own name: this process's pool holds phantom.MavlinkRaw's new one)
    old = Codec("old.MavlinkRaw", [Field("t"), Field("direction", "string"),
                                   Field("data", "bytes")])
    with Recorder(path) as rec:
        w = FlightWriter(rec)
        w.raw("U1", "in", [1.0, 1.25, 1.5], grams[:3])
        w.raw("U1", "out", [1.1], grams[3:4])
        rec.write_proto("/mavlink/U2/raw", old, round(2.0 * 1e9),
                        old.pack(2.0) + old.string("direction", "in")
                        + old.cls(data=grams[4]).SerializeToString())
    log = LogReader(path)
    assert raw_frames(log) == [(1_000_000_000, grams[0]), (1_100_000_000, grams[3]),
                               (1_250_000_000, grams[1]), (1_500_000_000, grams[2]),
                               (2_000_000_000, grams[4])]
    assert [g for _, g in raw_frames(log, "in")] == [grams[0], grams[1], grams[2], grams[4]]
    assert datagrams(5, {"t": 0.0, "data": "AAE=", "direction": "in"}) == [(5, "AAE=")]
    with pytest.raises(ValueError):
        datagrams(0, {"t": 0.0, "data": grams[:2], "times": [0.0], "direction": "in"})
