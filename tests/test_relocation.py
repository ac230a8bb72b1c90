"""Relocation of removed objects inside the shelf (arm/placement.py, episode.py).

Physical validity is checked with C MuJoCo on the scene_to_mjcf export: no interpenetration
over 2 mm, every object inside the interior and on the board, a relocated object at rest over
200 simulation steps, the arm's place configurations free of contacts. Episodes use the small
settings of test_pipeline.py (4 cm voxels, a 40x24 camera) and the net-free "Random" method, so
one compile serves the seeded episodes (the full shelf, without the arm, needs a second). The
staging option is exercised by test_robot.py (its replays run with relocation="staging").
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import lgas_jax as lg
from lgas_jax._src.arm.grasp import GraspConfig, grasp_candidates, grasp_choice, tcp_forward
from lgas_jax._src.evaluation.runner import run_episode
from lgas_jax._src.language.roi import roi_for
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.arm.placement import (PlacementConfig, find_placement, object_boxes,
                                         spot_tests)
from lgas_jax._src.data.datagen import SampleConfig, take_object
from lgas_jax._src.scene.catalog import BOX
from lgas_jax._src.scene.mjcf import scene_to_mjcf
from lgas_jax._src.scene.physics import contained, settle_mujoco
from lgas_jax._src.scene.scene import make_scene, side_table
from lgas_jax._src.sensing.labels import FREE
from lgas_jax._src.sensing.views import initial_viewpoint

from lgas_jax._src.arm.robot_time import RobotTimeModel

# robot time from straight joint segments: these tests check the episodes, not the planner
FAST_ROBOT = RobotTimeModel(plan_motions=False)

GRID = lg.GridConfig(voxel=0.04)
# Scenes with free floor to put objects on: 6-10 small objects, none stocked in rows along the
# opening (the default scenes' rows leave the views no observed free floor in front of an ROI)
SPARSE = lg.SceneConfig(num_objects=(6, 10), large_fraction=0.0)
CAM = lg.CameraConfig(width=40, height=24)
CFG = SensingConfig(
    c_max=0.95, max_views=2, max_removals_per_view=3, min_block_score=0.25, grid=GRID, cam=CAM,
    arm=lg.ArmConfig(relocation="shelf"))  # the board only: every removal here is a relocation on the board
RANDOM = lg.load_method("Random", dict(mpc=lg.MPCConfig(num_uniform=32, iterations=1,
                                                         num_samples=16, num_elites=8)))


def _penetrations(scene, arm_q=None, skip=()):
    """Contacts of MuJoCo's collision detection on the export: [(name1, name2, depth m)] of
    those deeper than 0 (arm_q: also the arm at these joint angles; skip: geom names left
    out)."""
    m = mujoco.MjModel.from_xml_string(scene_to_mjcf(scene, arm=arm_q is not None))
    d = mujoco.MjData(m)
    if arm_q is not None:
        for i, q in enumerate(arm_q):
            d.qpos[m.jnt_qposadr[m.joint(f"joint{i + 1}").id]] = q
    mujoco.mj_forward(m, d)
    out = []
    for c in d.contact[: d.ncon]:
        n1, n2 = m.geom(c.geom1).name, m.geom(c.geom2).name
        if n1 in skip or n2 in skip:
            continue
        if arm_q is not None and not (n1.startswith("arm") or n2.startswith("arm")):
            continue
        out.append((n1, n2, -c.dist))
    return out


def _check_physical(scene, tag, moved=()):
    """Item-3 validity of one Scene: no interpenetration over 2 mm, every active object inside
    the interior and resting on the board, the ``moved`` slots at rest for 200 steps."""
    deep = [p for p in _penetrations(scene) if p[2] > 2e-3]
    assert not deep, (tag, deep)
    assert bool(contained(scene, tol=1e-4)), tag
    lo, _ = (np.asarray(a) for a in object_boxes(scene))
    act = np.asarray(scene.active)
    floor = float(scene.shelf_lo[2])
    np.testing.assert_allclose(lo[act, 2], floor, atol=2e-4, err_msg=tag)  # on the board
    if len(moved):
        after, _ = settle_mujoco(scene, steps=200)
        shift = np.linalg.norm(np.asarray(after.obj_pos - scene.obj_pos)[list(moved)], axis=-1)
        assert np.all(shift < 5e-3), (tag, shift)


@jax.jit
def _relocate_all(key, scene, state, view, roi_box):
    """Every object the arm can grasp now, each relocated on its own (the others in place)."""
    gcfg = GraspConfig()
    grasps = grasp_candidates(jax.random.fold_in(key, 1), scene, gcfg)
    can, q, opening = grasp_choice(grasps, scene, scene.active, gcfg)
    slots = jnp.arange(scene.num_slots)

    def one(s, arm):
        return find_placement(jax.random.fold_in(key, s), scene, s, q[s], state, view, roi_box,
                              PlacementConfig(), arm, opening=opening[s])

    return (can, q, jax.vmap(lambda s: one(s, gcfg))(slots),
            jax.vmap(lambda s: one(s, None))(slots))


@pytest.fixture(scope="module")
def relocations():
    """Six random scenes with 6-10 objects (the paper's 10-20 leave the overview almost no
    observed free floor), the belief of the overview and two views from the shelf's front
    corners, an ROI behind a random object, and a placement for every graspable object."""
    scenes = lg.sample_scenes(jax.random.PRNGKey(5), SPARSE, n=6)
    out = []
    for i in range(6):
        sc = scenes[i]
        view = initial_viewpoint(sc, CFG.views)
        state = lg.init_grid(sc, GRID)
        lo, hi = np.asarray(sc.shelf_lo), np.asarray(sc.shelf_hi)
        mid = (lo + hi) / 2
        for y in (0.0, lo[1] + 0.1, hi[1] - 0.1):
            v = np.asarray(view).copy()
            v[1], v[3:] = y, mid
            _, state = lg.observe(sc, state, jnp.asarray(v, jnp.float32), CAM)
        anchor = int(np.flatnonzero(np.asarray(sc.active))[i % 3])
        roi = roi_for(sc, anchor, "behind", GRID)
        can, q, place, free = _relocate_all(jax.random.PRNGKey(i), sc, state, view, roi.box)
        out.append((sc, state, view, roi, np.asarray(can), q,
                     *(jax.tree_util.tree_map(np.asarray, p) for p in (place, free))))
    return out


def _check_spot(sc, state, roi, k, pos, tag):
    """A spot pos (3,) for object k: physically valid, outside the ROI, observed free."""
    moved = sc.replace(obj_pos=sc.obj_pos.at[k].set(pos))
    _check_physical(moved, tag, moved=[k])
    lo, hi = (np.asarray(a)[k] for a in object_boxes(moved))
    r_lo, r_hi = np.asarray(roi.box)
    assert np.any((hi <= r_lo) | (lo >= r_hi)), tag
    assert pos[2] == pytest.approx(float(sc.obj_pos[k, 2]))  # height and orientation kept
    # observed free: every voxel whose centre is in the object's box, bottom layer aside
    v, org = state.voxel, np.asarray(state.origin)
    centres = [org[ax] + (np.arange(n) + 0.5) * v for ax, n in enumerate(state.labels.shape)]
    sel = [(c >= lo[ax]) & (c <= hi[ax]) for ax, c in enumerate(centres)]
    sel[2][0] = False
    assert np.all(np.asarray(state.labels)[np.ix_(*sel)] == FREE), tag
    return moved


def test_placements_are_physically_valid_and_observed_free(relocations):
    """Every object of six scenes, searched without the reach test (module doc)."""
    n_ok = n_try = 0
    for i, (sc, state, view, roi, _, _, _, free) in enumerate(relocations):
        for k in np.flatnonzero(np.asarray(sc.active)):
            n_try += 1
            if free.ok[k]:
                n_ok += 1
                _check_spot(sc, state, roi, k, free.pos[k], (i, k))
    assert n_ok >= 5, (n_ok, n_try)


def test_reachable_placements_have_a_contact_free_place_pose(relocations):
    """Objects the arm can grasp: the place pose is the pick's moved by the offset, and MuJoCo
    finds no contact of the arm there (the carried object in the fingers aside)."""
    n_ok = n_try = 0
    for i, (sc, state, view, roi, can, q_pick, place, free) in enumerate(relocations):
        for k in np.flatnonzero(can):
            n_try += 1
            assert free.valid[k] == place.valid[k]  # the same spots, before the reach test
            if not place.ok[k]:
                continue
            n_ok += 1
            moved = _check_spot(sc, state, roi, k, place.pos[k], (i, k))
            off = place.pos[k] - np.asarray(sc.obj_pos[k])
            for j in range(2):
                want = np.asarray(tcp_forward(q_pick[k, j]))
                got = np.asarray(tcp_forward(place.q[k, j]))
                np.testing.assert_allclose(got[:3, 3], want[:3, 3] + off, atol=3e-3)
                np.testing.assert_allclose(got[:3, :3], want[:3, :3], atol=0.05)
                assert not [c for c in _penetrations(moved, place.q[k, j], skip=(f"obj_{k}",))
                            if c[2] > 1e-3], (i, k, j)
    assert n_try >= 3 and n_ok >= 1, (n_ok, n_try)


def test_training_situations_take_objects_as_the_episode_does(relocations):
    """Data generation's relocation situations (``data.datagen.take_object``): the object
    stands at a valid board spot, else leaves the shelf ("shelf_or_staging"), always leaves
    ("staging"), or stays where it was ("shelf" without a spot); the others never move."""
    take = jax.jit(take_object, static_argnames="cfg")
    modes = {m: SampleConfig(relocation=m) for m in ("shelf_or_staging", "staging", "shelf")}
    placed = 0
    for i, (sc, state, view, roi) in enumerate(r[:4] for r in relocations):
        for k in np.flatnonzero(np.asarray(sc.active))[:4]:
            key = jax.random.PRNGKey(100 + i)
            got = {m: take(key, sc, int(k), state, view, roi.box, cfg=c)
                   for m, c in modes.items()}
            others = np.arange(sc.num_slots) != k
            for m, g in got.items():
                np.testing.assert_array_equal(np.asarray(g.obj_pos)[others],
                                              np.asarray(sc.obj_pos)[others])
                np.testing.assert_array_equal(np.asarray(g.active)[others],
                                              np.asarray(sc.active)[others])
            assert not bool(got["staging"].active[k])
            board, shelf = got["shelf_or_staging"], got["shelf"]
            assert bool(shelf.active[k])
            np.testing.assert_array_equal(board.obj_pos[k], shelf.obj_pos[k])
            if bool(board.active[k]):
                placed += 1
                _check_spot(sc, state, roi, k, np.asarray(board.obj_pos[k]), (i, k))
            else:
                np.testing.assert_array_equal(shelf.obj_pos[k], sc.obj_pos[k])
    assert placed >= 3, placed


def test_no_free_space_means_no_placement(relocations):
    """Clear the belief to unknown: no spot is observed free, so none is valid."""
    i = next(i for i, r in enumerate(relocations) if r[-1].ok.any())
    sc, state, view, roi = relocations[i][:4]
    k = int(np.flatnonzero(relocations[i][-1].ok)[0])  # an object with a spot
    key = jax.random.fold_in(jax.random.PRNGKey(i), k)  # the fixture's candidates
    unknown = state.replace(labels=jnp.where(state.labels == FREE, 0, state.labels
                                             ).astype(jnp.int8))
    _, valid, _, _ = spot_tests(key, sc, k, unknown, roi.box, PlacementConfig())
    assert not bool(valid.any())
    _, valid, _, _ = spot_tests(key, sc, k, state, roi.box, PlacementConfig())
    assert bool(valid.any())


@pytest.fixture(scope="module")
def episodes():
    """Five seeded episodes of the Random method with relocation on the board only, on
    scenes of 6-10 objects (with the paper's 10-20 and this small grid, few objects can be
    grasped and placed: so they would rarely exercise a relocation)."""
    assert CFG.relocation == "shelf"
    scenes = lg.sample_scenes(jax.random.PRNGKey(5), SPARSE, n=5)
    out = []
    for i in range(5):
        sc = scenes[i]
        text, _, _ = lg.make_prompt(jax.random.PRNGKey(100 + i), sc, grid=GRID)
        out.append((sc, text, run_episode(jax.random.PRNGKey(7 + i), sc, text, RANDOM, cfg=CFG,
                                          images=False, robot=FAST_ROBOT)))
    return out


@pytest.mark.slow  # one episode compile: minutes on 2 shared cores
def test_every_step_of_an_episode_is_physically_valid(episodes):
    relocated = 0
    for i, (sc, _, res) in enumerate(episodes):
        moved_in_view: dict = {}
        for s in range(len(res.removed)):
            scene_s = res.scene_at(s)
            k, vi = int(res.removed[s]), int(res.step_view[s])
            if k < 0:  # a new viewpoint: everything restored exactly
                for f in ("obj_pos", "obj_quat", "active"):
                    np.testing.assert_array_equal(getattr(scene_s, f), getattr(sc, f))
                moved_in_view = {}
                continue
            moved_in_view[k] = True
            assert bool(scene_s.active[k])  # relocated, still there, occluding
            _check_physical(scene_s, (i, s), moved=list(moved_in_view))
            relocated += 1
        assert len(res.placements) == res.objects_moved
        for p in res.placements:
            assert p["to"] is not None and not np.allclose(p["to"], p["from"])
    assert relocated >= 1


@pytest.mark.slow  # one episode compile: minutes on 2 shared cores
def test_relocated_objects_occlude_and_are_rendered(episodes):
    """The record's images are the scene_at renders: the relocated object is seen where it was
    put, not where it stood."""
    for sc, _, res in episodes:
        for p in res.placements:
            s = p["step"]
            view = res.views[res.step_view[s]]
            seg = np.asarray(lg.render(res.scene_at(s), view, CAM).seg)
            gone = np.asarray(lg.render(res.scene_at(s).with_active(
                res.scene_at(s).active.at[p["slot"]].set(False)), view, CAM).seg)
            # the object is in the image where it stands, or hidden there by others
            assert (seg == p["slot"]).any() or np.array_equal(seg, gone)


@pytest.mark.slow  # one episode compile: minutes on 2 shared cores
def test_same_seed_same_episode(episodes):
    sc, text, res = episodes[0]
    again = run_episode(jax.random.PRNGKey(7), sc, text, RANDOM, cfg=CFG,
                        images=False, robot=FAST_ROBOT)
    for a, b in zip(jax.tree_util.tree_leaves(res.record), jax.tree_util.tree_leaves(again.record)):
        np.testing.assert_array_equal(a, b)


def _packed_shelf():
    """A 0.5 x 0.7 m shelf whose floor is tiled with 9 cm boxes 1 cm apart: no free spot."""
    lo, hi = np.array([0.45, -0.35, 0.40]), np.array([0.95, 0.35, 0.70])
    objs = []
    for x in np.arange(lo[0] + 0.055, hi[0] - 0.04, 0.10):
        for y in np.arange(lo[1] + 0.055, hi[1] - 0.04, 0.10):
            h = 0.06 + 0.04 * ((len(objs) * 7) % 3)
            objs.append(dict(type=BOX, size=(0.045, 0.045, h), pos=(x, y, lo[2] + h),
                             color=len(objs) % 5))
    return make_scene(lo, hi, objs)


@pytest.mark.slow  # one episode compile: minutes on 2 shared cores
def test_full_shelf_objects_stay_and_the_episode_ends():
    sc = _packed_shelf()
    assert bool(contained(sc, tol=1e-4))
    roi = roi_for(sc, 12, "behind", GRID)
    cfg = CFG.replace(arm=CFG.arm.replace(grasp=None))  # any visible object may be chosen: the search is what fails
    res = run_episode(jax.random.PRNGKey(3), sc, roi, RANDOM, cfg=cfg,
                      images=False, robot=FAST_ROBOT)
    rec = res.record
    assert res.unique_viewpoints >= 1 and not res.success
    assert res.objects_moved == 0 and res.placements == []
    assert int(rec.place_tries) > 0 and res.placement_failures == int(rec.place_tries)
    assert rec.place_refused.any()
    for s in range(len(res.removed)):
        np.testing.assert_array_equal(res.scene_at(s).obj_pos, sc.obj_pos)
    # the default, "shelf_or_staging": with no spot on the board, objects go to the side table
    staged = run_episode(jax.random.PRNGKey(3), sc, roi, RANDOM,
                         cfg=cfg.replace(arm=cfg.arm.replace(relocation="shelf_or_staging")),
                         images=False,
                         robot=FAST_ROBOT)
    assert staged.objects_moved > 0
    assert all(p["where"] == "table" and p["to"] is not None for p in staged.placements)
    lo, hi = (np.asarray(a) for a in side_table(sc))
    for p in staged.placements:  # on the side table, present, its footprint on the top
        at = staged.scene_at(p["step"])
        assert bool(at.active[p["slot"]])
        assert np.all(p["to"][:2] >= lo[:2]) and np.all(p["to"][:2] <= hi[:2])


def test_bad_relocation_settings():
    with pytest.raises(ValueError, match="relocation must be one of"):
        lg.ArmConfig(relocation="floor")
    with pytest.raises(ValueError, match="num_reach"):
        PlacementConfig(num_candidates=4, num_reach=8)
    with pytest.raises(ValueError, match="PlacementConfig.gap"):
        PlacementConfig(gap=-0.1)
    with pytest.raises(ValueError, match="GraspConfig.pull must be"):
        GraspConfig(pull=-0.01)
    with pytest.raises(ValueError, match="SensingConfig.arm must be"):
        SensingConfig(arm=GraspConfig())
    with pytest.raises(ValueError, match="GraspConfig.down_deg"):
        GraspConfig(down_deg=90.0)


def _table_scene_penetrations(scene):
    """Contacts deeper than 2 mm between objects, boards and the side table (no arm)."""
    return [p for p in _penetrations(scene) if p[2] > 2e-3]


def test_side_table_places_are_valid_reached_and_free_in_mujoco():
    """Objects the arm can grasp on the default scene, each carried to the side table: the
    spot is on the table top, the object there is at rest in MuJoCo (no contact over 2 mm,
    settled within 5 mm in 200 steps), and the arm's pre-place and place poses are free of
    contacts in MuJoCo (the carried object aside) with the fingers at the grasp's opening."""
    from lgas_jax._src.arm.placement import find_table_place, turn_quat

    sc = lg.default_scene()
    gcfg = GraspConfig()
    grasps = jax.jit(grasp_candidates)(jax.random.PRNGKey(0), sc, gcfg)
    can, q, opening = (np.asarray(a) for a in grasp_choice(grasps, sc, sc.active, gcfg))
    lo, hi = (np.asarray(a) for a in side_table(sc))
    f = jax.jit(lambda key, s, q_s, w: find_table_place(key, sc, s, q_s, PlacementConfig(),
                                                        gcfg, opening=w))
    placed = 0
    for k in np.flatnonzero(can):
        place = jax.tree_util.tree_map(np.asarray, f(jax.random.PRNGKey(int(k)), int(k),
                                                     jnp.asarray(q[k]), float(opening[k])))
        if not place.ok:
            continue
        placed += 1
        assert bool(place.table)
        quat = np.asarray(turn_quat(sc.obj_quat[k], float(place.turn)))
        moved = sc.replace(obj_pos=sc.obj_pos.at[k].set(place.pos),
                           obj_quat=sc.obj_quat.at[k].set(quat))
        assert np.all(place.pos[:2] >= lo[:2]) and np.all(place.pos[:2] <= hi[:2])
        assert not _table_scene_penetrations(moved), k
        after, _ = settle_mujoco(moved, steps=200)
        assert np.linalg.norm(np.asarray(after.obj_pos[k] - moved.obj_pos[k])) < 5e-3, k
        m = mujoco.MjModel.from_xml_string(scene_to_mjcf(moved, arm=True,
                                                         opening=float(opening[k])))
        d = mujoco.MjData(m)
        for j in range(2):
            for i in range(7):
                d.qpos[m.jnt_qposadr[m.joint(f"joint{i + 1}").id]] = place.q[j, i]
            mujoco.mj_forward(m, d)
            for c in d.contact[: d.ncon]:
                n1, n2 = m.geom(c.geom1).name, m.geom(c.geom2).name
                if f"obj_{k}" in (n1, n2) or not (n1.startswith("arm") or n2.startswith("arm")):
                    continue
                assert c.dist > -1e-3, (k, j, n1, n2, c.dist)
    assert placed >= 1, can.sum()
