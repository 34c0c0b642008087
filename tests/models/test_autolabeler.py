"""The autolabeler: box coding, frustum extraction, networks, losses, labelling (determinism,
empty frustums) against independent numpy references, on small synthetic scenes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

import wlst
from wlst.boxes import box_corners
from wlst.data.frame import Frame
from wlst.errors import InvalidInputError
from wlst.models.autolabeler import (
    Autolabeler,
    AutolabelerConfig,
    FrustumTargets,
    extract_frustums,
    match_pseudo_boxes,
    paired_iou_3d,
)
from wlst.models.autolabeler.coder import BoxCoder
from wlst.models.autolabeler.frustum import FrustumSet, frame_rng, points_in_box, ray_angles, scale_object, to_lidar
from wlst.models.autolabeler import nets
from wlst.models.autolabeler.nets import FCBN, AutolabelerNet, plain_segment
from wlst.models.autolabeler.synthetic import synthetic_camera, synthetic_frame, synthetic_frames

SMALL = AutolabelerConfig(num_points=128, num_mask_points=64, inference_batch_size=8, inference_precision="float32")


@pytest.fixture(autouse=True)
def _one_thread():  # type: ignore[no-untyped-def]
    """One torch thread: these tiny models gain nothing from more, and on a shared CPU extra
    OpenMP threads spin against other processes (5x slower here)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    b = np.empty((n, 7))
    b[:, :3] = rng.uniform(-20, 20, (n, 3))
    b[:, 3:6] = rng.uniform(0.3, 6.0, (n, 3))
    b[:, 6] = rng.uniform(-3 * np.pi, 3 * np.pi, n)
    return b


# ------------------------------------------------------------------ box coding


def test_coder_round_trip_any_heading_and_size() -> None:
    rng = np.random.default_rng(0)
    coder = BoxCoder(12, SMALL.templates)
    boxes = torch.from_numpy(_random_boxes(rng, 500)).float()
    t = coder.encode(boxes)
    assert (t.heading_res.abs() <= 1 + 1e-5).all()
    # an ideal head: one-hot scores at the target classes, residuals at the targets
    nh, ns = 12, len(SMALL.templates)
    out = torch.zeros(len(boxes), coder.dim)
    out[:, :3] = boxes[:, :3]
    out[torch.arange(len(boxes)), 3 + t.heading_cls] = 10.0
    out[torch.arange(len(boxes)), 3 + nh + t.heading_cls] = t.heading_res
    out[torch.arange(len(boxes)), 3 + 2 * nh + t.size_cls] = 10.0
    sres = torch.zeros(len(boxes), ns, 3)
    sres[torch.arange(len(boxes)), t.size_cls] = t.size_res
    out[:, 3 + 2 * nh + ns :] = sres.reshape(len(boxes), -1)
    dec = coder.decode(coder.split(out))
    assert torch.allclose(dec[:, :6], boxes[:, :6], atol=1e-4)
    dh = torch.remainder(dec[:, 6] - boxes[:, 6] + math.pi, 2 * math.pi) - math.pi
    assert dh.abs().max() < 1e-4
    # nearest template by L2 on lwh
    tpl = np.asarray(SMALL.templates)
    ref = np.argmin(np.linalg.norm(boxes[:, 3:6].numpy()[:, None] - tpl[None], axis=2), axis=1)
    assert (t.size_cls.numpy() == ref).all()
    # bin k is centred on k * 30 degrees
    h = torch.tensor([0.0, math.radians(29.0), math.radians(31.0), -math.radians(14.0), -math.radians(16.0)])
    b = torch.zeros(5, 7)
    b[:, 3:6] = 1.0
    b[:, 6] = h
    assert coder.encode(b).heading_cls.tolist() == [0, 1, 1, 0, 11]


# ------------------------------------------------------------------ paired IoU


def test_paired_iou_equals_diagonal_of_dense_iou() -> None:
    rng = np.random.default_rng(1)
    a = _random_boxes(rng, 300)
    b = a.copy()
    b[:, :3] += rng.normal(0, 0.6, (300, 3))
    b[:, 3:6] *= rng.uniform(0.7, 1.3, (300, 3))
    b[:, 6] += rng.normal(0, 0.3, 300)
    b[::7, 0] += 100.0  # some disjoint pairs
    ours = paired_iou_3d(a, b)
    dense = np.diag(wlst.iou_3d(a, b))
    np.testing.assert_allclose(ours, dense, atol=2e-6)
    assert (ours[::7] == 0).all() and (ours[1::7] > 0).any()


def test_paired_iou_bad_rows_give_zero_and_empty_is_empty() -> None:
    a = np.array([[0, 0, 0, 4, 2, 1.5, 0.0], [0, 0, 0, 4, 2, 1.5, 0.0]])
    b = a.copy()
    b[1, 0] = np.nan
    out = paired_iou_3d(a, b)
    assert out[0] == pytest.approx(1.0, abs=1e-6) and out[1] == 0.0
    assert paired_iou_3d(np.zeros((0, 7)), np.zeros((0, 7))).shape == (0,)


# ------------------------------------------------------------------ frustums


def _in_box(xyz: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Independent reference: strictly inside ``box`` in its own frame."""
    d = np.asarray(xyz, np.float64)[:, :3] - box[:3]
    c, s = np.cos(box[6]), np.sin(box[6])
    lx, ly = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    return (np.abs(lx) < box[3] / 2) & (np.abs(ly) < box[4] / 2) & (np.abs(d[:, 2]) < box[5] / 2)


def _numpy_frustum(frame: Frame, k: int, min_depth: float) -> np.ndarray:
    """Independent reference: indices of points projecting into 2D box k (half-open)."""
    m = frame.cameras[int(frame.box2d_camera[k])].lidar_to_image
    p = frame.points[:, :3].astype(np.float64)
    h = p @ m[:, :3].T + m[:, 3]
    d = h[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = h[:, 0] / d, h[:, 1] / d
    x1, y1, x2, y2 = frame.boxes2d[k]
    return np.nonzero((d > min_depth) & (u >= x1) & (u < x2) & (v >= y1) & (v < y2))[0]


@pytest.fixture(scope="module")
def frames() -> list[Frame]:
    return synthetic_frames(6, seed=3, density=1500.0)


def test_ray_angle_back_projects_onto_the_pixel() -> None:
    cam = synthetic_camera()
    uv = np.array([[620.0, 187.0], [100.0, 50.0], [1200.0, 300.0]])
    rot = ray_angles(cam.lidar_to_image, uv, 100.0)
    assert rot[0] == pytest.approx(0.0, abs=1e-12)  # principal point: straight ahead
    # the point at depth 100 along each ray lies on the rotated +x axis
    m = cam.lidar_to_image
    for (u, v), r in zip(uv, rot):
        x = np.linalg.solve(m[:, :3], np.array([u * 100, v * 100, 100.0]) - m[:, 3])
        c, s = np.cos(-r), np.sin(-r)
        assert c * x[1] + s * x[0] == pytest.approx(0.0, abs=1e-9)  # y' = 0
        assert c * x[0] - s * x[1] > 0
    assert rot[1] > 0 > rot[2]  # left of the image is +y (counter-clockwise)


def test_extract_matches_numpy_reference(frames: list[Frame]) -> None:
    f = frames[0]
    cfg = AutolabelerConfig(num_points=256, num_mask_points=64)
    k = np.arange(len(f.boxes2d))
    tg = FrustumTargets(k, f.boxes3d[f.box2d_to_box3d], np.ones(len(k), bool))
    fs, empty = extract_frustums(f, cfg, np.random.default_rng(0), targets=tg)
    assert fs is not None and len(empty) == 0 and len(fs) == len(k)
    for j in range(len(fs)):
        ref = _numpy_frustum(f, int(fs.box2d_index[j]), cfg.min_depth)
        nu = int(fs.n_unique[j])
        assert nu == min(len(ref), cfg.num_points)
        # undo the frustum rotation, then every row is a point of the reference frustum
        back = to_lidar(np.concatenate([fs.points[j], np.ones((cfg.num_points, 4))], 1), np.full(cfg.num_points, fs.rot[j]))
        d = np.linalg.norm(back[:, None, :3] - f.points[ref][None, :, :3], axis=2)
        nearest = d.argmin(1)
        assert d.min(1).max() < 1e-4
        assert len(np.unique(nearest[:nu])) == nu  # the first n_unique rows are distinct
        if len(ref) <= cfg.num_points:
            assert set(nearest[:nu]) == set(range(len(ref)))  # and all of them when few
        # labels = inside the object's 3D box; the target box maps back to the GT box
        box = to_lidar(fs.boxes[j][None], fs.rot[j : j + 1])[0]
        gt = f.boxes3d[f.box2d_to_box3d[fs.box2d_index[j]]]
        np.testing.assert_allclose(box[:6], gt[:6], atol=1e-9)
        assert abs((box[6] - gt[6] + np.pi) % (2 * np.pi) - np.pi) < 1e-9
        np.testing.assert_array_equal(fs.labels[j], _in_box(back[:, :3], gt))
        assert fs.labels[j].any()


def test_frustum_transform_off_keeps_lidar_frame(frames: list[Frame]) -> None:
    cfg = AutolabelerConfig(num_points=64, num_mask_points=32, frustum_transform=False)
    fs, _ = extract_frustums(frames[1], cfg, np.random.default_rng(0))
    assert fs is not None and (fs.rot == 0).all()
    idx = _numpy_frustum(frames[1], int(fs.box2d_index[0]), cfg.min_depth)
    d = np.linalg.norm(fs.points[0][:, None] - frames[1].points[idx][None, :, :3], axis=2)
    assert d.min(1).max() < 1e-6


def test_scale_object_about_bottom_centre() -> None:
    rng = np.random.default_rng(2)
    box = np.array([10.0, 2.0, 0.8, 4.0, 1.8, 1.6, 0.7])
    inside_pts = box_corners(box[None])[0] * 0.98 + box[:3] * 0.02
    outside = rng.uniform(-3, 3, (400, 3)) + box[:3]
    xyz = np.concatenate([inside_pts, outside])
    inside = _in_box(xyz, box)
    np.testing.assert_array_equal(points_in_box(xyz, box), inside)
    for s in (0.8, 1.2):
        out, ins, nb = scale_object(xyz, inside, box, s)
        assert nb[2] - nb[5] / 2 == pytest.approx(box[2] - box[5] / 2)  # stays on the ground
        np.testing.assert_allclose(nb[3:6], box[3:6] * s)
        assert _in_box(out[ins], nb).all()
        assert not _in_box(out[~ins], nb).any()  # newly covered background removed
        assert ins.sum() == inside.sum()


def test_empty_frustum_gives_no_box_and_is_counted(frames: list[Frame]) -> None:
    f = frames[2]
    # a 2D box in the sky: no point projects there
    b2 = np.concatenate([f.boxes2d, [[600.0, 0.0, 640.0, 2.0]]])
    g = replace(f, boxes2d=b2, box2d_names=np.append(f.box2d_names, "Car"),
                box2d_camera=np.append(f.box2d_camera, 0).astype(np.int32),
                box2d_to_box3d=np.append(f.box2d_to_box3d, -1).astype(np.int32))
    al = Autolabeler(SMALL)
    res = al.label(g)
    assert res.n_empty == 1 and res.empty_box2d_index.tolist() == [len(b2) - 1]
    assert len(res) == len(b2) - 1 and res.box2d_index.tolist() == list(range(len(b2) - 1))
    # a frame without 2D boxes and one without points in any frustum
    none = replace(f, boxes2d=np.zeros((0, 4)), box2d_names=np.zeros(0, "<U16"),
                   box2d_camera=np.zeros(0, np.int32), box2d_to_box3d=np.zeros(0, np.int32))
    r2 = al.label_frames([none, g.without_3d_labels()])
    assert len(r2[0]) == 0 and r2[0].boxes.shape == (0, 7) and r2[0].n_empty == 0
    assert len(r2[1]) == len(b2) - 1


def test_class_filter_and_bad_index(frames: list[Frame]) -> None:
    f = frames[0]
    names = f.box2d_names.copy()
    names[0] = "Pedestrian"
    g = replace(f, box2d_names=names)
    res = Autolabeler(SMALL).label(g)
    assert 0 not in res.box2d_index.tolist() and len(res) == len(names) - 1
    with pytest.raises(InvalidInputError, match="box2d_index"):
        extract_frustums(f, SMALL, np.random.default_rng(0), box2d_index=[99])


def test_rgb_channels_sample_the_image(tmp_path, frames: list[Frame]) -> None:
    from PIL import Image

    img = np.zeros((375, 1242, 3), np.uint8)
    img[:, :621] = (255, 0, 0)  # left half red, right half blue
    img[:, 621:] = (0, 0, 255)
    path = tmp_path / "im.png"
    Image.fromarray(img).save(path)
    f = replace(frames[0], image_paths=(str(path),))
    cfg = AutolabelerConfig(num_points=64, num_mask_points=32, use_rgb=True)
    fs, _ = extract_frustums(f, cfg, np.random.default_rng(0))
    assert fs is not None and fs.points.shape[2] == 6
    back = to_lidar(np.concatenate([fs.points[..., :3].reshape(-1, 3), np.ones((fs.points[..., 0].size, 4))], 1),
                    np.repeat(fs.rot, 64))
    m = f.cameras[0].lidar_to_image
    h = back[:, :3] @ m[:, :3].T + m[:, 3]
    left = (h[:, 0] / h[:, 2]) < 620.5
    rgb = fs.points[..., 3:].reshape(-1, 3)
    assert np.allclose(rgb[left], [1, 0, 0]) and np.allclose(rgb[~left & ((h[:, 0] / h[:, 2]) >= 621.5)], [0, 0, 1])
    # no image: zeros, same channel count
    fs2, _ = extract_frustums(frames[0], cfg, np.random.default_rng(0))
    assert fs2 is not None and fs2.points.shape[2] == 6 and (fs2.points[..., 3:] == 0).all()
    assert Autolabeler(cfg).label(f).boxes.shape[1] == 7


# ------------------------------------------------------------------ networks


def _randomise_bn(net: torch.nn.Module, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.weight.data.copy_(torch.randn(m.num_features, generator=g))  # some negative scales
            m.bias.data.copy_(torch.randn(m.num_features, generator=g) * 0.1)


def test_layer_sizes_follow_the_appendix() -> None:
    net = AutolabelerNet(AutolabelerConfig())
    seg = [m.linear.out_features for m in list(net.seg.local) + list(net.seg.glob)]
    assert seg == [64, 64, 64, 128, 1024]
    assert net.seg.cat.linear.in_features == 1088
    assert [m.linear.out_features for m in [net.seg.cat, *net.seg.head]] + [net.seg.out.out_features] == [512, 256, 128, 128, 2]
    assert net.seg.dropout.p == 0.5
    assert [m.linear.out_features for m in net.box1.mlp] == [128, 128, 256, 512]
    assert net.box1.box_head[0].linear.out_features == 512 and net.box1.box_head[1].linear.out_features == 256
    assert net.box1.box_head[2].out_features == 39 and net.box1.iou_head[2].out_features == 1
    assert [net.box1.iou_head[0].linear.out_features, net.box1.iou_head[1].linear.out_features] == [256, 256]
    assert net.box2 is not None and net.box2.mlp[0].linear.weight.data_ptr() != net.box1.mlp[0].linear.weight.data_ptr()
    assert AutolabelerNet(AutolabelerConfig(cascade=False)).box2 is None


def test_folded_inference_equals_plain_network() -> None:
    torch.manual_seed(0)
    net = AutolabelerNet(SMALL)
    _randomise_bn(net)
    net.eval()
    x = torch.randn(3, 50, 3) * 3
    ref = plain_segment(net, x)
    with torch.no_grad():
        ours = net.segment(x)
        with net.frozen(torch.float32):
            frozen = net.segment(x)
    torch.testing.assert_close(ours, ref, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(frozen, ref, atol=1e-4, rtol=1e-4)
    with torch.no_grad(), net.frozen(torch.bfloat16):
        bf = net.segment(x)
    assert bf.dtype == torch.float32 and (bf - ref).abs().max() < 0.1 * ref.abs().max()
    assert not net.training and all(m.frozen_wb is None for m in net.modules() if isinstance(m, FCBN))
    net.train()
    with net.frozen():
        assert not net.training
    assert net.training  # frozen() restores the mode


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_linear_relu_fused_and_fallback_agree(dtype: torch.dtype, monkeypatch: pytest.MonkeyPatch) -> None:
    """The oneDNN fused path (where this CPU builds it) and the addmm fallback compute one function."""
    g = torch.Generator().manual_seed(0)
    x, w, b = (torch.randn(*s, generator=g).to(dtype) for s in ((37, 9), (16, 9), (16,)))
    ref = torch.relu(x.double() @ w.double().T + b.double())
    tol = 1e-5 if dtype == torch.float32 else 0.05
    with torch.no_grad():
        used = nets.linear_relu(x, w, b)  # fused if the probe passed, else the fallback
        monkeypatch.setitem(nets._FUSED_OK, dtype, False)
        fallback = nets.linear_relu(x, w, b)
    assert used.dtype == fallback.dtype == dtype
    for y in (used, fallback):
        assert (y.double() - ref).abs().max() <= tol * (1 + ref.abs().max())


def test_duplicates_do_not_change_inference(frames: list[Frame]) -> None:
    """Feeding only the distinct rows (inference) equals the full sampled frustum."""
    torch.manual_seed(1)
    cfg = AutolabelerConfig(num_points=512, num_mask_points=256)
    al = Autolabeler(cfg)
    _randomise_bn(al.net)
    fs, _ = extract_frustums(frames[3], cfg, np.random.default_rng(0))
    assert fs is not None and (fs.n_unique < 512).any()
    with al.net.frozen(), torch.inference_mode():
        fast_box, fast_score = al._infer(fs)
        pts, keys, nu = al._tensors(fs)  # full size, count = num_mask_points (training path)
        mask = al.net.foreground(al.net.segment(pts), nu)
        out = al.net.forward_boxes(pts, mask, keys, count=cfg.num_mask_points)
    full = to_lidar(out.final.box.double().numpy(), fs.rot)
    np.testing.assert_allclose(fast_box, full, atol=1e-4)
    np.testing.assert_allclose(fast_score, torch.sigmoid(out.final.iou_logit).numpy(), atol=1e-5)


def test_mask_gather_and_centroid() -> None:
    net = AutolabelerNet(AutolabelerConfig(num_points=6, num_mask_points=4))
    pts = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [9, 9, 9], [9, 9, 9]]])
    logits = torch.tensor([[[0.0, 1], [0, 1], [1, 0], [0, 1], [0, 1], [0, 1]]])  # rows 4-5 duplicates
    mask = net.foreground(logits, torch.tensor([4]))
    assert mask.tolist() == [[True, True, False, True, False, False]]
    obj = net.gather(pts, mask, torch.rand(1, 6), 4)
    assert sorted(set(obj[0, :, 0].tolist())) == [0.0, 1.0, 3.0]  # every fg point, with repeats
    empty = net.foreground(torch.tensor([[[1.0, 0]] * 6]), torch.tensor([4]))
    assert empty.tolist() == [[True, True, True, True, False, False]]  # fallback: all distinct


def test_stage2_works_in_stage1_box_frame() -> None:
    """Stage 2 sees the gathered points translated to stage 1's centre and rotated by minus
    its heading; an object shifted and rotated with stage 1's box gives stage 2 the same input."""
    torch.manual_seed(0)
    cfg = AutolabelerConfig(num_points=64, num_mask_points=64)
    net = AutolabelerNet(cfg)
    net.eval()
    seen: list[torch.Tensor] = []
    assert net.box2 is not None
    net.box2.register_forward_pre_hook(lambda m, a: seen.append(a[0].clone()))
    pts = torch.randn(1, 64, 3)
    keys = torch.rand(1, 64)
    mask = torch.ones(1, 64, dtype=torch.bool)
    with torch.no_grad():
        out = net.forward_boxes(pts, mask, keys, count=64)
    b1 = out.stages[0].box[0]
    local = pts[0] - b1[:3]
    c, s = math.cos(-float(b1[6])), math.sin(-float(b1[6]))
    ref = torch.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]], 1)
    got = seen[0][0]
    # same set of points (gather order aside)
    d = (got[:, None] - ref[None]).norm(dim=2)
    assert d.min(1).values.max() < 1e-5
    # the final box composes stage 1 with stage 2's residual
    res = net.coder.decode(out.stages[1].head)[0]
    cxy = b1[:2] + torch.tensor([[math.cos(float(b1[6])), -math.sin(float(b1[6]))],
                                 [math.sin(float(b1[6])), math.cos(float(b1[6]))]]) @ res[:2]
    torch.testing.assert_close(out.final.box[0, :2], cxy, atol=1e-5, rtol=0)
    torch.testing.assert_close(out.final.box[0, 3:6], res[3:6])


# ------------------------------------------------------------------ labelling


def test_label_is_deterministic_and_batch_invariant(frames: list[Frame]) -> None:
    torch.manual_seed(0)
    al = Autolabeler(SMALL)
    _randomise_bn(al.net)
    a = al.label_frames(frames[:4])
    b = al.label_frames(frames[:4])
    singles = [al.label(f) for f in frames[:4]]
    for x, y, z in zip(a, b, singles):
        np.testing.assert_array_equal(x.boxes, y.boxes)
        np.testing.assert_array_equal(x.scores, y.scores)
        np.testing.assert_allclose(x.boxes, z.boxes, atol=1e-4)
        np.testing.assert_array_equal(x.box2d_index, z.box2d_index)
        assert x.boxes.dtype == np.float64 and x.scores.dtype == np.float32
        assert ((x.scores >= 0) & (x.scores <= 1)).all()
    # bfloat16 labelling: deterministic too, and close to float32
    bf = Autolabeler(replace(SMALL, inference_precision="bfloat16"))
    bf.net.load_state_dict(al.net.state_dict())
    assert bf.inference_dtype == torch.bfloat16 and al.inference_dtype == torch.float32
    c, d = bf.label_frames(frames[:4]), bf.label_frames(frames[:4])
    for x, y, z in zip(a, c, d):
        np.testing.assert_array_equal(y.boxes, z.boxes)
        assert np.median(np.abs(x.boxes - y.boxes)) < 0.05
    # the result does not depend on the frame's 3D labels
    w = al.label_frames([f.without_3d_labels() for f in frames[:4]])
    for x, y in zip(a, w):
        np.testing.assert_array_equal(x.boxes, y.boxes)


def test_label_boxes_are_in_the_lidar_frame(frames: list[Frame]) -> None:
    """An untrained model still regresses near its mask centroid: every box lies inside its
    frustum's ray direction (within a wide margin), i.e. the rotation was undone."""
    al = Autolabeler(SMALL)
    res = al.label(frames[0])
    f = frames[0]
    m = f.cameras[0].lidar_to_image
    for box, k in zip(res.boxes, res.box2d_index):
        h = m[:, :3] @ box[:3] + m[:, 3]
        u = h[0] / h[2]
        x1, _, x2, _ = f.boxes2d[k]
        w = x2 - x1
        assert h[2] > 0 and x1 - 2 * w - 100 <= u <= x2 + 2 * w + 100


def test_match_pseudo_boxes_projection_and_provenance(frames: list[Frame]) -> None:
    f = frames[0]
    gt = f.boxes3d[f.box2d_to_box3d]
    perm = np.random.default_rng(0).permutation(len(gt))
    far = np.array([[80.0, -60.0, 0.8, 4, 1.8, 1.6, 0]])  # outside the image
    pb = np.concatenate([gt[perm], far])
    k2d, kp = match_pseudo_boxes(f.without_3d_labels(), pb, ("Car",), 0.5)
    assert len(k2d) == len(gt)
    for a, b in zip(k2d, kp):
        assert perm[b] == a  # pseudo box j is gt[perm[j]] = the 3D box of 2D box perm[j]
    # provenance wins over the projection
    prov = np.full(len(pb), -1)
    prov[0] = (perm[0] + 1) % len(gt)
    k2d2, kp2 = match_pseudo_boxes(f, pb, ("Car",), 0.5, box2d_index=prov)
    assert (k2d2[kp2 == 0] == prov[0]).all()
    assert len(set(k2d2.tolist())) == len(k2d2)
    with pytest.raises(InvalidInputError, match="box2d_index"):
        match_pseudo_boxes(f, pb, ("Car",), 0.5, box2d_index=prov[:-1])


def test_frame_rng_depends_on_frame_only(frames: list[Frame]) -> None:
    a = frame_rng(0, frames[0]).random(3)
    assert np.array_equal(a, frame_rng(0, frames[0]).random(3))
    assert not np.array_equal(a, frame_rng(0, frames[1]).random(3))
    assert not np.array_equal(a, frame_rng(1, frames[0]).random(3))


def test_frustumset_concat_take() -> None:
    rng = np.random.default_rng(0)
    f = 5
    fs = FrustumSet(rng.random((f, 4, 3), dtype=np.float32), np.full(f, 4), rng.random((f, 4), dtype=np.float32),
                    np.zeros(f), np.arange(f), np.arange(f))
    both = FrustumSet.concat([fs, fs.take([1, 2])])
    assert len(both) == 7 and both.labels is None and both.frame_index.tolist() == [0, 1, 2, 3, 4, 1, 2]
    with pytest.raises(InvalidInputError):
        FrustumSet.concat([])


def test_synthetic_frame_is_consistent() -> None:
    f = synthetic_frame(np.random.default_rng(0), num_cars=3)
    assert len(f.boxes2d) >= 1 and (f.box2d_to_box3d >= 0).all()
    for k, j in enumerate(f.box2d_to_box3d):
        assert _in_box(f.points[_numpy_frustum(f, k, 0.5)], f.boxes3d[j]).sum() > 10


def test_inference_batches_cover_every_frustum_within_the_row_budget() -> None:
    from wlst.models.autolabeler.model import inference_batches

    rng = np.random.default_rng(0)
    nu = rng.integers(1, 2049, 500)
    nu[:5] = 2048
    batches = inference_batches(nu, 64 * 2048)
    idx = np.concatenate(batches)
    assert sorted(idx.tolist()) == list(range(500))
    for b in batches:
        assert len(b) * nu[b].max() <= 64 * 2048 or len(b) == 1
    assert len(inference_batches(np.full(3, 4000), 1000)) == 3  # oversized frustums go alone
    assert inference_batches(np.zeros(0, np.int64), 10) == []
