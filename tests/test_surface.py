"""The GP against scikit-learn and GPyTorch, marching cubes against scikit-image, uGPIS and GPIS on
known surfaces and on the env's tactile pokes of a YCB mug, and degenerate input."""

import math

import numpy as np
import pytest
from fistd.surface import GPIS, UGPIS, GaussianProcess, marching_cubes
from scipy.spatial import cKDTree


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance: mean of the two mean nearest-neighbour distances."""
    return 0.5 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


def sphere_points(n: int, r: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return r * u, u


def closed_and_oriented(faces: np.ndarray) -> bool:
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    directed = {tuple(e) for e in edges.tolist()}
    return len(directed) == len(edges) and all((b, a) in directed for a, b in directed)


def problem(n: int, seed: int):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, size=(n, 3))
    y = np.sin(2 * x[:, 0]) + 0.5 * x[:, 1] ** 2 - x[:, 2] + 0.05 * rng.normal(size=n)
    return x, y


# --- the GP ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 7, 120])
def test_predictions_and_lml_equal_sklearn(n):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    x, y = problem(n, 1)
    xq, _ = problem(50, 2)
    ls, os_, noise, mean = 0.7, 1.3, 0.02, 0.4
    gp = GaussianProcess(x, y, lengthscale=ls, outputscale=os_, noise=noise, mean=mean)
    kernel = ConstantKernel(os_, "fixed") * RBF(ls, "fixed")
    ref = GaussianProcessRegressor(kernel, alpha=noise, optimizer=None, normalize_y=False).fit(x, y - mean)
    m_ref, s_ref = ref.predict(xq, return_std=True)
    m, v = gp.predict(xq)
    np.testing.assert_allclose(m, m_ref + mean, atol=1e-6, rtol=0)
    np.testing.assert_allclose(v, s_ref**2, atol=1e-6, rtol=0)
    assert gp.log_marginal_likelihood() == pytest.approx(
        ref.log_marginal_likelihood_value_, rel=1e-9, abs=1e-9
    )


def test_gradient_matches_finite_differences():
    x, y = problem(80, 3)
    gp = GaussianProcess(x, y, lengthscale=0.5, outputscale=1.0, noise=0.01)
    q, _ = problem(10, 4)
    g = gp.gradient(q)
    h = 1e-6
    for d in range(3):
        e = np.zeros(3)
        e[d] = h
        fd = (gp.predict(q + e)[0] - gp.predict(q - e)[0]) / (2 * h)
        np.testing.assert_allclose(g[:, d], fd, rtol=1e-5, atol=1e-6)


def test_lml_gradient_matches_finite_differences():
    x, y = problem(40, 5)
    gp = GaussianProcess(x, y, lengthscale=0.6, outputscale=0.9, noise=0.05, mean=0.1)
    _, g = gp.lml_and_grad()

    def sp_inv(v):
        return math.log(math.expm1(v))

    raw = [sp_inv(0.6), sp_inv(0.9), sp_inv(0.05 - 1e-4), 0.1]
    for d in range(4):
        vals = []
        for s in (1, -1):
            r = list(raw)
            r[d] += s * 1e-6
            sp = [
                math.log1p(math.exp(r[0])),
                math.log1p(math.exp(r[1])),
                1e-4 + math.log1p(math.exp(r[2])),
                r[3],
            ]
            vals.append(GaussianProcess(x, y, *sp).log_marginal_likelihood())
        assert g[d] == pytest.approx((vals[0] - vals[1]) / 2e-6, rel=1e-4, abs=1e-6)


def test_adam_200_epochs_matches_gpytorch():
    torch = pytest.importorskip("torch")
    gpytorch = pytest.importorskip("gpytorch")
    x, y = problem(60, 6)

    class Model(gpytorch.models.ExactGP):
        def __init__(self, tx, ty, lik):
            super().__init__(tx, ty, lik)
            self.mean_module = gpytorch.means.ConstantMean()
            self.covar_module = gpytorch.kernels.ScaleKernel(gpytorch.kernels.RBFKernel())

        def forward(self, q):
            return gpytorch.distributions.MultivariateNormal(self.mean_module(q), self.covar_module(q))

    tx, ty = torch.tensor(x, dtype=torch.float64), torch.tensor(y, dtype=torch.float64)
    lik = gpytorch.likelihoods.GaussianLikelihood().double()
    model = Model(tx, ty, lik).double()
    model.train()
    lik.train()
    opt = torch.optim.Adam(model.parameters(), lr=0.1)
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(lik, model)
    with gpytorch.settings.max_cholesky_size(10_000):
        for _ in range(200):
            opt.zero_grad()
            loss = -mll(model(tx), ty)
            loss.backward()
            opt.step()
    ref = dict(
        lengthscale=model.covar_module.base_kernel.lengthscale.item(),
        outputscale=model.covar_module.outputscale.item(),
        noise=lik.noise.item(),
        mean=model.mean_module.constant.item(),
    )
    gp = GaussianProcess(x, y)
    losses = gp.train(epochs=200, lr=0.1)
    assert len(losses) == 200
    ours = gp.log_marginal_likelihood()
    theirs = GaussianProcess(x, y, **ref).log_marginal_likelihood()
    assert ours == pytest.approx(theirs, rel=0.01)
    # Same optimiser on the same loss: the trajectories agree closely, not just the end value.
    assert gp.lengthscale == pytest.approx(ref["lengthscale"], rel=0.02)
    assert gp.noise == pytest.approx(ref["noise"], rel=0.02)


def test_hyper_properties_refit():
    x, y = problem(30, 7)
    gp = GaussianProcess(x, y, lengthscale=0.5, outputscale=1.0, noise=0.01)
    before = gp.predict(x[:3])[0]
    gp.lengthscale = 0.3
    assert gp.lengthscale == 0.3
    assert not np.allclose(before, gp.predict(x[:3])[0])
    np.testing.assert_allclose(
        gp.predict(x[:3])[0], GaussianProcess(x, y, 0.3, 1.0, 0.01).predict(x[:3])[0], atol=1e-12
    )


def test_incremental_update_equals_refit():
    x, y = problem(200, 8)
    grid, _ = problem(64, 9)
    gp = GaussianProcess(x, y, lengthscale=0.5, outputscale=1.0, noise=0.01)
    gp.set_variance_grid(grid)
    xn, yn = problem(6, 10)
    gp.update([0, 3, 150], xn, yn)
    keep = np.setdiff1d(np.arange(200), [0, 3, 150])
    ref = GaussianProcess(np.concatenate([x[keep], xn]), np.concatenate([y[keep], yn]), 0.5, 1.0, 0.01)
    np.testing.assert_allclose(gp.grid_variance(), ref.predict(grid)[1], atol=1e-9)
    np.testing.assert_allclose(gp.predict(grid)[0], ref.predict(grid)[0], atol=1e-9)
    assert len(gp) == 203
    # A single-precision cache follows the same touch to its rounding; a bad dtype is refused
    # and leaves the GP as it was.
    single = GaussianProcess(x, y, lengthscale=0.5, outputscale=1.0, noise=0.01)
    single.set_variance_grid(grid, dtype="float32")
    single.update([0, 3, 150], xn, yn)
    err = np.abs(single.grid_variance() - ref.predict(grid)[1]).max()
    assert 1e-12 < err < 1e-4
    with pytest.raises(ValueError, match="float64"):
        single.set_variance_grid(grid, dtype="float16")
    assert single.grid_variance() is not None and len(single) == 203


# --- marching cubes -------------------------------------------------------------------------------


def _sphere_volume(n: int, r: float):
    h = 2.0 / (n - 1)
    g = np.linspace(-1, 1, n)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    return r - np.sqrt(X**2 + Y**2 + Z**2), h


def test_marching_cubes_sphere_closed_right_radius_like_skimage():
    from skimage.measure import marching_cubes as sk_mc

    vol, h = _sphere_volume(48, 0.6)
    m = marching_cubes(vol, 0.0, spacing=(h, h, h), origin=(-1, -1, -1))
    assert closed_and_oriented(m.faces)
    r = np.linalg.norm(m.vertices, axis=1)
    assert np.abs(r - 0.6).max() < 0.5 * h
    assert m.volume == pytest.approx(4 / 3 * math.pi * 0.6**3, rel=0.02)
    # Normals point outwards (towards lower values).
    assert np.mean(np.sum(m.normals * m.vertices, axis=1) > 0) > 0.99
    sv, sf, _, _ = sk_mc(vol, 0.0, spacing=(h, h, h))
    sv = sv - 1.0
    # Different vertex sets (tetrahedra add diagonal-edge vertices), the same surface.
    assert chamfer(m.vertices, sv) < 0.25 * h
    assert abs(np.linalg.norm(sv, axis=1).mean() - r.mean()) < 0.02 * h


def test_marching_cubes_torus_closed_genus_one():
    n = 64
    g = np.linspace(-1, 1, n)
    h = g[1] - g[0]
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    R, r = 0.6, 0.25
    vol = r - np.sqrt((np.sqrt(X**2 + Y**2) - R) ** 2 + Z**2)
    m = marching_cubes(vol, 0.0, spacing=h, origin=-1.0)
    assert closed_and_oriented(m.faces)
    v = m.vertices
    dist = np.sqrt((np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2) - R) ** 2 + v[:, 2] ** 2)
    assert np.abs(dist - r).max() < 0.5 * h
    # Euler characteristic V - E + F = 0 for a torus.
    e = len(m.faces) * 3 // 2
    assert len(v) - e + len(m.faces) == 0
    assert m.volume == pytest.approx(2 * math.pi**2 * R * r**2, rel=0.03)


def test_marching_cubes_same_mesh_for_any_memory_layout():
    # C-ordered volumes are read in place with the axes reversed, others are gathered: both give
    # the same triangles with the same winding, on an anisotropic grid that catches axis mixups.
    nx, ny, nz = 20, 26, 31
    sp, org = np.array([0.1, 0.07, 0.05]), np.array([1.0, -2.0, 0.5])
    ax = [org[d] + sp[d] * np.arange(n) for d, n in enumerate((nx, ny, nz))]
    X, Y, Z = np.meshgrid(*ax, indexing="ij")
    c = org + sp * (np.array([nx, ny, nz]) - 1) / 2
    vol = 0.6 - np.sqrt(((X - c[0]) / 1.0) ** 2 + ((Y - c[1]) / 0.8) ** 2 + ((Z - c[2]) / 0.6) ** 2)
    a = marching_cubes(np.ascontiguousarray(vol), 0.0, spacing=sp, origin=org)
    b = marching_cubes(np.asfortranarray(vol), 0.0, spacing=sp, origin=org)

    def triangles(m):
        t = np.round(m.vertices[m.faces], 10)
        # Rotate each triangle to start at its smallest vertex: keeps the winding comparable.
        first = [min(range(3), key=lambda i, tr=tr: tuple(tr[i])) for tr in t]
        return sorted(tuple(np.roll(tr, -f, axis=0).ravel()) for tr, f in zip(t, first, strict=True))

    assert len(a.faces) > 500 and triangles(a) == triangles(b)
    assert closed_and_oriented(a.faces) and a.volume > 0
    # The ellipsoid's semi-axes 0.6, 0.48, 0.36 along x, y, z: extents per axis say which is which.
    ext = a.vertices.max(axis=0) - a.vertices.min(axis=0)
    np.testing.assert_allclose(ext, [1.2, 0.96, 0.72], atol=0.1)


def test_mesh_saves_ply_obj_stl(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    vol, h = _sphere_volume(24, 0.5)
    m = marching_cubes(vol, 0.0, spacing=h, origin=-1.0)
    for ext in ("ply", "obj", "stl"):
        p = tmp_path / f"s.{ext}"
        m.save(str(p))
        t = trimesh.load_mesh(p)
        assert t.area == pytest.approx(m.area, rel=1e-4)
    with pytest.raises(ValueError):
        marching_cubes(np.zeros((4, 4)), 0.0)


# --- uGPIS and GPIS -------------------------------------------------------------------------------


def test_ugpis_recovers_sphere():
    p, nrm = sphere_points(400, 0.05, 1)
    free = p + 0.02 * nrm
    model = UGPIS(p, free[::4]).fit()
    mesh = model.surface(resolution=48)
    assert closed_and_oriented(mesh.faces)
    truth, _ = sphere_points(5000, 0.05, 2)
    cd = chamfer(mesh.vertices, truth)
    # Stated bound: Chamfer distance below 3 mm on a 5 cm sphere (grid spacing 1 cm). The
    # occupancy level set is a thin shell around the contacts (uGPIS does not tell inside from
    # outside), so its two sides sit ~2-3 mm off the true surface.
    assert cd < 3e-3, cd
    pts, nn = model.sample_surface(4096)
    assert pts.shape == (4096, 3) and nn.shape == (4096, 3)
    r = np.linalg.norm(pts, axis=1)
    assert np.median(np.abs(r - 0.05)) < 3e-3
    # The c-level set is a thin shell around the contacts (an outer and an inner sheet); the
    # normals -grad f point away from the occupied shell, i.e. away from the nearest contact.
    _, nearest = cKDTree(p).query(pts)
    assert np.mean(np.sum(nn * (pts - p[nearest]), axis=1) > 0) > 0.9
    mean, var = model.predict(np.zeros((1, 3)))
    assert mean.shape == (1,) and var[0] >= 0


def test_ugpis_void_sheet_keeps_the_outward_normals():
    # Sparse pokes: a bubble around each contact, half of whose normals point into the object.
    p, nrm = sphere_points(16, 0.05, 4)
    free = np.concatenate([p + (0.005 + 0.005 * k) * nrm for k in range(7)])
    model = UGPIS(p, free).fit()
    both, nb = model.sample_surface(4096)
    void, nv = model.sample_surface(4096, sheet="void")
    assert void.shape == (4096, 3)
    outward = lambda q, n: np.mean(np.sum(q * n, axis=1) > 0)  # noqa: E731 (the sphere's centre is 0)
    assert outward(both, nb) < 0.7 and outward(void, nv) > 0.95
    # faces_void is the stated test: the occupancy one lengthscale out along the normal below u/2.
    flags = model.faces_void(both, nb)
    mean, _ = model.predict(both + model.hyper["lengthscale"] * nb)
    np.testing.assert_array_equal(flags, mean < 0.25)
    with pytest.raises(ValueError, match='"both", "void"'):
        model.sample_surface(16, sheet="outer")
    with pytest.raises(ValueError, match="points but"):
        model.faces_void(both[:3], nb[:2])


def test_ugpis_incremental_equals_fit_with_fixed_bounds():
    p, nrm = sphere_points(200, 0.05, 3)
    free = p + 0.015 * nrm
    b = ((-0.07, -0.07, -0.07), (0.07, 0.07, 0.07))
    inc = UGPIS(p[:100], free[:100], bounds=b).fit()
    q = np.random.default_rng(0).uniform(-0.07, 0.07, size=(300, 3))
    inc.set_variance_grid(q)
    for s in range(100, 200, 20):
        inc.add_observations(p[s : s + 20], free[s : s + 20])
    ref = UGPIS(p, free, bounds=b).fit()
    np.testing.assert_allclose(inc.grid_variance(), ref.predict(q)[1], atol=1e-8)
    np.testing.assert_allclose(inc.predict(q)[0], ref.predict(q)[0], atol=1e-8)


def test_gpis_recovers_sphere():
    p, nrm = sphere_points(300, 0.05, 4)
    model = GPIS(p, nrm, d_n=0.01).fit()
    mesh = model.surface(resolution=48)
    truth, _ = sphere_points(5000, 0.05, 5)
    # Stated bound 5 mm: with the constant mean -d_n the field also crosses 0 inside, behind the
    # inward anchors, so the mesh has an inner sheet too (the baseline's known weakness).
    assert chamfer(mesh.vertices, truth) < 5e-3


def test_ugpis_on_tactile_pokes_of_the_mug():
    gym = pytest.importorskip("gymnasium")
    import fistd  # noqa: F401  (registers the env)
    from fistd.policies import SpreadPokes
    from fistd.reconstruction import explore, true_surface_points

    env = gym.make("fistd/TactileExplore-v0", object_id="025_mug", max_touches=32)
    cloud, info = explore(env, SpreadPokes(32, seed=0), 32, seed=0)
    truth = true_surface_points(info, 20000)
    env.close()
    assert len(cloud["points"]) >= 16
    model = UGPIS(cloud["points"], cloud["free"]).fit()
    mesh = model.surface(resolution=64)
    cd = chamfer(mesh.vertices, truth)
    # Stated bound: the mug (~12 cm) from 32 pokes within 8 mm symmetric Chamfer distance.
    assert cd < 8e-3, cd


# --- degenerate input -----------------------------------------------------------------------------


def test_degenerate_inputs_give_errors_or_answers():
    # No points: the GP is the prior.
    gp = GaussianProcess(np.zeros((0, 3)), np.zeros(0), 0.5, 1.0, 0.01, 0.3)
    m, v = gp.predict(np.ones((2, 3)))
    np.testing.assert_allclose(m, 0.3)
    np.testing.assert_allclose(v, 1.0)
    with pytest.raises(ValueError):
        gp.train()
    with pytest.raises(ValueError, match="at least one contact"):
        UGPIS(np.zeros((0, 3))).fit()
    # One point, collinear points, duplicates: sensible answers.
    one = UGPIS(np.array([[0.0, 0.0, 0.0]])).fit()
    m_at, _ = one.predict(np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]))
    assert m_at[0] > one.iso_level > m_at[1]
    assert np.all(np.isfinite(one.surface(resolution=24).vertices))
    line = np.c_[np.linspace(0, 0.1, 20), np.zeros(20), np.zeros(20)]
    lm = UGPIS(line).fit()
    # A thin tube around the line: above the level on it, below it 1 cm away; the coarse mesh
    # may miss a tube thinner than its cells, but it is finite.
    assert np.all(lm.predict(line[2:-2])[0] > lm.iso_level - 0.1)
    assert np.all(lm.predict(line + [0, 0.01, 0])[0] < lm.iso_level)
    assert np.all(np.isfinite(lm.surface(resolution=24).vertices))
    dup = np.repeat(sphere_points(50, 0.05)[0], 3, axis=0)
    model = UGPIS(dup).fit()
    assert len(model.surface(resolution=24).faces) > 0
    gdup = GaussianProcess(dup, np.ones(len(dup)), 0.02, 1.0, 1.01e-4)
    assert np.all(np.isfinite(gdup.predict(dup[:5])[0]))
    # NaN, wrong shapes, bad hyper-parameters, bad indices: ValueError with a message.
    bad = np.array([[0.0, np.nan, 0.0]])
    with pytest.raises(ValueError, match="finite"):
        GaussianProcess(bad, [1.0])
    with pytest.raises(ValueError, match="finite"):
        UGPIS(bad).fit()
    with pytest.raises(ValueError, match="shape"):
        GaussianProcess(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="3 values"):
        GaussianProcess(np.zeros((3, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="lengthscale"):
        GaussianProcess(np.zeros((3, 3)), np.zeros(3), lengthscale=-1.0)
    with pytest.raises(ValueError, match="noise"):
        GaussianProcess(np.zeros((3, 3)), np.zeros(3), noise=0.0)
    with pytest.raises(ValueError, match="remove"):
        gdup.update([10_000])
    with pytest.raises(ValueError, match="u must be"):
        UGPIS(dup, u=2.0).fit()
    with pytest.raises(TypeError, match="unknown"):
        UGPIS(dup, colour="red")
    with pytest.raises(RuntimeError, match="fit"):
        UGPIS(dup).predict(dup)
    with pytest.raises(ValueError, match="normal"):
        GPIS(dup, np.zeros_like(dup)).fit()
    with pytest.raises(ValueError, match="resolution"):
        UGPIS(dup).fit().surface(resolution=1)
