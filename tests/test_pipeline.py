"""The sensing pipeline (paper Alg. 2): episode invariants, determinism, batching, baselines.

Small on purpose: 4 cm voxels, a 40x24 camera, tiny random nets for the learned methods and
small GMM-MPC budgets, so one compile per scorer kind is a few seconds on a CPU. c_max is raised
to 0.95 and the limits lowered so that episodes use several viewpoints and removal phases.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lgas_jax as lg
from lgas_jax._src.scene.catalog import BOX, CYLINDER, SPHERE
from lgas_jax._src.models.nets import NetConfig, init_variables, make_net
from lgas_jax._src.planning.methods import METHODS, get_method
from lgas_jax._src.planning.removal import POLICIES
from lgas_jax._src.planning.episode import MethodIndex
from lgas_jax._src.planning.scorers import SCORE_FUNCTIONS, Scorer, ig_gain
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.evaluation.runner import run_episode
from lgas_jax._src.evaluation.runner import compiled_episode, episode_args
from lgas_jax._src.planning.removal import FrameObjects, select_object
from lgas_jax._src.sensing.render import render
from lgas_jax._src.sensing.voxels import FREE, OCCUPIED, UNKNOWN

from lgas_jax._src.arm.robot_time import RobotTimeModel

# robot time from straight joint segments: these tests check the episodes, not the planner
FAST_ROBOT = RobotTimeModel(plan_motions=False)

GRID = lg.GridConfig(voxel=0.04)
CFG = SensingConfig(
    c_max=0.95, max_views=3, max_removals_per_view=3, min_block_score=0.25, grid=GRID,
    cam=lg.CameraConfig(width=40, height=24),
    mpc=lg.MPCConfig(num_uniform=64, iterations=2, num_samples=32, num_elites=16),
    arm=lg.ArmConfig(grasp=None))  # the sensing loop on its own; tests/test_arm_grasp.py runs it with the arm
# the budget and scoring cameras of the methods that bring their own (IG, Oracle, Random)
SMALL_MPC = lg.MPCConfig(num_uniform=32, iterations=1, num_samples=16, num_elites=8)
SMALL_CAM = {"IG": lg.CameraConfig(width=16, height=9),
             "Oracle": lg.CameraConfig(width=24, height=14)}


def small(name):
    """The registry entry of ``name`` with this file's small settings where it has its own."""
    m = get_method(name)
    if m.default_config.mpc is None:
        return m
    return lg.load_method(m, dict(mpc=SMALL_MPC, **(
        {"score_cam": SMALL_CAM[m.name]} if m.name in SMALL_CAM else {})))

TINY = NetConfig(grid_shape=GRID.shape, voxel=GRID.voxel, channels=(4,), latent_channels=2,
                 latent=16, pose_hidden=(16,), head_hidden=(16,))


@pytest.fixture(scope="module")
def nets():
    out = {}
    for i, kind in enumerate(("roi", "scene")):
        net = make_net(kind, TINY)
        out[kind] = (net, init_variables(net, jax.random.PRNGKey(i)))
    return out


@pytest.fixture(scope="module")
def tasks(scenes):
    """Three seeded scenes of the shared fixture with a generated prompt each."""
    out = []
    for i in range(3):
        sc = scenes[i]
        text, slot, direction = lg.make_prompt(jax.random.PRNGKey(100 + i), sc, grid=GRID)
        out.append((sc, text, slot, direction))
    return out


@pytest.fixture(scope="module")
def episodes(tasks, nets):
    """Every registry method on every task through run_episode (the public path)."""
    out = {}
    for name in METHODS:
        out[name] = [run_episode(jax.random.PRNGKey(7 + i), sc, text, small(name), cfg=CFG,
                                 nets=nets,
                                 images=(i == 0), robot=FAST_ROBOT)
                     for i, (sc, text, _, _) in enumerate(tasks)]
    return out


def test_registry_and_bad_inputs(tasks, nets):
    assert {"ours", "RS-RB", "RS-NB", "S-VB", "S-NB", "IG", "Oracle"} <= set(METHODS)
    assert get_method("RS-VB") is METHODS["ours"]
    sc, text, _, _ = tasks[0]
    with pytest.raises(ValueError, match="unknown method 'nope'.*ours.*RS-RB.*Oracle"):
        run_episode(jax.random.PRNGKey(0), sc, text, "nope", cfg=CFG, nets=nets)
    with pytest.raises(lg.PromptError):
        run_episode(jax.random.PRNGKey(0), sc, "show me behind the purple unicorn", cfg=CFG,
                    nets=nets)
    with pytest.raises(lg.PromptError):
        run_episode(jax.random.PRNGKey(0), sc, "", cfg=CFG, nets=nets)
    with pytest.raises(ValueError, match="key must be one jax.random key"):
        run_episode(7, sc, text, cfg=CFG, nets=nets)
    with pytest.raises(ValueError, match="ONE scene"):
        run_episode(jax.random.PRNGKey(0), lg.sample_scenes(jax.random.PRNGKey(0), n=2), text,
                    cfg=CFG, nets=nets)
    with pytest.raises(ValueError, match="grid"):  # a net for another grid
        run_episode(jax.random.PRNGKey(0), sc, text, cfg=CFG.replace(grid=lg.GridConfig()),
                    nets=nets)
    for bad in (dict(c_max=0.0), dict(max_views=0), dict(max_removals_per_view=-1),
                dict(min_block_score=float("nan")), dict(cam="320x180")):
        with pytest.raises(ValueError, match="SensingConfig"):
            SensingConfig(**bad)
    with pytest.raises(ValueError, match="MethodConfig.*ig_step"):
        lg.MethodConfig(ig_step=3.0)
    with pytest.raises(ValueError, match="unknown settings.*'nope'"):
        lg.load_method("IG", dict(nope=1))


def _seg(scene, view):
    return np.asarray(render(scene, view, CFG.cam).seg)


def _futile_repeats(res, cfg) -> list:
    """NumPy re-check of the futile-removal rule: (slot, viewpoint) of every removal of an object
    whose latest earlier removal, from a viewpoint near this one, gained < cfg.min_removal_gain."""
    cov = np.concatenate([[res.coverage0], res.coverage]).astype(np.float64)
    last, out = {}, []
    for s, (k, vi) in enumerate(zip(res.removed, res.step_view)):
        if k < 0:
            continue
        view = np.asarray(res.views[vi], np.float64)
        if k in last:
            v, gain = last[k]
            d0, d1 = view[3:] - view[:3], v[3:] - v[:3]
            cos = d0 @ d1 / (np.linalg.norm(d0) * np.linalg.norm(d1))
            if (gain < cfg.min_removal_gain and np.linalg.norm(view[:3] - v[:3])
                    < cfg.near_view_radius and cos > np.cos(np.deg2rad(cfg.near_view_angle_deg))):
                out.append((int(k), int(vi)))
        last[k] = (view, cov[s + 1] - cov[s])
    return out


def test_episode_invariants_every_method(tasks, episodes):
    r_max = CFG.max_removals_per_view
    saw_removal = saw_views = 0
    for name, results in episodes.items():
        for (sc, _, slot, direction), res in zip(tasks, results):
            rec, active0 = res.record, np.asarray(sc.active)
            n = int(rec.n_steps)
            assert res.roi.anchor == slot and res.roi.direction == direction
            cov = np.concatenate([[res.coverage0], res.coverage])
            assert np.all(np.diff(cov) >= -1e-7), (name, cov)  # labels only rise
            assert 0 <= res.unique_viewpoints <= CFG.max_views
            assert len(res.views) == res.unique_viewpoints == len(res.removed_per_view)
            assert res.success == (res.final_coverage >= CFG.c_max)
            # the loop stops at success or at the viewpoint limit, nothing else
            assert res.success or res.unique_viewpoints == CFG.max_views
            assert res.final_coverage == pytest.approx(cov[-1])
            assert res.objects_moved == int((res.removed >= 0).sum()) == sum(
                len(v) for v in res.removed_per_view)
            assert all(len(v) <= r_max for v in res.removed_per_view)
            assert res.distinct_objects_moved == len({int(k) for k in res.removed if k >= 0})
            assert not _futile_repeats(res, CFG), name
            assert np.all(rec.step_view[n:] == -1) and np.all(np.diff(res.step_view) >= 0)
            for s in range(n):
                now, view = res.scene_at(s), rec.views[rec.step_view[s]]
                k = int(rec.step_removed[s])
                if k < 0:  # a new viewpoint: every removed object has been restored
                    assert np.array_equal(rec.step_active[s], active0), (name, s)
                    np.testing.assert_array_equal(now.obj_pos, sc.obj_pos)
                    continue
                prev = res.scene_at(s - 1)
                assert rec.step_view[s - 1] == rec.step_view[s]  # same viewpoint
                # only object k changed: relocated on the board (still present, elsewhere)
                # or, with no spot there, staged out of the shelf (gone, its pose kept)
                moved = np.any(np.asarray(now.obj_pos != prev.obj_pos), -1)
                changed = np.flatnonzero(moved | np.asarray(now.active != prev.active))
                assert changed.tolist() == [k], (name, s, k, changed)
                assert bool(prev.active[k]) and bool(now.active[k]) == bool(moved[k])
                assert (_seg(prev, view) == k).any(), (name, s, k)  # visible before
            saw_removal += res.objects_moved > 0
            saw_views += res.unique_viewpoints > 1
    assert saw_removal and saw_views  # the test exercised both loops


def test_futile_removals_closed_form():
    from lgas_jax._src.planning.episode import futile_removals

    cfg = SensingConfig(min_removal_gain=0.005, near_view_radius=0.3, near_view_angle_deg=45.0)
    view = jnp.asarray([0.0, 0.0, 0.8, 1.0, 0.0, 0.8])  # looking along +x
    last = jnp.asarray([[0.2, 0.0, 0.8, 1.0, 0.0, 0.8],    # 0.2 m away, same direction
                        [0.0, 0.29, 0.8, 1.0, 0.29, 0.8],  # 0.29 m away
                        [0.0, 0.31, 0.8, 1.0, 0.31, 0.8],  # 0.31 m: too far
                        [0.0, 0.0, 0.8, 1.0, 0.9, 0.8],    # 42 deg off
                        [0.0, 0.0, 0.8, 1.0, 1.1, 0.8],    # 48 deg off
                        [0.0, 0.0, 0.8, 1.0, 0.0, 0.8]])   # the same view
    gain = jnp.asarray([0.0, 0.004, 0.0, 0.0, 0.0, jnp.inf])
    assert futile_removals(view, last, gain, cfg).tolist() == [True, True, False, True, False,
                                                                False]
    big = gain.at[0].set(0.005)  # exactly the threshold gained enough
    assert not bool(futile_removals(view, last, big, cfg)[0])
    off = cfg.replace(min_removal_gain=0.0)
    assert not futile_removals(view, last, gain, off).any()


@pytest.mark.slow  # two more compiles (another SensingConfig) and six episodes
def test_rule_off_repeats_futile_removals(tasks, nets, episodes):
    """Without the rule (min_removal_gain 0, the literal Alg. 2) VB removes again what gained
    nothing from close by; with it (the episodes fixture) it never does."""
    off = CFG.replace(min_removal_gain=0.0)
    repeats = 0
    for name in ("ours", "S-VB"):
        for i, (sc, text, _, _) in enumerate(tasks):
            res = run_episode(jax.random.PRNGKey(7 + i), sc, text, small(name), cfg=off,
                              nets=nets,
                              images=False, robot=FAST_ROBOT)
            repeats += len(_futile_repeats(res, CFG))
            assert res.distinct_objects_moved <= res.objects_moved
            assert not _futile_repeats(episodes[name][i], CFG)
    assert repeats > 0


def test_images_and_record_agree(tasks, episodes):
    sc, _, _, _ = tasks[0]
    res = episodes["ours"][0]
    n = int(res.record.n_steps)
    assert len(res.images) == n + 1
    np.testing.assert_array_equal(res.images[0], np.asarray(render(sc, res.v0, CFG.cam).rgb))
    # replaying the record's observations with the public observe gives the same coverages
    state = lg.init_grid(sc, GRID)
    if CFG.integrate_overview:
        _, state = lg.observe(sc, state, res.v0, CFG.cam)
    assert float(lg.coverage(state, res.roi.mask)) == pytest.approx(res.coverage0, abs=1e-6)
    for s in range(n):
        scene_s = res.scene_at(s)
        view = res.views[res.step_view[s]]
        r, state = lg.observe(scene_s, state, view, CFG.cam)
        np.testing.assert_array_equal(res.images[s + 1], np.asarray(r.rgb))
        assert float(lg.coverage(state, res.roi.mask)) == pytest.approx(res.coverage[s],
                                                                          abs=1e-6)
    assert res.planning_seconds > 0 and res.robot_seconds > 0
    assert res.total_seconds == pytest.approx(res.parse_seconds + res.planning_seconds
                                              + res.robot_seconds)


def test_same_key_same_episode(tasks, nets, episodes):
    sc, text, _, _ = tasks[1]
    for name in ("ours", "RS-RB", "IG"):
        again = run_episode(jax.random.PRNGKey(8), sc, text, small(name), cfg=CFG, nets=nets,
                            images=False, robot=FAST_ROBOT)
        first = episodes[name][1]
        assert again.compile_seconds == 0.0  # cached executable, compile reported apart
        for a, b in zip(jax.tree_util.tree_leaves(first.record),
                        jax.tree_util.tree_leaves(again.record)):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("method", [pytest.param("Oracle", marks=pytest.mark.slow), "ours"])
def test_vmap_over_scenes_equals_loop(tasks, nets, method):
    m = small(method)
    from lgas_jax._src.planning.methods import method_table

    table = method_table([m], nets, GRID)
    variables, index = table.variables, table.index[m.name]
    rois = [lg.roi_for(sc, slot, d, GRID) for sc, _, slot, d in tasks]
    keys = jax.random.split(jax.random.PRNGKey(3), len(tasks))
    stack = lambda xs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    args = episode_args(keys, stack([t[0] for t in tasks]), jnp.stack([r.box for r in rois]),
                        jnp.stack([r.mask for r in rois]), variables, index)
    exe, _ = compiled_episode(True, table.scorers, CFG, args)
    batched = jax.device_get(exe(*args))
    for i, (sc, _, _, _) in enumerate(tasks):
        one_args = episode_args(keys[i], sc, rois[i].box, rois[i].mask, variables, index)
        one = jax.device_get(compiled_episode(False, table.scorers, CFG, one_args)[0](*one_args))
        for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(batched)):
            np.testing.assert_allclose(a, b[i], rtol=1e-5, atol=1e-6)


def test_oracle_first_view_beats_random_view(episodes):
    """Coverage right after the first planned viewpoint (before any removal)."""
    oracle = [r.coverage[0] for r in episodes["Oracle"] if len(r.coverage)]
    rand = [r.coverage[0] for r in episodes["Random"] if len(r.coverage)]
    assert len(oracle) == len(rand) >= 2
    assert np.mean(oracle) > np.mean(rand)
    assert sum(o >= r - 1e-6 for o, r in zip(oracle, rand)) >= len(oracle) - 1


def _blocker_scene():
    """A wide box right behind the opening hides most of the shelf; small objects elsewhere.

    Built on the default 24 slot types (the other slots inactive) so that it shares the
    compiled episode of the sampled scenes. Returns (scene, anchor slot, blocker slot); the
    anchor is a small cylinder at the front left, the others small objects near the back
    corners and the right wall that block little of the ROI behind the anchor.
    """
    from lgas_jax._src.scene.catalog import DEFAULT_SLOT_TYPES

    z0 = 0.40
    wanted = [(CYLINDER, (0.03, 0.06, 0.0), (0.56, 0.33, z0 + 0.06)),
              (BOX, (0.03, 0.30, 0.14), (0.64, 0.0, z0 + 0.14)),
              (SPHERE, (0.03, 0.0, 0.0), (1.05, 0.35, z0 + 0.03)),
              (SPHERE, (0.03, 0.0, 0.0), (1.05, -0.35, z0 + 0.03)),
              (BOX, (0.03, 0.03, 0.03), (0.85, -0.36, z0 + 0.03))]
    objects = [dict(type=t, size=(0.02, 0.02, 0.02), pos=(0.6, 0.0, -1.0), color=k % 8)
               for k, t in enumerate(DEFAULT_SLOT_TYPES)]
    used = []
    for t, size, pos in wanted:
        k = next(k for k, o in enumerate(objects) if o["type"] == t and k not in used)
        objects[k].update(size=size, pos=pos)
        used.append(k)
    sc = lg.make_scene((0.50, -0.40, z0), (1.10, 0.40, z0 + 0.30), objects)
    return sc.with_active(np.isin(np.arange(len(objects)), used)), used[0], used[1]


def test_vb_removal_beats_random_removal_on_a_blocker_scene():
    """The removal policies themselves, objects carried out of the shelf: the 60 cm wide
    blocker has no observed-free spot on this board to be relocated to."""
    sc, anchor, blocker = _blocker_scene()
    roi = lg.roi_for(sc, anchor, "behind", GRID)
    scorer = Scorer(fn=SCORE_FUNCTIONS["oracle"],
                    config=lg.MethodConfig(mpc=SMALL_MPC, score_cam=SMALL_CAM["Oracle"]))
    cfg = CFG.replace(arm=CFG.arm.replace(relocation="staging"))
    calls = []

    def run(policy, seed):
        args = episode_args(jax.random.PRNGKey(seed), sc, roi.box, roi.mask, ({},),
                            MethodIndex(scorer=0, policy=policy))
        exe, compile_s = compiled_episode(False, (scorer,), cfg, args)
        calls.append(compile_s)
        return jax.device_get(exe(*args))

    vb = run(POLICIES.index("VB"), 0)
    assert int(vb.step_removed[0]) == -1 and int(vb.step_removed[1]) == blocker  # first pick
    # 12 seeds: random picks from the same few candidates, so that some avoid the blocker
    # whatever float-level change moves the planned viewpoints (6 seeds all hit it once)
    rb = [run(POLICIES.index("RB"), seed) for seed in range(12)]
    # same key, same first viewpoint: the plan does not depend on the removal policy
    np.testing.assert_array_equal(vb.views[0], rb[0].views[0])
    after_one = lambda r: float(r.step_coverage[1])  # noqa: E731
    assert after_one(vb) >= after_one(rb[0]) - 1e-6
    # over the seeds: removing the blocker frees much more of the ROI than a random pick
    assert after_one(vb) > np.mean([after_one(r) for r in rb]) + 0.02
    assert any(int(r.step_removed[1]) != blocker for r in rb)
    assert all(c == 0.0 for c in calls[1:])  # VB, RB: one compiled episode (policy is data)


def test_select_object_policies():
    info = FrameObjects(blocking=jnp.asarray([0.0, 5.0, 9.0, 0.5, 7.0]),
                        points=jnp.asarray([10, 10, 2, 10, 10]),
                        overlap=jnp.asarray([True, True, True, False, True]),
                        nearest=jnp.asarray([0.3, 0.5, 0.1, 0.2, 0.4]))
    active = jnp.asarray([True, True, True, True, False])
    pick = lambda pol, key=0, thr=1.0: select_object(  # noqa: E731
        jax.random.PRNGKey(key), info, active, POLICIES.index(pol), thr, 3)
    # VB: slot 2 is hidden (2 points), slot 4 is away: slot 1 has the largest visible score
    assert [int(x) for x in pick("VB")] == [1, 1]
    assert [int(x) for x in pick("VB", thr=6.0)] == [-1, 0]  # nothing above the threshold
    # NB and RB: visible, present, overlapping -> slots 0 and 1; NB takes the nearer, 0
    assert int(pick("NB")[0]) == 0
    assert {int(pick("RB", key=k)[0]) for k in range(20)} == {0, 1}
    none = select_object(jax.random.PRNGKey(0), info, jnp.zeros(5, bool), 1, 1.0, 3)
    assert [int(x) for x in none] == [-1, 0]


def test_ig_counts_visible_unknown_roi_voxels():
    """A free belief with an unknown ROI block straight ahead, optionally behind a wall."""
    shape = (10, 10, 10)
    labels = np.full(shape, FREE, np.int8)
    labels[6:8, 4:6, 4:6] = UNKNOWN
    roi = np.zeros(shape, bool)
    roi[6:8] = True
    state = lg.VoxelState(labels=jnp.asarray(labels), origin=jnp.zeros(3), voxel=0.1)
    cam = lg.CameraConfig(width=32, height=32, hfov_deg=40.0)
    toward = jnp.asarray([[-0.5, 0.5, 0.5, 0.65, 0.5, 0.5]])  # from -x, at the block
    away = jnp.asarray([[-0.5, 0.5, 0.5, -1.5, 0.5, 0.5]])
    n_toward = float(ig_gain(toward, state, roi, cam)[0])
    assert n_toward == 4  # the block's front face: 2 x 2 voxels (the rest is behind it)
    assert float(ig_gain(away, state, roi, cam)[0]) == 0
    walled = labels.copy()
    walled[3, :, :] = OCCUPIED
    state_w = state.replace(labels=jnp.asarray(walled))
    assert float(ig_gain(toward, state_w, roi, cam)[0]) == 0
    roi_none = np.zeros(shape, bool)
    assert float(ig_gain(toward, state, roi_none, cam)[0]) == 0


@pytest.mark.parametrize("name", ["ours", "S-VB"])
def test_shipped_net_on_another_grid_names_the_weights(name):
    """The shipped nets read the default 2 cm grid: on GRID (4 cm) the method is refused with
    the mismatch, the weight file and how to restore it."""
    from lgas_jax._src.planning.methods import resolve_scorer

    with pytest.raises(ValueError, match=r"expects a grid .*lgas_jax/weights/.*Restore"):
        resolve_scorer(get_method(name), None, GRID)
