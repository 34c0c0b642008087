"""``results.json``, ``summary.json`` and the run plots, from the method results and the
metrics records of a run directory."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from wlst.selftrain.adapt.base import MethodResult
from wlst.selftrain.methods import ExperimentConfig
from wlst.selftrain.run_dir import RunDir

__all__ = ["pseudo_label_row", "pseudo_label_summary", "results_json", "summary", "task_name", "write_plots"]


def task_name(cfg: ExperimentConfig) -> str:
    """The config's ``task``, else ``"<source folder>-><target folder>"``."""
    if cfg.task:
        return cfg.task
    d = cfg.data
    return f"{Path(d.source_root).name}->{Path(d.target_root).name}"


def _safe_gap(fn: Callable[[float, float, float], float], a: float, s: float, o: float) -> float | None:
    """The closed gap, or None where it is undefined: the oracle not above source-only (e.g.
    the barely trained models of ``wlst demo --quick``) or non-finite APs."""
    if not o > s:
        return None
    try:
        v = fn(a, s, o)
    except ValueError:
        return None
    return None if v != v else float(v)


def pseudo_label_summary(cfg: ExperimentConfig, run: RunDir, method: str | None = None) -> dict[str, dict[str, float]]:
    """Recall / precision (percent) per source of a WLST method's last round (``wlst``, else
    the first WLST variant of the config; empty when none ran)."""
    recs = [r for r in run.metrics() if r.get("kind") == "pseudo_labels"]
    if method is None:
        wl = [n for n in cfg.methods if cfg.method(n).selftrain == "wlst"]
        method = "wlst" if "wlst" in wl else (wl[0] if wl else None)
    if method is None:
        return {}
    mine = [r for r in recs if r.get("method") == method]
    if not mine:
        return {}
    last = max(int(r["round"]) for r in mine)
    return {str(r["source"]): pseudo_label_row(r) for r in mine if int(r["round"]) == last}


def pseudo_label_row(record: Mapping[str, Any]) -> dict[str, Any]:
    """The table fields of one pseudo-label quality record: ``recall``, ``precision`` and,
    where recorded, ``size_bias``."""
    return {k: record[k] for k in ("recall", "precision", "size_bias") if k in record}


def _detail_gaps(r: Any, so: Any, orc: Any) -> dict[str, Any] | None:
    """Closed gaps of every ``detail`` entry (same nesting), None when unknown."""
    from wlst.eval import closed_gap

    if not (r.detail and so is not None and orc is not None and so.detail and orc.detail):
        return None
    out: dict[str, Any] = {}
    for iou, metrics in r.detail.items():
        for metric, cols in metrics.items():
            for col, ap in cols.items():
                try:
                    s, o = so.detail[iou][metric][col], orc.detail[iou][metric][col]
                except KeyError:
                    continue
                out.setdefault(iou, {}).setdefault(metric, {})[col] = _safe_gap(closed_gap, ap, s, o)
    return out


def results_json(cfg: ExperimentConfig, run: RunDir, results: Mapping[str, MethodResult],
                 task: str | None = None) -> dict[str, Any]:
    """``{"task", "protocol", "methods": {name: {"ap_bev", "ap_3d", "closed_gap_bev",
    "closed_gap_3d", "ap_bev_05", "ap_3d_05", "closed_gap_bev_05", "closed_gap_3d_05", "ap",
    "closed_gap"}}, "pseudo_labels": {"detector" | "autolabeler" | "fused": {"recall",
    "precision"}}}``.

    AP in percent (R40 @0.7 and @0.5; moderate for KITTI-protocol targets, overall for
    ring-view ones). ``ap`` / ``closed_gap``: the paper's appendix detail,
    ``[iou_0.7 | iou_0.5][bev | 3d][column]`` with columns easy / moderate / hard (KITTI) or
    all / 0-30 / 30-50 / 50-inf (ring; :attr:`~wlst.selftrain.evaluate.TargetScore.detail`).
    ``protocol``: ``{"name", "columns", "text"}`` (what the numbers cover). Closed gaps in
    percent, None (JSON null) when Source Only or Oracle was not run or they are equal.
    Pseudo-label quality (percent, 3D IoU ``quality_iou``) of WLST's last round
    (:func:`pseudo_label_summary`).
    """
    from wlst.eval import closed_gap
    from wlst.selftrain.evaluate import KITTI_COLUMNS, RING_COLUMNS, eval_range, protocol_text

    so, orc = results.get("source_only"), results.get("oracle")

    def gap(name: str, r: MethodResult) -> float | None:
        return _safe_gap(closed_gap, getattr(r, name), getattr(so, name), getattr(orc, name)) if so and orc else None

    methods: dict[str, Any] = {}
    for name, r in results.items():
        methods[name] = {
            "ap_bev": r.ap_bev,
            "ap_3d": r.ap_3d,
            "closed_gap_bev": gap("ap_bev", r),
            "closed_gap_3d": gap("ap_3d", r),
            "ap_bev_05": r.ap_bev_05,
            "ap_3d_05": r.ap_3d_05,
            "closed_gap_bev_05": gap("ap_bev_05", r),
            "closed_gap_3d_05": gap("ap_3d_05", r),
        }
        if r.detail:
            methods[name]["ap"] = r.detail
            methods[name]["closed_gap"] = _detail_gaps(r, so, orc)
    proto = cfg.data.target_protocol
    protocol = {"name": proto, "columns": list(KITTI_COLUMNS if proto == "kitti" else RING_COLUMNS),
                "text": protocol_text(proto, eval_range(cfg))}
    return {"task": task or task_name(cfg), "protocol": protocol, "methods": methods,
            "pseudo_labels": pseudo_label_summary(cfg, run)}


def summary(cfg: ExperimentConfig, run: RunDir, results: Mapping[str, MethodResult]) -> dict[str, Any]:
    """Everything of ``results.json`` plus AP@0.5, wall times and every pseudo-label round."""
    rounds = [{k: r[k] for k in ("method", "round", "source", "recall", "precision", "n_pred", "n_gt", "size_bias") if k in r}
              for r in run.metrics() if r.get("kind") == "pseudo_labels"]
    return {"task": task_name(cfg), "methods": {n: r.to_dict() for n, r in results.items()},
            "pseudo_label_rounds": rounds, "state": run.state().get("done", {})}


def write_plots(cfg: ExperimentConfig, run: RunDir) -> list[Path]:
    """(Re)draw the run's PNG plots from ``metrics.jsonl``."""
    from wlst.selftrain.plots import plot_ap_over_epochs, plot_pseudo_label_quality

    recs = list(run.metrics())
    out = [plot_ap_over_epochs(recs, run.plots / "ap_over_epochs.png", title=task_name(cfg)),
           plot_pseudo_label_quality(recs, run.plots / "pseudo_label_quality.png", title=task_name(cfg))]
    return [p for p in out if p is not None]
