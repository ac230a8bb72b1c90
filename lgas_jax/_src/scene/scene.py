"""Randomized shelf scenes (paper §IV): the shelf box, object slots, and the batched sampler.

A scene is written for ONE shelf; a batch is the same pytree with a leading axis
(``sample_scenes``). Object slots have a static primitive type (MJX keeps ``geom_type`` static
across a batch); ``active`` says which slots hold an object in this scene.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lgas_jax._src.runtime.checks import check_number
from lgas_jax._src.scene import catalog
from lgas_jax._src.scene.catalog import BOX, CAPSULE, CYLINDER, SPHERE

# Clearances (m): between footprints, to the walls, and above the tallest object.
_GAP = 0.008
_WALL_GAP = 0.006
_HEAD_ROOM = 0.012
_CANDIDATES = 256  # placement tries per object, evaluated in one vectorized batch


def _check_range(name: str, value, lo_ok: float = 0.0, integer: bool = False):
    if not (isinstance(value, tuple) and len(value) == 2):
        raise ValueError(f"SceneConfig.{name} must be a (min, max) tuple, got {value!r}")
    a, b = value
    for v in (a, b):
        if integer and not (isinstance(v, (int, np.integer)) and not isinstance(v, bool)):
            raise ValueError(f"SceneConfig.{name} must hold integers, got {value!r}")
        if not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
            raise ValueError(f"SceneConfig.{name} must hold finite numbers, got {value!r}")
        if v < lo_ok or (not integer and v <= 0 and lo_ok == 0.0):
            raise ValueError(f"SceneConfig.{name} must be positive, got {value!r}")
    if a > b:
        raise ValueError(f"SceneConfig.{name}: min {a} is larger than max {b}")


@struct.dataclass
class SceneConfig:
    """Ranges of the randomized shelf (paper §IV). Lengths in metres.

    shelf_width/height/depth: interior size; shelf_distance: front face from the robot base
    (+x); shelf_elevation: interior bottom above the floor; num_objects: inclusive range;
    slot_types: primitive type of each object slot (static, see module doc);
    lying_prob: chance that an object that may both stand and lie is placed lying (objects that
    cannot stand, or do not fit under the top standing, always lie);
    front_fraction: large objects go into this front part of the depth, in rows along the
    opening or the front-most free spot; large_fraction: chance that a slot holds a large item (when its primitive
    has large and small items that fit): the paper's large objects "block a majority of the
    view for any camera angle"; yaw_jitter_deg: how far (degrees) objects turn from facing
    the robot (boxes) or from the shelf's axes (the rest); tall_fraction: a large object
    standing at least this fraction of the shelf's height tall joins the rows along the
    opening, and large slots take such items four times as often as shorter ones (a home
    shelf's spacing follows what it holds); front_span: such row items are among the objects
    first, until their widths span this many times the opening (1: a full front row whatever
    the object count; 0: the count alone decides, as drawn at random).

    The shelf's ranges lie inside the paper's (width 70-140 cm, height 25-40, depth 50-100,
    30-70 cm from the robot, 30-60 above the ground), narrowed where the arm or the objects
    ask: width to 70-100 cm and distance to 30-45 cm so that the arm (0.855 m from its
    shoulder) reaches the front row's objects across the shelf (the corners of a 1.4 m
    shelf lie out of its reach); depth to 50-70 cm (a back wall 0.8-1.15 m from the base,
    not 1.7 m); height to 25-30 cm because household objects stand 10-27 cm tall and a home
    shelf is spaced to what it holds: over a 40 cm shelf's front row the views see most of
    what lies behind it (bench/views_alone.py).
    """

    shelf_width: tuple = struct.field(pytree_node=False, default=(0.70, 1.00))
    shelf_height: tuple = struct.field(pytree_node=False, default=(0.25, 0.30))
    shelf_depth: tuple = struct.field(pytree_node=False, default=(0.50, 0.70))
    shelf_distance: tuple = struct.field(pytree_node=False, default=(0.30, 0.45))
    shelf_elevation: tuple = struct.field(pytree_node=False, default=(0.30, 0.60))
    num_objects: tuple = struct.field(pytree_node=False, default=(10, 20))
    slot_types: tuple = struct.field(pytree_node=False, default=catalog.DEFAULT_SLOT_TYPES)
    board: float = struct.field(pytree_node=False, default=0.02)
    lying_prob: float = struct.field(pytree_node=False, default=0.1)
    front_fraction: float = struct.field(pytree_node=False, default=0.45)
    large_fraction: float = struct.field(pytree_node=False, default=0.85)
    yaw_jitter_deg: float = struct.field(pytree_node=False, default=10.0)
    tall_fraction: float = struct.field(pytree_node=False, default=0.75)
    front_span: float = struct.field(pytree_node=False, default=1.0)

    def __post_init__(self):
        for name in ("shelf_width", "shelf_height", "shelf_depth", "shelf_distance",
                     "shelf_elevation"):
            _check_range(name, getattr(self, name))
        _check_range("num_objects", self.num_objects, lo_ok=1, integer=True)
        if not self.slot_types or any(t not in catalog.GEOM_TYPE_NAMES for t in self.slot_types):
            raise ValueError(f"SceneConfig.slot_types must be non-empty primitive types "
                             f"{sorted(catalog.GEOM_TYPE_NAMES)}, got {self.slot_types!r}")
        if self.num_objects[1] > len(self.slot_types):
            raise ValueError(f"SceneConfig.num_objects: max {self.num_objects[1]} is more than the "
                             f"{len(self.slot_types)} object slots (slot_types)")
        check_number("SceneConfig", "board", self.board, 0, 0.2, lo_open=True, hi_open=True,
                     unit="m")
        check_number("SceneConfig", "lying_prob", self.lying_prob, 0.0, 1.0)
        check_number("SceneConfig", "large_fraction", self.large_fraction, 0.0, 1.0)
        check_number("SceneConfig", "yaw_jitter_deg", self.yaw_jitter_deg, 0.0, 180.0)
        check_number("SceneConfig", "tall_fraction", self.tall_fraction, 0.0, 1.0)
        check_number("SceneConfig", "front_span", self.front_span, 0.0, 4.0)
        check_number("SceneConfig", "front_fraction", self.front_fraction, 0.0, 1.0,
                     lo_open=True)
        if self.shelf_height[0] < 0.2:
            raise ValueError("SceneConfig.shelf_height: min must be at least 0.2 m so that every "
                             f"catalog item fits lying down, got {self.shelf_height!r}")
        # More objects than fit: compare the smallest footprints with the smallest floor.
        tables = catalog.catalog_tables()
        foot = np.array([_min_footprint_area(it) for it in catalog.CATALOG])
        smallest = np.sort(np.array([foot[[i for i in catalog.items_of_type(t)]].min()
                                     for t in self.slot_types]))
        need = smallest[: self.num_objects[1]].sum()
        floor = (self.shelf_width[0] - 2 * _WALL_GAP) * (self.shelf_depth[0] - 2 * _WALL_GAP)
        if need > 0.5 * floor:
            raise ValueError(f"SceneConfig.num_objects: {self.num_objects[1]} objects need at least "
                             f"{need:.3f} m^2 of floor, more than fits on the smallest shelf "
                             f"({floor:.3f} m^2 at 50% packing)")
        del tables

    @property
    def max_objects(self) -> int:
        return len(self.slot_types)


def _min_footprint_area(it: catalog.Item) -> float:
    lo = it.size_lo
    if it.geom == BOX:
        return 4 * (lo[0] + _GAP) * (lo[1] + _GAP)
    return 4 * (lo[0] + _GAP) ** 2


@struct.dataclass
class Scene:
    """One shelf with its objects (or a batch: every array gets a leading axis).

    shelf_lo, shelf_hi: (3,) world frame corners of the shelf interior (x = front face).
    obj_size: (K, 3) MuJoCo sizes; obj_pos: (K, 3) world centres; obj_quat: (K, 4) wxyz;
    obj_rgb: (K, 3) in [0, 1]; obj_item: (K,) catalog index; obj_color: (K,) palette index;
    obj_lying: (K,) bool; active: (K,) bool, slot holds an object.
    slot_types: static primitive type per slot; board: shelf board thickness (m).
    """

    shelf_lo: jax.Array
    shelf_hi: jax.Array
    obj_size: jax.Array
    obj_pos: jax.Array
    obj_quat: jax.Array
    obj_rgb: jax.Array
    obj_item: jax.Array
    obj_color: jax.Array
    obj_lying: jax.Array
    active: jax.Array
    slot_types: tuple = struct.field(pytree_node=False, default=catalog.DEFAULT_SLOT_TYPES)
    board: float = struct.field(pytree_node=False, default=0.02)

    @property
    def num_slots(self) -> int:
        return len(self.slot_types)

    @property
    def batch_shape(self) -> tuple:
        return tuple(self.shelf_lo.shape[:-1])

    def __getitem__(self, i) -> "Scene":
        """Index a batch of scenes: ``scenes[3]`` is one scene."""
        return jax.tree_util.tree_map(lambda x: x[i], self)

    def with_active(self, active) -> "Scene":
        return self.replace(active=jnp.asarray(active, bool))


def quat_yaw_tilt(yaw, tilt):
    """Quaternion (wxyz) of Rz(yaw) @ Rx(tilt)."""
    cy, sy = jnp.cos(yaw / 2), jnp.sin(yaw / 2)
    ca, sa = jnp.cos(tilt / 2), jnp.sin(tilt / 2)
    return jnp.stack([cy * ca, cy * sa, sy * sa, sy * ca], -1)


def quat_to_mat(q):
    """(..., 4) wxyz unit quaternions -> (..., 3, 3) rotation matrices (columns = local axes)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def rest_extents(types, size, lying):
    """Footprint half extents in the yaw frame and rest height of the centre above the floor.

    types (K,) int, size (K, 3), lying (K,) bool -> (ex (K,), ey (K,), zc (K,)).
    Lying = rotated 90 degrees about local x, so local z lies along the yaw frame's y.
    """
    r, hl, hz = size[:, 0], size[:, 1], size[:, 2]
    is_box, is_cyl = types == BOX, types == CYLINDER
    is_sph, is_cap = types == SPHERE, types == CAPSULE
    ex = jnp.where(is_box, r, r)  # box: hx; round shapes: radius
    ey_up = jnp.where(is_box, hl, r)
    ey_lie = jnp.where(is_box, hz, jnp.where(is_cap, hl + r, jnp.where(is_cyl, hl, r)))
    z_up = jnp.where(is_box, hz, jnp.where(is_cyl, hl, jnp.where(is_cap, hl + r, r)))
    z_lie = jnp.where(is_box, hl, r)
    lie = lying & ~is_sph
    return ex, jnp.where(lie, ey_lie, ey_up), jnp.where(lie, z_lie, z_up)


def _obb_overlap(c1, e1, yaw1, c2, e2, yaw2, gap):
    """Whether 2-D oriented rectangles (centre, half extents, yaw) come closer than ``gap``.

    Separating-axis test; broadcasts over leading axes.
    """
    a1 = jnp.stack([jnp.cos(yaw1), jnp.sin(yaw1)], -1)
    b1 = jnp.stack([-jnp.sin(yaw1), jnp.cos(yaw1)], -1)
    a2 = jnp.stack([jnp.cos(yaw2), jnp.sin(yaw2)], -1)
    b2 = jnp.stack([-jnp.sin(yaw2), jnp.cos(yaw2)], -1)
    d = c2 - c1
    separated = jnp.zeros(jnp.broadcast_shapes(d.shape[:-1]), bool)
    for u in (a1, b1, a2, b2):
        r1 = e1[..., 0] * jnp.abs((u * a1).sum(-1)) + e1[..., 1] * jnp.abs((u * b1).sum(-1))
        r2 = e2[..., 0] * jnp.abs((u * a2).sum(-1)) + e2[..., 1] * jnp.abs((u * b2).sum(-1))
        separated = separated | (jnp.abs((u * d).sum(-1)) > r1 + r2 + gap)
    return ~separated


def _sample_shelf(key, cfg: SceneConfig):
    ks = jax.random.split(key, 5)
    u = lambda k, rng: jax.random.uniform(k, (), minval=rng[0], maxval=rng[1])
    w, h, dp = u(ks[0], cfg.shelf_width), u(ks[1], cfg.shelf_height), u(ks[2], cfg.shelf_depth)
    x0, z0 = u(ks[3], cfg.shelf_distance), u(ks[4], cfg.shelf_elevation)
    lo = jnp.stack([x0, -w / 2, z0])
    hi = jnp.stack([x0 + dp, w / 2, z0 + h])
    return lo, hi


def fits_height(types, size, lying, height):
    """(K,) bool: the object stands (or lies) below the shelf's top with head room."""
    return 2 * rest_extents(types, size, lying)[2] <= height - _HEAD_ROOM


def _front_rows(order, member, half, lo, hi, x_max, max_rows: int = 6):
    """Large standing objects stocked in rows along the opening, as on a home shelf (paper §IV:
    they "block a majority of the view for any camera angle"): in ``order``, each ``member``
    joins the first row that still has room across the interior for its footprint (world AABB
    half extents ``half`` (K, 2), ``_GAP`` apart), as a person fills the front row's last gap
    with a narrower packet before starting the next row; each row stands just behind the
    deepest object of the one before it. A row's objects share its front line and spread
    evenly across the width, so its gaps are as narrow as its contents allow. Objects whose
    row would reach past ``x_max``, or that find no room in ``max_rows`` rows, are left to
    the free placement. -> (pos_xy (K, 2), placed (K,) bool)."""
    K = order.shape[0]
    width = hi[1] - lo[1] - 2 * _WALL_GAP
    w = 2 * half[:, 1] + _GAP  # each object's share of a row
    d = 2 * half[:, 0]

    def step(used, s):
        room = member[s] & (used + w[s] <= width)
        r = jnp.argmax(room)  # the first row with room
        ok = room[r]
        offset = used[r]
        used = used.at[r].add(jnp.where(ok, w[s], 0.0))
        return used, (jnp.where(ok, r, -1), offset)

    _, (row_o, offset_o) = jax.lax.scan(step, jnp.zeros(max_rows), order)
    row, offset = (jnp.zeros_like(a).at[order].set(a) for a in (row_o, offset_o))
    in_row = row >= 0
    r = jnp.where(in_row, row, max_rows)  # out of range: dropped from the sums below
    deep = jnp.zeros(max_rows + 1).at[r].max(jnp.where(in_row, d, 0.0))[:max_rows]
    total = jnp.zeros(max_rows + 1).at[r].add(jnp.where(in_row, w, 0.0))[:max_rows]
    count = jnp.zeros(max_rows + 1).at[r].add(in_row.astype(jnp.float32))[:max_rows]
    fronts = lo[0] + _WALL_GAP + jnp.cumsum(deep + _GAP) - (deep + _GAP)
    rc = jnp.clip(row, 0, max_rows - 1)
    front = fronts[rc]
    placed = in_row & (front + d <= x_max)
    # the rank of each object in its row (rows are filled in ``order``)
    pos_in_order = jnp.zeros(K, jnp.int32).at[order].set(jnp.arange(K))
    same = (row[:, None] == row[None, :]) & in_row[None, :] & \
        (pos_in_order[None, :] < pos_in_order[:, None])
    rank = same.sum(1)
    spare = (width - total[rc]) / (count[rc] + 1)
    y = lo[1] + _WALL_GAP + spare * (rank + 1) + offset + w / 2
    x = front + half[:, 0]
    return jnp.where(placed[:, None], jnp.stack([x, y], -1), 0.0), placed


@functools.partial(jax.jit, static_argnums=1)
def _sample_scene(key, cfg: SceneConfig) -> Scene:
    tab = {k: jnp.asarray(v) for k, v in catalog.catalog_tables().items()}
    types = jnp.asarray(cfg.slot_types, jnp.int32)
    K, I = cfg.max_objects, len(catalog.CATALOG)
    (k_shelf, k_n, k_perm, k_item, k_size, k_col, k_lie, k_yaw, k_ord, k_place, k_turn,
     k_large) = jax.random.split(key, 12)
    lo, hi = _sample_shelf(k_shelf, cfg)
    height = hi[2] - lo[2]

    n = jax.random.randint(k_n, (), cfg.num_objects[0], cfg.num_objects[1] + 1)

    # item per slot, among the catalog items of the slot's primitive type that fit under this
    # shelf's top standing or lying (at their largest size); a slot is large with probability
    # large_fraction when its type has a large item that fits
    geom_i = tab["geom"]
    stand_fit = fits_height(geom_i, tab["size_hi"], jnp.zeros(I, bool), height) & tab["can_stand"]
    lie_fit = fits_height(geom_i, tab["size_hi"], jnp.ones(I, bool), height) & tab["can_lie"]
    item_ok = (types[:, None] == geom_i[None, :]) & (stand_fit | lie_fit)[None, :]  # (K, I)
    want_large = jax.random.uniform(k_large, (K,)) < cfg.large_fraction
    # a large object blocks the view standing, and a shelf's spacing follows what it holds:
    # large slots take large items that stand here, those at least tall_fraction of the
    # height tall four times as often as the others (a coffee can stands behind the row)
    up_h = 2 * rest_extents(geom_i, tab["size_lo"], jnp.zeros(I, bool))[2]
    tall = stand_fit & (up_h >= cfg.tall_fraction * height)
    large_ok = item_ok & (tab["large"] & stand_fit)[None, :]
    small_ok = item_ok & ~tab["large"][None, :]
    both = jnp.any(large_ok, 1, keepdims=True) & jnp.any(small_ok, 1, keepdims=True)
    pick_ok = jnp.where(both, jnp.where(want_large[:, None], large_ok, small_ok), item_ok)
    prefer = jnp.where(tall, 0.0, -math.log(4.0))[None, :]
    item = jax.random.categorical(k_item, jnp.where(pick_ok, prefer, -jnp.inf), axis=-1)
    usable = jnp.any(item_ok, axis=1)  # a slot whose type has no item that fits stays empty
    t = jax.random.uniform(k_size, (K, 3))
    size = tab["size_lo"][item] + t * (tab["size_hi"][item] - tab["size_lo"][item])
    color = jax.random.categorical(k_col, jnp.where(tab["color_mask"][item], 0.0, -jnp.inf), -1)
    large = tab["large"][item]

    # Objects stand as on a home shelf: upright unless they cannot (a marker) or do not fit
    # under the top (a chips can in a low shelf lies), now and then lying when they may.
    stands = tab["can_stand"][item] & fits_height(types, size, jnp.zeros(K, bool), height)
    lying = ~stands | ((jax.random.uniform(k_lie, (K,)) < cfg.lying_prob) & tab["can_lie"][item])
    lying = lying & (types != SPHERE)
    fits = fits_height(types, size, lying, height) & usable
    ex, ey, zc = rest_extents(types, size, lying)
    ext = jnp.stack([ex, ey], -1)
    # Boxes turn their broad side (local x) to the robot, round things line up with the
    # shelf's axes (a lying can points into the shelf or along it); a few degrees off either.
    is_box = types == BOX
    base = jnp.where(is_box | jax.random.bernoulli(k_turn, 0.5, (K,)), jnp.pi / 2, 0.0)
    jitter = jnp.deg2rad(cfg.yaw_jitter_deg)
    yaw = base + jax.random.uniform(k_yaw, (K,), minval=-jitter, maxval=jitter)

    # Which n slots the shelf holds: a stocked shelf's front is full whatever else it holds,
    # so the tall large items that stand in the rows along the opening are taken first, in a
    # random order, until their shares of a row (footprint width + _GAP) span front_span
    # times the interior's width; the rest of the count is drawn at random from the other
    # slots. (With the count alone deciding, a 10-object shelf had a front row with gaps
    # that the views looked through: bench/views_alone.py.)
    depth = hi[0] - lo[0]
    c, sn = jnp.abs(jnp.cos(yaw)), jnp.abs(jnp.sin(yaw))
    half_all = jnp.stack([c * ex + sn * ey, sn * ex + c * ey], -1)  # (K, 2) world AABB halves
    row_ok = fits & large & ~lying & (2 * zc >= cfg.tall_fraction * height)
    u = jax.random.uniform(k_perm, (K,))
    share = jnp.where(row_ok, 2 * half_all[:, 1] + _GAP, 0.0)
    by_u = jnp.argsort(u)
    before = jnp.cumsum(share[by_u]) - share[by_u]  # row width of the earlier row items
    width_in = hi[1] - lo[1] - 2 * _WALL_GAP
    stock = jnp.zeros(K, bool).at[by_u].set(row_ok[by_u] & (before < cfg.front_span * width_in))
    rank = jnp.argsort(u - 2.0 * stock)  # stocked row items first, then the rest by u
    chosen = jnp.zeros(K, bool).at[rank].set(jnp.arange(K) < n)

    # chosen slots first, large before small (they go to the front row first); unchosen slots
    # follow as stand-ins for chosen ones that found no room
    prio = 4.0 * (chosen & fits) + 2.0 * fits + large.astype(jnp.float32) + jax.random.uniform(
        k_ord, (K,))
    order = jnp.argsort(-prio)
    n_flush = _CANDIDATES // 4
    in_row = chosen & row_ok
    pos_xy, placed = _front_rows(order, in_row, half_all, lo, hi,
                                 lo[0] + cfg.front_fraction * depth)

    def place(i, carry):
        pos_xy, placed = carry
        need = placed.sum() < n
        s = order[i]
        done = placed[s]  # stands in a front row already
        half = half_all[s]
        kc = jax.random.fold_in(k_place, i)
        cand = jax.random.uniform(kc, (_CANDIDATES, 2))
        # Large objects stock the front as on a home shelf (paper §IV: they "block a majority
        # of the view for any camera angle"): spots flush with the opening, spots beside an
        # object already there (front faces in line, a few millimetres apart) and spots in
        # the front part; the free one whose footprint reaches furthest forward is taken, so
        # the row along the opening closes up before a second one starts behind it.
        front_hi = jnp.where(large[s], lo[0] + cfg.front_fraction * depth, hi[0])
        x = lo[0] + cand[:, 0] * (front_hi - lo[0])
        x = jnp.where(large[s] & (jnp.arange(_CANDIDATES) < n_flush),
                      lo[0] + _WALL_GAP + half[0] + 1e-4, x)
        y = lo[1] + cand[:, 1] * (hi[1] - lo[1])
        beside_x = pos_xy[:, 0] - half_all[:, 0] + half[0]
        beside_y = half_all[:, 1] + half[1] + _GAP + 0.002
        xy = jnp.concatenate([
            jnp.stack([x, y], -1),
            jnp.stack([beside_x, pos_xy[:, 1] + beside_y], -1),
            jnp.stack([beside_x, pos_xy[:, 1] - beside_y], -1)])
        beside = jnp.concatenate([jnp.zeros(_CANDIDATES, bool), placed & large, placed & large])
        inside = jnp.all((xy - half >= lo[:2] + _WALL_GAP) & (xy + half <= hi[:2] - _WALL_GAP), -1)
        hit = _obb_overlap(xy[:, None, :], ext[s], yaw[s], pos_xy[None], ext[None], yaw[None], _GAP)
        free = ~jnp.any(hit & placed[None, :], axis=1)
        ok = inside & free & (beside | (jnp.arange(xy.shape[0]) < _CANDIDATES)) & \
            (large[s] | (jnp.arange(xy.shape[0]) < _CANDIDATES))
        # (a spot beside a neighbour wins over a lone one as far forward: no gaps in the row)
        rank = jnp.where(large[s], xy[:, 0] - half[0] - 1e-3 * beside, 0.0) + \
            jnp.arange(xy.shape[0]) * 1e-9
        j = jnp.argmin(jnp.where(ok, rank, jnp.inf))
        put = need & ok[j] & fits[s] & ~done
        pos_xy = pos_xy.at[s].set(jnp.where(put, xy[j], pos_xy[s]))
        return pos_xy, placed.at[s].set(put | done)

    pos_xy, placed = jax.lax.fori_loop(0, K, place, (pos_xy, placed))
    # parked slots sit out of the way below the shelf; renderer and exporter skip them anyway
    pos = jnp.concatenate([pos_xy, (lo[2] + zc)[:, None]], -1)
    pos = jnp.where(placed[:, None], pos, jnp.stack([lo[0], 0.0, -1.0]))
    quat = quat_yaw_tilt(yaw, jnp.where(lying, jnp.pi / 2, 0.0))
    return Scene(
        shelf_lo=lo, shelf_hi=hi, obj_size=size.astype(jnp.float32), obj_pos=pos,
        obj_quat=quat, obj_rgb=jnp.asarray(catalog.COLOR_RGB)[color],
        obj_item=item.astype(jnp.int32), obj_color=color.astype(jnp.int32), obj_lying=lying,
        active=placed, slot_types=cfg.slot_types, board=cfg.board)


def sample_scene(key, cfg: SceneConfig | None = None) -> Scene:
    """Sample one shelf scene (paper §IV ranges). Same key, same scene.

    Objects rest on the shelf floor without interpenetration (``physics.check_valid``), standing
    as on a home shelf (boxes broad side to the robot, a few lying), the tall large ones in
    rows along the opening (``SceneConfig``). A chosen slot that finds no room is replaced by
    another slot, so the count stays in range unless the shelf is full.
    """
    cfg = SceneConfig() if cfg is None else cfg
    if not isinstance(cfg, SceneConfig):
        raise TypeError(f"cfg must be a SceneConfig, got {type(cfg).__name__}")
    return _sample_scene(jnp.asarray(key), cfg)


def sample_scenes(key, cfg: SceneConfig | None = None, n: int = 1) -> Scene:
    """A batch of ``n`` scenes with a leading axis; scene i equals ``sample_scene(split[i])``."""
    cfg = SceneConfig() if cfg is None else cfg
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    keys = jax.random.split(key, int(n))
    return jax.vmap(_sample_scene, in_axes=(0, None))(keys, cfg)


def make_scene(shelf_lo, shelf_hi, objects, board: float = 0.02) -> Scene:
    """A hand-built scene, for tests and examples.

    objects: list of dicts with ``type`` (catalog.BOX/CYLINDER/SPHERE/CAPSULE), ``size`` (3,),
    ``pos`` (3,), and optional ``quat`` (wxyz), ``rgb``, ``item``, ``color``, ``lying``.
    One slot per object, in the given order.
    """
    if not objects:
        raise ValueError("make_scene needs at least one object")
    k = len(objects)
    f = lambda name, default: np.array([o.get(name, default) for o in objects], np.float32)
    color = np.array([o.get("color", 0) for o in objects], np.int32)
    rgb = np.array([o.get("rgb", catalog.COLOR_RGB[c]) for o, c in zip(objects, color)],
                   np.float32)
    for o in objects:
        if not np.all(np.isfinite(o["size"])) or np.any(np.asarray(o["size"]) < 0):
            raise ValueError(f"object size must be finite and non-negative, got {o['size']!r}")
    return Scene(
        shelf_lo=jnp.asarray(shelf_lo, jnp.float32), shelf_hi=jnp.asarray(shelf_hi, jnp.float32),
        obj_size=jnp.asarray(f("size", 0.0)), obj_pos=jnp.asarray(f("pos", 0.0)),
        obj_quat=jnp.asarray(f("quat", (1.0, 0.0, 0.0, 0.0))), obj_rgb=jnp.asarray(rgb),
        obj_item=jnp.asarray([o.get("item", 0) for o in objects], jnp.int32),
        obj_color=jnp.asarray(color), obj_lying=jnp.asarray([o.get("lying", False)
                                                             for o in objects]),
        active=jnp.ones(k, bool), slot_types=tuple(int(o["type"]) for o in objects), board=board)


def shelf_boxes(scene: Scene):
    """The five boards as axis-aligned boxes: (centres (5, 3), half extents (5, 3)).

    Order: bottom, top, left (+y), right (-y), back (+x); the front (-x) is open.
    """
    lo, hi, t = scene.shelf_lo, scene.shelf_hi, scene.board
    ylo, yhi, xhi = lo[1] - t, hi[1] + t, hi[0] + t
    boxes_lo = jnp.stack([
        jnp.stack([lo[0], ylo, lo[2] - t]), jnp.stack([lo[0], ylo, hi[2]]),
        jnp.stack([lo[0], hi[1], lo[2]]), jnp.stack([lo[0], ylo, lo[2]]),
        jnp.stack([hi[0], ylo, lo[2] - t])])
    boxes_hi = jnp.stack([
        jnp.stack([xhi, yhi, lo[2]]), jnp.stack([xhi, yhi, hi[2] + t]),
        jnp.stack([hi[0], yhi, hi[2]]), jnp.stack([hi[0], lo[1], hi[2]]),
        jnp.stack([xhi, yhi, hi[2] + t])])
    return (boxes_lo + boxes_hi) / 2, (boxes_hi - boxes_lo) / 2


SHELF_PART_NAMES = ("shelf_bottom", "shelf_top", "shelf_left", "shelf_right", "shelf_back")

# The side table where removed objects wait (paper Alg. 2 lines 12-13, "a feasible region outside
# the ROI"): a table top beside the robot on its left (+y), level with the shelf's floor (a held
# object is carried level), set back from the shelf's opening by more than the viewpoints'
# standoff (``ViewConfig.standoff``, 0.45 m) so that it stands behind every camera: a table in
# the cameras' corridor in front of the opening would occlude the shelf with what it holds.
# Derived from the shelf, so it follows any shelf range; only the top is modelled (its legs
# stand outside the arm's workspace under it).
SIDE_TABLE_NAME = "side_table"
SIDE_TABLE_SETBACK = 0.47   # m: the table's front edge this far before the shelf's opening
SIDE_TABLE_DEPTH = 0.30     # m along x
SIDE_TABLE_Y = (0.22, 0.62)  # m: its extent to the robot's left
SIDE_TABLE_THICKNESS = 0.03
STRUCTURE_NAMES = SHELF_PART_NAMES + (SIDE_TABLE_NAME,)


def side_table(scene: Scene):
    """The side table's top surface as a box (lo (3,), hi (3,)): x from the front edge
    ``SIDE_TABLE_SETBACK`` before the shelf's opening back ``SIDE_TABLE_DEPTH``, y over
    ``SIDE_TABLE_Y``, z of the top = the shelf's floor (``shelf_lo[2]``); lo[2] = hi[2]."""
    lo = scene.shelf_lo
    x_hi = lo[0] - SIDE_TABLE_SETBACK
    top = jnp.stack([x_hi - SIDE_TABLE_DEPTH, jnp.asarray(SIDE_TABLE_Y[0], lo.dtype), lo[2]])
    return top, jnp.stack([x_hi, jnp.asarray(SIDE_TABLE_Y[1], lo.dtype), lo[2]])


def structure_boxes(scene: Scene):
    """``shelf_boxes`` and then the side table's slab: (centres (6, 3), half extents (6, 3)),
    in the order of STRUCTURE_NAMES. The renderer, the MJCF export and the arm's collision test
    all read this, so they see the same structure."""
    bc, bh = shelf_boxes(scene)
    t_lo, t_hi = side_table(scene)
    slab_lo = t_lo - jnp.array([0.0, 0.0, SIDE_TABLE_THICKNESS], t_lo.dtype)
    return (jnp.concatenate([bc, ((slab_lo + t_hi) / 2)[None]]),
            jnp.concatenate([bh, ((t_hi - slab_lo) / 2)[None]]))


_ARRAY_FIELDS = ("shelf_lo", "shelf_hi", "obj_size", "obj_pos", "obj_quat", "obj_rgb", "obj_item",
                 "obj_color", "obj_lying", "active")


def scene_to_dict(scene: Scene) -> dict:
    """A JSON-ready dict of one scene (``scene_from_dict`` inverts it exactly)."""
    if scene.batch_shape:
        raise ValueError("scene_to_dict takes one scene; index the batch first")
    d = {k: np.asarray(getattr(scene, k)).tolist() for k in _ARRAY_FIELDS}
    d.update(slot_types=list(scene.slot_types), board=scene.board)
    return d


def scene_from_dict(d: dict) -> Scene:
    """Inverse of ``scene_to_dict``; raises ValueError naming a missing or malformed field."""
    dtypes = dict(obj_item=jnp.int32, obj_color=jnp.int32, obj_lying=bool, active=bool)
    try:
        arrays = {k: jnp.asarray(np.asarray(d[k], dtypes.get(k, np.float32))) for k in _ARRAY_FIELDS}
        slot_types, board = tuple(int(t) for t in d["slot_types"]), float(d["board"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"not a scene dict: {e!r}") from None
    k = len(slot_types)
    for name in _ARRAY_FIELDS[2:]:
        if arrays[name].shape[:1] != (k,):
            raise ValueError(f"scene field {name} has shape {arrays[name].shape}, expected {k} slots")
    return Scene(**arrays, slot_types=slot_types, board=board)


def default_scene() -> Scene:
    """The fixed scene of ``lgas demo``: shipped with the package (lgas_jax/assets)."""
    import json
    from importlib import resources

    text = resources.files("lgas_jax").joinpath("assets/default_scene.json").read_text()
    return scene_from_dict(json.loads(text))
