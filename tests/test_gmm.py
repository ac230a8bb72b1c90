"""GMM-MPC (Alg. 1), single-Gaussian CEM and random search: quality, budget, robustness."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.experimental import io_callback

from lgas_jax._src.planning import gmm
from lgas_jax._src.planning.gmm import REGISTRY, MPCConfig, gmm_mpc

D = 6
LO, HI = jnp.zeros(D), jnp.ones(D)
SMALL = MPCConfig(num_uniform=200, num_components=4, iterations=3, num_samples=100,
                  num_elites=20)

# Multimodal test function: four equal-width Gaussian peaks in the unit 6-cube. The tallest
# (1.0) sits off-centre near a corner; a lower one (0.8) sits at the centre, two more in other
# corners. Peaks are ~3.6 widths apart, so valleys separate them. CEM succeeds only when the
# single best uniform sample falls in the tallest basin; GMM-MPC when any of its N = 7 seeds
# does (the paper's argument for a mixture: several candidate optima are refined in parallel).
PEAK_C = jnp.asarray([[0.2, 0.8, 0.2, 0.8, 0.2, 0.8], [0.5] * 6,
                      [0.8, 0.2, 0.8, 0.2, 0.8, 0.2], [0.8, 0.8, 0.2, 0.2, 0.8, 0.8]], jnp.float32)
PEAK_H = jnp.asarray([1.0, 0.8, 0.8, 0.8], jnp.float32)
PEAK_W = 0.2
ASK, TELL = jax.jit(gmm.ask), jax.jit(gmm.tell)  # compiled once for every SMALL-sized state


def peaks(x, centres=PEAK_C):
    """(B, 6) -> (B,): max_j h_j exp(-|x - c_j|^2 / 2w^2); global max 1.0 at PEAK_C[0]."""
    d2 = jnp.sum((x[:, None, :] - centres[None]) ** 2, -1)
    return jnp.max(PEAK_H * jnp.exp(-d2 / (2 * PEAK_W ** 2)), -1)


def bowl(x):
    return -jnp.sum((x - 0.3) ** 2, -1)


def test_multimodal_success_rates():
    """Same budget (S + M*B = 3500 scores), 100 seeds: share of runs reaching >= 0.95 of max."""
    keys = jax.random.split(jax.random.key(0), 100)
    rates = {}
    for name, opt in REGISTRY.items():
        best = jax.vmap(lambda k, opt=opt: opt(k, peaks, LO, HI, MPCConfig())[0])(keys)
        rates[name] = float(jnp.mean(peaks(best) >= 0.95))
    print("success rates (>= 0.95 of the global max, 100 seeds):", rates)
    assert rates["gmm"] >= 0.9, rates
    assert rates["gmm"] >= rates["cem"] + 0.3, rates
    assert rates["gmm"] >= rates["random"] + 0.5, rates


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_same_budget_and_sorted_elites(name):
    rows = []

    def counted(x):
        io_callback(lambda a: rows.append(a.shape[0]), None, x, ordered=True)
        return bowl(x)

    best, elites, scores = REGISTRY[name](jax.random.key(1), counted, LO, HI, SMALL)
    jax.block_until_ready(scores)
    assert sum(rows) == SMALL.budget == 200 + 3 * 100
    assert elites.shape == (SMALL.num_elites, D) and scores.shape == (SMALL.num_elites,)
    assert np.all(np.diff(np.asarray(scores)) <= 0)
    np.testing.assert_array_equal(best, elites[0])
    np.testing.assert_allclose(scores, bowl(elites), rtol=1e-6)


# Degenerate scenarios, run as one vmapped batch per optimizer (one compile, not five):
# 0 constant score; 1 NaN scores on x0 > 0.5 (count as -inf); 2 score rises with x0 but only
# x0 < 0.4 is feasible; 3 nothing feasible; 4 a zero-width dimension (lower == upper in dim 2).
SCENARIOS = ("constant", "nan_right", "feasible_left", "never_feasible", "zero_width")


def _scenario_score(x, sid):
    rising = x[:, 0]
    return jnp.select([sid == 0, sid == 1, sid == 4],
                      [jnp.zeros_like(rising), jnp.where(rising > 0.5, jnp.nan, rising), bowl(x)],
                      rising)


def _scenario_feasible(x, sid):
    return jnp.where(sid == 2, x[:, 0] < 0.4, sid != 3)


def _scenario_box(sid):
    lo = LO.at[2].set(jnp.where(sid == 4, 0.25, 0.0))
    return lo, HI.at[2].set(jnp.where(sid == 4, 0.25, 1.0))


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_degenerate_inputs_no_nan(name):
    opt = REGISTRY[name]

    def run(key, sid):
        lo, hi = _scenario_box(sid)
        return opt(key, lambda x: _scenario_score(x, sid), lo, hi, SMALL,
                   feasible_fn=lambda x: _scenario_feasible(x, sid))

    sids = jnp.arange(len(SCENARIOS))
    out = jax.vmap(run)(jax.random.split(jax.random.key(2), len(SCENARIOS)), sids)
    best, elites, scores = (np.asarray(a) for a in out)
    assert np.all(np.isfinite(elites)) and not np.any(np.isnan(scores))
    c = {n: i for i, n in enumerate(SCENARIOS)}
    # Constant score: every elite ties; still finite, in the box.
    i = c["constant"]
    assert np.all(scores[i] == 0) and np.all((elites[i] >= 0) & (elites[i] <= 1))
    # NaN scores count as -inf: the winner is the best finite one (x0 just below 0.5).
    i = c["nan_right"]
    assert np.isfinite(scores[i, 0]) and 0.3 < best[i, 0] <= 0.5
    # Infeasible never wins, even though it scores higher; no infeasible elite has a score.
    i = c["feasible_left"]
    assert best[i, 0] < 0.4 and np.all(elites[i][np.isfinite(scores[i]), 0] < 0.4)
    # Nothing feasible: flagged by scores[0] == -inf, best is the best-scoring infeasible point.
    i = c["never_feasible"]
    assert np.all(np.isneginf(scores[i])) and best[i, 0] > 0.9
    # A zero-width dimension is held fixed.
    i = c["zero_width"]
    assert np.all(elites[i, :, 2] == np.float32(0.25)) and np.all(np.isfinite(scores[i]))


def test_mixture_state_stays_finite_under_degenerate_scores():
    fns = (lambda x: jnp.zeros(x.shape[0]), lambda x: jnp.where(x[:, 0] > 0.5, jnp.nan, 1.0),
           lambda x: jnp.full(x.shape[0], -jnp.inf))
    hi = HI.at[1].set(0.0)  # and a zero-width dimension

    keys = jax.random.split(jax.random.key(3), SMALL.iterations + 1)
    for fn in fns:
        st = jax.jit(lambda k, fn=fn: gmm.init(k, fn, LO, hi, SMALL))(keys[0])
        for k in keys[1:]:
            x = ASK(k, st)
            st = TELL(st, x, fn(x))
            for a in (st.means, st.sigmas, st.weights):
                assert np.all(np.isfinite(a))
            assert np.all(st.sigmas >= st.sigma_floor * (1 - 1e-6))
            np.testing.assert_allclose(st.weights.sum(), 1.0, rtol=1e-5)


def test_ask_samples_the_mixture():
    st = gmm.init(jax.random.key(0), bowl, -100 * HI, 100 * HI, SMALL)
    st = st.replace(means=jnp.asarray([[-50.0] * D, [0.0] * D, [50.0] * D, [20.0] * D]),
                    sigmas=jnp.ones((4, D)), weights=jnp.asarray([0.0, 0.25, 0.0, 0.75]),
                    cfg=SMALL.replace(num_samples=20000))
    x = np.asarray(ASK(jax.random.key(1), st))
    comp = np.argmin(((x[:, None] - np.asarray(st.means)[None]) ** 2).sum(-1), 1)
    np.testing.assert_allclose(np.bincount(comp, minlength=4) / len(x), [0, 0.25, 0, 0.75],
                               atol=0.015)
    for k in (1, 3):
        np.testing.assert_allclose(x[comp == k].mean(0), st.means[k], atol=0.05)
        np.testing.assert_allclose(x[comp == k].std(0), 1.0, atol=0.05)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="lower > upper"):
        gmm_mpc(jax.random.key(0), bowl, HI, LO, SMALL)
    with pytest.raises(ValueError, match="shape"):
        gmm_mpc(jax.random.key(0), bowl, LO, jnp.ones(5), SMALL)
    with pytest.raises(ValueError, match="finite"):
        gmm_mpc(jax.random.key(0), bowl, LO, HI.at[0].set(jnp.inf), SMALL)
    with pytest.raises(ValueError, match="finite"):
        gmm_mpc(jax.random.key(0), bowl, LO.at[0].set(jnp.nan), HI, SMALL)
    with pytest.raises(ValueError, match="key"):
        gmm_mpc(jax.random.split(jax.random.key(0), 3), bowl, LO, HI, SMALL)
    with pytest.raises(ValueError, match="score_fn"):
        gmm_mpc(jax.random.key(0), lambda x: x, LO, HI, SMALL)
    with pytest.raises(ValueError, match="feasible_fn"):
        gmm_mpc(jax.random.key(0), bowl, LO, HI, SMALL, feasible_fn=lambda x: x > 0)
    with pytest.raises(ValueError, match="unknown optimizer"):
        gmm.get_optimizer("bayes")
    for field, value in (("num_elites", 0), ("num_elites", 10**6), ("num_components", 2.5),
                         ("iterations", -1), ("init_sigma", float("nan")), ("min_sigma", 0.5),
                         ("num_uniform", True)):
        with pytest.raises(ValueError, match=f"MPCConfig.{field}"):
            MPCConfig(**{field: value})


def test_same_key_same_result_and_ask_tell_equivalence():
    key = jax.random.key(4)
    a = gmm_mpc(key, peaks, LO, HI, SMALL)
    b = gmm_mpc(key, peaks, LO, HI, SMALL)
    c = gmm_mpc(jax.random.key(5), peaks, LO, HI, SMALL)
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)
    assert not np.array_equal(a[1], c[1])
    # The evosax-style loop gives the same answer as the fused call.
    keys = jax.random.split(key, SMALL.iterations + 1)
    st = jax.jit(lambda k: gmm.init(k, peaks, LO, HI, SMALL))(keys[0])
    for k in keys[1:]:
        x = ASK(k, st)
        st = TELL(st, x, peaks(x))
    for u, v in zip(gmm.result(st), a):
        np.testing.assert_allclose(u, v, rtol=1e-6, atol=1e-7)


def test_vmap_over_scenes_equals_loop():
    """Per-scene score functions close over per-scene arrays (here: shifted peak centres)."""
    shifts = jnp.asarray([[0.0] * D, [0.05] * D, [-0.1] * D])

    def solve(key, shift):
        return gmm_mpc(key, lambda x: peaks(x, PEAK_C + shift), LO, HI, SMALL)

    keys = jax.random.split(jax.random.key(6), 3)
    batched = jax.vmap(solve)(keys, shifts)
    jitted = jax.jit(solve)
    for i in range(3):
        for u, v in zip(jitted(keys[i], shifts[i]), batched):
            np.testing.assert_allclose(u, v[i], rtol=1e-5, atol=1e-6)


def test_em_refit_matches_sklearn_one_step():
    from sklearn.mixture import GaussianMixture
    rng = np.random.default_rng(0)
    n, k = 7, 100
    means = rng.uniform(0, 1, (n, D))
    x = means[rng.integers(0, n, k)] + 0.05 * rng.normal(size=(k, D))
    sig, w = np.full((n, D), 0.08), np.full(n, 1 / n)
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    refit = jax.jit(gmm.em_refit)
    m2, s2, w2 = refit(f32(x), jnp.ones(k), f32(means), f32(sig), f32(w), jnp.full(D, 1e-6))
    ref = GaussianMixture(n, covariance_type="diag", max_iter=1, weights_init=w,
                          means_init=means, precisions_init=1 / sig ** 2, reg_covar=1e-12,
                          init_params="random_from_data")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning: one step is the point
        ref.fit(x)
    np.testing.assert_allclose(m2, ref.means_, atol=1e-5)
    np.testing.assert_allclose(s2, np.sqrt(ref.covariances_), atol=1e-5)
    np.testing.assert_allclose(w2, ref.weights_, atol=1e-5)
    # A component far from every elite keeps its mean and sigma; zero-weight elites are ignored.
    far = f32(means).at[0].set(50.0)
    m3, s3, w3 = refit(f32(x), jnp.ones(k).at[:10].set(0.0), far, f32(sig), f32(w),
                              jnp.full(D, 1e-3))
    np.testing.assert_array_equal(m3[0], far[0])
    np.testing.assert_array_equal(s3[0], f32(sig)[0])
    assert float(w3[0]) == 0.0 and np.all(np.isfinite(m3)) and np.all(np.isfinite(s3))


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_score_and_feasible_traced_once(name):
    """The uniform stage runs in the rounds' loop: one copy of each function in the program."""
    traced = {"score": 0, "feasible": 0}

    def score(x):
        traced["score"] += 1
        return bowl(x)

    def feasible(x):
        traced["feasible"] += 1
        return x[:, 0] < 0.7

    REGISTRY[name](jax.random.key(2), score, LO, HI, SMALL, feasible)
    assert traced == {"score": 1, "feasible": 1}


CHUNKED = MPCConfig(num_uniform=130, num_components=4, iterations=2, num_samples=50,
                    num_elites=20)  # the uniform stage in 3 chunks, the last one padded


@pytest.mark.parametrize("fn", ["ties", "nan", "bowl"])
def test_chunked_uniform_stage_ranks_like_init(fn):
    """Elites and centroids from the chunks equal ranking all S samples at once (``init``),
    ties and non-finite scores included; the rounds after equal the ask / tell loop."""
    score = {"ties": lambda x: jnp.round(x[:, 0] * 3),
             "nan": lambda x: jnp.where(x[:, 1] > 0.6, jnp.nan, bowl(x)), "bowl": bowl}[fn]
    feasible = lambda x: x[:, 2] < 0.8  # noqa: E731
    key = jax.random.key(6)
    for cfg in (CHUNKED.replace(iterations=0), CHUNKED):
        keys = jax.random.split(key, cfg.iterations + 1)
        st = gmm.init(keys[0], score, LO, HI, cfg, feasible)
        if cfg.iterations == 0:
            _, elites, scores = gmm_mpc(key, score, LO, HI, cfg, feasible)
            np.testing.assert_array_equal(elites, st.elite_x)
            # the scores may differ in the last bit: bowl's sum is vectorised by batch shape
            np.testing.assert_allclose(scores, gmm.result(st)[2], rtol=1e-6)
            continue
        for k in keys[1:]:
            x = ASK(k, st)
            st = TELL(st, x, score(x), feasible(x))
        for u, v in zip(gmm.result(st), gmm_mpc(key, score, LO, HI, cfg, feasible)):
            np.testing.assert_allclose(u, v, rtol=1e-6, atol=1e-7)
