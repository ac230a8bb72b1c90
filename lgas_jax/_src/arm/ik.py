"""Inverse kinematics for viewpoints: put the wrist camera at p, looking at f.

A viewpoint fixes 5 numbers of the camera pose (centre and optical axis); roll is free. The
solver is damped least squares (Levenberg-Marquardt) on 7 weighted residuals: the centre
error (3), the optical axis minus the wanted direction (3; the difference, not a cross
product, so the reversed axis is no solution), and a small-weight roll term that pulls the
camera's x axis level (the roll-free look-at the renderer images; the pull never blocks a
solution, ``ok`` ignores roll). The step is dq = J^T (J J^T + mu I)^-1 (-e), a 7x7 Cholesky
solve written out over the batch, joints clipped into their limits after each step.
Restarts: a few forward-looking postures (``SEEDS``) and random ones; the best collision-free
solution within tolerance wins.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from lgas_jax._src.arm import collision as col
from lgas_jax._src.arm import kinematics as kin
from lgas_jax._src.scene import arm_model as am
from lgas_jax._src.scene.arm_model import IKConfig
from lgas_jax._src.scene.gripper import Gripper

# residual weights: centre (m), optical axis (m per unit of direction error), roll
_W_AXIS, _W_ROLL = 0.2, 0.02
_DAMPING = 1e-4

# Forward-looking postures, restarts begin here: view_ik solutions for a level camera at
# (0.35, 0, 0.75), one at (0.35, 0, 0.9) looking 45 degrees down, and cameras at (0.4, +-0.3,
# 0.8) looking down into a shelf toward (1.2, +-0.1, 0.4), and two for a low camera near the
# base (0.25, 0, 0.53) looking 10 degrees down (a near shelf's overview, hard from the others)
SEEDS = np.asarray([
    (0.0, -0.912, 0.0, -2.656, 0.0, 3.314, 0.785),
    (0.0, -0.689, 0.0, -1.676, 0.0, 1.772, 0.785),
    (-0.429, -0.713, 0.807, -1.860, -0.211, 2.249, 1.578),
    (0.547, -0.801, -0.840, -1.864, 0.044, 2.263, 0.100),
    (0.065, -1.148, 0.065, -2.552, 2.843, 3.432, 1.140),
    (0.011, -1.412, -0.087, -3.065, -0.268, 3.118, -2.174),
], np.float32)


def _look_frame(p, f):
    """Target axes of the roll-free look-at camera (right, down, forward) as 3-lists."""
    fw = [f[k] - p[k] for k in range(3)]
    n = jnp.sqrt(kin.dot3(fw, fw))
    fw = [v / jnp.maximum(n, 1e-9) for v in fw]
    right = [fw[1], -fw[0], jnp.zeros_like(fw[0])]  # forward x world up
    n = jnp.sqrt(right[0] ** 2 + right[1] ** 2)
    level = n > 1e-6
    right = [jnp.where(level, right[0] / jnp.maximum(n, 1e-9), 0.0),
             jnp.where(level, right[1] / jnp.maximum(n, 1e-9), 1.0), right[2]]
    return right, kin.cross3(fw, right), fw


def _residual_jacobian(qs, p, right, down, fw, gripper, w_roll=_W_ROLL):
    """Residuals e (6 arrays) and Jacobian columns (7 x 6 arrays) at joint angles qs."""
    frames = kin.body_frames(qs, gripper)
    rot, pos = kin.camera_frame(frames, gripper)
    z = [rot[k][2] for k in range(3)]
    x = [rot[k][0] for k in range(3)]
    e = ([pos[k] - p[k] for k in range(3)]
         + [_W_AXIS * (z[k] - fw[k]) for k in range(3)] + [w_roll * kin.dot3(x, down)])
    cols = []
    for i in range(am.NUM_JOINTS):  # joint i turns body i + 1 about its z axis
        r_i, o_i = frames[i + 1]
        axis = [kin._full(r_i[k][2], qs[0]) for k in range(3)]
        lever = [pos[k] - o_i[k] for k in range(3)]
        dz, dx = kin.cross3(axis, z), kin.cross3(axis, x)
        cols.append(kin.cross3(axis, lever) + [_W_AXIS * v for v in dz]
                    + [w_roll * kin.dot3(dx, down)])
    return e, cols


def _cholesky_solve(a, b):
    """Solve a x = b for a symmetric positive definite n x n (nested lists of arrays)."""
    n = len(b)
    low = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = a[i][j]
            for k in range(j):
                s = s - low[i][k] * low[j][k]
            low[i][j] = jnp.sqrt(jnp.maximum(s, 1e-12)) if i == j else s / low[j][j]
    y = []
    for i in range(n):
        s = b[i]
        for k in range(i):
            s = s - low[i][k] * y[k]
        y.append(s / low[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        s = y[i]
        for k in range(i + 1, n):
            s = s - low[k][i] * x[k]
        x[i] = s / low[i][i]
    return x


def _lm_step(q, p, right, down, fw, gripper, w_roll=_W_ROLL):
    """One damped least-squares step for joint angles q (7, N)."""
    qs = [q[i] for i in range(am.NUM_JOINTS)]
    e, cols = _residual_jacobian(qs, p, right, down, fw, gripper, w_roll)
    mu = _DAMPING + 0.1 * sum(v * v for v in e)  # more damping far from the goal
    m = len(e)
    jjt = [[sum(cols[k][i] * cols[k][j] for k in range(am.NUM_JOINTS))
            + (mu if i == j else 0.0) for j in range(m)] for i in range(m)]
    y = _cholesky_solve(jjt, [-v for v in e])
    dq = [sum(cols[k][i] * y[i] for i in range(m)) for k in range(am.NUM_JOINTS)]
    q = jnp.stack([q[k] + dq[k] for k in range(am.NUM_JOINTS)])
    return jnp.clip(q, kin.Q_LOWER[:, None], kin.Q_UPPER[:, None])


def solve_views(q0, views, iterations: int, gripper: Gripper | None = None,
                w_roll: float = _W_ROLL):
    """LM from q0 (N, 7) toward views (N, 6) -> (q (N, 7), centre error (N,), axis error (N,)
    in radians), the camera mounted on ``gripper`` (None: default); w_roll: the weight of the
    level-roll pull (0: roll left where the start has it)."""
    p = [views[:, k] for k in range(3)]
    right, down, fw = _look_frame(p, [views[:, 3 + k] for k in range(3)])
    q = jax.lax.fori_loop(0, iterations,
                          lambda _, q: _lm_step(q, p, right, down, fw, gripper, w_roll), q0.T)
    rot, pos = kin.camera_frame(kin.body_frames([q[i] for i in range(am.NUM_JOINTS)], gripper),
                                gripper)
    err_p = jnp.sqrt(sum((pos[k] - p[k]) ** 2 for k in range(3)))
    cos = sum(rot[k][2] * fw[k] for k in range(3))
    return q.T, err_p, jnp.arccos(jnp.clip(cos, -1.0, 1.0))


def seeds(key, n: int, restarts: int):
    """(n, R, 7) start postures: SEEDS first, then uniform random ones within the limits."""
    fixed = SEEDS[:restarts]
    k = restarts - fixed.shape[0]
    rnd = jax.random.uniform(key, (n, max(k, 0), am.NUM_JOINTS), minval=kin.Q_LOWER,
                             maxval=kin.Q_UPPER)
    return jnp.concatenate([jnp.broadcast_to(jnp.asarray(fixed), (n,) + fixed.shape), rnd], 1)


def view_ik_unchecked(key, views, scene, state=None, cfg: IKConfig | None = None,
                      objects: bool = True, gripper: Gripper | None = None):
    """``view_ik`` without input checks, for use inside jit; objects=False: collision with the
    shelf boards and the arm itself only (the shelf as if empty)."""
    cfg = IKConfig() if cfg is None else cfg
    restarts, tol_pos, tol_deg = cfg.restarts, cfg.tol_pos, cfg.tol_deg
    views = jnp.asarray(views, jnp.float32)
    n = views.shape[0]
    q0 = seeds(key, n, restarts).reshape(n * restarts, am.NUM_JOINTS)
    rep = jnp.repeat(views, restarts, axis=0)
    # the random starts keep their own roll (no level pull): the hand then comes out turned
    # other ways round, which clears a board beside the camera where the level hand would not
    fixed = min(restarts, SEEDS.shape[0])
    w_roll = jnp.tile(jnp.asarray([_W_ROLL] * fixed + [cfg.random_roll] * (restarts - fixed),
                                  jnp.float32), n)
    q, err_p, err_a = solve_views(q0, rep, cfg.iterations, gripper, w_roll)
    if cfg.refine:
        # Most misses reach the pose with the hand's palm or fingers on a board next to the
        # camera: the level-roll pull puts the hand the same way round each time. The roll is
        # free (``ok`` ignores it), so restart from the most accurate solution of each view
        # with the hand turned (joint 7 by a quarter or half turn) and the other joints shaken
        # by refine_sigma, for refine_iterations steps without the roll pull; these solves join
        # the candidates.
        acc = (err_p + 0.1 * err_a).reshape(n, restarts)
        best = q.reshape(n, restarts, am.NUM_JOINTS)[jnp.arange(n), acc.argmin(1)]
        k_ref = jax.random.fold_in(key, 0x5EF)
        shake = cfg.refine_sigma * jax.random.normal(k_ref, (n, cfg.refine, am.NUM_JOINTS))
        turns = np.asarray([math.pi / 2, -math.pi / 2, math.pi, -math.pi], np.float32)
        turn = np.resize(turns, cfg.refine)
        shake = shake.at[:, :, 6].set(turn + 0.25 * shake[:, :, 6])
        q1 = best[:, None] + shake
        # a turn past joint 7's limit goes the other way round
        q7 = q1[..., 6]
        q7 = jnp.where(q7 > kin.Q_UPPER[6], q7 - 2 * math.pi,
                       jnp.where(q7 < kin.Q_LOWER[6], q7 + 2 * math.pi, q7))
        q1 = jnp.clip(q1.at[..., 6].set(q7), kin.Q_LOWER, kin.Q_UPPER)
        q1, e1p, e1a = solve_views(q1.reshape(n * cfg.refine, am.NUM_JOINTS),
                                   jnp.repeat(views, cfg.refine, axis=0),
                                   cfg.refine_iterations, gripper, w_roll=0.0)
        cat = lambda a, b, d: jnp.concatenate(  # noqa: E731  per view: restarts, then shakes
            [a.reshape((n, restarts) + d), b.reshape((n, cfg.refine) + d)], 1).reshape(
            (-1,) + d)
        q, err_p, err_a = cat(q, q1, (am.NUM_JOINTS,)), cat(err_p, e1p, ()), cat(err_a, e1a, ())
        restarts = restarts + cfg.refine
    # one collision test for every candidate (the belief test erodes the free space per call)
    hit = col.collision_unchecked(q, scene, state, cfg.probe_spacing, objects, gripper)
    good = (err_p <= tol_pos) & (err_a <= math.radians(tol_deg)) & ~hit
    cost = jnp.where(good, err_p + 0.1 * err_a, jnp.inf).reshape(n, restarts)
    # fall back to the most accurate (even if infeasible) when no restart succeeds
    fallback = (err_p + 0.1 * err_a).reshape(n, restarts)
    pick = jnp.where(jnp.isfinite(cost.min(1)), cost.argmin(1), fallback.argmin(1))
    q = q.reshape(n, restarts, am.NUM_JOINTS)[jnp.arange(n), pick]
    return q, good.reshape(n, restarts).any(1)


def _check_views(views):
    a = np.asarray(views)
    if a.ndim not in (1, 2) or a.shape[-1] != 6:
        raise ValueError(f"views must have shape (B, 6) or (6,): camera position p then look-at "
                         f"point f, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("views hold NaN or inf; pass finite positions in metres")
    if np.any(np.linalg.norm(a[..., 3:] - a[..., :3], axis=-1) < 1e-6):
        raise ValueError("a view's look-at point equals its camera position; move f away from p")


def view_ik(key, views, scene, state=None, cfg: IKConfig | None = None,
            gripper: Gripper | None = None):
    """Joint angles that put the wrist camera at p looking at f: views (B, 6) -> (q (B, 7),
    ok (B,)), with ``gripper`` on the flange (None: the default preset; its camera mount and
    collision capsules count).

    ok: a restart reached the centre within cfg.tol_pos and the axis within cfg.tol_deg,
    inside the joint limits, and ``arm_in_collision`` (true geometry when state is None, the
    belief test otherwise) is False there. Where ok is False, q is the most accurate attempt.
    One jitted batched solve; the same key gives the same answer.
    """
    if not isinstance(views, jax.core.Tracer):
        _check_views(views)
    if scene.batch_shape:
        raise ValueError(f"view_ik takes one scene, got a batch of shape {scene.batch_shape}; "
                         "index it first (scenes[i])")
    single = jnp.ndim(views) == 1
    v = jnp.atleast_2d(jnp.asarray(views, jnp.float32))
    q, ok = _view_ik_jit(key, v, scene, state, IKConfig() if cfg is None else cfg,
                         gripper=kin.resolve(gripper))
    return (q[0], ok[0]) if single else (q, ok)


_view_ik_jit = jax.jit(view_ik_unchecked, static_argnames=("cfg", "objects", "gripper"))
