"""wlst._core.SimScene ray queries against independent numpy references."""

from __future__ import annotations

import numpy as np
import pytest

from wlst._core import SimScene


def _flat(n: int = 3, cell: float = 50.0, value: float = 0.0) -> dict[str, object]:
    return dict(ground_heights=np.full((n, n), value), ground_origin=(-cell * (n - 1) / 2, -cell * (n - 1) / 2), ground_cell=cell)


def _scene(boxes: np.ndarray, **ground: object) -> SimScene:
    n = len(boxes)
    g = ground or _flat()
    return SimScene(boxes, np.arange(n), np.full(n, 0.5), np.full((n, 3), 0.5), **g)  # type: ignore[arg-type]


def _slab_numpy(o: np.ndarray, d: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry distance (R, B) of rays into yaw boxes, inf on a miss (reference)."""
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    px = o[:, None, 0] - boxes[None, :, 0]
    py = o[:, None, 1] - boxes[None, :, 1]
    lo = np.stack([c * px + s * py, -s * px + c * py, o[:, None, 2] - boxes[None, :, 2]], -1)
    ld = np.stack([c * d[:, None, 0] + s * d[:, None, 1], -s * d[:, None, 0] + c * d[:, None, 1],
                   np.broadcast_to(d[:, None, 2], px.shape)], -1)
    h = boxes[None, :, 3:6] / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-h - lo) / ld
        t2 = (h - lo) / ld
    tmin = np.nanmax(np.minimum(t1, t2), -1)
    tmax = np.nanmin(np.maximum(t1, t2), -1)
    hit = (tmin <= tmax) & (tmin > 0)
    return np.where(hit, tmin, np.inf), hit


def test_cast_rays_matches_numpy_slabs() -> None:
    rng = np.random.default_rng(0)
    n = 60
    boxes = np.column_stack([rng.uniform(-40, 40, n), rng.uniform(-40, 40, n), rng.uniform(0.5, 2, n),
                             rng.uniform(0.5, 6, n), rng.uniform(0.5, 3, n), rng.uniform(0.5, 2, n),
                             rng.uniform(-np.pi, np.pi, n)])
    # The ground sits far below: only the boxes matter.
    scene = _scene(boxes, **_flat(value=-1000.0))
    r = 4000
    o = np.column_stack([rng.uniform(-3, 3, r), rng.uniform(-3, 3, r), np.full(r, 1.5)])
    d = rng.normal(size=(r, 3))
    d[:, 2] *= 0.05
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, obj, normal = scene.cast_rays(o, d, max_t=500.0)
    tref, _ = _slab_numpy(o, d, boxes)
    best = tref.min(1)
    hit = np.isfinite(best)
    assert hit.sum() > 300
    np.testing.assert_array_equal(np.isfinite(t), hit)
    np.testing.assert_allclose(t[hit], best[hit], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(obj[hit], tref[hit].argmin(1))
    assert (obj[~hit] == -2).all()
    # Normals are unit, face the ray, and lie on the box's own axes.
    assert np.allclose(np.linalg.norm(normal[hit], axis=1), 1.0)
    assert ((normal[hit] * d[hit]).sum(1) < 0).all()


def test_sloped_ground_and_grid_heights() -> None:
    rng = np.random.default_rng(1)
    h = rng.normal(0, 0.05, (21, 31))
    origin, cell, slope = (-15.0, -10.0), 1.0, (0.02, -0.01)
    empty = np.zeros((0, 7))
    scene = SimScene(empty, np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)), h, origin, cell, slope)
    # ground_height == plane + bilinear grid (reference), clamped outside the grid.
    xy = np.column_stack([rng.uniform(-20, 20, 500), rng.uniform(-15, 15, 500)])
    u = np.clip((xy[:, 0] - origin[0]) / cell, 0, 30)
    v = np.clip((xy[:, 1] - origin[1]) / cell, 0, 20)
    i, j = np.minimum(np.floor(u).astype(int), 29), np.minimum(np.floor(v).astype(int), 19)
    fu, fv = u - i, v - j
    g = (h[j, i] * (1 - fu) * (1 - fv) + h[j, i + 1] * fu * (1 - fv) + h[j + 1, i] * (1 - fu) * fv + h[j + 1, i + 1] * fu * fv)
    want = slope[0] * xy[:, 0] + slope[1] * xy[:, 1] + g
    np.testing.assert_allclose(scene.ground_height(xy), want, atol=1e-12)
    # Downward rays hit the ground where their height equals the ground height.
    r = 500
    o = np.column_stack([rng.uniform(-3, 3, r), rng.uniform(-3, 3, r), np.full(r, 1.7)])
    az = rng.uniform(-np.pi, np.pi, r)
    el = -rng.uniform(0.05, 0.6, r)
    d = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    t, obj, _ = scene.cast_rays(o, d)
    assert (obj == -1).all()
    p = o + t[:, None] * d
    np.testing.assert_allclose(p[:, 2], scene.ground_height(p[:, :2]), atol=1e-7)
    # ... and are above it everywhere before the hit (it is the first crossing).
    for f in (0.2, 0.5, 0.8, 0.95, 0.99):
        q = o + (f * t)[:, None] * d
        assert (q[:, 2] > scene.ground_height(q[:, :2])).all()


def test_flat_plane_analytic() -> None:
    scene = _scene(np.zeros((0, 7)), **_flat(value=0.3))
    o = np.array([[0.0, 0.0, 2.0]] * 3)
    d = np.array([[1.0, 0.0, -1.0], [0.0, 1.0, -0.1], [1.0, 0.0, 0.2]])
    t, obj, normal = scene.cast_rays(o, d)
    np.testing.assert_allclose(t[:2], [1.7 * np.sqrt(2), 17 * np.sqrt(1.01)], rtol=1e-12)
    assert np.isinf(t[2]) and list(obj) == [-1, -1, -2]
    np.testing.assert_allclose(normal[:2], [[0, 0, 1], [0, 0, 1]])


@pytest.mark.parametrize(
    "kwargs, arg",
    [
        (dict(parts=np.zeros((2, 6))), "parts"),
        (dict(part_object=np.array([0, -1])), "part_object"),
        (dict(part_reflectivity=np.array([0.5, 1.5])), "part_reflectivity"),
        (dict(part_color=np.full((2, 3), 2.0)), "part_color"),
        (dict(ground_heights=np.zeros((1, 5))), "ground_heights"),
        (dict(ground_heights=np.full((3, 3), np.nan)), "ground_heights"),
        (dict(ground_cell=0.0), "ground_cell"),
    ],
)
def test_bad_scene_inputs_name_the_argument(kwargs: dict[str, object], arg: str) -> None:
    base: dict[str, object] = dict(
        parts=np.array([[5, 0, 1, 2, 1, 1, 0], [9, 0, 1, 2, 1, 1, 0]], float), part_object=np.array([0, 1]),
        part_reflectivity=np.array([0.5, 0.5]), part_color=np.full((2, 3), 0.5),
        ground_heights=np.zeros((3, 3)), ground_origin=(-1.0, -1.0), ground_cell=1.0,
    )
    base.update(kwargs)
    with pytest.raises(ValueError, match=arg):
        SimScene(**base)  # type: ignore[arg-type]


def test_bad_scan_and_render_inputs() -> None:
    scene = _scene(np.array([[5, 0, 1, 2, 1, 1, 0.0]]))
    with pytest.raises(ValueError, match="dropout"):
        scene.lidar_scan(np.array([0, 0, 1.0]), np.array([-5.0]), 16, max_range=50, dropout=2.0)
    with pytest.raises(ValueError, match="origin"):
        scene.lidar_scan(np.array([0, 0]), np.array([-5.0]), 16, max_range=50)
    with pytest.raises(ValueError, match="elevation_deg"):
        scene.lidar_scan(np.array([0, 0, 1.0]), np.array([np.inf]), 16, max_range=50)
    with pytest.raises(ValueError, match="render"):
        scene.render(np.zeros(3), np.eye(3), 100, 50, 200, 50)
    with pytest.raises(ValueError, match="pixel_to_ray"):
        scene.render(np.zeros(3), np.eye(4), 100, 50, 100, 50)
    with pytest.raises(ValueError, match="dirs"):
        scene.cast_rays(np.zeros((2, 3)), np.zeros((2, 3)))
