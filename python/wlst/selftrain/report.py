"""Plain-text tables of a comparison, in the paper's layout.

Both functions take the content of ``results.json`` (see
:meth:`wlst.selftrain.framework.Experiment.results_json`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from wlst.selftrain.names import display_name

__all__ = ["format_detail_table", "format_pseudo_label_table", "format_results_table"]

_ORDER = ("source_only", "source_only_ros", "st3d", "sn", "st3d_sn", "wlst")


def _name(method: str) -> str:
    return display_name(method)


def _ap(v: Any) -> str:
    return "   -  " if v is None else f"{float(v):6.2f}"


def _gap(v: Any) -> str:
    return "     -  " if v is None else f"{float(v):+7.2f}%"


def format_results_table(results: Mapping[str, Any], protocol: str = "R40 @0.7, moderate") -> str:
    """The main table: AP_BEV and AP_3D with the closed gap per method, Source Only first
    and Oracle last (other methods in the paper's order, then as run)."""
    methods: Mapping[str, Mapping[str, Any]] = results.get("methods", {})
    order = _order(methods)
    width = max([len(_name(m)) for m in order] + [12])
    head = f"{'Method':<{width}}  {'AP_BEV':>6}  {'Closed Gap':>10}  {'AP_3D':>6}  {'Closed Gap':>10}"
    lines = [f"{results.get('task', '')}  (AP {protocol})", head, "-" * len(head)]
    for m in order:
        r = methods[m]
        plain = m in ("source_only", "oracle")
        lines.append(f"{_name(m):<{width}}  {_ap(r.get('ap_bev'))}  {'     -  ' if plain else _gap(r.get('closed_gap_bev')):>10}"
                     f"  {_ap(r.get('ap_3d'))}  {'     -  ' if plain else _gap(r.get('closed_gap_3d')):>10}")
    return "\n".join(lines)


def _order(methods: Mapping[str, Any]) -> list[str]:
    order = [m for m in _ORDER if m in methods] + [m for m in methods if m not in _ORDER and m != "oracle"]
    return order + (["oracle"] if "oracle" in methods else [])


def _cell(ap: Any, gap: Any, plain: bool) -> str:
    a = "-" if ap is None else f"{float(ap):.2f}"
    g = "" if plain or gap is None else f" ({float(gap):+.0f}%)"
    return a + g


def format_detail_table(results: Mapping[str, Any]) -> str:
    """The paper's appendix layout: per IoU (0.7, 0.5), AP_BEV and AP_3D of every column
    (easy / moderate / hard for KITTI targets, overall and range bins for ring-view ones),
    each with its closed gap in parentheses; the protocol line first. Empty string when no
    method has the detail (results of older runs)."""
    methods: Mapping[str, Mapping[str, Any]] = results.get("methods", {})
    order = [m for m in _order(methods) if methods[m].get("ap")]
    if not order:
        return ""
    proto = results.get("protocol") or {}
    cols = list(proto.get("columns") or next(iter(methods[order[0]]["ap"].values()))["bev"].keys())
    width = max([len(_name(m)) for m in order] + [12])
    cw = 16
    lines = [f"{results.get('task', '')}  ({proto.get('text', 'AP R40')}; closed gap in parentheses)"]
    for iou in ("iou_0.7", "iou_0.5"):
        if not any(iou in methods[m]["ap"] for m in order):
            continue
        head1 = f"{'IoU ' + iou[4:]:<{width}}  " + "  ".join(f"{f'AP_{k} ' + c:>{cw}}" for k in ("BEV", "3D") for c in cols)
        lines += ["", head1, "-" * len(head1)]
        for m in order:
            ap, gap = methods[m]["ap"].get(iou, {}), (methods[m].get("closed_gap") or {}).get(iou, {})
            plain = m in ("source_only", "oracle")
            cells = [_cell(ap.get(k, {}).get(c), gap.get(k, {}).get(c), plain) for k in ("bev", "3d") for c in cols]
            lines.append(f"{_name(m):<{width}}  " + "  ".join(f"{c:>{cw}}" for c in cells))
    return "\n".join(lines)


def _bias_cell(b: Mapping[str, Any] | None) -> str:
    """``dl / dw / dh`` of a ``size_bias`` record in metres, ``-`` where unknown."""
    if not b:
        return "-"
    vals = [b.get(k) for k in ("dl", "dw", "dh")]
    return " / ".join("-" if v is None else f"{v:+.2f}" for v in vals)


def format_pseudo_label_table(results: Mapping[str, Any], iou: float = 0.7) -> str:
    """The pseudo-label analysis: recall and precision (percent, 3D IoU ``iou``) of the
    detector's, the autolabeler's and the fused pseudo-labels, and where recorded their size
    bias (mean signed length / width / height error in metres of the boxes on a car,
    :func:`wlst.eval.pseudo_labels.pseudo_label_bias`); empty string when none."""
    pl: Mapping[str, Mapping[str, Any]] = results.get("pseudo_labels", {})
    if not pl:
        return ""
    rows = [("detector", "L_det (detector)"), ("autolabeler", "L_aut (autolabeler)"), ("fused", "L (fused)")]
    with_bias = any(r.get("size_bias") for r in pl.values())
    bias_head = "Size bias l / w / h (m)"
    head = f"{'Pseudo labels':<20}  {f'Recall {iou:g}':>10}  {f'Precision {iou:g}':>13}" + (f"  {bias_head:>23}" if with_bias else "")
    lines = [head, "-" * len(head)]
    for key, label in rows + [(k, k) for k in pl if k not in ("detector", "autolabeler", "fused")]:
        if key not in pl:
            continue
        r = pl[key]
        rec, prec = r.get("recall"), r.get("precision")
        line = f"{label:<20}  {'-' if rec is None else f'{rec:.2f}':>10}  {'-' if prec is None else f'{prec:.2f}':>13}"
        lines.append(line + (f"  {_bias_cell(r.get('size_bias')):>23}" if with_bias else ""))
    return "\n".join(lines)
