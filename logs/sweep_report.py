"""A sweep's figures and ``index.html``: the feasible fraction, feasibility maps over every
pair of varied keys (heat maps), the distribution of the tightest margin, and the first
failures by class."""

from __future__ import annotations

import html
import itertools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

MAX_BINS = 24  # a key with more distinct values than this is binned
MAX_MAPS = 6  # heat maps for the first this many pairs of keys


def _axis(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each value's bin index, and the bins' centres."""
    distinct = np.unique(values)
    if len(distinct) <= MAX_BINS:
        return np.searchsorted(distinct, values), distinct
    edges = np.linspace(values.min(), values.max(), MAX_BINS + 1)
    idx = np.clip(np.digitize(values, edges) - 1, 0, MAX_BINS - 1)
    return idx, 0.5 * (edges[:-1] + edges[1:])


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def render(rows: list[dict], out: Path, title: str) -> list[Path]:
    """Write the figures and ``out/index.html``; returns the figure files."""
    keys = [k for k in (rows[0] if rows else {}) if k.startswith("vary:")]
    numeric = [k for k in keys if all(isinstance(r[k], int | float) for r in rows)]
    feasible = np.array([r["outcome"] == "reached" for r in rows], float)
    figures: list[Path] = []
    for a, b in list(itertools.combinations(numeric, 2))[:MAX_MAPS]:
        ia, ca = _axis(np.array([r[a] for r in rows], float))
        ib, cb = _axis(np.array([r[b] for r in rows], float))
        total = np.zeros((len(cb), len(ca)))
        good = np.zeros_like(total)
        np.add.at(total, (ib, ia), 1.0)
        np.add.at(good, (ib, ia), feasible)
        with np.errstate(invalid="ignore"):
            frac = good / total
        fig, ax = plt.subplots(figsize=(7, 5.5))
        im = ax.pcolormesh(ca, cb, frac, vmin=0, vmax=1, cmap="RdYlGn", shading="nearest")
        fig.colorbar(im, ax=ax, label="feasible fraction")
        ax.set(xlabel=a[5:], ylabel=b[5:], title=f"Feasible: {a[5:]} x {b[5:]}")
        figures.append(_save(fig, out / f"map_{len(figures)}.png"))
        for col, label in (("separation", "least separation between two UAVs (m)"),
                           ("fence_margin", "least margin to the fence and band (m)")):
            vals = np.array([r.get(col) if r.get(col) is not None else np.nan for r in rows],
                            float)
            if not np.isfinite(vals).any():
                continue
            least = np.full_like(total, np.inf)
            np.minimum.at(least, (ib, ia), np.where(np.isfinite(vals), vals, np.inf))
            least[~np.isfinite(least)] = np.nan
            fig, ax = plt.subplots(figsize=(7, 5.5))
            im = ax.pcolormesh(ca, cb, least, cmap="viridis", shading="nearest")
            fig.colorbar(im, ax=ax, label=label)
            ax.set(xlabel=a[5:], ylabel=b[5:], title=f"{label.split(' (')[0].capitalize()}, "
                   f"the least of each cell: {a[5:]} x {b[5:]}")
            figures.append(_save(fig, out / f"map_{len(figures)}.png"))
    margins = np.array([r.get("margin") for r in rows if r["outcome"] == "reached"
                        and r.get("margin") is not None], float)
    margins = margins[np.isfinite(margins)]
    if len(margins):
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.hist(margins, bins=30, color="tab:green")
        ax.set(xlabel="tightest limit margin (0 = on the bound)", ylabel="cases",
               title="Tightest margin of the feasible cases")
        figures.append(_save(fig, out / "margins.png"))
    flown = [r for r in rows if r.get("tracking") is not None
             and np.isfinite(r["tracking"])]
    if flown:  # --fly: how closely the vehicle model flew the plans, and the track's coherence
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 4))
        ax1.hist([r["tracking"] for r in flown], bins=30, color="tab:blue")
        ax1.set(xlabel="largest tracking error of any UAV (m)", ylabel="cases",
                title="Tracking, flown")
        ax2.hist([r["coherence"] for r in flown], bins=30, color="tab:purple")
        ax2.set(xlabel="largest coherence spread (m)", title="Coherence, flown")
        figures.append(_save(fig, out / "flown.png"))
    classes: dict[str, int] = {}
    for r in rows:
        label = r.get("failure_class") or ("invalid" if r["outcome"] == "invalid" else "")
        if label:
            classes[label] = classes.get(label, 0) + 1
    if classes:
        items = sorted(classes.items(), key=lambda kv: -kv[1])[:15]
        fig, ax = plt.subplots(figsize=(7, 0.6 + 0.35 * len(items)))
        ax.barh([k for k, _ in items][::-1], [v for _, v in items][::-1], color="tab:red")
        ax.set(xlabel="cases", title="First failures (vehicle, limit), and invalid cases")
        figures.append(_save(fig, out / "failures.png"))
    outcomes: dict[str, int] = {}
    for r in rows:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    table = "".join(f"<tr><th>{html.escape(k)}</th><td>{v}</td></tr>"
                    for k, v in sorted(outcomes.items()))
    imgs = "".join(f'<figure><img src="{p.name}"></figure>' for p in figures)
    share = 100 * feasible.mean() if len(feasible) else 0.0
    varied = html.escape(", ".join(k[5:] for k in keys))
    (out / "index.html").write_text(f"""<!doctype html>
<html><head><meta charset="utf-8"><title>sweep: {html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}img{{max-width:100%}}
th{{text-align:left;padding-right:1em}}</style></head><body>
<h1>sweep: {html.escape(title)}</h1>
<p>{len(rows)} cases, feasible {share:.1f} %; varied: {varied}</p>
<table>{table}</table>{imgs}</body></html>
""", encoding="utf-8")
    return figures
