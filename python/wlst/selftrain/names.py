"""Method and fusion names (import-light: the CLI's ``--help`` needs them without torch)."""

from __future__ import annotations

__all__ = ["ALL_METHODS", "FUSIONS", "METHOD_NAMES", "SELFTRAIN_METHODS", "display_name"]

#: The six methods of the paper's main table, in its order.
ALL_METHODS: tuple[str, ...] = ("source_only", "sn", "st3d", "st3d_sn", "wlst", "oracle")
#: WLST's fusion strategies (the first is the paper's).
FUSIONS: tuple[str, ...] = ("consistency", "nms", "bayesian", "clocs", "detector_only", "autolabeler_only")
#: Every built-in method (:data:`wlst.selftrain.methods.METHODS` has their configs).
METHOD_NAMES: tuple[str, ...] = (ALL_METHODS + tuple(f"wlst_{f}" for f in FUSIONS[1:])
                                 + ("wlst_background", "wlst_released", "wlst_fgr", "st3dpp", "st3dpp_sn",
                                    "source_only_ros"))
#: The methods that produce pseudo-labels.
SELFTRAIN_METHODS: tuple[str, ...] = tuple(m for m in METHOD_NAMES if m.startswith(("st3d", "wlst")))

_DISPLAY = {
    "source_only": "Source Only",
    "source_only_ros": "Source Only (ROS)",
    "sn": "SN",
    "st3d": "ST3D",
    "st3d_sn": "ST3D (w/ SN)",
    "wlst": "WLST",
    "oracle": "Oracle",
    "wlst_nms": "WLST (NMS fusion)",
    "wlst_bayesian": "WLST (Bayesian fusion)",
    "wlst_clocs": "WLST (CLOCs3D fusion)",
    "wlst_detector_only": "WLST (detector only)",
    "wlst_autolabeler_only": "WLST (autolabeler only)",
    "wlst_background": "WLST (unlabelled 2D = background)",
    "wlst_released": "WLST (released code)",
    "wlst_fgr": "WLST (FGR)",
    "st3dpp": "ST3D++",
    "st3dpp_sn": "ST3D++ (w/ SN)",
}


def display_name(method: str) -> str:
    """The paper-table name of a method (``"st3d_sn"`` -> ``"ST3D (w/ SN)"``)."""
    return _DISPLAY.get(method, method)
