"""Scene sampler: paper ranges, determinism, batching, placement, invalid configs."""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lgas_jax._src.scene import catalog
from lgas_jax._src.scene.mjcf import scene_to_mjcf
from lgas_jax._src.scene.scene import (SHELF_PART_NAMES, SceneConfig, default_scene, quat_to_mat,
                                 sample_scene, sample_scenes, scene_from_dict, scene_to_dict)


def test_paper_ranges(scenes):
    size = np.asarray(scenes.shelf_hi - scenes.shelf_lo)
    lo = np.asarray(scenes.shelf_lo)
    assert np.all((size[:, 0] >= 0.50) & (size[:, 0] <= 1.00))  # depth
    assert np.all((size[:, 1] >= 0.70) & (size[:, 1] <= 1.40))  # width
    assert np.all((size[:, 2] >= 0.25) & (size[:, 2] <= 0.40))  # height
    assert np.all((lo[:, 0] >= 0.30) & (lo[:, 0] <= 0.70))  # front face from the base
    assert np.all((lo[:, 2] >= 0.30) & (lo[:, 2] <= 0.60))  # bottom above the floor
    n = np.asarray(scenes.active.sum(-1))
    assert np.all((n >= 10) & (n <= 20))
    assert np.asarray(scenes.obj_lying)[np.asarray(scenes.active)].mean() > 0.05


def test_same_key_same_scene_and_batch_equals_loop(scenes):
    keys = jax.random.split(jax.random.PRNGKey(20261213), 20)
    for i in (0, 7, 19):
        one = sample_scene(keys[i])
        for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(scenes[i])):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    other = sample_scene(keys[1])
    assert not np.allclose(np.asarray(other.obj_pos), np.asarray(scenes[0].obj_pos))


def _invalid(scenes):
    from lgas_jax._src.scene.physics import check_valid

    bad = {}
    for i in range(scenes.active.shape[0]):
        problems = check_valid(scenes[i])
        if problems:
            bad[i] = problems
    return bad


def test_scenes_are_physically_valid(scenes):
    """MuJoCo distances on the export (mj_geomDistance): no object 2 mm into another, a board,
    the top or a wall; each one on the board. Also the seed whose boxes stood 8.6 and 21 mm
    through the top in the first generator (a box laid on its side taller than the shelf)."""
    from lgas_jax._src.scene.physics import check_valid

    assert _invalid(scenes) == {}
    assert check_valid(sample_scene(jax.random.PRNGKey(770015))) == []
    assert _invalid(sample_scenes(jax.random.PRNGKey(38), n=64)) == {}


@pytest.mark.slow  # ~1,000 MuJoCo exports: about a minute on 2 cores
def test_a_thousand_seeds_are_physically_valid():
    scenes = sample_scenes(jax.random.PRNGKey(2026), n=1000)
    bad = _invalid(scenes)
    assert bad == {}, f"{len(bad)} invalid scenes, e.g. {next(iter(bad.items()))}"


def test_validity_check_finds_what_is_wrong():
    """The check is no rubber stamp: a box through the top, two objects inside each other and
    one floating above the board are each reported."""
    from lgas_jax._src.scene.physics import check_valid
    from lgas_jax._src.scene.scene import make_scene

    lo, hi = (0.5, -0.4, 0.4), (1.1, 0.4, 0.7)

    def box(x, y, hz, z=None):
        return dict(type=catalog.BOX, size=(0.04, 0.04, hz), pos=(x, y, 0.4 + hz if z is None
                                                                 else z))
    assert check_valid(make_scene(lo, hi, [box(0.7, 0.0, 0.1), box(0.9, 0.2, 0.1)])) == []
    through_top = check_valid(make_scene(lo, hi, [box(0.7, 0.0, 0.16)]))
    assert any("penetrates shelf_top by 20.0 mm" in p for p in through_top), through_top
    inside = check_valid(make_scene(lo, hi, [box(0.7, 0.0, 0.1), box(0.75, 0.0, 0.1)]))
    assert any("obj_0 penetrates obj_1" in p for p in inside), inside
    floating = check_valid(make_scene(lo, hi, [box(0.7, 0.0, 0.1, z=0.52)]))
    assert any("does not rest on the board (gap 20.0 mm)" in p for p in floating), floating


def test_objects_stand_as_on_a_home_shelf(scenes):
    """Boxes face the robot with their broad side; what cannot stand (a marker) lies; what
    stands fits under the top (test_scenes_are_physically_valid); large objects stand."""
    tab = catalog.catalog_tables()
    act = np.asarray(scenes.active)
    item = np.asarray(scenes.obj_item)
    lying = np.asarray(scenes.obj_lying)
    rot = np.asarray(quat_to_mat(scenes.obj_quat))
    types = np.asarray(scenes.slot_types)[None].repeat(act.shape[0], 0)
    box = act & (types == catalog.BOX)
    # local x (the broad side) runs along the shelf's width, within the yaw jitter
    assert np.all(np.abs(rot[..., 1, 0][box]) > np.cos(np.deg2rad(11)))
    assert np.all(lying[act & ~tab["can_stand"][item]])
    assert not np.any(lying[act & (types == catalog.SPHERE)])
    large = act & tab["large"][item]
    assert lying[large].mean() < 0.25  # the view blockers stand (a thermos always lies)


def test_objects_inside_and_not_interpenetrating(scenes):
    """MuJoCo's own collision detection on the export finds no object-object penetration."""
    for i in range(scenes.active.shape[0]):
        s = scenes[i]
        m = mujoco.MjModel.from_xml_string(scene_to_mjcf(s))
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        for c in d.contact[: d.ncon]:
            n1, n2 = m.geom(c.geom1).name, m.geom(c.geom2).name
            assert c.dist > -2e-4, f"scene {i}: {n1} penetrates {n2} by {-c.dist:.4f} m"
        from lgas_jax._src.scene.physics import contained
        assert bool(contained(s, tol=1e-4))


def test_large_objects_toward_the_front(scenes):
    large = catalog.catalog_tables()["large"][np.asarray(scenes.obj_item)]
    act = np.asarray(scenes.active)
    rel = (np.asarray(scenes.obj_pos[..., 0]) - np.asarray(scenes.shelf_lo[:, None, 0])) / \
        np.asarray(scenes.shelf_hi[:, None, 0] - scenes.shelf_lo[:, None, 0])
    assert rel[act & large].mean() < rel[act & ~large].mean() - 0.1


def _front_row_fill(scenes):
    """Per scene: the width the objects standing at the opening cover, over the interior's."""
    from lgas_jax._src.scene.scene import rest_extents

    out = []
    for i in range(scenes.batch_shape[0]):
        sc = scenes[i]
        ex, ey, _ = (np.asarray(a) for a in rest_extents(jnp.asarray(sc.slot_types), sc.obj_size,
                                                         sc.obj_lying))
        q = np.asarray(sc.obj_quat)
        yaw = 2 * np.arctan2(q[:, 3], q[:, 0])
        c, s = np.abs(np.cos(yaw)), np.abs(np.sin(yaw))
        hx, hy = c * ex + s * ey, s * ex + c * ey
        lo, hi = np.asarray(sc.shelf_lo), np.asarray(sc.shelf_hi)
        front = np.asarray(sc.active) & (np.asarray(sc.obj_pos)[:, 0] - hx < lo[0] + 0.02)
        out.append((2 * hy[front]).sum() / (hi[1] - lo[1]))
    return np.asarray(out)


def test_front_row_spans_the_opening_whatever_the_count(scenes):
    # the tall large items are stocked first: a front row across the opening even on a shelf of
    # 10 objects (with the count alone deciding, front_span=0, 1 in 4 of 200 front rows covered
    # less than 72% of the width, 1 in 20 less than 53%; now 1 in 20 less than 75%)
    fill = _front_row_fill(scenes)
    assert np.median(fill) >= 0.8 and np.mean(fill >= 0.7) >= 0.9, fill.round(2)


def test_catalog_has_what_the_paper_needs():
    shapes = {it.shape for it in catalog.CATALOG}
    colors = {c for it in catalog.CATALOG for c in it.colors}
    assert "cylinder" in shapes and {"pink", "purple", "green"} <= colors
    assert {True, False} == {it.large for it in catalog.CATALOG}
    assert len({it.name for it in catalog.CATALOG}) == len(catalog.CATALOG)


def test_default_scene_is_fixed_and_round_trips():
    s = default_scene()
    assert int(s.active.sum()) == 17
    again = scene_from_dict(scene_to_dict(s))
    for a, b in zip(jax.tree_util.tree_leaves(s), jax.tree_util.tree_leaves(again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_mjcf_names_and_geometry():
    s = default_scene()
    m = mujoco.MjModel.from_xml_string(scene_to_mjcf(s))
    names = {m.geom(i).name for i in range(m.ngeom)}
    assert set(SHELF_PART_NAMES) <= names
    for k in np.flatnonzero(np.asarray(s.active)):
        g = m.geom(f"obj_{k}")
        np.testing.assert_allclose(g.size[:2], np.asarray(s.obj_size[k])[:2] *
                                   (np.array([1, 0]) if s.slot_types[k] == catalog.SPHERE else 1),
                                   atol=1e-6)
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.geom_xpos[g.id], np.asarray(s.obj_pos[k]), atol=1e-6)


_FIELDS = ["shelf_width", "shelf_height", "shelf_depth", "shelf_distance", "shelf_elevation"]


@settings(max_examples=40, deadline=None)
@given(field=st.sampled_from(_FIELDS),
       bad=st.sampled_from([(-0.5, 1.0), (0.0, 1.0), (math.nan, 1.0), (1.0, math.inf),
                            (1.2, 0.8), (1.0,), "wide"]))
def test_invalid_ranges_raise_naming_the_field(field, bad):
    with pytest.raises(ValueError, match=field):
        SceneConfig(**{field: bad})


@pytest.mark.parametrize("n, why", [((0, 5), "num_objects"), ((5, 2), "num_objects"),
                                    ((10, 60), "num_objects"), ((1.5, 3), "num_objects")])
def test_invalid_object_counts(n, why):
    with pytest.raises(ValueError, match=why):
        SceneConfig(num_objects=n)


def test_more_objects_than_fit_on_the_floor():
    with pytest.raises(ValueError, match="num_objects"):
        SceneConfig(num_objects=(20, 24), shelf_width=(0.3, 0.3), shelf_depth=(0.3, 0.3),
                    shelf_height=(0.25, 0.4))


def test_small_config_samples():
    cfg = SceneConfig(num_objects=(3, 3))
    s = sample_scenes(jax.random.PRNGKey(1), cfg, 4)
    assert np.all(np.asarray(s.active.sum(-1)) == 3)
    with pytest.raises(ValueError):
        sample_scenes(jax.random.PRNGKey(1), cfg, 0)


def test_catalog_sizes_are_the_household_objects():
    """Published outer sizes (YCB) in MuJoCo half sizes, within the catalog's spread."""
    by_name = {it.name: it for it in catalog.CATALOG}
    for name, full in (("cracker box", (0.158, 0.060, 0.210)), ("pringles can", (0.075, 0.250)),
                       ("soup can", (0.066, 0.101)), ("sugar box", (0.089, 0.038, 0.175)),
                       ("tuna can", (0.085, 0.033)), ("tennis ball", (0.065,))):
        mid = catalog.nominal_size(by_name[name])
        np.testing.assert_allclose(mid[:len(full)], np.asarray(full) / 2, rtol=1e-3)
    # the names and colours are words a person says
    words = {w for it in catalog.CATALOG for w in it.name.split()}
    assert words <= {"cereal", "cracker", "box", "bottle", "pringles", "can", "jar", "ball",
                     "thermos", "soda", "mug", "spice", "tea", "gelatin", "tennis", "orange",
                     "banana", "marker", "sugar", "bleach", "mustard", "coffee", "soup", "tuna",
                     "pudding", "meat", "apple", "lemon"}
    assert {c for it in catalog.CATALOG for c in it.colors} <= set(catalog.COLOR_NAMES)


def test_catalog_graspable_fractions_per_gripper():
    """can_hold of the grippers' presets on each item at its published size, in its usual pose:
    the Franka Hand's 80 mm leaves out what is wider than 8 cm every way (softball 96 mm,
    coffee can 102 mm, tuna can 85 mm); the 140 mm stroke holds everything; the 30 mm suction
    cup finds no face on the thin round things (marker, banana, lemon)."""
    from lgas_jax._src.scene.gripper import GRIPPER_NAMES, can_hold, gripper

    missed = {}
    for name in GRIPPER_NAMES:
        g = gripper(name)
        rows = catalog.holdable(g)
        assert [r[0] for r in rows] == [it.name for it in catalog.CATALOG]
        for (item, ok, why), it in zip(rows, catalog.CATALOG):
            assert (ok, why) == can_hold(g, it.geom, catalog.nominal_size(it),
                                         not it.can_stand)
        missed[name] = {item for item, ok, _ in rows if not ok}
        assert catalog.graspable_fraction(g) == pytest.approx(1 - len(missed[name]) / len(rows))
    assert missed["franka_hand"] == {"ball", "coffee can", "tuna can"}
    assert missed["long_stroke"] == set()
    assert missed["suction"] == {"marker", "banana", "lemon"}
