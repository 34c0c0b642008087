"""``DIR/benchmark.md``: the aggregation of ``wlst benchmark`` as Markdown tables laid out
like the paper's Table I (rows = methods, columns = tasks), plus the paired differences,
the fusion-strategy table and the pseudo-label table.

Takes the content of ``benchmark_results.json`` (:func:`wlst.selftrain.benchmark.aggregate`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from wlst.selftrain.names import display_name

__all__ = ["format_markdown"]

_ORDER = ("source_only", "source_only_ros", "sn", "st3d", "st3d_sn", "wlst", "oracle")


def _cell(stat: Mapping[str, Any], noise: float | None) -> str:
    m, s = stat.get("mean"), stat.get("std")
    if m is None:
        return "–"
    text = f"{m:.2f}" + (f" ± {s:.2f}" if s is not None else "")
    return text + (f" [{noise:.2f}]" if noise is not None else "")


def _gap(v: Any) -> str:
    return "" if v is None else f" ({v:+.1f} %)"


def _order(methods: Mapping[str, Any]) -> list[str]:
    return [m for m in _ORDER if m in methods] + [m for m in methods if m not in _ORDER]


def format_markdown(res: Mapping[str, Any]) -> str:
    """The Markdown report of a benchmark (see the module docstring)."""
    tasks: Mapping[str, Any] = res["tasks"]
    spec = res["spec"]
    names = list(tasks)
    methods: list[str] = []
    for t in names:
        methods += [m for m in _order(tasks[t]["methods"]) if m not in methods]
    varied = {"train": "training", "data": "simulation"}.get(spec["vary"], "simulation and training")
    lines = [f"# wlst benchmark ({spec['profile']} profile; seeds {', '.join(map(str, spec['seeds']))}, "
             f"varying the {varied})",
             "",
             "AP R40 @0.7 (KITTI-protocol targets: moderate; others: ring view), mean ± std over seeds "
             "[bootstrap std over evaluation frames, mean over seeds]; (closed gap of the means).", ""]
    head = "| Method | " + " | ".join(f"{t} AP_BEV | {t} AP_3D" for t in names) + " |"
    lines += [head, "|---|" + "---:|---:|" * len(names)]
    for m in methods:
        cells = []
        for t in names:
            r = tasks[t]["methods"].get(m)
            if r is None:
                cells += ["–", "–"]
                continue
            noise = r.get("eval_noise") or {}
            plain = m in ("source_only", "oracle")
            cells.append(_cell(r["ap_bev"], noise.get("ap_bev")) + ("" if plain else _gap(r.get("closed_gap_bev"))))
            cells.append(_cell(r["ap_3d"], noise.get("ap_3d")) + ("" if plain else _gap(r.get("closed_gap_3d"))))
        lines.append(f"| {display_name(m)} | " + " | ".join(cells) + " |")
    lines += ["", "Evaluation frames per target: " + ", ".join(
        f"{t} {tasks[t]['val_frames'] if tasks[t]['val_frames'] is not None else 'n/a'}"
        + (f" (AP_3D bootstrap std <= 1 needs ~{tasks[t]['val_frames_for_1pt']})"
           if tasks[t].get("val_frames_for_1pt") else "") for t in names), ""]
    lines += ["## WLST − baseline, paired by seed (mean, 95 % t-interval)", "",
              "| Baseline | " + " | ".join(f"{t} ΔAP_BEV | {t} ΔAP_3D" for t in names) + " |",
              "|---|" + "---:|---:|" * len(names)]
    bases = []
    for t in names:
        bases += [b for b in _order(tasks[t]["paired"]) if b not in bases]
    for b in bases:
        cells = []
        for t in names:
            p = tasks[t]["paired"].get(b)
            for k in ("ap_bev", "ap_3d"):
                d = None if p is None else p[k]
                if d is None or d["mean"] is None:
                    cells.append("–")
                else:
                    ci = d.get("ci95")
                    cells.append(f"{d['mean']:+.2f}" + (f" [{ci[0]:+.2f}, {ci[1]:+.2f}]" if ci else ""))
        lines.append(f"| {display_name(b)} | " + " | ".join(cells) + " |")
    fusion = res.get("fusion")
    if fusion and fusion["methods"]:
        lines += ["", f"## Fusion strategies ({fusion['task']}, means over seeds)", "",
                  "| Fusion | AP_BEV | AP_3D |", "|---|---:|---:|"]
        for m, r in fusion["methods"].items():
            lines.append(f"| {display_name(m)} | {_num(r['ap_bev'])} | {_num(r['ap_3d'])} |")
    pls = {t: tasks[t]["pseudo_labels"] for t in names if tasks[t]["pseudo_labels"]}
    if pls:
        lines += ["", "## WLST pseudo-labels, last round (recall / precision @0.7, %, means over seeds)", "",
                  "| Pseudo labels | " + " | ".join(f"{t} recall | {t} precision" for t in pls) + " |",
                  "|---|" + "---:|---:|" * len(pls)]
        srcs: list[str] = []
        for t in pls:
            srcs += [s for s in pls[t] if s not in srcs]
        for s in srcs:
            cells = []
            for t in pls:
                r = pls[t].get(s) or {}
                cells += [_num(r.get("recall")), _num(r.get("precision"))]
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _num(v: Any) -> str:
    return "–" if v is None else f"{float(v):.2f}"
