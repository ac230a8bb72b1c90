"""ROI-ScoreNet (paper §III-C) and the predecessor's whole-scene ScoreNet (docs/DESIGN.md, "Numbers from the paper and its predecessor"), flax.linen.

Both predict the coverage ĉ ∈ [0, 1] that observing a viewpoint would reach from belief S^t:

    trunk(grid, roi) -> Z_S (B, latent)      3 × [Conv3d k4 → ReLU → BatchNorm → MaxPool 2],
                                             16/32/64 channels, 1×1×1 conv to latent_channels,
                                             flatten, Dense(latent) → ReLU
    head(Z_S, views, origin) -> ĉ (B,)       pose MLP 9 → 64 → 256 → 512 = Z_v;
                                             [Z_S, Z_v] (1024) → 256 → 64 → 1 → sigmoid

The trunk does not depend on the viewpoint, so a planner runs it once per step and scores
thousands of views through the small head (``predict.viewpoint_scorer``); the predecessor reran the whole
net per candidate. The head has no BatchNorm, so it is a pure function of (Z_S, views).

Input encoding (why): labels are categories, not magnitudes, so S^t enters one-hot as
[unknown, free, occupied] with "outside" (-1) all zero -- which is also what the convolutions'
zero padding reads beyond the grid edge, so padding means "not shelf interior". ROI-ScoreNet
adds the ROI mask (restricted to the interior) as a 4th channel; ScoreNet has 3 channels.

View encoding (why): the world frame moves with the randomised shelf, the grid does not: the
grid corner ``origin`` (VoxelState.origin) sits at the shelf interior's front-bottom-centre
minus half the grid width. Positions p, f are taken relative to the grid centre and divided by
half the largest grid extent (one scale for all axes keeps angles intact), plus the unit viewing
direction (f - p)/|f - p|: 9 numbers.
"""

from __future__ import annotations

import functools
import math
import os
from typing import ClassVar

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lgas_jax._src.runtime.checks import check_int, check_ints, check_number

ONE_HOT_LABELS = (0, 1, 2)  # unknown, free, occupied: the one-hot channels


@struct.dataclass
class NetConfig:
    """Static architecture. grid_shape: (X, Y, Z) voxels; voxel: edge (m), so that views can be
    expressed in grid-relative metres; channels: conv block widths; kernel: conv size;
    latent_channels: 1×1×1 conv width before flattening (keeps the flatten → latent layer, the
    largest, under the ~10 MB budget); latent: Z_S size; pose_hidden: pose MLP widths (last =
    Z_v size); head_hidden: head MLP widths before the output; bn_momentum: BatchNorm running
    average momentum."""

    grid_shape: tuple = struct.field(pytree_node=False, default=(50, 70, 20))
    voxel: float = struct.field(pytree_node=False, default=0.02)
    channels: tuple = struct.field(pytree_node=False, default=(16, 32, 64))
    kernel: int = struct.field(pytree_node=False, default=4)
    latent_channels: int = struct.field(pytree_node=False, default=16)
    latent: int = struct.field(pytree_node=False, default=512)
    pose_hidden: tuple = struct.field(pytree_node=False, default=(64, 256, 512))
    head_hidden: tuple = struct.field(pytree_node=False, default=(256, 64))
    bn_momentum: float = struct.field(pytree_node=False, default=0.9)

    def __post_init__(self):
        check_ints("NetConfig", "grid_shape", self.grid_shape, 3)
        for name in ("channels", "pose_hidden", "head_hidden"):
            check_ints("NetConfig", name, getattr(self, name))
        for name in ("kernel", "latent_channels", "latent"):
            check_int("NetConfig", name, getattr(self, name), 1)
        check_number("NetConfig", "voxel", self.voxel, 0, lo_open=True, unit="m")
        check_number("NetConfig", "bn_momentum", self.bn_momentum, 0.0, 1.0, lo_open=True,
                     hi_open=True)

    @property
    def extent(self) -> tuple:
        return tuple(n * self.voxel for n in self.grid_shape)

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in {
            "grid_shape": self.grid_shape, "voxel": self.voxel, "channels": self.channels,
            "kernel": self.kernel, "latent_channels": self.latent_channels,
            "latent": self.latent, "pose_hidden": self.pose_hidden,
            "head_hidden": self.head_hidden, "bn_momentum": self.bn_momentum}.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "NetConfig":
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})


def encode_grid(grid, roi=None):
    """(..., X, Y, Z) int labels (+ bool ROI) -> (..., X, Y, Z, 3 or 4) float32 channels."""
    grid = jnp.asarray(grid)
    chans = [(grid == lab) for lab in ONE_HOT_LABELS]
    if roi is not None:
        chans.append(jnp.asarray(roi, bool) & (grid >= 0))
    return jnp.stack(chans, -1).astype(jnp.float32)


def encode_views(views, origin, cfg: NetConfig):
    """(B, 6) world-frame views, (B, 3) grid origins -> (B, 9) grid-relative features."""
    centre = origin + 0.5 * jnp.asarray(cfg.extent, jnp.float32)
    scale = 0.5 * max(cfg.extent)
    p = (views[..., :3] - centre) / scale
    f = (views[..., 3:] - centre) / scale
    d = f - p
    d = d / jnp.maximum(jnp.linalg.norm(d, axis=-1, keepdims=True), 1e-6)
    return jnp.concatenate([p, f, d], -1)


def conv_impl() -> str:
    """"fold2d" on CPU, "native" elsewhere; LGAS_CONV_IMPL overrides (benchmarks)."""
    impl = os.environ.get("LGAS_CONV_IMPL") or (
        "fold2d" if jax.default_backend() == "cpu" else "native")
    if impl not in ("fold2d", "native"):
        raise ValueError(f"LGAS_CONV_IMPL must be 'fold2d' or 'native', got {impl!r}")
    return impl


def conv3d_same(x, w, impl: str | None = None):
    """Stride-1 SAME 3-D convolution: x (B, X, Y, Z, C), w (k, k, k, C, O) -> (B, X, Y, Z, O).

    XLA's CPU backend has no fast 3-D convolution (measured ~6× slower forward, ~15× slower
    gradient than this), so on CPU the k z-taps are folded into channels and one 2-D
    convolution over (X, Y) runs with batch B·Z. Same maths, same parameters.
    """
    impl = impl or conv_impl()
    if impl == "native":
        return jax.lax.conv_general_dilated(x, w, (1, 1, 1), "SAME",
                                            dimension_numbers=("NDHWC", "DHWIO", "NDHWC"))
    b, nx, ny, nz, c = x.shape
    k = w.shape[2]
    lo = (k - 1) // 2  # XLA's SAME split for an even kernel: less padding in front
    xp = jnp.pad(x, ((0, 0), (0, 0), (0, 0), (lo, k - 1 - lo), (0, 0)))
    cols = jnp.stack([xp[:, :, :, dz:dz + nz] for dz in range(k)], -2)  # (B, X, Y, Z, k, C)
    cols = cols.transpose(0, 3, 1, 2, 4, 5).reshape(b * nz, nx, ny, k * c)
    y = jax.lax.conv_general_dilated(cols, w.reshape(w.shape[0], w.shape[1], k * c, -1), (1, 1),
                                     "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    return y.reshape(b, nz, nx, ny, -1).transpose(0, 2, 3, 1, 4)


class Conv3D(nn.Module):
    """SAME, stride-1 3-D convolution with bias; params ``kernel`` (k, k, k, C, O), ``bias``."""

    features: int
    kernel: int

    @nn.compact
    def __call__(self, x):
        k = self.kernel
        w = self.param("kernel", nn.initializers.lecun_normal(), (k, k, k, x.shape[-1],
                                                                  self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        return conv3d_same(x, w) + bias


class _Trunk(nn.Module):
    cfg: NetConfig

    @nn.compact
    def __call__(self, x, train: bool):
        k = self.cfg.kernel
        for c in self.cfg.channels:
            x = Conv3D(c, k)(x)
            x = nn.relu(x)
            x = nn.BatchNorm(use_running_average=not train, momentum=self.cfg.bn_momentum)(x)
            # SAME (ceil) pooling so that thin grids (e.g. 20 voxels high, or 6 in tests)
            # never pool down to zero size
            x = nn.max_pool(x, (2, 2, 2), strides=(2, 2, 2), padding="SAME")
        x = nn.Dense(self.cfg.latent_channels)(x)  # 1×1×1 conv
        x = x.reshape(x.shape[0], -1)
        return nn.relu(nn.Dense(self.cfg.latent)(x))


class _Head(nn.Module):
    cfg: NetConfig

    @nn.compact
    def __call__(self, features, view_feats):
        z = view_feats
        for w in self.cfg.pose_hidden:
            z = nn.relu(nn.Dense(w)(z))
        h = jnp.concatenate([features, z], -1)
        for w in self.cfg.head_hidden:
            h = nn.relu(nn.Dense(w)(h))
        return nn.sigmoid(nn.Dense(1, name="out")(h)[..., 0])


class _ScoreNetBase(nn.Module):
    cfg: NetConfig = NetConfig()
    use_roi: ClassVar[bool] = True

    def setup(self):
        self.trunk_net = _Trunk(self.cfg)
        self.head_net = _Head(self.cfg)

    def _check_grid(self, grid):
        if tuple(grid.shape[-3:]) != self.cfg.grid_shape:
            raise ValueError(f"{type(self).__name__}: grid shape {tuple(grid.shape)} does not end "
                             f"in the net's grid_shape {self.cfg.grid_shape}")

    def trunk(self, grid, roi=None, train: bool = False, dtype=None):
        """grid (B, X, Y, Z) int8 labels, roi (B, X, Y, Z) bool -> Z_S (B, latent) float32.

        dtype: the computation's dtype (None: float32); with variables cast to the same dtype
        (``predict.cast_floats``) the layers run in it, e.g. bfloat16."""
        self._check_grid(grid)
        if self.use_roi:
            if roi is None or tuple(roi.shape) != tuple(grid.shape):
                raise ValueError(f"{type(self).__name__} needs an roi of the grid's shape "
                                 f"{tuple(grid.shape)}, got "
                                 f"{None if roi is None else tuple(roi.shape)}")
            x = encode_grid(grid, roi)
        else:
            x = encode_grid(grid)
        if dtype is not None:
            x = x.astype(dtype)
        return self.trunk_net(x, train).astype(jnp.float32)

    def head(self, features, views, origin):
        """features (B, latent) or (latent,), views (B, 6), origin (B, 3) or (3,) -> ĉ (B,).

        An unbatched feature vector / origin is shared by all views (one belief, many views).
        """
        views = jnp.asarray(views, jnp.float32)
        if views.ndim != 2 or views.shape[-1] != 6:
            raise ValueError(f"views must be (B, 6), got {views.shape}")
        b = views.shape[0]
        features = jnp.broadcast_to(features, (b, self.cfg.latent))
        origin = jnp.broadcast_to(jnp.asarray(origin, jnp.float32), (b, 3))
        return self.head_net(features, encode_views(views, origin, self.cfg))

    def __call__(self, grid, roi, views, origin, train: bool = False):
        """(B, X, Y, Z) grid, roi, (B, 6) views, (B, 3) origins -> (B,) coverage in [0, 1]."""
        return self.head(self.trunk(grid, roi, train), views, origin)


class ROIScoreNet(_ScoreNetBase):
    """Predicts ROI coverage after a view: inputs S^t (one-hot) + S_ROI, 4 channels."""

    use_roi: ClassVar[bool] = True


class ScoreNet(_ScoreNetBase):
    """Predecessor's whole-scene coverage predictor: S^t only (one-hot, 3 channels)."""

    use_roi: ClassVar[bool] = False


NETS = {"roi": ROIScoreNet, "scene": ScoreNet}


def make_net(kind: str, cfg: NetConfig | None = None) -> _ScoreNetBase:
    if kind not in NETS:
        raise ValueError(f"kind must be one of {sorted(NETS)}, got {kind!r}")
    return NETS[kind](cfg=NetConfig() if cfg is None else cfg)


def _abstract_init(net, key):
    shape = (1,) + net.cfg.grid_shape
    grid = jnp.zeros(shape, jnp.int8)
    roi = jnp.zeros(shape, bool)
    return net.init(key, grid, roi, jnp.zeros((1, 6)), jnp.zeros((1, 3)), train=False)


def variables_shapes(net: _ScoreNetBase):
    """The variables' structure as ShapeDtypeStructs (no compute)."""
    return jax.eval_shape(functools.partial(_abstract_init, net), jax.random.PRNGKey(0))


def init_variables(net: _ScoreNetBase, key):
    """Fresh {"params", "batch_stats"} for ``net``, deterministic in ``key``.

    The structure comes from flax (``eval_shape`` of ``net.init``, nothing compiled); the
    values are drawn with NumPy from the key's bits, following flax's defaults: kernels
    LeCun-normal (truncated at 2 sigma, fan-in = all axes but the last), biases and BatchNorm
    shifts 0, scales 1, running mean 0 and variance 1. Why not ``net.init``: on XLA:CPU its
    threefry draws take seconds to compile per parameter set, and NumPy gives the same initial
    weights on every backend.
    """
    shapes = variables_shapes(net)
    bits = np.asarray(jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
                      else key, np.uint32)
    rng = np.random.default_rng(bits.ravel().tolist())

    def draw(path, s):
        name = getattr(path[-1], "key", None)
        if name == "kernel":
            std = math.sqrt(1.0 / math.prod(s.shape[:-1])) / 0.87962566103423978
            x = rng.standard_normal(s.shape)
            while np.any(bad := np.abs(x) > 2):
                x[bad] = rng.standard_normal(int(bad.sum()))
            return jnp.asarray(x * std, s.dtype)
        if name in ("scale", "var"):
            return jnp.ones(s.shape, s.dtype)
        return jnp.zeros(s.shape, s.dtype)

    return jax.tree_util.tree_map_with_path(draw, shapes)


def num_params(variables) -> int:
    return sum(int(np.prod(x.shape)) for x in jax.tree_util.tree_leaves(variables))
