"""Learned models: the 3D detector (:mod:`wlst.models.detector`) and the 2D-box autolabeler."""
