"""GMM-MPC viewpoint search (paper §III-D, Alg. 1) and the optimizers it is compared with.

A generic maximiser of a batched ``score_fn: (B, D) -> (B,)`` over a box ``[lower, upper]``.
ROI-ScoreNet is one score function (viewpoints, D = 6), a synthetic function another (tests).

Choices the paper leaves open (documented here once):

* Fit (Alg. 1 line 10) is ONE EM step of a diagonal Gaussian mixture on the K elites, warm-started
  from the current mixture: responsibilities from the current weights/means/sigmas (E-step), then
  weights, means and variances from them (M-step) — the same update as scikit-learn's
  ``GaussianMixture(covariance_type="diag", max_iter=1)`` warm-started with our parameters. Soft
  assignment lets an elite between two components pull both, and reduces to hard assignment when
  components are far apart (the usual case in 6-D). Sigmas are floored at ``min_sigma`` x box width;
  a component whose elites sum to less than 1e-3 keeps its mean and sigma (its weight falls to ~0).
* Returned ``elites`` are the K best samples seen over the whole run (uniform stage included),
  best first; ``best = elites[0]`` is therefore the running best across iterations.
* Scores that are not finite (NaN, +-inf) count as -inf. A sample is *valid* when its score is
  finite and ``feasible_fn`` (if given) says True. Ranking is lexicographic: every valid sample
  beats every invalid one, then higher raw score wins, then the earlier sample (stable). The
  reported score of an invalid sample is -inf, so ``not isfinite(scores[0])`` flags "nothing
  feasible was found"; ``best`` is then the infeasible sample with the highest finite score.
  The Fit uses only valid elites when there is at least one, else all K (to keep moving).
* Samples are clipped to the box.
* The S uniform samples are scored in chunks of B inside the same loop as the M rounds, so
  ``score_fn`` and ``feasible_fn`` are traced once and the compiled program holds one copy of
  each (for the planner, the arm's IK and the nets' head are most of its compile time). The
  ranking is stable and each merge puts the archive first, so the elites and centroids are
  those of ranking all S at once, as ``init`` does.

Shapes: D search dimensions, N components, K elites, B samples per iteration, S uniform samples.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lgas_jax._src.runtime.checks import check_int, check_number

_ALIVE = 1e-3  # summed responsibility below which a component "got no elites"


@struct.dataclass
class MPCConfig:
    """Static sizes of GMM-MPC (Alg. 1). Defaults: the paper's N = 7, predecessor-like budget.

    num_uniform: S uniform samples of the first stage; num_components: N mixture components;
    iterations: M refinement rounds; num_samples: B samples per round; num_elites: K elites;
    init_sigma: sigma_0 as a fraction of the box width (per dimension);
    min_sigma: sigma floor as a fraction of the box width (no collapse, no NaN).
    """

    num_uniform: int = struct.field(pytree_node=False, default=1000)
    num_components: int = struct.field(pytree_node=False, default=7)
    iterations: int = struct.field(pytree_node=False, default=5)
    num_samples: int = struct.field(pytree_node=False, default=500)
    num_elites: int = struct.field(pytree_node=False, default=100)
    init_sigma: float = struct.field(pytree_node=False, default=0.1)
    min_sigma: float = struct.field(pytree_node=False, default=0.01)

    def __post_init__(self):
        for name, lo in (("num_uniform", 1), ("num_components", 1), ("iterations", 0),
                         ("num_samples", 1), ("num_elites", 1)):
            check_int("MPCConfig", name, getattr(self, name), lo, 10**7)
        if self.num_components > self.num_uniform:
            raise ValueError(f"MPCConfig.num_components ({self.num_components}) must not exceed "
                             f"num_uniform ({self.num_uniform}): centroids are uniform samples")
        if self.num_elites > min(self.num_samples, self.num_uniform):
            raise ValueError(f"MPCConfig.num_elites ({self.num_elites}) must not exceed "
                             f"num_samples ({self.num_samples}) or num_uniform "
                             f"({self.num_uniform})")
        for name in ("init_sigma", "min_sigma"):
            check_number("MPCConfig", name, getattr(self, name), 0, 10, lo_open=True,
                         unit="(a fraction of the box width)")
        if self.min_sigma > self.init_sigma:
            raise ValueError(f"MPCConfig.min_sigma ({self.min_sigma}) must not exceed init_sigma "
                             f"({self.init_sigma})")

    @property
    def budget(self) -> int:
        """Score evaluations of one run: S + M * B."""
        return self.num_uniform + self.iterations * self.num_samples


@struct.dataclass
class GMMState:
    """Search state. lower, upper: (D,) box; means, sigmas: (N, D); weights: (N,) sum 1;
    elite_x: (K, D) K best samples seen, best first; elite_raw: (K,) their scores (non-finite
    -> -inf); elite_ok: (K,) bool valid (finite and feasible); cfg: static sizes."""

    lower: jax.Array
    upper: jax.Array
    means: jax.Array
    sigmas: jax.Array
    weights: jax.Array
    elite_x: jax.Array
    elite_raw: jax.Array
    elite_ok: jax.Array
    cfg: MPCConfig = struct.field(pytree_node=False, default_factory=MPCConfig)

    @property
    def sigma_floor(self):
        """(D,) absolute sigma floor; the 1e-6 keeps zero-width dimensions finite."""
        return self.cfg.min_sigma * (self.upper - self.lower) + 1e-6


# ----------------------------------------------------------------------------- pieces


def _sanitize(scores, feasible):
    """(B,) scores, (B,) bool|None -> raw (non-finite -> -inf), ok (valid)."""
    scores = jnp.asarray(scores, jnp.float32)
    finite = jnp.isfinite(scores)
    ok = finite if feasible is None else finite & jnp.asarray(feasible, bool)
    return jnp.where(finite, scores, -jnp.inf), ok


def _rank(raw, ok):
    """Indices (B,) that order samples best first: valid before invalid, then by raw score desc,
    ties by position (stable sort, so the same inputs give the same order). A raw NaN marks an
    empty archive slot (``_sanitize`` never lets one through): it ranks after every sample."""
    idx = jnp.arange(raw.shape[0], dtype=jnp.int32)
    group = jnp.where(ok, 0, jnp.where(jnp.isnan(raw), 2, 1)).astype(jnp.int32)
    _, _, order = jax.lax.sort((group, -raw, idx), num_keys=2, is_stable=True)
    return order


def _top(x, raw, ok, k):
    order = _rank(raw, ok)[:k]
    return x[order], raw[order], ok[order]


def _merge_elites(state: GMMState, x, raw, ok) -> GMMState:
    """Keep the K best of (archive, new batch): the running best across iterations."""
    ex, er, eo = _top(jnp.concatenate([state.elite_x, x]), jnp.concatenate([state.elite_raw, raw]),
                      jnp.concatenate([state.elite_ok, ok]), state.cfg.num_elites)
    return state.replace(elite_x=ex, elite_raw=er, elite_ok=eo)


def uniform_samples(key, lower, upper, n: int):
    """(n, D) samples uniform in the box (Alg. 1 line 2)."""
    u = jax.random.uniform(key, (n, lower.shape[0]), jnp.float32)
    return lower + u * (upper - lower)


def uniform_chunks(key, lower, upper, n: int, b: int):
    """The n samples of ``uniform_samples`` in ceil(n / b) chunks of b, the last one padded:
    -> (x (C, b, D), real (C, b) bool, False on the padding)."""
    c = -(-n // b)
    x = uniform_samples(key, lower, upper, n)
    x = jnp.concatenate([x, jnp.broadcast_to(lower, (c * b - n, lower.shape[0]))])
    return x.reshape(c, b, -1), (jnp.arange(c * b) < n).reshape(c, b)


def em_refit(x, w, means, sigmas, weights, floor):
    """Fit of Alg. 1 line 10: one EM step of a diagonal GMM on weighted elites.

    x: (K, D) elites; w: (K,) elite weights >= 0 (0 = ignore); means, sigmas: (N, D);
    weights: (N,) current mixture weights; floor: (D,) sigma floor.
    Returns new (means (N, D), sigmas (N, D), weights (N,)). Components whose summed
    responsibility is below 1e-3 keep their mean and sigma; nothing here can produce NaN for
    finite x and sigmas >= floor > 0.
    """
    d = x.shape[-1]
    z = (x[:, None, :] - means[None]) / sigmas[None]                       # (K, N, D)
    log_pdf = (-0.5 * jnp.sum(z * z, -1) - jnp.sum(jnp.log(sigmas), -1)[None]
               - 0.5 * d * math.log(2 * math.pi))                          # (K, N)
    log_w = jnp.where(weights > 0, jnp.log(jnp.maximum(weights, 1e-30)), -jnp.inf)
    logp = log_pdf + log_w[None]
    resp = jnp.exp(logp - jax.nn.logsumexp(logp, axis=1, keepdims=True)) * w[:, None]
    nk = resp.sum(0)                                                       # (N,)
    alive = nk > _ALIVE
    inv = 1.0 / jnp.maximum(nk, _ALIVE)
    mu = (resp.T @ x) * inv[:, None]
    var = jnp.einsum("kn,knd->nd", resp, (x[:, None, :] - mu[None]) ** 2) * inv[:, None]
    sig = jnp.maximum(jnp.sqrt(jnp.maximum(var, 0.0)), floor)
    new_means = jnp.where(alive[:, None], mu, means)
    new_sigmas = jnp.where(alive[:, None], sig, sigmas)
    total = nk.sum()  # all elites weighted 0: nothing to learn, keep the weights
    new_weights = jnp.where(total > _ALIVE, nk / jnp.maximum(total, 1e-30), weights)
    return new_means, new_sigmas, new_weights


# ----------------------------------------------------------------------------- init / ask / tell


def _score(score_fn, feasible_fn, x):
    """Call the user functions and check their static output shapes."""
    s = score_fn(x)
    if getattr(s, "shape", None) != (x.shape[0],):
        raise ValueError(f"score_fn must map ({x.shape[0]}, {x.shape[1]}) samples to "
                         f"({x.shape[0]},) scores, got shape {getattr(s, 'shape', None)}")
    f = None
    if feasible_fn is not None:
        f = feasible_fn(x)
        if getattr(f, "shape", None) != (x.shape[0],):
            raise ValueError(f"feasible_fn must map ({x.shape[0]}, {x.shape[1]}) samples to "
                             f"({x.shape[0]},) bools, got shape {getattr(f, 'shape', None)}")
    return s, f


def init(key, score_fn, lower, upper, cfg: MPCConfig, feasible_fn=None) -> GMMState:
    """Alg. 1 lines 1-5: S uniform samples, the N best become the centroids, sigma_0 each.

    key: PRNG key; lower, upper: (D,) box; returns a GMMState with uniform weights 1/N.
    """
    _validate(key, score_fn, lower, upper, cfg, feasible_fn)
    lower = jnp.asarray(lower, jnp.float32)
    upper = jnp.asarray(upper, jnp.float32)
    x = uniform_samples(key, lower, upper, cfg.num_uniform)
    raw, ok = _sanitize(*_score(score_fn, feasible_fn, x))
    return _centroids(_merge_elites(_empty_state(lower, upper, cfg), x, raw, ok))


def ask(key, state: GMMState):
    """Alg. 1 line 7: (B, D) samples from the mixture (component by weight), clipped to the box."""
    n, d = state.cfg.num_samples, state.means.shape[1]
    # One uniform draw serves both the component (inverse CDF of the weights) and the normal
    # noise (inverse erf): a single threefry call keeps the jitted program small to compile.
    u = jax.random.uniform(key, (n, d + 1), jnp.float32)
    cdf = jnp.cumsum(state.weights)
    comp = jnp.minimum(jnp.sum(cdf[None, :] <= u[:, :1] * cdf[-1], -1), cdf.shape[0] - 1)
    eps = math.sqrt(2.0) * jax.scipy.special.erfinv(jnp.clip(2.0 * u[:, 1:] - 1.0,
                                                             -1 + 1e-7, 1 - 1e-7))
    x = state.means[comp] + state.sigmas[comp] * eps
    return jnp.clip(x, state.lower, state.upper)


def tell(state: GMMState, x, scores, feasible=None) -> GMMState:
    """Alg. 1 lines 8-10: take the K elites of this batch, refit the mixture, update the archive.

    x: (B, D) samples; scores: (B,) (non-finite -> -inf); feasible: (B,) bool or None.
    """
    x = jnp.asarray(x, jnp.float32)
    b, d = x.shape[0], state.means.shape[1]
    if x.shape != (b, d) or b < 1 or jnp.shape(scores) != (b,) or (
            feasible is not None and jnp.shape(feasible) != (b,)):
        raise ValueError(f"tell expects x (B, {d}), scores (B,) and feasible (B,) or None with "
                         f"B >= 1; got {x.shape}, {jnp.shape(scores)}, "
                         f"{None if feasible is None else jnp.shape(feasible)}")
    finite_x = jnp.all(jnp.isfinite(x), -1)
    x = jnp.where(finite_x[:, None], x, state.lower)  # a non-finite sample can never be fitted
    raw, ok = _sanitize(scores, feasible)
    raw, ok = jnp.where(finite_x, raw, -jnp.inf), ok & finite_x
    ex, _, eo = _top(x, raw, ok, state.cfg.num_elites)
    w = jnp.where(jnp.any(eo), eo, True).astype(jnp.float32)
    means, sigmas, weights = em_refit(ex, w, state.means, state.sigmas, state.weights,
                                      state.sigma_floor)
    state = state.replace(means=means, sigmas=sigmas, weights=weights)
    return _merge_elites(state, x, raw, ok)


def result(state: GMMState):
    """-> best (D,), elites (K, D) best first, scores (K,) with -inf for invalid samples."""
    scores = jnp.where(state.elite_ok, state.elite_raw, -jnp.inf)
    return state.elite_x[0], state.elite_x, scores


# ----------------------------------------------------------------------------- optimizers


def _empty_state(lower, upper, cfg: MPCConfig) -> GMMState:
    """A state with an empty elite archive (raw NaN: ranks after any sample, see ``_rank``)
    and the mixture of ``_centroids`` still to fit."""
    n, k, d = cfg.num_components, cfg.num_elites, lower.shape[0]
    return GMMState(lower=lower, upper=upper, means=jnp.zeros((n, d), jnp.float32),
                    sigmas=jnp.zeros((n, d), jnp.float32), weights=jnp.zeros((n,), jnp.float32),
                    elite_x=jnp.zeros((k, d), jnp.float32),
                    elite_raw=jnp.full((k,), jnp.nan, jnp.float32),
                    elite_ok=jnp.zeros((k,), bool), cfg=cfg)


def _centroids(state: GMMState) -> GMMState:
    """Alg. 1 lines 4-5 once the uniform samples are in the archive: its N best become the
    centroids (the archive keeps the K best, K >= N, best first), sigma_0 each, weights 1/N."""
    cfg = state.cfg
    n = cfg.num_components
    sigma0 = cfg.init_sigma * (state.upper - state.lower) + 1e-6
    return state.replace(means=state.elite_x[:n],
                         sigmas=jnp.broadcast_to(sigma0, state.sigmas.shape),
                         weights=jnp.full((n,), 1.0 / n, jnp.float32))


def _mixture_where(pred, a: GMMState, b: GMMState) -> GMMState:
    """``b`` with a's means, sigmas and weights where ``pred`` (a scalar bool)."""
    return b.replace(**{f: jnp.where(pred, getattr(a, f), getattr(b, f))
                        for f in ("means", "sigmas", "weights")})


def _one_site_search(key, score_fn, lower, upper, cfg: MPCConfig, feasible_fn, refine: bool):
    """Alg. 1 (refine) or uniform random search in ONE lax.scan, so that score_fn and
    feasible_fn appear once in the compiled program (their compile time counts once): the S
    uniform samples go through the loop in chunks of B (``uniform_chunks``) into the elite
    archive, then M rounds of ask / score / tell (random search: B more uniform samples).
    The ranking is stable and the archive comes first in every merge, so the elites, and the
    centroids taken from them, are those of ranking all S at once (``init``)."""
    keys = jax.random.split(key, cfg.iterations + 1)
    x0, real = uniform_chunks(keys[0], lower, upper, cfg.num_uniform, cfg.num_samples)
    c = x0.shape[0]

    def body(state, i):
        k = keys[jnp.minimum(jnp.maximum(i - c, 0) + 1, cfg.iterations)]  # round i - c's key
        chunk = jnp.minimum(i, c - 1)
        uniform = i < c
        counted = real[chunk] | ~uniform  # False on the uniform stage's padding
        if refine:  # the first round: the uniform stage is over, fit the centroids
            state = _mixture_where(i == c, _centroids(state), state)
            drawn = ask(k, state)
        else:
            drawn = uniform_samples(k, state.lower, state.upper, cfg.num_samples)
        x = jnp.where(uniform, x0[chunk], drawn)
        raw, ok = _sanitize(*_score(score_fn, feasible_fn, x))
        raw, ok = jnp.where(counted, raw, -jnp.inf), ok & counted
        if not refine:
            return _merge_elites(state, x, raw, ok), None
        # tell merges x into the archive as the uniform stage must; that stage keeps the mixture
        return _mixture_where(uniform, state, tell(state, x, raw, ok)), None

    state, _ = jax.lax.scan(body, _empty_state(lower, upper, cfg), jnp.arange(c + cfg.iterations))
    return result(state)


@functools.partial(jax.jit, static_argnames=("score_fn", "cfg", "feasible_fn"))
def _mixture_search(key, score_fn, lower, upper, cfg: MPCConfig, feasible_fn=None):
    """Alg. 1 end to end in one jit: init, then M rounds of ask / score / tell."""
    return _one_site_search(key, score_fn, lower, upper, cfg, feasible_fn, refine=True)


@functools.partial(jax.jit, static_argnames=("score_fn", "cfg", "feasible_fn"))
def _random_search(key, score_fn, lower, upper, cfg: MPCConfig, feasible_fn=None):
    """Uniform random search with the same budget and batch shapes as Alg. 1 (S + M * B)."""
    return _one_site_search(key, score_fn, lower, upper, cfg, feasible_fn, refine=False)


def _validate(key, score_fn, lower, upper, cfg, feasible_fn):
    """Edge checks (shapes always; values when concrete, i.e. not under jit/vmap tracing)."""
    if not isinstance(cfg, MPCConfig):
        raise TypeError(f"cfg must be an MPCConfig, got {type(cfg).__name__}")
    if not callable(score_fn):
        raise TypeError("score_fn must be callable: (B, D) -> (B,)")
    if feasible_fn is not None and not callable(feasible_fn):
        raise TypeError("feasible_fn must be None or callable: (B, D) -> (B,) bool")
    k_shape = jnp.shape(key)
    typed = jnp.issubdtype(getattr(key, "dtype", np.float32), jax.dtypes.prng_key)
    if not ((typed and k_shape == ()) or (not typed and k_shape == (2,))):
        raise ValueError(f"key must be one PRNG key (jax.random.key or PRNGKey), got shape "
                         f"{k_shape}; vmap over keys for several")
    shapes = (jnp.shape(lower), jnp.shape(upper))
    if len(shapes[0]) != 1 or shapes[0] != shapes[1] or shapes[0][0] < 1:
        raise ValueError(f"lower and upper must both have shape (D,), D >= 1; got {shapes[0]} "
                         f"and {shapes[1]}")
    if not (isinstance(lower, jax.core.Tracer) or isinstance(upper, jax.core.Tracer)):
        lo, hi = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"lower and upper must be finite, got {lo} and {hi}")
        if np.any(lo > hi):
            bad = np.flatnonzero(lo > hi).tolist()
            raise ValueError(f"lower > upper in dimensions {bad}: {lo[bad]} > {hi[bad]}")


def gmm_mpc(key, score_fn, lower, upper, cfg: MPCConfig | None = None, feasible_fn=None):
    """GMM-MPC (paper Alg. 1): maximise ``score_fn`` over the box ``[lower, upper]``.

    key: PRNG key; score_fn: (B, D) -> (B,), called on B = num_samples samples at a time (the
    S uniform ones in chunks of B, the last chunk padded; see the module doc);
    lower, upper: (D,) box (a dimension with lower == upper is held fixed);
    feasible_fn: optional (B, D) -> (B,) bool, infeasible samples never win.
    Returns best (D,), elites (K, D) best first, scores (K,); ``scores[0] == -inf`` flags that
    no feasible sample was found (``best`` is then the best-scoring infeasible one).
    Pure and jitted (score_fn / feasible_fn / cfg are static: reuse the same function object to
    hit the compile cache); vmap it over scenes with a score_fn that closes over per-scene arrays.
    """
    cfg = MPCConfig() if cfg is None else cfg
    _validate(key, score_fn, lower, upper, cfg, feasible_fn)
    lower, upper = jnp.asarray(lower, jnp.float32), jnp.asarray(upper, jnp.float32)
    return _mixture_search(key, score_fn, lower, upper, cfg, feasible_fn)


def cem_mpc(key, score_fn, lower, upper, cfg: MPCConfig | None = None, feasible_fn=None):
    """Single diagonal-Gaussian CEM (the predecessor's planner), same budget as ``gmm_mpc``.

    Seeded from the best uniform sample; it is Alg. 1 with N = 1 (the Fit of one component on its
    elites is the CEM mean/variance update). Same signature and returns as ``gmm_mpc``.
    """
    cfg = MPCConfig() if cfg is None else cfg
    _validate(key, score_fn, lower, upper, cfg, feasible_fn)
    lower, upper = jnp.asarray(lower, jnp.float32), jnp.asarray(upper, jnp.float32)
    return _mixture_search(key, score_fn, lower, upper, cfg.replace(num_components=1),
                           feasible_fn)


def random_search(key, score_fn, lower, upper, cfg: MPCConfig | None = None, feasible_fn=None):
    """Uniform random search over S + M * B samples. Same signature and returns as ``gmm_mpc``."""
    cfg = MPCConfig() if cfg is None else cfg
    _validate(key, score_fn, lower, upper, cfg, feasible_fn)
    lower, upper = jnp.asarray(lower, jnp.float32), jnp.asarray(upper, jnp.float32)
    return _random_search(key, score_fn, lower, upper, cfg, feasible_fn)


REGISTRY = {"gmm": gmm_mpc, "cem": cem_mpc, "random": random_search}


def get_optimizer(name: str):
    """Optimizer by registry name ("gmm", "cem", "random")."""
    if name not in REGISTRY:
        raise ValueError(f"unknown optimizer {name!r}; choose one of {sorted(REGISTRY)}")
    return REGISTRY[name]
