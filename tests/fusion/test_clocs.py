"""CLOCs3D: pair features, a short training run whose loss falls and whose output is
evaluated on held-out frames, and checkpoints."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import torch

from wlst import _core
from wlst.errors import CheckpointError, InvalidInputError
from wlst.eval.pseudo_labels import pseudo_label_quality
from wlst.fusion import Clocs3D, Clocs3DConfig, DetectorOnly, FusionStrategy, Source, pair_features


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    pos, neg = scores[labels == 1], scores[labels == 0]
    return float((pos[:, None] > neg[None]).mean() + 0.5 * (pos[:, None] == neg[None]).mean())


@pytest.fixture(scope="module")
def data(scenes: ModuleType) -> tuple[list, list]:  # type: ignore[type-arg]
    rng = np.random.default_rng(0)
    train = [scenes.random_frame_with_gt(rng) for _ in range(48)]
    test = [scenes.random_frame_with_gt(rng) for _ in range(30)]
    return train, test


@pytest.fixture(scope="module")
def fitted(data: tuple[list, list]) -> tuple[Clocs3D, object]:  # type: ignore[type-arg]
    model = Clocs3D(Clocs3DConfig(epochs=40, lr=1e-2, batch_frames=16))
    return model, model.fit(data[0])


def test_pair_features(scenes: ModuleType) -> None:
    x, _ = scenes.random_frame_with_gt(np.random.default_rng(4), n_cars=6)
    pf, dp, ap = pair_features(x)
    n = len(x.det_boxes)
    r, c, v = _core.iou_sparse_pairs(x.det_boxes, x.aut_boxes, "3d", 0.0)
    assert pf.features.shape == (len(r) + n, 5) and pf.n_det == n
    np.testing.assert_array_equal(pf.det[: len(r)], r)
    np.testing.assert_array_equal(pf.features[: len(r), 0], v)
    np.testing.assert_allclose(pf.features[: len(r), 1], x.det_scores[r].astype(np.float32))
    np.testing.assert_allclose(pf.features[: len(r), 4], ap[c])
    # one "no partner" row per detector box
    null = pf.features[len(r) :]
    np.testing.assert_array_equal(pf.det[len(r) :], np.arange(n))
    assert (null[:, [0, 2, 4]] == -1).all()
    np.testing.assert_allclose(null[:, 3], dp)


def test_training_lowers_the_loss_and_helps(fitted: tuple[Clocs3D, object], data: tuple[list, list]) -> None:
    model, fit = fitted
    losses = fit.losses  # type: ignore[attr-defined]
    assert len(losses) == 40 and all(np.isfinite(losses))
    assert np.mean(losses[-5:]) < 0.8 * losses[0]
    assert 0 < fit.n_pos < fit.n_det  # type: ignore[attr-defined]
    # held-out frames: the fused score ranks true detections better than the detector's score
    s, d, y = [], [], []
    for x, gt in data[1]:
        s.append(model.predict(x))
        d.append(x.det_scores)
        y.append(model.targets(x, gt))
    ss, dd, yy = np.concatenate(s), np.concatenate(d), np.concatenate(y)
    assert 0.1 < yy.mean() < 0.9
    assert auc(ss, yy) > auc(dd, yy) + 0.05
    # ... and its pseudo-labels are more precise than the detector's at the same threshold
    res = [model(x) for x, _ in data[1]]
    gts = [gt for _, gt in data[1]]
    q_clocs = pseudo_label_quality([r.boxes for r in res], gts)
    q_det = pseudo_label_quality([DetectorOnly()(x).boxes for x, _ in data[1]], gts)
    assert q_clocs.n_pred > 0
    assert q_clocs.precision > q_det.precision, (q_clocs, q_det)


def test_fusion_output(fitted: tuple[Clocs3D, object], data: tuple[list, list]) -> None:
    model, _ = fitted
    assert isinstance(model, FusionStrategy)
    x, _ = data[1][0]
    r = model(x)
    fused = model.predict(x)
    np.testing.assert_array_equal(r.det_index, np.nonzero(fused >= 0.6)[0])
    np.testing.assert_allclose(r.scores, fused[r.det_index])
    assert set(r.source.tolist()) <= {Source.DETECTOR, Source.BOTH}
    assert ((r.source == Source.BOTH) == (r.aut_index >= 0)).all()
    extra = Clocs3D(Clocs3DConfig(keep_unmatched_autolabeler=True))
    extra.net.load_state_dict(model.net.state_dict())
    extra.fitted = True
    r2 = extra.fuse_batch([x])[0]
    assert len(r2) >= len(r)
    np.testing.assert_array_equal(r2.boxes[: len(r)], r.boxes)
    assert (r2.source[len(r) :] == Source.AUTOLABELER).all()


def test_checkpoint_round_trip(fitted: tuple[Clocs3D, object], data: tuple[list, list], tmp_path: Path) -> None:
    model, _ = fitted
    path = model.save(tmp_path / "clocs.safetensors")
    assert path.is_file() and not list(tmp_path.glob("*.tmp*"))
    back = Clocs3D.load(path)
    assert back.config == model.config
    x, _ = data[1][1]
    np.testing.assert_array_equal(back.predict(x), model.predict(x))
    # damaged / foreign files are rejected with the file's name
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(path.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="bad.safetensors"):
        Clocs3D.load(bad)
    from wlst.train.checkpoint import save_checkpoint

    other = save_checkpoint(tmp_path / "other.safetensors", {"w": torch.zeros(2)}, meta={"kind": "detector"})
    with pytest.raises(CheckpointError, match="not a CLOCs3D"):
        Clocs3D.load(other)
    with pytest.raises(CheckpointError):
        Clocs3D.load(tmp_path / "missing.safetensors")


def test_unfitted_and_empty(scenes: ModuleType) -> None:
    with pytest.raises(InvalidInputError, match="fit"):
        Clocs3D()(scenes.random_frame(np.random.default_rng(0)))
    x, _ = scenes.random_frame_with_gt(np.random.default_rng(1))
    with pytest.raises(InvalidInputError, match="samples"):
        Clocs3D().fit([])
    empty = type(x)([], [], [], [], [], x.boxes2d, x.box2d_camera, x.lidar_to_image, x.image_sizes)
    m = Clocs3D(Clocs3DConfig(epochs=1))
    m.fit([(x, np.zeros((0, 7)))])
    assert len(m(empty)) == 0 and m.predict(empty).shape == (0,)
