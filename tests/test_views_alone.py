"""Scenes where moving the camera is not enough (paper §III-E, §IV): measured, not assumed.

The Oracle -- true coverage from the simulator, the best viewpoint scorer there is -- with
removals off (``max_removals_per_view=0``), the usual 8 viewpoints and the overview integrated,
on the scenes and prompts ``lgas evaluate`` draws (bench/views_alone.py): the evaluation's scene
set (``evaluation.scene_set``: rows stocked across the opening, ROIs at least 10 cm deep, and the
acceptance rule ``needs_manipulation``), and the sampled scenes without the rule. And the other
side: with ideal manipulation ours must still succeed, so the rate is not bought with ROIs that
nothing could reveal.
"""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "bench"))

from views_alone import measure  # noqa: E402

# The target: views alone reach c_max on at most 5% of the evaluation's scenes (measured: 1 of
# 200, bench/results/views_alone.json; the previous generator 57 of 200, the first 141).
TARGET = 0.05
# Without the acceptance rule (the scenes as sampled): 13 of 200; this bound (about 2 standard
# errors over it) keeps the generator's own rate from rising unnoticed.
WITHOUT_RULE_BOUND = 0.10


@pytest.fixture(scope="module")
def views_alone():
    # 200 Oracle episodes and the replacements' (~10%): ~30 min on 2 loaded CPU cores
    return measure(200, seed=0, log=False)


@pytest.mark.slow
def test_views_alone_reach_c_max_on_at_most_5_percent(views_alone):
    assert views_alone["views_alone_rate"] <= TARGET, views_alone["views_alone_rate"]


@pytest.mark.slow
def test_views_alone_rate_without_the_rule_stays_low(views_alone):
    rate = views_alone["without_rule"]["views_alone_rate"]
    assert rate <= WITHOUT_RULE_BOUND, rate


@pytest.mark.slow  # 40 + 40 episodes and the rule on ~43 scenes: minutes on 2 CPU cores
def test_ideal_manipulation_still_succeeds():
    out = measure(40, seed=0, ideal=40, log=False)  # 98 of 100 in the committed run
    assert out["ideal_success_rate"] >= 0.9, out["ideal_success_rate"]
