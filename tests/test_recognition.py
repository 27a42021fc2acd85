"""Recognition: Alg. 1, Triangle-Net descriptors (against a numpy reimplementation), Rust inference
against PyTorch, incremental classification, scaled registration and the Recognizer."""

from __future__ import annotations

import numpy as np
import pytest
from fistd import _core
from fistd import objects as library
from scipy.spatial.transform import Rotation


def np_descriptor(p: np.ndarray, n: np.ndarray, scale_invariant: bool = False) -> np.ndarray:
    """Independent numpy version of the 24 numbers (docs/recognition.md)."""

    def unit(v):
        m = np.linalg.norm(v)
        return v / m if m > 1e-12 else np.zeros(3)

    n = [unit(x) for x in n]
    e = [p[1] - p[0], p[2] - p[1], p[0] - p[2]]
    lengths = [np.linalg.norm(x) for x in e]
    u01, u12, u20 = (unit(x) for x in e)
    c = p.mean(axis=0)
    r = [np.linalg.norm(x - c) for x in p]
    uc = [unit(x - c) for x in p]
    s = 1.0 / max(lengths) if scale_invariant else 1.0

    def cos(a, b):
        return float(np.dot(a, b))

    inner = [cos(p[1] - p[0], p[2] - p[0]), cos(p[0] - p[1], p[2] - p[1]), cos(p[0] - p[2], p[1] - p[2])]
    inner = [
        inner[0] / (lengths[0] * lengths[2]),
        inner[1] / (lengths[0] * lengths[1]),
        inner[2] / (lengths[2] * lengths[1]),
    ]
    return np.array(
        [x * s for x in lengths]
        + [cos(u01, n[0]), cos(u01, n[1]), cos(u12, n[1]), cos(u12, n[2]), cos(u20, n[2]), cos(u20, n[0])]
        + inner
        + [x * s for x in r]
        + [cos(uc[i], n[i]) for i in range(3)]
        + [cos(uc[0], uc[1]), cos(uc[1], uc[2]), cos(uc[2], uc[0])]
        + [cos(n[0], n[1]), cos(n[1], n[2]), cos(n[2], n[0])]
    )


@pytest.fixture(scope="module")
def mug():
    return library.load("025_mug")


def test_expand_and_erosion_ratios_are_exact(mug):
    v = len(mug.vertices)
    s, kept = _core.expand_erode(mug, [0, 100, 2000], [5, 50, 500, 1500], 0.6, 0.4, seed=3)
    assert len(s) == round(0.6 * v) and len(np.unique(s)) == len(s)
    assert len(kept) == len(s) - round(0.4 * len(s))
    assert set(kept) <= set(s)


def test_samples_have_shape_unit_normals_and_lie_on_the_surface(mug):
    import trimesh

    p, n = _core.augment_samples(mug, 4, 1, rotate=False)
    assert p.shape == (4, 512, 3) and n.shape == (4, 512, 3) and p.dtype == np.float32
    assert np.allclose(np.linalg.norm(n, axis=2), 1.0, atol=1e-5)
    tm = trimesh.Trimesh(mug.vertices, mug.faces)
    _, d, _ = trimesh.proximity.closest_point(tm, p[0].astype(np.float64))
    assert d.max() < 1e-5
    # Rotated samples are the same shapes in another orientation: same radii of gyration.
    q, _ = _core.augment_samples(mug, 1, 1, rotate=True)
    assert not np.allclose(q[0], p[0], atol=1e-3)


def test_descriptors_match_numpy_and_are_rigid_invariant(mug):
    p, n = _core.augment_samples(mug, 1, 2)
    p, n = p[0].astype(np.float64), n[0].astype(np.float64)
    for si in (False, True):
        d, t = _core.triangle_descriptors(p, n, triplets_per_point=8, scale_invariant=si, seed=4)
        assert d.shape == (4096, 24) and t.shape == (4096, 3)
        assert np.all(t[:, 0] == np.repeat(np.arange(512), 8))
        ref = np.stack([np_descriptor(p[i], n[i], si) for i in t[:200]])
        np.testing.assert_allclose(d[:200], ref, atol=1e-5)
    r = Rotation.random(random_state=5)
    p2 = r.apply(p) + np.array([0.3, -1.0, 2.0])
    d0, _ = _core.triangle_descriptors(p, n, 8, False, 4)
    d1, _ = _core.triangle_descriptors(p2, r.apply(n), 8, False, 4)
    np.testing.assert_allclose(d0, d1, atol=1e-5)


def _random_net(tmp_path, k=5):
    torch = pytest.importorskip("torch")
    pytest.importorskip("safetensors")
    from fistd.recognition.models import TriangleNet, export_triangle_net

    torch.manual_seed(0)
    m = TriangleNet(k, mlp=(16, 32, 64), head=(32, 16))
    for mod in m.modules():  # non-trivial batch-norm statistics, so folding is exercised
        if isinstance(mod, torch.nn.BatchNorm1d):
            mod.running_mean.uniform_(-0.5, 0.5)
            mod.running_var.uniform_(0.5, 2.0)
            mod.weight.data.uniform_(0.5, 1.5)
            mod.bias.data.uniform_(-0.2, 0.2)
    m.eval()
    path = tmp_path / "net.safetensors"
    classes = [f"c{i}" for i in range(k)]
    export_triangle_net(m, classes, str(path), 2, False)
    return m, path, classes


def test_rust_inference_equals_pytorch(tmp_path, mug):
    torch = pytest.importorskip("torch")
    m, path, classes = _random_net(tmp_path)
    net = _core.TriangleNet(str(path))
    assert net.classes == classes and net.triplets_per_point == 2
    p, n = _core.augment_samples(mug, 3, 9)
    d = _core.batch_descriptors(p, n, 2, False, 1)
    with torch.no_grad():
        ref = m(torch.from_numpy(d)).numpy()
    for b in range(3):
        got = net.logits_from_descriptors(np.ascontiguousarray(d[b]))
        np.testing.assert_allclose(got, ref[b], atol=1e-4, rtol=0)
    # classify() == softmax of the logits of the same triplets.
    pd, _ = _core.triangle_descriptors(p[0].astype(np.float64), n[0].astype(np.float64), 2, False, 11)
    with torch.no_grad():
        pr = torch.softmax(m(torch.from_numpy(pd)[None]), 1)[0].numpy()
    np.testing.assert_allclose(
        net.classify(p[0].astype(np.float64), n[0].astype(np.float64), 11), pr, atol=1e-5
    )


def test_incremental_classifier_matches_batch_and_accumulates(tmp_path, mug):
    _, path, classes = _random_net(tmp_path)
    net = _core.TriangleNet(str(path))
    p, n = _core.augment_samples(mug, 1, 3)
    p, n = p[0].astype(np.float64), n[0].astype(np.float64)
    inc = net.incremental(seed=11)
    assert np.allclose(inc.probabilities(), 1 / len(classes))
    inc.add(p, n)
    np.testing.assert_allclose(inc.probabilities(), net.classify(p, n, 11), atol=1e-6)
    inc.reset(seed=2)
    for s in range(0, 512, 16):
        inc.add(p[s : s + 16], n[s : s + 16])
    assert len(inc) == 512 and abs(float(inc.probabilities().sum()) - 1) < 1e-5
    with pytest.raises(ValueError):
        inc.add(np.full((1, 3), np.nan), np.zeros((1, 3)))


def test_incremental_touches_equal_the_network_from_scratch(tmp_path, mug):
    """Touch by touch (1-10 contacts each), the incremental probabilities equal the PyTorch
    network run once on all the points with the same triplets; only new points get triplets."""
    torch = pytest.importorskip("torch")
    m, path, classes = _random_net(tmp_path)
    p, n = _core.augment_samples(mug, 1, 4, n_points=300)
    p, n = p[0].astype(np.float64), n[0].astype(np.float64)
    inc = _core.IncrementalClassifier(str(path), 7)  # from a path, or a TriangleNet
    assert inc.classes == classes and len(inc) == 0 and inc.triplets().shape == (0, 3)
    rng = np.random.default_rng(0)
    s = 0
    while s < len(p):
        k = int(rng.integers(1, 11))
        before = inc.triplets()
        inc.add(p[s : s + k], n[s : s + k])
        s = min(s + k, len(p))
        t = inc.triplets()
        # Earlier triplets are kept; the new ones start at the new points and index only points
        # seen so far.
        np.testing.assert_array_equal(t[: len(before)], before)
        if s >= 3:
            new = t[len(before) :]
            assert new[:, 0].min() >= (len(before) // 2 if len(before) else 0) and t.max() < s
            d = _core.triplet_descriptors(p[:s], n[:s], t, False)
            with torch.no_grad():
                ref = torch.softmax(m(torch.from_numpy(d)[None]), 1)[0].numpy()
            np.testing.assert_allclose(inc.probabilities(), ref, atol=1e-4, rtol=0)
    assert len(inc) == len(p) and len(inc.triplets()) == 2 * len(p)
    # The check can fail: a pooling that forgot earlier touches (only the last 20 triplets) differs.
    d = _core.triplet_descriptors(p, n, inc.triplets()[-20:], False)
    with torch.no_grad():
        ref = torch.softmax(m(torch.from_numpy(d)[None]), 1)[0].numpy()
    assert np.abs(inc.probabilities() - ref).max() > 1e-4
    net = _core.TriangleNet(str(path))
    inc2 = _core.IncrementalClassifier(net)
    inc2.add(p[:2], n[:2])
    assert np.allclose(inc2.probabilities(), 1 / len(classes)) and len(inc2.triplets()) == 0
    inc2.reset(7)
    assert len(inc2) == 0
    with pytest.raises(TypeError, match="TriangleNet or a path"):
        _core.IncrementalClassifier(3.5)
    with pytest.raises(OSError):
        _core.IncrementalClassifier(str(tmp_path / "missing.safetensors"))


def test_registration_recovers_known_rigid_motions():
    drill = library.load("035_power_drill")
    targets = _core.RegistrationTargets([drill, library.load("025_mug")])
    ok = 0
    for seed in range(6):
        p, _ = _core.augment_samples(drill, 1, seed, rotate=False, n_points=256)
        x = p[0].astype(np.float64)
        r = Rotation.random(random_state=seed)
        src = r.apply(x) + np.array([0.2, 0.1, -0.3])  # tactile clouds come at the model's true size
        (m, s, loss), (_, _, loss_mug) = targets.register(src, [0, 1])
        back = (m[:3, :3] @ src.T).T + m[:3, 3]
        if np.abs(back - x).max() < 0.01:
            ok += 1
            assert abs(s - 1.0) < 0.02 and loss < 1e-5 < loss_mug
    assert ok >= 4, f"{ok} of 6 partial clouds registered (measured: 4 of 6, the misses 2 cm off)"


def test_registration_parameters_starts_and_errors():
    mug = library.load("025_mug")
    t = _core.RegistrationTargets([mug], restarts=8, translations=2)
    assert t.params["restarts"] == 8 and t.params["keep"] == 16
    p, _ = _core.augment_samples(mug, 1, 2, n_points=100)
    src = p[0].astype(np.float64)
    s = t.starts(src, 0)
    assert s.shape == (16, 4, 4)
    r = s[:, :3, :3]
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
    # The first translation of every rotation puts the cloud's centroid on the model's.
    model_c = t.points(0).mean(axis=0)
    np.testing.assert_allclose((r[0] @ src.mean(axis=0)) + s[0, :3, 3], model_c, atol=1e-9)
    u = t.configure(restarts=4)
    assert u.params["restarts"] == 4 and t.params["restarts"] == 8 and len(u.starts(src, 0)) == 8
    assert u.register(src, [0])[0][2] >= 0
    for bad in ({"keep": 0}, {"scale_range": (1.2, 0.9)}, {"coarse_points": 2}):
        with pytest.raises(ValueError, match="must"):
            t.configure(**bad)
    with pytest.raises(ValueError, match="below 1"):
        t.register(src, [1])
    with pytest.raises(ValueError, match="finite"):
        t.register(np.full((5, 3), np.nan), [0])


def test_recognizer_default_api():
    from fistd.recognition import DEFAULT_WEIGHTS, SUPPORT_SET, Recognizer

    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip("no shipped weights yet")
    rec = Recognizer.default()
    assert rec.classes == list(SUPPORT_SET)
    p, n = _core.augment_samples(library.load("011_banana"), 1, 8, n_points=300)
    pr = rec.classify(p[0], n[0])
    assert pr.shape == (24,) and abs(float(pr.sum()) - 1) < 1e-4
    out = rec.recognize(p[0], n[0])
    assert len(out.top5) == 5 and out.transform.shape == (4, 4) and out.object_id in rec.classes
    assert out.loss == min(out.losses)
    assert out.success == (out.loss < rec.loss_threshold)


def test_baselines_run_forward_and_backward():
    torch = pytest.importorskip("torch")
    from fistd.recognition.models import DGCNN, PointNet

    x = torch.randn(3, 128, 3) * 0.05
    for m in (PointNet(7), DGCNN(7, neighbours=8)):
        out = m(x)
        assert out.shape == (3, 7)
        out.sum().backward()
        m.eval()
        with torch.no_grad():  # variable point counts at test time
            assert m(x[:1, :50]).shape == (1, 7)


def test_degenerate_clouds_and_bad_top_k_are_refused():
    from fistd.recognition import Recognizer

    r = Recognizer()
    one = np.tile([[0.01, 0.02, 0.03]], (300, 1))
    with pytest.raises(ValueError, match="1 distinct points"):
        r.recognize(one, np.tile([[0, 0, 1.0]], (300, 1)))
    rng = np.random.default_rng(0)
    pts = rng.normal(scale=0.03, size=(5, 3))
    nrm = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    for k in (0, -1, 25, 2.5):
        with pytest.raises(ValueError, match="top_k must be an integer in 1..24"):
            r.recognize(pts, nrm, top_k=k)
    # Five points fit some model well, but that is no recognition.
    assert r.recognize(pts, nrm).success is False
