"""Plots are real PNGs drawn from metrics records."""

from __future__ import annotations

from pathlib import Path

from PIL import Image

from wlst.selftrain.plots import plot_ap_over_epochs, plot_pseudo_label_quality


def test_plots(tmp_path: Path) -> None:
    recs = [{"kind": "eval", "method": m, "epoch": e, "ap_bev": 10.0 * e, "ap_3d": 5.0 * e}
            for m in ("wlst", "st3d") for e in range(3)]
    recs += [{"kind": "pseudo_labels", "method": "wlst", "round": r, "source": s, "recall": 40.0 + r, "precision": 60.0 + r}
             for r in range(2) for s in ("detector", "fused")]
    p1 = plot_ap_over_epochs(recs, tmp_path / "ap.png")
    p2 = plot_pseudo_label_quality(recs, tmp_path / "pl.png")
    for p in (p1, p2):
        assert p is not None
        with Image.open(p) as im:
            assert im.format == "PNG" and im.size[0] > 500
    assert plot_ap_over_epochs([], tmp_path / "none.png") is None
