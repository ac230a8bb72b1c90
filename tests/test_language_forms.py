"""Language a person uses beyond "<direction> the <object>": look-alikes singled out by
position or relation, compound directions, "between", parts of the shelf, follow-ups, and
error messages whose examples work on the scene at hand."""

from __future__ import annotations

import collections
import re

import jax
import numpy as np
import pytest

from lgas_jax._src.language import (
    FORMS, PromptError, Roi, ground_request, make_prompt, make_request, parse_prompt,
    parse_prompts, roi_from_prompt)
from lgas_jax._src.language.ground import scene_objects, scene_vocabulary
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.robot.session import SensingSession
from lgas_jax._src.scene import catalog
from lgas_jax._src.scene.scene import make_scene, sample_scenes
from lgas_jax._src.sensing.voxels import GridConfig
from lgas_jax._src.language.roi import ground_prompt
from lgas_jax._src.geometry.camera import CameraConfig

BACKENDS = ("spacy", "rules")
GRID = GridConfig(voxel=0.02, extent=(1.00, 1.40, 0.40))
ITEM = {it.name: i for i, it in enumerate(catalog.CATALOG)}
COLOR = {c: i for i, c in enumerate(catalog.COLOR_NAMES)}
N_SCENES, PER_SCENE = 48, 13


def _obj(name, color, pos, size):
    it = catalog.CATALOG[ITEM[name]]
    return dict(type=it.geom, size=size, pos=pos, item=ITEM[name], color=COLOR[color])


# no anchor coordinate or shelf middle on a voxel centre: float32 and float64 agree
LO, HI = (0.50, -0.40, 0.40), (1.21, 0.41, 0.75)


@pytest.fixture(scope="module")
def twins():
    """Three blue bottles (left, middle, right-and-back), a white mug next to the middle one,
    a red cereal box, a green ball and two red soda cans (front-left, back)."""
    return make_scene(LO, HI, [
        _obj("bottle", "blue", (0.70, 0.25, 0.50), (0.04, 0.10, 0.0)),        # 0
        _obj("bottle", "blue", (0.752, -0.05, 0.50), (0.04, 0.10, 0.0)),       # 1
        _obj("bottle", "blue", (1.00, -0.30, 0.50), (0.04, 0.10, 0.0)),       # 2
        _obj("mug", "white", (0.652, -0.15, 0.45), (0.04, 0.045, 0.0)),        # 3
        _obj("cereal box", "red", (0.951, 0.20, 0.49), (0.03, 0.06, 0.09)),   # 4
        _obj("ball", "green", (0.60, 0.05, 0.47), (0.06, 0.0, 0.0)),          # 5
        _obj("soda can", "red", (0.62, 0.33, 0.46), (0.032, 0.06, 0.0)),      # 6
        _obj("soda can", "red", (1.053, 0.10, 0.46), (0.032, 0.06, 0.0)),      # 7
    ])


def _with_twins(scene, rng, n):
    """Copy one object's item, colour and size onto n other active slots of its type."""
    act = np.flatnonzero(scene.active)
    types = np.asarray(scene.slot_types)
    for k in rng.permutation(act):
        same = [j for j in act if j != k and types[j] == types[k]]
        if len(same) >= n:
            b = rng.choice(same, size=n, replace=False)
            item, color, size, lying = (np.array(x) for x in (
                scene.obj_item, scene.obj_color, scene.obj_size, scene.obj_lying))
            item[b], color[b], size[b], lying[b] = item[k], color[k], size[k], lying[k]
            return scene.replace(obj_item=item, obj_color=color, obj_size=size,
                                 obj_lying=lying)
    return scene


@pytest.fixture(scope="module")
def scenes():
    """48 random scenes; every other one gets one or two extra look-alikes of an object."""
    batch = jax.tree_util.tree_map(np.asarray, sample_scenes(jax.random.key(5), n=N_SCENES))
    rng = np.random.default_rng(0)
    return [_with_twins(batch[i], rng, 1 + (i % 4 == 1)) if i % 2 else batch[i]
            for i in range(N_SCENES)]


@pytest.fixture(scope="module")
def corpus(scenes):
    """624 prompts over the 48 scenes, every form in turn (a form the scene cannot give, such
    as 'twin' without look-alikes, yields to another); answers from object positions."""
    items, key = [], jax.random.key(1)
    for i, scene in enumerate(scenes):
        for r in range(PER_SCENE):
            k = jax.random.fold_in(key, 100 * i + r)
            try:
                req = make_request(k, scene, forms=(FORMS[(i + r) % len(FORMS)],))
            except PromptError:
                req = make_request(k, scene)
            items.append((i, scene, req))
    return items


# ---- the corpus ------------------------------------------------------------------------------
def _accuracy(corpus, backend):
    cmds = parse_prompts([r.text for _, _, r in corpus], backend=backend, errors="return")
    wrong = []
    for (_, scene, req), cmd in zip(corpus, cmds):
        try:
            if isinstance(cmd, PromptError):
                raise cmd
            kind, anchors, dirs = ground_request(scene_objects(scene), cmd)
            if (kind, tuple(anchors), set(dirs)) != (req.kind, req.anchors, set(req.directions)):
                wrong.append((req.form, req.text, (kind, anchors, dirs), req[1:4]))
        except PromptError as err:
            wrong.append((req.form, req.text, str(err)))
    return 1 - len(wrong) / len(corpus), wrong


def test_corpus_size_and_variety(corpus):
    assert len(corpus) >= 600
    assert len({i for i, _, _ in corpus}) >= 40
    templates = {t for _, _, r in corpus for t in r.templates}
    assert len(templates) >= 40, sorted(templates)
    forms = collections.Counter(r.form for _, _, r in corpus)
    assert set(forms) == set(FORMS) and min(forms.values()) >= 40, forms
    assert forms["twin"] + forms["relation"] >= 100  # look-alikes singled out
    assert len({r.text for _, _, r in corpus}) > 550


def test_corpus_trained_pipeline_at_least_98_percent(corpus):
    acc, wrong = _accuracy(corpus, "spacy")
    assert acc >= 0.98, wrong[:10]


def test_corpus_fallback_at_least_95_percent(corpus):
    acc, wrong = _accuracy(corpus, "rules")
    assert acc >= 0.95, wrong[:10]


def test_make_request_answers_come_from_positions(corpus):
    """The generator's answers, re-derived here from obj_pos: a look-alike picked "the left"
    is the one furthest left (+y) of its colour and item by at least GEN_MARGIN."""
    from lgas_jax._src.language.prompts import GEN_MARGIN

    checked = 0
    for _, scene, req in corpus:
        if req.form != "twin" or "refer:left" not in req.templates[2]:
            continue
        slot = req.anchors[0]
        same = [k for k in np.flatnonzero(scene.active) if k != slot
                and scene.obj_item[k] == scene.obj_item[slot]
                and scene.obj_color[k] == scene.obj_color[slot]]
        assert same and all(scene.obj_pos[slot, 1] - scene.obj_pos[k, 1] >= GEN_MARGIN
                            for k in same)
        checked += 1
    assert checked >= 3


def test_make_prompt_learns_the_forms(twins):
    """make_prompt(forms=...) gives what roi_from_prompt gives as Roi.anchor / direction;
    without forms it is the paper's generator, unchanged."""
    assert make_prompt(jax.random.key(0), twins) == make_prompt(jax.random.key(0), twins)
    seen = set()
    for k in range(40):
        text, anchor, direction = make_prompt(jax.random.key(k), twins, forms=FORMS, grid=GRID)
        roi = roi_from_prompt(text, twins, GRID)
        assert (roi.anchor, roi.direction) == (anchor, direction), text
        seen.add(roi.kind)
    assert seen == {"object", "between", "shelf"}
    with pytest.raises(ValueError, match="forms"):
        make_request(jax.random.key(0), twins, forms=("limerick",))


# ---- referring expressions -------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("text, slot", [
    ("show me behind the left blue bottle", 0),
    ("show me behind the blue bottle on the left", 0),
    ("what is in front of the leftmost blue bottle?", 0),
    ("look behind the second blue bottle from the left", 1),
    ("left of the third blue bottle from the left", 2),
    ("show me behind the blue bottle on the right", 2),
    ("show me left of the blue bottle closest to me", 0),
    ("what is behind the blue bottle nearest the camera", 0),
    ("show me left of the blue bottle at the back", 2),
    ("show me behind the blue bottle next to the mug", 1),
    ("show me behind the bottle beside the white cup", 1),
    ("show me behind the blue bottle left of the mug", 1),
    ("show me left of the blue bottle behind the cereal box", 2),
    ("The blue bottle on the right is in the way. What is behind it?", 2),
    ("Do you see the red can at the back? Show me to the left of it.", 7),
    ("what sits ahead of the leftmost bottle?", 0),
    ("show me the area before the rightmost blue bottle", 2),
    ("show me behind the middle blue bottle", 1),
    ("show me behind the blue bottle in the middle", 1),
    ("left of the last blue bottle on the right", 2),
    ("show me behind the nearer red can", 6),
    ("show me behind the farther red can", 7),
    ("behind the red can closer to me", 6),
    ("what's behind the left-most blue bottle", 0),
    ("show me behind the blue bottle second from the left", 1),
    ("show me behind the blue bottle on the far left", 0),
    ("in front of the rightmost can", 7),
    ("what is to the left of the blue bottle which is in front of the cereal box", 0),
])
def test_referring_expressions_single_out_look_alikes(twins, backend, text, slot):
    roi = roi_from_prompt(text, twins, GRID, backend=backend)
    assert roi.anchor == slot and roi.kind == "object", text


@pytest.mark.parametrize("backend", BACKENDS)
def test_anchor_and_direction_stay_apart(twins, backend):
    cmd = parse_prompt("show me behind the blue bottle on the left", backend=backend)
    assert cmd.direction == "behind" and cmd.anchor_words == ("blue", "bottle")
    assert cmd.refs[0].select == ("left", 0)
    cmd = parse_prompt("show me in front of the can left of the mug", backend=backend)
    assert cmd.direction == "front" and cmd.refs[0].relation[0] == "left"
    assert cmd.refs[0].relation[1].words == ("mug",)


# ---- regions: synonyms, compounds, between, the shelf ---------------------------------------
def _numpy_mask(box, grid):
    lo, hi = np.asarray(LO, np.float64), np.asarray(HI, np.float64)
    origin = np.array([lo[0], (lo[1] + hi[1]) / 2 - grid.extent[1] / 2, lo[2]])
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in grid.shape], indexing="ij"), -1)
    c = origin + (idx + 0.5) * grid.voxel
    return np.all((c > lo) & (c < hi), -1) & np.all((c >= box[0]) & (c <= box[1]), -1)


def _expected_box(twins, kind, anchors, directions):
    """The region's box in NumPy from the definitions (roi.py's module docstring)."""
    lo, hi = np.asarray(LO, np.float64), np.asarray(HI, np.float64)
    pos = np.asarray(twins.obj_pos, np.float64)
    b = np.stack([lo, hi])
    if kind == "between":
        a, c = pos[anchors[0]], pos[anchors[1]]
        mid, half = (a + c) / 2, np.maximum(np.abs(a - c) / 2, 0.05)
        b[0, :2], b[1, :2] = np.maximum(mid - half, lo)[:2], np.minimum(mid + half, hi)[:2]
        return b
    side = {"left": (1, 0), "right": (1, 1), "behind": (0, 0), "front": (0, 1)}
    for d in directions:
        axis, row = side[d]
        b[row, axis] = pos[anchors[0], axis] if kind == "object" else (lo[axis] + hi[axis]) / 2
    return b


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("text, kind, anchors, directions", [
    ("What sits ahead of the ball?", "object", (5,), ("front",)),
    ("show me the area before the cereal box", "object", (4,), ("front",)),
    ("what is at the rear of the mug", "object", (3,), ("behind",)),
    ("show me behind and to the left of the mug", "object", (3,), ("behind", "left")),
    ("look back left of the mug", "object", (3,), ("behind", "left")),
    ("what is to the front right of the cereal box?", "object", (4,), ("front", "right")),
    ("show me to the right of and in front of the ball", "object", (5,), ("right", "front")),
    ("what is between the mug and the cereal box?", "between", (3, 4), ()),
    ("show me the gap in between the ball and the mug", "between", (5, 3), ()),
    ("show me the area between the two red cans", "between", (6, 7), ()),
    ("show me the back of the shelf", "shelf", (), ("behind",)),
    ("scan the left end of the shelf", "shelf", (), ("left",)),
    ("show me the back left corner of the shelf", "shelf", (), ("behind", "left")),
    ("what is in the front right corner?", "shelf", (), ("front", "right")),
    ("show me the whole shelf", "shelf", (), ()),
])
def test_regions_match_numpy(twins, backend, text, kind, anchors, directions):
    roi = roi_from_prompt(text, twins, GRID, backend=backend)
    assert (roi.kind, roi.anchors, set(roi.directions)) == (kind, anchors, set(directions))
    box = _expected_box(twins, kind, anchors, directions)
    np.testing.assert_allclose(np.asarray(roi.box), box, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(roi.mask), _numpy_mask(box, GRID))


# ---- follow-ups ------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_follow_ups_refer_to_the_last_request(twins, backend):
    first = roi_from_prompt("show me behind the left blue bottle", twins, GRID, backend=backend)
    assert first.anchor == 0
    roi = roi_from_prompt("now to its left", twins, GRID, backend=backend, after=first)
    assert (roi.anchor, roi.direction) == (0, "left")
    roi = roi_from_prompt("what about the cereal box?", twins, GRID, backend=backend,
                          after=first)
    assert (roi.anchor, roi.direction) == (4, "behind")
    both = roi_from_prompt("and behind the mug too", twins, GRID, backend=backend, after=first)
    mug = roi_from_prompt("behind the mug", twins, GRID, backend=backend)
    assert both.kind == "union" and both.anchors == (0, 3)
    np.testing.assert_array_equal(np.asarray(both.mask),
                                  np.asarray(first.mask) | np.asarray(mug.mask))
    can = roi_from_prompt("show me in front of the red soda can at the back", twins, GRID,
                          backend=backend)
    other = roi_from_prompt("the other one", twins, GRID, backend=backend, after=can)
    assert (can.anchor, other.anchor, other.direction) == (7, 6, "front")
    with pytest.raises(PromptError) as err:  # three blue bottles: "the other" is not one
        roi_from_prompt("the other one", twins, GRID, backend=backend, after=first)
    assert err.value.kind == "ambiguous" and set(err.value.candidates) == {1, 2}
    for text in ("now to its left", "the other one"):  # nothing to refer back to
        with pytest.raises(PromptError) as err:
            roi_from_prompt(text, twins, GRID, backend=backend)
        assert err.value.kind in ("no_anchor", "no_direction"), str(err.value)


def test_episode_api_takes_a_follow_up(twins):
    first, _ = ground_prompt("show me behind the left blue bottle", twins, GRID)
    roi, cmd = ground_prompt("now to its left", twins, GRID, after=first)
    assert isinstance(roi, Roi) and (roi.anchor, roi.direction) == (0, "left")
    assert cmd.refs[0].pronoun == "it"


def test_session_takes_a_follow_up(twins):
    cfg = SensingConfig(grid=GridConfig(voxel=0.04))
    s = SensingSession(twins.shelf_lo, twins.shelf_hi, CameraConfig(width=80, height=45),
                       cfg=cfg, scorenet=False)
    pos = np.asarray(twins.obj_pos)
    dets = [dict(id=10 + k, label=label, centre=pos[k]) for k, label in enumerate(
        ["blue bottle", "blue bottle", "blue bottle", "white mug", "red cereal box",
         "green ball", "red soda can", "red soda can"])]
    roi = s.set_prompt("show me behind the blue bottle next to the mug", dets)
    assert roi.anchor == 11
    roi = s.set_prompt("now to its left", dets)
    assert (roi.anchor, roi.direction) == (11, "left")
    roi = s.set_prompt("in front of the red soda can on the left", dets)
    assert roi.anchor == 16
    roi = s.set_prompt("the other one", dets)
    assert (roi.anchor, roi.direction) == (17, "front")
    roi = s.set_prompt("what is between the mug and the cereal box?", dets)
    assert roi.kind == "between" and roi.anchors == (13, 14)
    with pytest.raises(PromptError) as err:
        s.set_prompt("show me behind the blue bottle", dets)
    assert err.value.kind == "ambiguous" and "(slot 10)" in str(err.value)


# ---- errors that lead somewhere ---------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_ambiguous_look_alikes_are_listed_by_position(twins, backend):
    with pytest.raises(PromptError) as err:
        roi_from_prompt("show me behind the blue bottle", twins, GRID, backend=backend)
    msg = str(err.value)
    assert err.value.kind == "ambiguous" and set(err.value.candidates) == {0, 1, 2}
    assert "the blue bottle on the left (slot 0)" in msg and "(slot 2)" in msg
    assert 'e.g. "show me behind the left blue bottle"' in msg
    with pytest.raises(PromptError) as err:
        roi_from_prompt("show me to the side of the mug", twins, GRID, backend=backend)
    assert err.value.kind == "unsupported_direction" and "which side" in str(err.value)
    with pytest.raises(PromptError) as err:
        roi_from_prompt("show me above the mug", twins, GRID, backend=backend)
    assert "between two objects" in str(err.value) and "behind" in str(err.value)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("text, kind", [
    ("to the left of the mug and the ball", "multiple_anchors"),
    ("show me the middle of the shelf", "unsupported_direction"),
    ("show me what is behind the mug and to its left", "multiple_directions"),
    ("show me left and right of the ball", "multiple_directions"),
    ("show me behind the bigger red can", "ambiguous"),  # the two cans are the same size
])
def test_refused_rather_than_misread(twins, backend, text, kind):
    with pytest.raises(PromptError) as err:
        roi_from_prompt(text, twins, GRID, backend=backend)
    assert err.value.kind == kind, str(err.value)


_EXAMPLE = re.compile(r'e\.g\. "([^"]+)"')
BAD = ["", "show me the moon", "above the ball", "show me beside the mug", "behind it",
       "look to the side of the box", "behind the toaster",
       "behind the ball and left of the mug",
       "left and right of the ball", "🙂🤖", "Zeig mir, was hinter der Dose ist", "the other one",
       "x" * 2000, "show me behind the cylinder", "show me behind the box",
       "show me behind the second ball from the left", "the leftmost toaster",
       "to the left of the mug and the ball", "show me the middle of the shelf",
       "between the two mugs"]


def test_every_suggested_example_works_on_its_scene(scenes, twins):
    """Each example a message suggests parses and grounds on the scene it was made for: to
    one of the candidates when the message is about several, else with a non-empty ROI."""
    checked = 0
    for scene in [twins] + scenes[:12]:
        objs = scene_objects(scene)
        groups = collections.Counter((o.color, o.item.name) for o in objs)
        alike = [f"show me behind the {c} {n}" for (c, n), k in groups.items() if k > 1]
        for text in BAD + alike:
            try:
                roi_from_prompt(text, scene, GRID)
                continue
            except PromptError as err:
                examples = _EXAMPLE.findall(str(err))
                assert examples, str(err)
                for ex in examples:
                    cmd = parse_prompt(ex, vocabulary=scene_vocabulary(scene))
                    kind, anchors, _ = ground_request(objs, cmd)
                    if err.kind == "ambiguous":  # says which one, in the user's direction
                        assert anchors[0] in err.candidates, (text, ex)
                    else:  # a prompt that works here
                        assert roi_from_prompt(ex, scene, GRID).num_voxels > 0
                    checked += 1
    assert checked >= 100
