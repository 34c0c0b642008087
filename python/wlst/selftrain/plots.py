"""Run plots (PNG, matplotlib Agg): AP over epochs and pseudo-label quality over rounds.

Both read the metrics records of :class:`~wlst.selftrain.run_dir.RunDir` (dicts), so they
can be redrawn from ``metrics.jsonl`` at any time.

Records used:

* ``{"kind": "eval", "method": str, "epoch": int, "ap_bev": float, "ap_3d": float}``
* ``{"kind": "pseudo_labels", "method": str, "round": int, "source": str,
  "recall": float, "precision": float}``
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

__all__ = ["plot_ap_over_epochs", "plot_pseudo_label_quality"]


def _f(v: Any) -> float:
    """A plotted value: None (no boxes to score) becomes NaN, which matplotlib leaves out."""
    return float("nan") if v is None else float(v)


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _two_panel(series: dict[str, list[tuple[int, float, float]]], path: str | Path, xlabel: str,
               ylabels: tuple[str, str], title: str) -> Path:
    """Draw ``series`` (key -> [(x, left value, right value)]) as two line panels."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    for key, pts in sorted(series.items()):
        pts = sorted(pts)
        xs = [p[0] for p in pts]
        axes[0].plot(xs, [p[1] for p in pts], marker="o", label=key)
        axes[1].plot(xs, [p[2] for p in pts], marker="o", label=key)
    for ax, name in zip(axes, ylabels):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    plt.close(fig)
    return p


def plot_ap_over_epochs(records: Iterable[Mapping[str, Any]], path: str | Path, title: str = "") -> Path | None:
    """AP_BEV and AP_3D (R40 @0.7) over self-training epochs, one line per method.

    Returns the PNG path, or None when there are no eval records.
    """
    series: dict[str, list[tuple[int, float, float]]] = defaultdict(list)
    for r in records:
        if r.get("kind") == "eval" and "epoch" in r:
            series[str(r["method"])].append((int(r["epoch"]), _f(r.get("ap_bev")), _f(r.get("ap_3d"))))
    if not series:
        return None
    return _two_panel(series, path, "epoch", ("AP_BEV R40 @0.7 (%)", "AP_3D R40 @0.7 (%)"), title)


def plot_pseudo_label_quality(records: Iterable[Mapping[str, Any]], path: str | Path, title: str = "") -> Path | None:
    """Pseudo-label recall and precision @0.7 over rounds, one line per (method, source)."""
    series: dict[str, list[tuple[int, float, float]]] = defaultdict(list)
    for r in records:
        if r.get("kind") == "pseudo_labels":
            key = f"{r['method']}/{r['source']}"
            series[key].append((int(r["round"]), _f(r.get("recall")), _f(r.get("precision"))))
    if not series:
        return None
    return _two_panel(series, path, "round", ("pseudo-label recall @0.7 (%)", "pseudo-label precision @0.7 (%)"), title)
