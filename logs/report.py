"""``phantom report``: the paper's figures from a plan or flight log, and an index.html.

Fig. 4 tracks (radars, lines of sight at a few instants, phantom and UAV paths); Fig. 5
speed and turn rate with their bounds, and the same per UAV (small multiples, planned
against flown); Fig. 6 torque and force; Fig. 7 ``v_i/v`` and
``r_i/R_i``; for flights, tracking error and coherence spread.
"""

from __future__ import annotations

import html
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from logs.errors import LogError
from logs.reader import LogReader
from planner.model import Limits

PHANTOM_COLOR = "black"
PANELS_MAX = 12  # per-UAV small multiples: the first this many UAVs (a note names the rest)


@dataclass(frozen=True)
class Figure:
    path: Path
    title: str
    panels: tuple[str, ...]


@dataclass
class _Data:
    mission: dict
    plan: dict[str, np.ndarray]  # who -> (S, 8) t, x, y, heading, speed, turn_rate, f, tau
    flown: dict[str, np.ndarray]  # vid -> (S, 6) t, x, y, alt, heading, speed
    metrics_t: np.ndarray
    tracking: dict[str, np.ndarray]
    spread: np.ndarray
    stop: dict | None
    horizons: list[dict]
    verdict: list[dict] = field(default_factory=list)  # the flight's summary (/log)
    tolerance: float | None = None  # m: the tracking tolerance the flight was judged by
    spread_3d: np.ndarray = field(default_factory=lambda: np.empty(0))
    echo: dict[str, np.ndarray] = field(default_factory=dict)  # radar -> (S, 2) az, el mrad
    decisions: list[dict] = field(default_factory=list)  # /flight/go, in order


_PLAN_FIELDS = ("t", "x", "y", "heading", "speed", "turn_rate", "force", "torque")


def _load(log: LogReader) -> _Data:
    names = log.topic_names()
    wanted = None if names is None else [
        t for t in names if t in ("/mission", "/plan/phantom", "/plan/stop", "/plan/horizon",
                                  "/metrics", "/log", "/flight", "/flight/go")
        or t.startswith("/plan/uav/") or (t.startswith("/vehicle/") and t.endswith("/state"))]
    mission, stop = None, None
    verdict: list[dict] = []  # the flight's own summary lines, from /log
    tolerance = None
    plan: dict[str, list] = defaultdict(list)
    flown: dict[str, list] = defaultdict(list)
    metrics: list[dict] = []
    horizons: list[dict] = []
    decisions: list[dict] = []
    for topic, _, m in log.messages(wanted, ordered=False):  # sorted below
        if topic == "/flight/go":
            decisions.append(m)
        elif topic == "/mission":
            mission = m
        elif topic == "/plan/phantom" or topic.startswith("/plan/uav/"):
            who = "phantom" if topic == "/plan/phantom" else topic.rsplit("/", 1)[1]
            plan[who].append([m[k] for k in _PLAN_FIELDS])
        elif topic.startswith("/vehicle/") and topic.endswith("/state"):
            flown[topic.split("/")[2]].append(
                [m[k] for k in ("t", "x", "y", "alt", "heading", "speed")])
        elif topic == "/metrics":
            metrics.append(m)
        elif topic == "/plan/stop":
            stop = m
        elif topic == "/plan/horizon":
            horizons.append(m)
        elif topic == "/flight":
            tolerance = m.get("track_tolerance")
        elif topic == "/log" and m.get("name") == "flight" and m.get("message", "").startswith(
                "flight:"):
            verdict = [m]  # the flight's summary begins here (a new one replaces it)
        elif topic == "/log" and m.get("name") == "flight" and verdict:
            verdict.append(m)
    # a flight stopped before its run (a no-go) has its mission and decisions, no plan
    if mission is None or ("phantom" not in plan and not decisions):
        raise LogError(log.path, "no /mission and /plan/phantom: not a phantom-track log")

    def arr(d: dict[str, list]) -> dict[str, np.ndarray]:
        return {k: np.array(sorted(v)) for k, v in d.items()}

    metrics.sort(key=lambda m: m["t"])
    horizons.sort(key=lambda h: h["t"])
    ids = sorted({k for m in metrics for k in m["tracking_error"]})
    mt = np.array([m["t"] for m in metrics])
    tracking = {v: np.array([m["tracking_error"].get(v, np.nan) for m in metrics])
                for v in ids}
    spread = np.array([np.nan if m.get("coherence_spread") is None else m["coherence_spread"]
                       for m in metrics])
    spread_3d = np.array([np.nan if m.get("coherence_spread_3d") is None
                          else m["coherence_spread_3d"] for m in metrics])
    rids = sorted({r for m in metrics for r in m.get("radars", {})})
    echo = {r: np.array([[m["radars"][r]["azimuth_error"], m["radars"][r]["elevation_error"]]
                         if r in m.get("radars", {}) else [np.nan, np.nan] for m in metrics])
            for r in rids}
    decisions.sort(key=lambda m: m["t"])
    return _Data(mission, arr(plan), arr(flown), mt, tracking, spread, stop, horizons,
                 verdict, tolerance, spread_3d, echo, decisions)


def _colors(d: _Data) -> dict[str, object]:
    """One colour per vehicle, the same in every figure, for its plan (dashed) and its
    flight (solid); the phantom black."""
    uids = sorted(k for k in d.plan if k != "phantom")
    cmap = plt.get_cmap("tab10" if len(uids) <= 10 else "tab20")
    return {"phantom": PHANTOM_COLOR} | {u: cmap(k % cmap.N) for k, u in enumerate(uids)}


def _flown_turn_rate(fl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn rate from the telemetry's heading: unwrapped, resampled at 10 Hz (telemetry
    arrives unevenly and sometimes twice with one time), differentiated."""
    t, k = np.unique(fl[:, 0], return_index=True)
    if len(t) < 3:
        return t, np.zeros_like(t)
    grid = np.arange(t[0], t[-1], 0.1)
    heading = np.interp(grid, t, np.unwrap(fl[k, 4]))
    return grid, np.gradient(heading, grid)


def _bounds(lim: dict, v: np.ndarray) -> np.ndarray:
    """The turn-rate bound at speeds ``v``, by the planner's own rule."""
    return np.broadcast_to(Limits.from_dict(lim).turn_bound(v), v.shape)


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig4(d: _Data, out: Path) -> Figure:
    fig, ax = plt.subplots(figsize=(8, 7))
    radars = {r["id"]: (r["x"], r["y"]) for r in d.mission["radars"]}
    ph = d.plan["phantom"]
    for rid, (x, y) in radars.items():
        ax.plot(x / 1e3, y / 1e3, "^", color="tab:orange", ms=10)
        ax.annotate(rid, (x / 1e3, y / 1e3), textcoords="offset points", xytext=(5, 5))
    for k in np.linspace(0, len(ph) - 1, 5).astype(int):
        for x, y in radars.values():
            ax.plot([x / 1e3, ph[k, 1] / 1e3], [y / 1e3, ph[k, 2] / 1e3], color="0.75",
                    lw=0.7, zorder=0)
    ax.plot(ph[:, 1] / 1e3, ph[:, 2] / 1e3, color=PHANTOM_COLOR, lw=2, label="phantom")
    colors = _colors(d)
    for uid, tr in sorted(d.plan.items()):
        if uid == "phantom":
            continue
        ax.plot(tr[:, 1] / 1e3, tr[:, 2] / 1e3, "--", lw=1.2, color=colors[uid],
                label=f"{uid} plan" + (" (dashed) / flown" if uid in d.flown else ""))
        if uid in d.flown:
            fl = d.flown[uid]
            ax.plot(fl[:, 1] / 1e3, fl[:, 2] / 1e3, lw=0.8, color=colors[uid])
    for wp in d.mission["phantom"]["waypoints"]:
        ax.plot(wp[0] / 1e3, wp[1] / 1e3, "x", color=PHANTOM_COLOR, ms=10)
    title = "Fig. 4: tracks of the phantom and the UAVs"
    ax.set(title=title, xlabel="east (km)", ylabel="north (km)", aspect="equal")
    ax.legend(fontsize=7, loc="best")
    _save(fig, out / "fig4_tracks.png")
    return Figure(out / "fig4_tracks.png", title, (title,))


def _per_vehicle(d: _Data):
    lims = {u["id"]: u["limits"] for u in d.mission["uavs"]}
    lims["phantom"] = d.mission["phantom"]["limits"]
    for who in ["phantom", *sorted(k for k in d.plan if k != "phantom")]:
        yield who, d.plan[who], lims[who]


def _fig5(d: _Data, out: Path) -> Figure:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    colors = _colors(d)
    for who, tr, lim in _per_vehicle(d):
        line, = a1.plot(tr[:, 0], tr[:, 4], label=who, color=colors[who])
        for b in (lim["speed_min"], lim["speed_max"]):
            a1.axhline(b, ls=":", lw=0.8, color=line.get_color())
        a2.plot(tr[:, 0], tr[:, 5], color=line.get_color(), label=who)
        bound = _bounds(lim, tr[:, 4])
        a2.plot(tr[:, 0], bound, ":", lw=0.8, color=line.get_color())
        a2.plot(tr[:, 0], -bound, ":", lw=0.8, color=line.get_color())
        if who in d.flown:
            a1.plot(d.flown[who][:, 0], d.flown[who][:, 5], lw=0.6, alpha=0.6,
                    color=line.get_color())
    t1, t2 = "Fig. 5a: speed (m/s) with bounds", "Fig. 5b: turn rate (rad/s) with bounds"
    a1.set(title=t1, ylabel="m/s")
    a2.set(title=t2, ylabel="rad/s", xlabel="mission time (s)")
    a1.legend(fontsize=7, ncol=5)
    _save(fig, out / "fig5_speed_turn_rate.png")
    return Figure(out / "fig5_speed_turn_rate.png", "Fig. 5: speed and turn rate", (t1, t2))


def _fig6(d: _Data, out: Path) -> Figure:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    colors = _colors(d)
    for who, tr, _lim in _per_vehicle(d):
        line, = a1.plot(tr[:, 0], tr[:, 7], label=who, color=colors[who])
        a2.plot(tr[:, 0], tr[:, 6], label=who, color=line.get_color())
    tau = d.mission["phantom"]["limits"]["torque_max"]
    f = d.mission["phantom"]["limits"]["force_max"]
    for ax, b in ((a1, tau), (a2, f)):
        ax.axhline(b, ls=":", color="k", lw=0.8)
        ax.axhline(-b, ls=":", color="k", lw=0.8)
    t1, t2 = "Fig. 6a: torque (rad/s², unit inertia)", "Fig. 6b: force (m/s², unit mass)"
    a1.set(title=t1)
    a2.set(title=t2, xlabel="mission time (s)")
    a1.legend(fontsize=7, ncol=5)
    _save(fig, out / "fig6_torque_force.png")
    return Figure(out / "fig6_torque_force.png", "Fig. 6: torque and force", (t1, t2))


def _fig7(d: _Data, out: Path) -> Figure:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    ph = d.plan["phantom"]
    radars = {r["id"]: (r["x"], r["y"]) for r in d.mission["radars"]}
    spans: list[str] = []  # curves that coincide hide each other: their values, in words
    colors = _colors(d)
    for u in d.mission["uavs"]:
        tr = d.plan.get(u["id"])
        if tr is None:
            continue
        n = min(len(tr), len(ph))
        bx, by = radars[u["radar"]]
        ratio = tr[:n, 4] / ph[:n, 4]
        line, = a1.plot(tr[:n, 0], ratio, label=u["id"], color=colors[u["id"]])
        spans.append(f"{u['id']} {ratio[0]:.6g} (max drift {np.max(np.abs(ratio - ratio[0])):.1e})")
        r = np.hypot(tr[:n, 1] - bx, tr[:n, 2] - by)
        big_r = np.hypot(ph[:n, 1] - bx, ph[:n, 2] - by)
        a2.plot(tr[:n, 0], r / big_r, color=line.get_color(), label=u["id"])
        a2.axhline(u["speed_ratio"], ls=":", lw=0.8, color=line.get_color())
    t1, t2 = "Fig. 7a: speed ratio v_i/v", "Fig. 7b: range ratio r_i/R_i (dotted: v_i/v)"
    # v_i/v is conserved: no offset notation (it turns round-off into steps), and an axis
    # at least 2 % of the ratio wide, so that a constant reads as one
    a1.ticklabel_format(axis="y", useOffset=False)
    lo, hi = a1.get_ylim()
    mid, half = 0.5 * (lo + hi), max(0.5 * (hi - lo), 0.01 * abs(0.5 * (lo + hi)), 1e-6)
    a1.set_ylim(mid - half, mid + half)
    a1.text(0.01, 0.04, "\n".join(spans[:8]), transform=a1.transAxes, fontsize=7,
            va="bottom", family="monospace")
    a1.set(title=t1)
    a2.set(title=t2, xlabel="mission time (s)")
    a1.legend(fontsize=7, ncol=5)
    _save(fig, out / "fig7_ratios.png")
    return Figure(out / "fig7_ratios.png", "Fig. 7: v_i/v and r_i/R_i", (t1, t2))


def _fig_uavs(d: _Data, out: Path) -> Figure:
    """Small multiples, one row per UAV: speed and turn rate as planned (dashed) and, for
    a flight, as flown (solid, from telemetry), with the UAV's bounds (dotted). Curves
    that coincide in Fig. 5 stand apart here."""
    colors = _colors(d)
    rows = [(w, tr, lim) for w, tr, lim in _per_vehicle(d) if w != "phantom"]
    shown = rows[:PANELS_MAX]
    fig, axes = plt.subplots(len(shown), 2, figsize=(10, 1.0 + 1.6 * len(shown)),
                             sharex=True, squeeze=False)
    for (who, tr, lim), (a1, a2) in zip(shown, axes, strict=True):
        c = colors[who]
        a1.plot(tr[:, 0], tr[:, 4], "--", color=c, lw=1.2, label="planned")
        a2.plot(tr[:, 0], tr[:, 5], "--", color=c, lw=1.2, label="planned")
        for b in (lim["speed_min"], lim["speed_max"]):
            a1.axhline(b, ls=":", lw=0.8, color="0.4")
        bound = _bounds(lim, tr[:, 4])
        a2.plot(tr[:, 0], bound, ":", lw=0.8, color="0.4")
        a2.plot(tr[:, 0], -bound, ":", lw=0.8, color="0.4")
        if who in d.flown:
            fl = d.flown[who]
            a1.plot(fl[:, 0], fl[:, 5], color=c, lw=0.8, label="flown")
            a2.plot(*_flown_turn_rate(fl), color=c, lw=0.8, label="flown")
        a1.set_ylabel(f"{who}\nm/s")
        a2.set_ylabel("rad/s")
    flight = any(w in d.flown for w, _, _ in shown)
    t1 = ("Per UAV: speed, planned (dashed)" + (" and flown (solid)" if flight else "")
          + "; dotted: bounds")
    t2 = "Per UAV: turn rate" + (" (flown: from telemetry heading)" if flight else "")
    axes[0, 0].set_title(t1, fontsize=9)
    axes[0, 1].set_title(t2, fontsize=9)
    axes[0, 0].legend(fontsize=7, loc="best")
    for a in axes[-1]:
        a.set_xlabel("mission time (s)")
    if len(rows) > len(shown):
        fig.text(0.5, 0.002, f"the first {len(shown)} of {len(rows)} UAVs", ha="center",
                 fontsize=8)
    _save(fig, out / "per_uav_speed_turn_rate.png")
    return Figure(out / "per_uav_speed_turn_rate.png",
                  "Per UAV: speed and turn rate" + (", planned and flown" if flight else ""),
                  (t1, t2))


def _fig_flight(d: _Data, out: Path) -> Figure:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    colors = _colors(d)
    for vid, err in d.tracking.items():
        a1.plot(d.metrics_t, err, label=vid, color=colors.get(vid))
    a2.plot(d.metrics_t, d.spread, color="k")
    t1 = "Tracking error (m): distance from the reference at the telemetry's time"
    worst = max((np.nanmax(e) for e in d.tracking.values() if np.isfinite(e).any()),
                default=0.0)
    if d.tolerance is not None and worst >= 0.3 * d.tolerance:
        a1.axhline(d.tolerance, color=(0.8, 0.2, 0.2), ls="--", lw=1.0,
                   label=f"tolerance {d.tolerance:g} m")
    elif d.tolerance is not None:  # far below it: a line would flatten the curves
        t1 += f"; tolerance {d.tolerance:g} m, far above"
    t2 = "Coherence spread (m): largest distance between the phantoms the radars see"
    if np.isfinite(d.spread_3d).any():
        a2.plot(d.metrics_t, d.spread_3d, color="tab:purple", label="3-D (echoes)")
        a2.plot([], [], color="k", label="in the plane")
        a2.legend(fontsize=7)
    a1.set(title=t1)
    a2.set(title=t2, xlabel="mission time (s)")
    a1.legend(fontsize=7, ncol=5)
    _save(fig, out / "flight_metrics.png")
    return Figure(out / "flight_metrics.png", "Flight: tracking error and coherence", (t1, t2))


def _fig_radars(d: _Data, out: Path) -> Figure:
    """Each radar's echo against the planned phantom: azimuth and elevation error (mrad)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    colors = _colors(d)
    by_radar = {u["radar"]: u["id"] for u in d.mission["uavs"]}
    for rid, e in d.echo.items():
        c = colors.get(by_radar.get(rid, ""))
        a1.plot(d.metrics_t, e[:, 0], color=c, label=f"{rid} ({by_radar.get(rid, '?')})")
        a2.plot(d.metrics_t, e[:, 1], color=c)
    t1 = "As the radars see it: azimuth error of each echo (mrad)"
    t2 = "Elevation error of each echo (mrad)"
    a1.set(title=t1)
    a2.set(title=t2, xlabel="mission time (s)")
    a1.legend(fontsize=7, ncol=4)
    _save(fig, out / "radar_view.png")
    return Figure(out / "radar_view.png", "As the radars see it: echo angle errors", (t1, t2))


def render(log: LogReader, out: Path) -> list[Figure]:
    """Render every figure the log supports into ``out``; write ``out/index.html``."""
    d = _load(log)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(str(out), f"cannot create: {exc.strerror or exc}") from None
    figures = [] if "phantom" not in d.plan else [  # (none for a flight stopped before)
        _fig4(d, out), _fig5(d, out), _fig_uavs(d, out), _fig6(d, out), _fig7(d, out)]
    if d.flown and len(d.metrics_t):
        figures.append(_fig_flight(d, out))
        if d.echo:
            figures.append(_fig_radars(d, out))
    _index(d, log, out, figures)
    return figures


def _verdict(d: _Data, log: LogReader) -> tuple[bool, str]:
    """Whether the run did what it set out to, and one line saying so: a flight from its
    own summary (as ``phantom fly`` printed it, with its exit status), a plan from its
    stop."""
    if d.verdict:
        first = d.verdict[0]["message"]
        ok = all(m.get("level") == 2 for m in d.verdict)
        lines = " ".join(m["message"] for m in d.verdict)
        status = 0 if ok else (2 if any(w in lines for w in (
            "vehicle lost", "vehicle fault", "log write failed")) else 1)
        what = "tracked, limits respected" if ok else "NOT a success: " + ", ".join(
            w for w, hit in (("not tracked", "NOT TRACKED" in lines),
                             ("limits broken", "limits broken" in lines),
                             ("not measured", "NOT MEASURED" in lines),
                             ("rate not kept", "NOT KEPT" in lines),
                             ("stopped early", not first.startswith("flight: reached")))
            if hit)
        who = "phantom team" if any(m["message"].strip().startswith("team: ")
                                    for m in d.verdict) else "phantom fly"  # (merged)
        return ok, f"Flight: {what} ({who} exit status {status})"
    if not d.flown and d.decisions and d.decisions[-1].get("decision") == "no-go":
        return False, f"Flight: stopped before the gates: {d.decisions[-1]['text']}"
    if d.flown:
        return False, ("Flight: no summary in the log (the flight did not finish: "
                       + ("killed?" if not log.complete else "an older log?") + ")")
    if d.stop is None:
        return False, "Plan: unfinished (no stop recorded)"
    return d.stop.get("kind") == "reached", f"Plan: {d.stop['message']}"


def _index(d: _Data, log: LogReader, out: Path, figures: list[Figure]) -> None:
    modes: dict[str, int] = defaultdict(int)
    for h in d.horizons:
        modes[h["mode"] if isinstance(h["mode"], str) else "partial"] += 1
    rows = [("mission", d.mission.get("name", "?")),
            ("log", log.path + ("" if log.complete else " (recovered, unfinished)")),
            ("UAVs", ", ".join(u["id"] for u in d.mission["uavs"])),
            ("horizons", ", ".join(f"{k} {v}" for k, v in sorted(modes.items()))),
            ("stop", d.stop["message"] if d.stop else "-")]
    if d.flown and len(d.metrics_t):
        rows.append(("max tracking error", ", ".join(
            f"{v} {np.nanmax(e):.2f} m" for v, e in d.tracking.items())))
        rows.append(("max coherence spread", f"{np.nanmax(d.spread):.2f} m"
                     if np.isfinite(d.spread).any() else "-"))
    for m in d.decisions:
        when = "before the clock ran" if m["t"] < -1e5 else f"t={m['t']:.1f} s"  # (a hold)
        rows.append(("go/no-go", f"{when}: {m['text']} [{m.get('action', '?')}]"))
    table = "\n".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>"
                      for k, v in rows)
    ok, headline = _verdict(d, log)
    summary = "\n".join(m["message"] for m in d.verdict)
    banner = (f'<p class="verdict {"ok" if ok else "fail"}">{html.escape(headline)}</p>'
              + (f"<pre>{html.escape(summary)}</pre>" if summary else ""))
    imgs = "\n".join(f'<figure><img src="{f.path.name}" alt="{html.escape(f.title)}">'
                     f"<figcaption>{html.escape(f.title)}</figcaption></figure>" for f in figures)
    (out / "index.html").write_text(f"""<!doctype html>
<html><head><meta charset="utf-8"><title>phantom-track report: {html.escape(
        str(d.mission.get("name", "")))}</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}
th{{text-align:left;padding-right:1em}}img{{max-width:100%}}
.verdict{{font-size:1.3em;font-weight:bold;padding:.4em .6em}}
.ok{{background:#dfd}}.fail{{background:#fdd}}</style></head>
<body><h1>phantom-track report</h1>{banner}<table>{table}</table>
{imgs}
</body></html>
""", encoding="utf-8")
