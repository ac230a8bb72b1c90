"""The registry of sensing methods (paper §V baselines, plus IG, Oracle and Random).

A method is one entry: its viewpoint scorer for GMM-MPC (a builder of scorers.py, or its own),
its object-removal policy (a name of removal.POLICIES) and its own settings, ``default_config``
(a ``MethodConfig``: GMM-MPC budget, scoring camera, IG step, trunk dtype). As in
mujoco_playground's registry, ``load(name, overrides)`` gives the entry with its config changed;
``register`` adds one from outside the package. ``method_table`` turns the methods of a run into
the data of ONE episode program: the distinct planners (scorer + net + config) as a static table
the episode switches over, and each method as two indices into it (``episode.MethodIndex``).

    ours    RS-VB   ROI-ScoreNet + blocking score (the paper's method)
    RS-RB           ROI-ScoreNet + random object overlapping the ROI's view
    RS-NB           ROI-ScoreNet + nearest visible object overlapping the ROI's view
    S-VB            whole-scene ScoreNet + blocking score
    S-NB            whole-scene ScoreNet + nearest object
    IG              volumetric information gain (ray casting through the belief) + blocking score
    Oracle          true coverage from the simulator + blocking score (an upper bound)
    Random          a random feasible viewpoint + blocking score (a floor)

IG, Oracle and Random plan with the smaller ``config.CHEAP_MPC`` budget, the learned methods
with the episode's ``SensingConfig.mpc``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Callable

import jax.numpy as jnp

from lgas_jax._src.models.checkpoint import (WEIGHT_FILES, WeightsNotFoundError, load_scorenet,
                                             restore_hint)
from lgas_jax._src.models.nets import NetConfig, init_variables, make_net
from lgas_jax._src.models.predict import grid_mismatch
from lgas_jax._src.planning.config import CHEAP_MPC, IG_CAMERA, ORACLE_CAMERA, MethodConfig
from lgas_jax._src.planning.episode import MethodIndex
from lgas_jax._src.planning.removal import POLICIES
from lgas_jax._src.planning.scorers import SCORE_FUNCTIONS, Scorer


@dataclass(frozen=True)
class Method:
    """One registry entry.

    name: registry key; scorer: a score-function builder (``scorers.SCORE_FUNCTIONS`` or one
    of the same signature); removal: a name of ``removal.POLICIES``; default_config: the
    method's own ``MethodConfig``; net: the trained net it needs ("roi" / "scene"), or None;
    paper: one of the paper's Table I rows; description: one line for the CLI's help.
    """

    name: str
    scorer: Callable
    removal: str
    default_config: MethodConfig = field(default_factory=MethodConfig)
    net: str | None = None
    paper: bool = False
    description: str = ""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"a method needs a name, got {self.name!r}")
        if not callable(self.scorer):
            raise ValueError(f"method {self.name!r}: scorer must be a score-function builder")
        if self.removal not in POLICIES:
            raise ValueError(f"method {self.name!r}: removal must be one of {POLICIES}, got "
                             f"{self.removal!r}")
        if self.net not in (None, "roi", "scene"):
            raise ValueError(f"method {self.name!r}: net must be None, 'roi' or 'scene'")
        if not isinstance(self.default_config, MethodConfig):
            raise ValueError(f"method {self.name!r}: default_config must be a MethodConfig")

    @property
    def net_kind(self) -> str | None:
        """Which trained net it needs ("roi" / "scene"), or None."""
        return self.net

    @property
    def policy(self) -> int:
        """Its removal policy as data: the index into removal.POLICIES."""
        return POLICIES.index(self.removal)


_CHEAP = MethodConfig(mpc=CHEAP_MPC)
METHODS: dict[str, Method] = {}
ALIASES = {"RS-VB": "ours"}


def register(method: Method) -> Method:
    """Add ``method`` to the registry (a name taken raises: ``load`` + overrides changes one)."""
    if not isinstance(method, Method):
        raise TypeError(f"register takes a Method, got {type(method).__name__}")
    if method.name in METHODS or method.name in ALIASES:
        raise ValueError(f"method {method.name!r} is registered already")
    METHODS[method.name] = method
    return method


def unregister(name: str) -> None:
    """Remove a method added with ``register`` (tests that register a toy method)."""
    METHODS.pop(name)


for _m in (
        Method("ours", SCORE_FUNCTIONS["roi"], "VB", net="roi", paper=True,
               description="RS-VB: ROI-ScoreNet viewpoints, blocking-score removal"),
        Method("RS-RB", SCORE_FUNCTIONS["roi"], "RB", net="roi", paper=True,
               description="ROI-ScoreNet viewpoints, random removal"),
        Method("RS-NB", SCORE_FUNCTIONS["roi"], "NB", net="roi", paper=True,
               description="ROI-ScoreNet viewpoints, nearest-object removal"),
        Method("S-VB", SCORE_FUNCTIONS["scene"], "VB", net="scene", paper=True,
               description="ScoreNet viewpoints, blocking-score removal"),
        Method("S-NB", SCORE_FUNCTIONS["scene"], "NB", net="scene", paper=True,
               description="ScoreNet viewpoints, nearest-object removal"),
        Method("IG", SCORE_FUNCTIONS["ig"], "VB", _CHEAP.replace(score_cam=IG_CAMERA),
               description="volumetric information gain viewpoints, blocking-score removal"),
        Method("Oracle", SCORE_FUNCTIONS["oracle"], "VB",
               _CHEAP.replace(score_cam=ORACLE_CAMERA),
               description="true coverage from the simulator (upper bound), blocking-score "
                           "removal"),
        Method("Random", SCORE_FUNCTIONS["random"], "VB", _CHEAP,
               description="random feasible viewpoints, blocking-score removal")):
    register(_m)

# The paper's Table I (100 scenes): SR %, objects moved, viewpoints, time (s) as (mean, std).
PAPER_TABLE = {
    "ours": (93, (2.69, 1.72), (2.79, 2.42), (61.3, 44.4)),
    "RS-RB": (66, (3.62, 3.54), (6.60, 3.67), (265.11, 190.35)),
    "RS-NB": (65, (4.78, 2.03), (4.16, 1.46), (145.54, 62.93)),
    "S-VB": (60, (4.68, 1.61), (4.25, 1.46), (152.59, 58.76)),
    "S-NB": (58, (4.84, 1.83), (4.39, 1.48), (159.40, 61.89)),
}


def get_method(name) -> Method:
    """The registry entry for ``name`` ("RS-VB" is an alias of "ours"); a Method is itself."""
    if isinstance(name, Method):
        return name
    key = ALIASES.get(name, name) if isinstance(name, str) else name
    if key not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose one of {list(METHODS)} "
                         f"(alias: RS-VB = ours)")
    return METHODS[key]


def default_config(name) -> MethodConfig:
    """The registered ``MethodConfig`` of method ``name``."""
    return get_method(name).default_config


def load(name, overrides: dict | None = None) -> Method:
    """The entry of ``name`` with ``overrides`` ({MethodConfig field: value}) applied to its
    config (an unknown field raises, naming the fields)."""
    m = get_method(name)
    if not overrides:
        return m
    fields = set(MethodConfig.__dataclass_fields__)
    bad = set(overrides) - fields
    if bad:
        raise ValueError(f"method {m.name!r}: unknown settings {sorted(bad)}; a MethodConfig "
                         f"has {sorted(fields)}")
    return Method(m.name, m.scorer, m.removal, m.default_config.replace(**overrides), m.net,
                  m.paper, m.description)


def help_lines() -> str:
    """One "name: description" per registered method (the CLI's help text)."""
    return "; ".join(f"{n}: {m.description}" if m.description else n for n, m in METHODS.items())


def untrained_scorenet(kind: str, grid_shape: tuple, voxel: float, key=None):
    """(net, variables) of a randomly initialised net of the default architecture for a grid
    (tests, CPU smoke runs before trained weights ship)."""
    import jax

    net = make_net(kind, NetConfig(grid_shape=tuple(grid_shape), voxel=float(voxel)))
    key = jax.random.PRNGKey(0) if key is None else key
    return net, init_variables(net, key)


def resolve_scorer(method: Method, nets: dict | None, grid, allow_untrained: bool = False):
    """(Scorer, variables) for ``method``.

    nets: optional {"roi": (net, variables), "scene": (net, variables)} overriding the shipped
    weights; otherwise ``load_scorenet`` loads them from lgas_jax/weights/. With
    ``allow_untrained`` a missing weight file gives a random-initialised net and a warning
    (the results then say nothing about the method). grid: the SensingConfig's GridConfig.
    """
    kind = method.net_kind
    if kind is None:
        return Scorer(fn=method.scorer, config=method.default_config), {}
    shipped = not (nets is not None and kind in nets)
    if not shipped:
        net, variables = nets[kind]
    else:
        try:
            net, variables = load_scorenet(kind)
        except WeightsNotFoundError:
            if not allow_untrained:
                raise
            warnings.warn(f"no trained {kind!r} ScoreNet weights are shipped; method "
                          f"{method.name!r} runs with an UNTRAINED random net", stacklevel=3)
            net, variables = untrained_scorenet(kind, grid.shape, grid.voxel)
    why = grid_mismatch(net, grid)
    if why is not None:
        raise ValueError(f"method {method.name!r}, {kind!r} net: {why}"
                         + (f" (the net of lgas_jax/weights/{WEIGHT_FILES[kind]}.json; if that "
                            f"is not the shipped file: {restore_hint(kind)})" if shipped else ""))
    return Scorer(fn=method.scorer, net=net, config=method.default_config), variables


@dataclass(frozen=True)
class MethodTable:
    """The methods of one run as the data of one episode program.

    scorers: the distinct planners (static: the episode's ``lax.switch`` table); variables:
    each planner's net variables ({} for the unlearned ones), in the same order; index:
    {method name: MethodIndex}; methods: the entries, in the run's order.
    """

    scorers: tuple
    variables: tuple
    index: dict
    methods: tuple

    def variables_of(self, name: str):
        """The net variables method ``name`` plans with (for fingerprints)."""
        return self.variables[int(self.index[name].scorer)]


def method_table(methods, nets: dict | None, grid, allow_untrained: bool = False) -> MethodTable:
    """The ``MethodTable`` of ``methods`` (names or Method entries). Methods with the same
    scorer, net and config share one planner (ours, RS-RB and RS-NB: one ROI-ScoreNet branch)."""
    chosen = tuple(get_method(m) for m in methods)
    scorers, variables, index, seen = [], [], {}, {}
    for m in chosen:
        scorer, var = resolve_scorer(m, nets, grid, allow_untrained)
        key = (scorer, m.net_kind)
        if key not in seen:
            seen[key] = len(scorers)
            scorers.append(scorer)
            variables.append(var)
        index[m.name] = MethodIndex(scorer=jnp.int32(seen[key]), policy=jnp.int32(m.policy))
    return MethodTable(tuple(scorers), tuple(variables), index, chosen)
