"""The method registry and the one episode program of a run: a method registered from outside
the package runs through ``run_episode`` and ``evaluate``; the methods of a run share one
compiled program (their planners a ``lax.switch`` table) and each gives there the episodes it
gives alone. Small settings of test_pipeline.py."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lgas_jax as lg
from lgas_jax._src.evaluation.evaluate import evaluate
from lgas_jax._src.models.nets import init_variables, make_net
from lgas_jax._src.planning import methods as methods_lib
from lgas_jax._src.runtime import program_cache

from test_pipeline import CFG, FAST_ROBOT, GRID, SMALL_MPC, TINY, small  # noqa: E402

# the outcome columns of an episode row (wall times measure the machine)
WALL = {"planning_s", "total_s"}


def toy_score(scorer, variables, scene, state, roi_mask):
    """A score function of the registry's signature, written outside the package: views that
    look nearer the shelf's centre score higher."""
    centre = (scene.shelf_lo + scene.shelf_hi) / 2
    return lambda views: -jnp.linalg.norm(views[:, 3:] - centre, axis=-1)


@pytest.fixture(scope="module")
def toy():
    m = lg.register_method(lg.Method("toy", toy_score, "NB", lg.MethodConfig(mpc=SMALL_MPC),
                                     description="look at the shelf's centre"))
    yield m
    methods_lib.unregister("toy")


def test_registry_entries_and_overrides(toy):
    assert methods_lib.get_method("toy") is toy and "toy: look at the shelf" in \
        methods_lib.help_lines()
    with pytest.raises(ValueError, match="registered already"):
        lg.register_method(toy)
    with pytest.raises(ValueError, match="removal must be one of"):
        lg.Method("bad", toy_score, "XX")
    ig = methods_lib.load("IG", dict(ig_step=0.25))
    assert ig.default_config.ig_step == 0.25 and methods_lib.default_config("IG").ig_step == 0.5
    assert ig.default_config.score_cam == methods_lib.default_config("IG").score_cam
    # ours, RS-RB and RS-NB share one planner; the table has one branch per distinct planner
    nets = {k: (make_net(k, TINY), {}) for k in ("roi", "scene")}
    table = methods_lib.method_table(list(methods_lib.METHODS), nets, GRID)
    assert len(table.scorers) == 6  # roi, scene, IG, Oracle, Random, toy
    idx = {k: (int(v.scorer), int(v.policy)) for k, v in table.index.items()}
    assert idx["ours"][0] == idx["RS-RB"][0] == idx["RS-NB"][0]
    assert [idx[n][1] for n in ("ours", "RS-RB", "RS-NB")] == [0, 1, 2]


def test_scorer_repr_is_the_same_in_every_process():
    """The disk cache of lowered programs keys by the static arguments' repr: a builder is
    named by its code, never by an address (two copies of one code name alike, other code
    another name)."""
    from lgas_jax._src.planning.scorers import Scorer

    def builder(body):
        ns = {}
        exec(f"def toy(s, v, sc, st, r):\n    return lambda x: {body}", ns)
        return ns["toy"]

    a, b, c = builder("x"), builder("x"), builder("-x")
    assert a.__code__ is not b.__code__
    assert repr(Scorer(fn=a)) == repr(Scorer(fn=b)) != repr(Scorer(fn=c))
    assert "0x" not in repr(Scorer(fn=a))


def test_toy_method_through_run_episode_and_evaluate(toy):
    """The toy method through evaluate, in ONE episode program with Random (two planners in
    its switch), and through run_episode alone (a program of one planner): the same episode."""
    from lgas_jax._src.evaluation import report
    from lgas_jax._src.evaluation.evaluate import make_tasks

    key = jax.random.PRNGKey(11)
    before = program_cache.counts()
    both = evaluate(key, 1, ["toy", small("Random")], cfg=CFG, batch_size=1, progress=False,
                    scene_rule=False,
                    robot=FAST_ROBOT, robot_workers=0)
    assert program_cache.counts(since=before)["episode_programs"] == 1
    assert both.settings["compile_cache"]["episode_programs"] == 1
    assert [r["method"] for r in both.rows] == ["toy", "Random"]
    assert both.settings["method_settings"]["toy"]["mpc"]["num_uniform"] == SMALL_MPC.num_uniform

    # evaluate's scene, prompt and episode key (evaluate.py: split into scene, prompt, episodes)
    k_scene, k_prompt, k_ep = jax.random.split(key, 3)
    scenes = lg.sample_scenes(k_scene, lg.SceneConfig(), 1)
    task = make_tasks(k_prompt, scenes, 1, GRID)[0]
    res = lg.run_episode(jax.random.split(k_ep, 1)[0], scenes[0], task.roi, "toy", cfg=CFG,
                         images=False, robot=FAST_ROBOT)
    assert res.method == "toy" and res.unique_viewpoints >= 1
    centre = (np.asarray(scenes[0].shelf_lo) + np.asarray(scenes[0].shelf_hi)) / 2
    # the recorded plan score is the toy function's value of the chosen view
    v = np.asarray(res.record.views[0])
    np.testing.assert_allclose(float(res.record.plan_score[0]),
                               -np.linalg.norm(v[3:] - centre), rtol=1e-5)
    row = report.episode_row(res, task) | dict(prompt=both.episodes[0]["prompt"])
    strip = lambda e: {k: v for k, v in e.items() if k not in WALL}  # noqa: E731
    assert strip(row) == strip(both.episodes[0])


@pytest.mark.slow
def test_all_methods_one_program():
    """Every registered method of a run (a planner per distinct scorer) in one program, with
    the episodes each method gives alone."""
    nets = {}
    for i, kind in enumerate(("roi", "scene")):
        net = make_net(kind, TINY)
        nets[kind] = (net, init_variables(net, jax.random.PRNGKey(i)))
    before = program_cache.counts()
    res = evaluate(jax.random.PRNGKey(3), 1, [small(n) for n in methods_lib.METHODS], cfg=CFG,
                   nets=nets, batch_size=1, progress=False, robot=FAST_ROBOT, robot_workers=0)
    assert program_cache.counts(since=before)["episode_programs"] == 1
    assert {r["method"] for r in res.rows} == set(methods_lib.METHODS)
    # each method's episodes there equal those of its own one-planner program
    strip = lambda e: {k: v for k, v in e.items() if k not in WALL}  # noqa: E731
    for name in methods_lib.METHODS:
        alone = evaluate(jax.random.PRNGKey(3), 1, [small(name)], cfg=CFG, nets=nets,
                         batch_size=1, progress=False, robot=FAST_ROBOT, robot_workers=0)
        assert [strip(e) for e in alone.episodes] == [
            strip(e) for e in res.episodes if e["method"] == name], name
