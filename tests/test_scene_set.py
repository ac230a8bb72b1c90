"""The evaluation's scene set: the acceptance rule that keeps scenes which need manipulation
(paper §III-E), its fixed dense viewpoints, and the set's determinism."""

import jax
import numpy as np
import pytest

from lgas_jax._src.evaluation import scene_set
from lgas_jax._src.language import roi_box, roi_mask
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.scene.catalog import BOX
from lgas_jax._src.scene.scene import SceneConfig, make_scene

LO, HI = (0.40, -0.40, 0.40), (0.95, 0.40, 0.68)


def _shelf(wall: bool):
    """A shelf with a small box at the back and, with ``wall``, a row of cereal-box-sized
    packets across the opening, 26 cm tall under a 28 cm top, 8 mm apart."""
    objs = [dict(type=BOX, size=(0.04, 0.03, 0.05), pos=(0.85, 0.0, 0.45))]
    if wall:
        y = -0.394 + 0.095
        while y + 0.095 <= 0.394:
            objs.append(dict(type=BOX, size=(0.095, 0.0325, 0.13), pos=(0.44, y, 0.53),
                             quat=(np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4))))
            y += 0.198
    return make_scene(LO, HI, objs)


def test_dense_views_are_fixed_and_stand_in_front_of_the_opening():
    sc = _shelf(True)
    box = roi_box(sc, 0, 3)  # in front of the small box
    v = np.asarray(scene_set.dense_views(sc, box))
    n = (len(scene_set.DENSE_STANDOFFS) * scene_set.DENSE_COLUMNS * len(scene_set.DENSE_LEVELS)
         * len(scene_set.DENSE_AIMS))
    assert v.shape == (n, 6)
    p, f = v[:, :3], v[:, 3:]
    assert (p[:, 0] < LO[0]).all() and (p[:, 0] >= LO[0] - 0.45).all()
    assert ((p[:, 1:] >= np.asarray(LO[1:])) & (p[:, 1:] <= np.asarray(HI[1:]))).all()
    assert ((f > np.asarray(LO)) & (f < np.asarray(HI))).all()
    np.testing.assert_array_equal(v, np.asarray(scene_set.dense_views(sc, box)))


@pytest.mark.slow  # one compile of 120 renders and view IKs: about a minute on 2 CPU cores
def test_needs_manipulation_tells_a_walled_roi_from_an_open_one():
    cfg = SensingConfig()
    verdict = {}
    for wall in (False, True):
        sc = _shelf(wall)
        box = roi_box(sc, 0, 3)  # in front of the small box at the back: the row's side
        mask = roi_mask(sc, box, cfg.grid)
        cov, best, n_ok = (float(x) for x in scene_set.dense_views_coverage(sc, box, mask, cfg))
        assert 0.0 <= best <= cov <= 1.0 and n_ok > 0
        verdict[wall] = cov
    # open: the views alone cover it, the rule rejects it; walled: kept
    assert verdict[False] >= cfg.c_max, verdict
    assert verdict[True] < cfg.c_max - scene_set.DENSE_MARGIN, verdict


@pytest.mark.slow  # dense views on ~12 candidate scenes
def test_evaluation_scenes_keep_their_places_and_repeat():
    cfg = SensingConfig()
    k_scene, k_prompt = jax.random.split(jax.random.PRNGKey(5))
    scfg = SceneConfig()
    a_scenes, a_tasks, a = scene_set.evaluation_scenes(k_scene, k_prompt, scfg, 8, cfg)
    b_scenes, b_tasks, b = scene_set.evaluation_scenes(k_scene, k_prompt, scfg, 8, cfg)
    assert [t.prompt for t in a_tasks] == [t.prompt for t in b_tasks]
    np.testing.assert_array_equal(np.asarray(a_scenes.obj_pos), np.asarray(b_scenes.obj_pos))
    assert all(c < cfg.c_max for c in a["dense_coverage"]) and len(a_tasks) == 8
    assert [t.index for t in a_tasks] == list(range(8))
    assert a["candidates"] == 8 + a["rejected_views"] + a["rejected_prompt"]
    plain, plain_tasks, _ = scene_set.evaluation_scenes(k_scene, k_prompt, scfg, 8, cfg,
                                                        rule=False)
    for place, (blk, i) in enumerate(a["source"]):
        if blk == 0:  # a kept scene of the plain set stays in its place with its prompt
            assert i == place and a_tasks[place].prompt == plain_tasks[place].prompt
            np.testing.assert_array_equal(np.asarray(a_scenes.obj_pos[place]),
                                          np.asarray(plain.obj_pos[place]))
