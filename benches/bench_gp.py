"""GP fit + predict against scikit-learn, and 200 Adam epochs against GPyTorch, side by side.

Run (numpy's BLAS untouched by the machine's OpenBLAS overrides):
    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benches/bench_gp.py
"""

import argparse
import time

import numpy as np
from fistd.surface import GaussianProcess


def blas_info() -> str:
    try:
        from threadpoolctl import threadpool_info

        return "; ".join(
            f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')} "
            f"threads={i.get('num_threads')}"
            for i in threadpool_info()
            if i.get("user_api") == "blas"
        )
    except ImportError:
        return "threadpoolctl not installed"


def problem(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.1, 0.1, size=(n, 3))
    y = (np.linalg.norm(x, axis=1) < 0.07).astype(float) + 0.05 * rng.normal(size=n)
    return x, y


def best(f, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return min(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", nargs="+", type=int, default=[500, 1000, 2000, 4000])
    ap.add_argument("--train-n", type=int, default=500)
    ap.add_argument("--queries", type=int, default=4096)
    args = ap.parse_args()
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    print(f"numpy BLAS: {blas_info()}")
    ls, os_, noise, mean = 0.02, 0.25, 0.01, 0.5
    print(f"\nfit + predict (mean and variance at {args.queries} queries), best of 3")
    print("| n | fistd (ms) | scikit-learn (ms) | speed-up |")
    print("|---|---|---|---|")
    for n in args.sizes:
        x, y = problem(n)
        xq, _ = problem(args.queries, 1)

        def ours(x=x, y=y, xq=xq):
            gp = GaussianProcess(x, y, lengthscale=ls, outputscale=os_, noise=noise, mean=mean)
            return gp.predict(xq)

        def sk(x=x, y=y, xq=xq):
            k = ConstantKernel(os_, "fixed") * RBF(ls, "fixed")
            r = GaussianProcessRegressor(k, alpha=noise, optimizer=None).fit(x, y - mean)
            return r.predict(xq, return_std=True)

        m1, v1 = ours()
        m2, s2 = sk()
        assert np.allclose(m1, m2 + mean, atol=1e-6) and np.allclose(v1, s2**2, atol=1e-6)
        t1, t2 = best(ours, 3), best(sk, 3)
        print(f"| {n} | {1e3 * t1:.1f} | {1e3 * t2:.1f} | {t2 / t1:.1f}x |")

    print(f"\n200 Adam epochs (lr 0.1) from GPyTorch's initial values, n = {args.train_n}")
    x, y = problem(args.train_n, 2)
    t = time.perf_counter()
    gp = GaussianProcess(x, y)
    gp.train(epochs=200, lr=0.1)
    t_ours = time.perf_counter() - t
    lml_ours = gp.log_marginal_likelihood()
    try:
        import gpytorch
        import torch
    except ImportError:
        print(f"fistd {t_ours:.2f} s, LML {lml_ours:.3f}; GPyTorch not installed")
        return

    class Model(gpytorch.models.ExactGP):
        def __init__(self, tx, ty, lik):
            super().__init__(tx, ty, lik)
            self.mean_module = gpytorch.means.ConstantMean()
            self.covar_module = gpytorch.kernels.ScaleKernel(gpytorch.kernels.RBFKernel())

        def forward(self, q):
            return gpytorch.distributions.MultivariateNormal(self.mean_module(q), self.covar_module(q))

    tx, ty = torch.tensor(x), torch.tensor(y)
    lik = gpytorch.likelihoods.GaussianLikelihood().double()
    model = Model(tx, ty, lik).double()
    model.train()
    lik.train()
    opt = torch.optim.Adam(model.parameters(), lr=0.1)
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(lik, model)
    t = time.perf_counter()
    with gpytorch.settings.max_cholesky_size(100_000):
        for _ in range(200):
            opt.zero_grad()
            loss = -mll(model(tx), ty)
            loss.backward()
            opt.step()
    t_ref = time.perf_counter() - t
    ref = GaussianProcess(
        x,
        y,
        lengthscale=model.covar_module.base_kernel.lengthscale.item(),
        outputscale=model.covar_module.outputscale.item(),
        noise=lik.noise.item(),
        mean=model.mean_module.constant.item(),
    )
    lml_ref = ref.log_marginal_likelihood()
    print("| | time (s) | final LML |")
    print("|---|---|---|")
    print(f"| fistd | {t_ours:.2f} | {lml_ours:.3f} |")
    print(
        f"| GPyTorch {gpytorch.__version__} (float64, Cholesky, torch threads={torch.get_num_threads()}) "
        f"| {t_ref:.2f} | {lml_ref:.3f} |"
    )
    print(
        f"speed-up {t_ref / t_ours:.1f}x; LML difference {100 * abs(lml_ours - lml_ref) / abs(lml_ref):.3f} %"
    )


if __name__ == "__main__":
    main()
