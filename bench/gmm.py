"""Benchmark: one GMM refit (Alg. 1 line 10) vs scikit-learn, and full GMM-MPC latency.

Usage: python bench/gmm.py [--out bench/results/gmm_cpu.json] [--repeats 200] [--scenes 32]

* refit: our jitted ``em_refit`` vs ``sklearn.mixture.GaussianMixture`` (diagonal, 7 components,
  warm-started from the same weights/means/precisions, max_iter=1) on the same K = 100 elites,
  both the public ``fit`` (what a user calls) and its E+M step alone (``_e_step``/``_m_step``).
* planner: ``gmm_mpc`` / ``cem_mpc`` / ``random_search`` with the default MPCConfig on a cheap
  synthetic 6-D score, one call, and ``gmm_mpc`` vmapped over scenes (decisions/s).
Compile time is reported apart; timings are median/min/max over repeats after warm-up.
"""

from __future__ import annotations

import os
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import sklearn
from sklearn.mixture import GaussianMixture

sys.path.insert(0, os.path.dirname(__file__))
from common import block, parser, timeit, write  # noqa: E402

from lgas_jax._src.planning import gmm  # noqa: E402


def timed(fn, repeats: int) -> dict:
    """First call (compile + run) apart, then median/min/max of ``repeats`` blocked calls."""
    return timeit(lambda: block(fn()), repeats=repeats)


def bench_refit(repeats: int, k=100, n=7, d=6, seed=0):
    rng = np.random.default_rng(seed)
    true = rng.uniform(0, 1, (n, d))
    x = (true[rng.integers(0, n, k)] + 0.04 * rng.normal(size=(k, d))).astype(np.float32)
    means = (true + 0.02 * rng.normal(size=(n, d))).astype(np.float32)
    sig = np.full((n, d), 0.08, np.float32)
    w = np.full(n, 1 / n, np.float32)  # ours; sklearn gets float64 1/n (it checks the sum)
    floor = np.full(d, 1e-6, np.float32)
    args = [jnp.asarray(a) for a in (x, np.ones(k, np.float32), means, sig, w, floor)]
    refit = jax.jit(gmm.em_refit)
    ours = timed(lambda: refit(*args), repeats)

    def make():
        return GaussianMixture(n, covariance_type="diag", max_iter=1,
                               weights_init=np.full(n, 1 / n), means_init=means.astype(float),
                               precisions_init=1 / sig.astype(float) ** 2, reg_covar=1e-12,
                               init_params="random_from_data", random_state=0)

    def sk_fit():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ConvergenceWarning: one step is the point
            return make().fit(x)

    x64 = x.astype(np.float64)
    core = sk_fit()  # a fitted object carries the private E/M-step state; restore it per call

    def sk_step():
        core.weights_, core.means_ = np.full(n, 1 / n), means.astype(float)
        core.covariances_ = sig.astype(float) ** 2
        core.precisions_cholesky_ = 1 / sig.astype(float)
        _, log_resp = core._e_step(x64)
        core._m_step(x64, log_resp)
        return core.means_

    sk_public = timed(sk_fit, max(repeats // 4, 5))
    sk_core = timed(sk_step, repeats)
    m, s, _ = refit(*args)
    ref = sk_fit()
    return {"sizes": {"elites": k, "components": n, "dims": d}, "ours_jit": ours,
            "sklearn_fit_max_iter1": sk_public, "sklearn_e_m_step_only": sk_core,
            "max_abs_diff_means": float(np.abs(np.asarray(m) - ref.means_).max()),
            "max_abs_diff_sigmas": float(np.abs(np.asarray(s) - np.sqrt(ref.covariances_)).max())}


def peaks(x):
    """Cheap multimodal 6-D score (four Gaussian peaks), ~20 flops per sample."""
    c = jnp.asarray([[0.2, 0.8, 0.2, 0.8, 0.2, 0.8], [0.5] * 6, [0.8, 0.2, 0.8, 0.2, 0.8, 0.2],
                     [0.8, 0.8, 0.2, 0.2, 0.8, 0.8]], jnp.float32)
    h = jnp.asarray([1.0, 0.8, 0.8, 0.8], jnp.float32)
    d2 = jnp.sum((x[:, None, :] - c[None]) ** 2, -1)
    return jnp.max(h * jnp.exp(-d2 / 0.08), -1)


def bench_planner(repeats: int, scenes: int):
    cfg = gmm.MPCConfig()
    lo, hi = jnp.zeros(6), jnp.ones(6)
    key = jax.random.key(0)
    out = {"config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
           "budget_scores": cfg.budget}
    for name, opt in gmm.REGISTRY.items():
        out[name] = timed(lambda opt=opt: opt(key, peaks, lo, hi, cfg), repeats)
    keys = jax.random.split(key, scenes)
    batched = jax.jit(jax.vmap(lambda k: gmm.gmm_mpc(k, peaks, lo, hi, cfg)))
    r = timed(lambda: batched(keys), max(repeats // 4, 3))
    r["scenes"] = scenes
    r["decisions_per_s"] = scenes / r["median_s"]
    out["gmm_vmapped"] = r
    return out


def main():
    ap = parser("gmm")
    ap.set_defaults(repeats=200)
    ap.add_argument("--scenes", type=int, default=32, help="batch of the vmapped planner")
    a = ap.parse_args()
    res = {"name": "gmm", "numpy": np.__version__, "sklearn": sklearn.__version__,
           "units": "seconds", "refit": bench_refit(a.repeats),
           "planner": bench_planner(max(a.repeats // 10, 5), a.scenes)}
    write(a.out, res)


if __name__ == "__main__":
    main()
