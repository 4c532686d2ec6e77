"""The distributed team against its network: ``phantom team`` flown at each team-network
delay and loss, each run's agent logs merged, and what the vote did.

    python bench/team_bench.py [--mission paper] [--delays 0,50,100,250,500,1000]
                               [--losses 0,0.05,0.2,0.5] [--jitter 0.2] [--plot OUT.png]
                               [--runs DIR]

Each case flies the whole mission at 1x (the network's delay is wall time) with
``--team-delay D,J`` (J = ``--jitter`` times D) and ``--team-loss P``, then prints
``case=team delay_ms=<d> jitter_ms=<j> loss=<p> exit=<e> max_spread_m=<s>
max_tracking_m=<t> late=<l> repairs=<r> divergences=<v> latency_p50_ms=<m>``: the merged
log's largest coherence spread, the worst UAV's tracking error, the decisions taken at a
deadline with a ballot missing, the repairs and the divergences seen (over every agent),
and the median ballot latency. ``--runs DIR`` keeps each case's logs there (else a
temporary folder); ``--plot`` draws the spread and the late decisions against the delay,
one line per loss. A full grid is 24 flights of about 100 s each.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fly(mission: str, delay_ms: float, jitter_ms: float, loss: float, out: Path) -> int:
    cmd = [sys.executable, "-m", "mission.cli", "team", mission, "--out-dir", str(out),
           "--team-loss", f"{loss:g}"]
    if delay_ms:
        cmd += ["--team-delay", f"{delay_ms:g},{jitter_ms:g}"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
    (out.parent / f"{out.name}.txt").write_text(res.stdout + res.stderr)
    return res.returncode


def measure(out: Path) -> dict:
    """A team run's figures from its agent logs (merged into ``out``.mcap) and their
    summaries."""
    from logs.merge import merge

    merged_path = out.parent / f"{out.name}-merged.mcap"
    merged_path.unlink(missing_ok=True)
    merged = merge(sorted(out.glob("*.mcap")), merged_path)
    tracking = []
    for txt in out.glob("*.txt"):
        tracking += [float(x) for x in re.findall(r"max tracking error ([\d.]+) m",
                                                  txt.read_text())]
    return {"max_spread_m": merged.max_spread, "max_tracking_m": max(tracking, default=None),
            "late": merged.late, "repairs": merged.repairs,
            "divergences": merged.divergences,
            "latency_p50_ms": None if merged.latency_p50 is None
            else 1e3 * merged.latency_p50}


def _fmt(v) -> str:
    return "nan" if v is None else f"{v:.2f}" if isinstance(v, float) else str(v)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="paper")
    ap.add_argument("--delays", default="0,50,100,250,500,1000")
    ap.add_argument("--losses", default="0,0.05,0.2,0.5")
    ap.add_argument("--jitter", type=float, default=0.2, help="jitter as a share of delay")
    ap.add_argument("--plot", metavar="OUT.png")
    ap.add_argument("--runs", metavar="DIR")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    runs = Path(args.runs) if args.runs else Path(tempfile.mkdtemp(prefix="team-bench-"))
    runs.mkdir(parents=True, exist_ok=True)
    rows = []
    for loss in (float(v) for v in args.losses.split(",")):
        for delay in (float(v) for v in args.delays.split(",")):
            jitter = args.jitter * delay
            out = runs / f"d{delay:g}_l{loss:g}"
            # a case kept from an earlier run (--runs) is measured again, not flown
            code = fly(args.mission, delay, jitter, loss, out) if not out.exists() else 0
            fig = measure(out) if any(out.glob("*.mcap")) else {}
            rows.append((delay, loss, fig))
            print(f"case=team delay_ms={delay:g} jitter_ms={jitter:g} loss={loss:g} "
                  f"exit={code} " + " ".join(f"{k}={_fmt(v)}" for k, v in fig.items()),
                  flush=True)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
        for loss in sorted({r[1] for r in rows}):
            pts = [(d, f) for d, p, f in rows if p == loss and f]
            a1.plot([d for d, _ in pts], [f["max_spread_m"] for _, f in pts], "o-",
                    label=f"loss {loss:g}")
            a2.plot([d for d, _ in pts], [f["late"] for _, f in pts], "o-",
                    label=f"loss {loss:g}")
        a1.set(xlabel="team-network delay (ms, jitter 20 %)", ylabel="max coherence spread (m)")
        a2.set(xlabel="team-network delay (ms, jitter 20 %)",
               ylabel="decisions at the deadline, a ballot missing (all agents)")
        for a in (a1, a2):
            a.grid(True, alpha=0.3)
            a.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
