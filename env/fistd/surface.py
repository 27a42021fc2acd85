"""Implicit surfaces from touch: an exact GP, uGPIS (the paper's Section III-B) and GPIS.

All three run in the Rust core (faer Cholesky, rayon) and release the GIL while they work.
Inputs are ``(N, 3)`` arrays of points in metres (any float dtype; converted to float64).

* :class:`GaussianProcess` -- exact GP regression with GPyTorch's model: ``ScaleKernel(RBFKernel())``
  (``k(x, x') = outputscale * exp(-|x - x'|^2 / (2 lengthscale^2))``), ``GaussianLikelihood``
  (noise variance > 1e-4) and ``ConstantMean``. ``predict`` returns the *latent* variance (no
  noise), like ``model(x).variance`` in GPyTorch and sklearn with the noise as ``alpha``.
  ``train`` runs Adam on GPyTorch's loss ``-LML / n`` over the softplus-raw parameters, so it
  follows ``torch.optim.Adam`` on a GPyTorch ``ExactGP`` step for step.
* :class:`UGPIS` -- unilateral GPIS: occupancy targets 1 at contacts (O), 0 at free-space points (V)
  and ``u`` on a grid U (spacing 1/10 of each axis of the contacts' box) minus the grid points
  within ``d`` of O and V; the surface is the ``c``-isosurface of Eq. 5 (``alpha = 0.05``) with
  normals ``-grad f``.
* :class:`GPIS` -- the baseline: signed-distance targets 0 at contacts and ``+-d_n`` at anchors
  shifted along the normals (positive inside), same kernel and extraction.

Example::

    import numpy as np, fistd
    rng = np.random.default_rng(0)
    p = rng.normal(size=(300, 3)); p = 0.05 * p / np.linalg.norm(p, axis=1, keepdims=True)
    model = fistd.UGPIS(p).fit()
    mesh = model.surface(resolution=64)
    mesh.save("sphere.ply")
    points, normals = model.sample_surface(16384)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fistd import _core

__all__ = ["GPIS", "UGPIS", "GaussianProcess", "SurfaceMesh", "marching_cubes"]

SurfaceMesh = _core.SurfaceMesh
"""A reconstructed mesh: ``vertices`` (V, 3), ``faces`` (F, 3), ``normals`` (V, 3), ``level``,
``area``, ``volume`` and ``save(path)`` for ``.ply``, ``.obj`` or ``.stl``."""

_LN2 = math.log(2.0)


def _points(name: str, a: Any, allow_none: bool = False) -> np.ndarray | None:
    if a is None:
        if allow_none:
            return None
        raise ValueError(f"{name} is required: an (N, 3) array of points")
    arr = np.asarray(a, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 3))
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    return np.ascontiguousarray(arr)


def _values(name: str, a: Any, n: int) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(-1))
    if arr.shape[0] != n:
        raise ValueError(f"{name} must have {n} values (one per point), got {arr.shape[0]}")
    return arr


class GaussianProcess:
    """Exact GP regression in 3-D (see the module docs for the model).

    Args:
        x: ``(N, 3)`` training inputs.
        y: ``(N,)`` targets.
        lengthscale, outputscale, noise, mean: hyper-parameters; the defaults are GPyTorch's
            initial values (every raw parameter 0: ``ln 2``, ``ln 2``, ``1e-4 + ln 2``, ``0``).
    """

    def __init__(
        self,
        x: Any,
        y: Any,
        lengthscale: float = _LN2,
        outputscale: float = _LN2,
        noise: float = 1e-4 + _LN2,
        mean: float = 0.0,
    ) -> None:
        xs = _points("x", x)
        self._gp = _core.GaussianProcess(
            xs, _values("y", y, len(xs)), float(lengthscale), float(outputscale), float(noise), float(mean)
        )
        self._grid: tuple[np.ndarray, str] | None = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickles the data, the hyper-parameters and the variance grid; unpickling refits (the
        fit is deterministic, so the copy predicts what this one does, to rounding)."""
        return {"x": self.x, "y": self.y, "hyper": list(self._gp.hyper()), "grid": self._grid}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["x"], state["y"], *state["hyper"])
        if state["grid"] is not None:
            self.set_variance_grid(*state["grid"])

    def predict(self, xq: Any) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and latent variance (Eqs. 3-4) at ``(M, 3)`` query points."""
        return self._gp.predict(_points("xq", xq))

    def gradient(self, xq: Any) -> np.ndarray:
        """Gradient of the posterior mean, ``(M, 3)``."""
        return self._gp.gradient(_points("xq", xq))

    def log_marginal_likelihood(self) -> float:
        """``log N(y; mean, K + noise I)`` (not divided by n)."""
        return self._gp.log_marginal_likelihood()

    def lml_and_grad(self) -> tuple[float, np.ndarray]:
        """LML and its gradient w.r.t. ``[raw_lengthscale, raw_outputscale, raw_noise, mean]``."""
        return self._gp.lml_and_grad()

    def train(self, epochs: int = 200, lr: float = 0.1, train_mean: bool = True) -> np.ndarray:
        """Adam on ``-LML / n`` (GPyTorch's ``ExactMarginalLogLikelihood``), from the current
        hyper-parameters; returns the loss before every step and refits with the result."""
        return self._gp.train(int(epochs), float(lr), bool(train_mean))

    def update(self, remove: Any = (), x: Any = None, y: Any = None) -> None:
        """Removes the training points with indices ``remove`` and appends ``(x, y)``, updating the
        factor incrementally (exactly equal to a refit)."""
        xs = _points("x", x, allow_none=True)
        xs = np.zeros((0, 3)) if xs is None else xs
        ys = np.zeros(0) if y is None else _values("y", y, len(xs))
        idx = [int(i) for i in np.asarray(remove, dtype=np.int64).reshape(-1)]
        if any(i < 0 for i in idx):
            raise ValueError("indices to remove must be >= 0")
        self._gp.update(idx, xs, ys)

    def set_variance_grid(self, q: Any, dtype: str = "float64") -> None:
        """Attaches query points whose variance is maintained through :meth:`update`.

        ``dtype="float32"`` stores the cache in single precision and runs a touch's product with
        it in single precision: about twice as fast per update, variances within about 1e-6 of
        the prior variance for well-conditioned kernels (the env's choice: it observes float32).
        """
        points = _points("q", q)
        self._gp.set_variance_grid(points, dtype)
        self._grid = (points, dtype)

    def grid_variance(self) -> np.ndarray | None:
        """Latent variance at the attached grid points (None without a grid)."""
        return self._gp.grid_variance()

    def _set(self, **kw: float) -> None:
        h = dict(zip(("lengthscale", "outputscale", "noise", "mean"), self._gp.hyper(), strict=True))
        h.update({k: float(v) for k, v in kw.items()})
        self._gp.set_hyper(h["lengthscale"], h["outputscale"], h["noise"], h["mean"])

    @property
    def lengthscale(self) -> float:
        return self._gp.hyper()[0]

    @lengthscale.setter
    def lengthscale(self, v: float) -> None:
        self._set(lengthscale=v)

    @property
    def outputscale(self) -> float:
        return self._gp.hyper()[1]

    @outputscale.setter
    def outputscale(self, v: float) -> None:
        self._set(outputscale=v)

    @property
    def noise(self) -> float:
        return self._gp.hyper()[2]

    @noise.setter
    def noise(self, v: float) -> None:
        self._set(noise=v)

    @property
    def mean(self) -> float:
        return self._gp.hyper()[3]

    @mean.setter
    def mean(self, v: float) -> None:
        self._set(mean=v)

    @property
    def jitter(self) -> float:
        """Diagonal jitter the Cholesky needed on top of the noise (0 if none)."""
        return self._gp.jitter()

    @property
    def x(self) -> np.ndarray:
        return self._gp.inputs()

    @property
    def y(self) -> np.ndarray:
        return self._gp.targets()

    def __len__(self) -> int:
        return len(self._gp)

    def __repr__(self) -> str:
        return repr(self._gp)


class UGPIS:
    """uGPIS (Section III-B): occupancy GP over contacts, free-space points and a prior grid.

    Args:
        points: ``(N, 3)`` contact points (set O, target 1).
        free: ``(M, 3)`` free-space points the probe passed through (set V, target 0), or None.
        u: target of the uncertainty grid U. Default 0.5.
        d: grid points closer than ``d`` to O or V are dropped; None = one grid spacing.
        lengthscale: RBF lengthscale (initial value if trained); None = one grid spacing.
        outputscale, noise, mean: kernel scale, noise variance, constant mean (0.25, 0.01, 0.5).
        alpha: the ``alpha`` of Eq. 5 (0.05).
        grid_divisions: grid cells per axis of the box, ``d_U = extent / divisions`` (10).
        padding: the extraction box is the contacts' box padded by this fraction (0.2).
        bounds: ``((x0, y0, z0), (x1, y1, z1))`` box of the grid; None = the contacts' box.
        min_extent: minimum box extent (m) so flat or collinear data get a 3-D grid (1e-3).
        epochs, lr: Adam epochs and learning rate when ``fit(train=True)`` (200, 0.1).
        resolution: default marching-cubes samples along the box's longest axis (64).
        seed: seed of the surface sampling.
    """

    def __init__(self, points: Any, free: Any = None, **params: Any) -> None:
        defaults = {
            "u": 0.5,
            "d": None,
            "lengthscale": None,
            "outputscale": 0.25,
            "noise": 0.01,
            "mean": 0.5,
            "alpha": 0.05,
            "grid_divisions": 10,
            "padding": 0.2,
            "bounds": None,
            "min_extent": 1e-3,
            "epochs": 200,
            "lr": 0.1,
            "resolution": 64,
            "seed": 0,
        }
        unknown = set(params) - set(defaults)
        if unknown:
            raise TypeError(f"unknown uGPIS parameter(s) {sorted(unknown)}; valid: {sorted(defaults)}")
        self.params = {**defaults, **params}
        self._points = _points("points", points)
        f = _points("free", free, allow_none=True)
        self._free = np.zeros((0, 3)) if f is None else f
        self._core: Any = None

    def fit(self, train: bool = False) -> UGPIS:
        """Builds the training set and fits the GP; with ``train=True`` also runs Adam
        (``epochs`` at ``lr``, Section IV-E). Returns ``self``."""
        p = self.params
        bounds = p["bounds"]
        if bounds is not None:
            b = np.asarray(bounds, dtype=np.float64)
            if b.shape != (2, 3):
                raise ValueError(f"bounds must be ((x0, y0, z0), (x1, y1, z1)), got shape {b.shape}")
            bounds = (tuple(b[0]), tuple(b[1]))
        self._core = _core.UgpisCore(
            self._points,
            self._free,
            float(p["u"]),
            None if p["d"] is None else float(p["d"]),
            None if p["lengthscale"] is None else float(p["lengthscale"]),
            float(p["outputscale"]),
            float(p["noise"]),
            float(p["mean"]),
            float(p["alpha"]),
            int(p["grid_divisions"]),
            float(p["padding"]),
            bounds,
            float(p["min_extent"]),
            int(p["epochs"]) if train else 0,
            float(p["lr"]),
        )
        return self

    def _fitted(self) -> Any:
        if self._core is None:
            raise RuntimeError("call fit() before using the model")
        return self._core

    def predict(self, xq: Any) -> tuple[np.ndarray, np.ndarray]:
        """Occupancy posterior mean and latent variance at ``(M, 3)`` points."""
        return self._fitted().predict(_points("xq", xq))

    def normals(self, xq: Any) -> np.ndarray:
        """Unit surface normals ``-grad f / |grad f|`` at ``(M, 3)`` points."""
        return self._fitted().normals(_points("xq", xq))

    def surface(self, resolution: int | None = None) -> SurfaceMesh:
        """The ``c``-isosurface (Eq. 5) by marching tetrahedra, ``resolution`` samples along the
        longest axis of the padded contacts' box."""
        res = self.params["resolution"] if resolution is None else resolution
        return self._fitted().reconstruct(int(res), 0, int(self.params["seed"]))

    def sample_surface(
        self, n: int = 16384, resolution: int | None = None, sheet: str = "both"
    ) -> tuple[np.ndarray, np.ndarray]:
        """``n`` area-uniform points on the surface (projected onto the level set) and their
        normals, the upsampled cloud for grasp detection.

        ``sheet="both"`` samples the whole ``c``-isosurface (Section III-B). It is a thin shell
        around the contacts whose inner sheet's normals point into the object (a bubble around
        each contact when they are sparse); ``sheet="void"`` samples only the faces that face
        observed free space (:meth:`faces_void`), the cloud the env's grasp path plans on
        (docs/DEVIATIONS.md)."""
        if int(n) < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        res = self.params["resolution"] if resolution is None else resolution
        return self._fitted().sample_surface(int(n), int(res), int(self.params["seed"]), str(sheet))

    def faces_void(self, points: Any, normals: Any) -> np.ndarray:
        """Whether each point with its unit outward normal faces observed void: one lengthscale
        out along the normal, the occupancy is below ``u / 2`` (nearer the void's 0 than the
        unexplored prior ``u``). ``sample_surface(sheet="void")`` keeps the faces whose vertices
        mostly pass."""
        p = _points("points", points)
        nn = _points("normals", normals)
        if len(p) != len(nn):
            raise ValueError(f"{len(p)} points but {len(nn)} normals")
        return np.asarray(self._fitted().faces_void(p, nn), dtype=bool)

    def add_observations(self, points: Any = None, free: Any = None) -> None:
        """Adds contacts and free-space points; after ``fit`` the GP is updated incrementally
        (no refit or retraining, the grid box stays the one chosen at fit time)."""
        pp = _points("points", points, allow_none=True)
        ff = _points("free", free, allow_none=True)
        pp = np.zeros((0, 3)) if pp is None else pp
        ff = np.zeros((0, 3)) if ff is None else ff
        if self._core is not None:
            self._core.add_observations(pp, ff)
        self._points = np.concatenate([self._points, pp])
        self._free = np.concatenate([self._free, ff])

    def set_variance_grid(self, q: Any, dtype: str = "float64") -> None:
        """Attaches query points whose variance follows :meth:`add_observations` in
        ``O(n k m)`` per call (``dtype``: as :meth:`GaussianProcess.set_variance_grid`)."""
        self._fitted().set_variance_grid(_points("q", q), dtype)

    def grid_variance(self) -> np.ndarray | None:
        return self._fitted().grid_variance()

    @property
    def iso_level(self) -> float:
        """``c`` of Eq. 5."""
        return self._fitted().iso_level()

    @property
    def hyper(self) -> dict[str, float]:
        """Hyper-parameters in use (after training, the trained ones)."""
        return dict(zip(("lengthscale", "outputscale", "noise", "mean"), self._fitted().hyper(), strict=True))

    @property
    def bounds(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return self._fitted().bounds()

    @property
    def removal_distance(self) -> float:
        """The ``d`` in use."""
        return self._fitted().removal_distance()

    def training_set(self) -> tuple[np.ndarray, np.ndarray]:
        """The GP's ``(inputs, targets)``: O, V and the remaining grid points."""
        return self._fitted().training_set()


class GPIS:
    """The GPIS baseline ([19], [29], [35]): GP regression of a signed distance (positive inside).

    Args:
        points: ``(N, 3)`` contacts (target 0).
        normals: ``(N, 3)`` outward contact normals.
        d_n: anchor offset along the normals (m); inward anchors get ``+d_n``, outward ``-d_n``.
        outward_anchors: also place outward anchors (True).
        lengthscale: None = a tenth of the contacts' mean box extent (uGPIS's grid spacing).
        outputscale, noise, mean: 1e-4, 1.01e-4, None (= ``-d_n``: far space is outside).
        padding, min_extent, epochs, lr, resolution, seed: as :class:`UGPIS`.
    """

    def __init__(self, points: Any, normals: Any, d_n: float = 0.01, **params: Any) -> None:
        defaults = {
            "outward_anchors": True,
            "lengthscale": None,
            "outputscale": 1e-4,
            "noise": 1.01e-4,
            "mean": None,
            "padding": 0.2,
            "min_extent": 1e-3,
            "epochs": 200,
            "lr": 0.1,
            "resolution": 64,
            "seed": 0,
        }
        unknown = set(params) - set(defaults)
        if unknown:
            raise TypeError(f"unknown GPIS parameter(s) {sorted(unknown)}; valid: {sorted(defaults)}")
        self.params = {**defaults, **params, "d_n": float(d_n)}
        self._points = _points("points", points)
        self._normals = _points("normals", normals)
        self._core: Any = None

    def fit(self, train: bool = False) -> GPIS:
        p = self.params
        self._core = _core.GpisCore(
            self._points,
            self._normals,
            p["d_n"],
            bool(p["outward_anchors"]),
            None if p["lengthscale"] is None else float(p["lengthscale"]),
            float(p["outputscale"]),
            float(p["noise"]),
            None if p["mean"] is None else float(p["mean"]),
            float(p["padding"]),
            float(p["min_extent"]),
            int(p["epochs"]) if train else 0,
            float(p["lr"]),
        )
        return self

    def _fitted(self) -> Any:
        if self._core is None:
            raise RuntimeError("call fit() before using the model")
        return self._core

    def predict(self, xq: Any) -> tuple[np.ndarray, np.ndarray]:
        """Signed-distance posterior mean (positive inside) and latent variance."""
        return self._fitted().predict(_points("xq", xq))

    def surface(self, resolution: int | None = None) -> SurfaceMesh:
        """The 0-isosurface over the contacts' padded box."""
        res = self.params["resolution"] if resolution is None else resolution
        return self._fitted().reconstruct(int(res), 0, int(self.params["seed"]))

    def sample_surface(self, n: int = 16384, resolution: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        if int(n) < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        res = self.params["resolution"] if resolution is None else resolution
        return self._fitted().sample_surface(int(n), int(res), int(self.params["seed"]))

    def add_observations(self, points: Any, normals: Any) -> None:
        """Adds contacts with normals; a fitted model is refitted with the same settings (GPIS
        anchors depend on every normal, so there is no incremental path)."""
        pp, nn = _points("points", points), _points("normals", normals)
        if len(pp) != len(nn):
            raise ValueError(f"need one normal per point, got {len(pp)} points and {len(nn)} normals")
        self._points = np.concatenate([self._points, pp])
        self._normals = np.concatenate([self._normals, nn])
        if self._core is not None:
            self.fit(train=False)

    @property
    def hyper(self) -> dict[str, float]:
        return dict(zip(("lengthscale", "outputscale", "noise", "mean"), self._fitted().hyper(), strict=True))


def marching_cubes(
    volume: Any,
    level: float,
    spacing: Any = (1.0, 1.0, 1.0),
    origin: Any = (0.0, 0.0, 0.0),
) -> SurfaceMesh:
    """The ``level`` set of a 3-D array by marching tetrahedra (watertight for a closed level set
    inside the volume). ``volume[i, j, k]`` sits at ``origin + (i, j, k) * spacing``, the same
    vertex coordinates as ``skimage.measure.marching_cubes(volume, level, spacing=spacing)`` plus
    ``origin``. Faces are counter-clockwise seen from the side of lower values."""
    v = np.asarray(volume, dtype=np.float64)
    if v.ndim != 3:
        raise ValueError(f"volume must be a 3-D array, got shape {v.shape}")
    sp = tuple(float(s) for s in np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,)))
    org = tuple(float(s) for s in np.broadcast_to(np.asarray(origin, dtype=np.float64), (3,)))
    return _core.marching_cubes(v, float(level), sp, org)
