"""A RealSense-like sensor model for the simulator's frames (to test the robot path).

``apply_sensor_noise(key, render, noise)`` turns a perfect ``Render`` into what a stereo depth
camera and an instance segmenter would report, in this order:

1. depth edges: a pixel whose 4-neighbour has no return, or whose depth jumps by more than
   ``edge_jump`` x its own depth, is at an edge (found on the clean depth: the jump is
   geometry). Stereo matching fails there (occlusion shadows, mixed pixels): with
   probability ``edge_dropout`` it reads 0;
2. depth noise growing with distance: z + sigma(z) * N(0, 1) with sigma(z) = a * z^2, the
   stereo error model RMS = z^2 * subpixel / (f * baseline). With the D435-like f = 910 px
   (docs/DESIGN.md, "Numbers from the paper and its predecessor"), its 50 mm baseline and Intel's typical 0.08 px subpixel accuracy,
   a = 0.08 / (910 * 0.050) = 0.0018 1/m: 1.8 mm at 1 m, 0.5 mm at the shelf's 0.5 m;
3. quantisation to ``depth_step`` (1 mm: what a uint16 millimetre image holds), computed as
   round(z / step) * step, so that it equals a uint16 mm image converted back (mm * 0.001);
4. random dropout: any valid pixel reads 0 with probability ``dropout``;
5. mask erosion: an object pixel with a pixel of another label within ``mask_erosion`` pixels
   (square neighbourhood; the image border does not erode) loses its label and reads
   ``SEG_UNLABELLED`` (-3), as a segmenter's masks fall short of the object's silhouette.

The colour image is unchanged. Everything in ``SensorNoise`` is static; the function is pure
JAX for ONE frame (vmap it over frames). ``frame_noise_key`` derives the key of frame i of an
episode (i = 0 for the overview I^0) from the episode key, so the jitted episode and a
recording that re-renders its frames draw the same noise.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
from flax import struct

from lgas_jax._src.runtime.checks import check_int, check_number

from lgas_jax._src.sensing.render import Render

SEG_UNLABELLED = -3  # an object pixel the segmenter left out (eroded border)
_NOISE_STREAM = 0x5E450  # folds the episode key into the sensor's own stream
REALSENSE_A = 0.0018  # 1/m, see the module doc


@struct.dataclass
class SensorNoise:
    """Static knobs of the sensor model (module doc). Defaults: a clean RealSense-like camera.

    depth_a: sigma(z) = depth_a * z^2 (1/m; 0 = no noise); depth_step: quantisation step (m,
    0 = none); dropout: probability that a valid pixel reads 0; edge_dropout: the same at a
    depth edge; edge_jump: relative depth jump that makes an edge; mask_erosion: pixels taken
    off every object mask's border.
    """

    depth_a: float = struct.field(pytree_node=False, default=REALSENSE_A)
    depth_step: float = struct.field(pytree_node=False, default=0.001)
    dropout: float = struct.field(pytree_node=False, default=0.0)
    edge_dropout: float = struct.field(pytree_node=False, default=0.0)
    edge_jump: float = struct.field(pytree_node=False, default=0.05)
    mask_erosion: int = struct.field(pytree_node=False, default=0)

    def __post_init__(self):
        for name in ("depth_a", "depth_step", "edge_jump", "dropout", "edge_dropout"):
            check_number("SensorNoise", name, getattr(self, name), 0.0, 1.0)
        check_int("SensorNoise", "mask_erosion", self.mask_erosion, 0, 8, unit="pixels")

    def to_dict(self) -> dict:
        return dict(depth_a=self.depth_a, depth_step=self.depth_step, dropout=self.dropout,
                    edge_dropout=self.edge_dropout, edge_jump=self.edge_jump,
                    mask_erosion=self.mask_erosion)


# Two levels for tests and the noise study: a good RealSense frame, and a bad one (3x the depth
# noise, heavy dropout, masks 2 px short).
SENSOR_PRESETS = {
    "realsense": SensorNoise(dropout=0.02, edge_dropout=0.5, mask_erosion=1),
    "heavy": SensorNoise(depth_a=3 * REALSENSE_A, dropout=0.10, edge_dropout=0.9,
                         mask_erosion=2),
}


def frame_noise_key(episode_key, frame):
    """Key of frame ``frame`` (int, traced or not; 0 = I^0) of the episode with ``episode_key``
    (a raw uint32 (2,) key or a typed key; the result has the same kind)."""
    return jax.random.fold_in(jax.random.fold_in(episode_key, _NOISE_STREAM), frame)


def _shifted(x, dy: int, dx: int):
    """x[i + dy, j + dx] with the border replicated (the image edge is no object edge)."""
    h, w = x.shape
    r = max(abs(dy), abs(dx))
    p = jnp.pad(x, r, mode="edge")
    return p[r + dy:r + dy + h, r + dx:r + dx + w]


def depth_edges(depth, jump: float):
    """(H, W) bool: valid pixels with a 4-neighbour without return or a relative depth jump
    above ``jump``; depth (H, W) metres, 0 = no return."""
    valid = depth > 0
    edge = jnp.zeros(depth.shape, bool)
    for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        nb = _shifted(depth, dy, dx)
        edge = edge | (nb <= 0) | (jnp.abs(nb - depth) > jump * depth)
    return valid & edge


def erode_masks(seg, radius: int):
    """(H, W) int labels -> labels with every object (>= 0) pixel within ``radius`` pixels of
    another label set to SEG_UNLABELLED (static radius; 0 = unchanged)."""
    if radius == 0:
        return seg
    keep = seg >= 0
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            if dy or dx:
                keep = keep & (_shifted(seg, dy, dx) == seg)
    return jnp.where((seg >= 0) & ~keep, SEG_UNLABELLED, seg)


def apply_sensor_noise(key, render: Render, noise: SensorNoise) -> Render:
    """A perfect ONE-frame ``Render`` (depth (H, W) m, seg (H, W), rgb) -> the sensor's view
    of it (module doc). key: PRNG key of this frame (``frame_noise_key``); noise: static."""
    if not isinstance(noise, SensorNoise):
        raise ValueError(f"noise must be a SensorNoise, got {type(noise).__name__}")
    k_z, k_drop, k_edge = jax.random.split(key, 3)
    depth = render.depth
    valid = depth > 0
    lost = jnp.zeros(depth.shape, bool)
    if noise.edge_dropout > 0:
        lost = depth_edges(depth, noise.edge_jump) & jax.random.bernoulli(
            k_edge, noise.edge_dropout, depth.shape)
    z = depth
    if noise.depth_a > 0:
        z = z + noise.depth_a * z * z * jax.random.normal(k_z, depth.shape, jnp.float32)
    if noise.depth_step > 0:
        # k * step, a product (XLA turns a division by a constant into an inexact product):
        # the same float32 as a uint16 millimetre image times 0.001 (frames.depth_metres)
        z = jnp.round(z / noise.depth_step) * noise.depth_step
    if noise.dropout > 0:
        lost = lost | jax.random.bernoulli(k_drop, noise.dropout, depth.shape)
    # a return pushed to <= 0 by the noise is no return (a real sensor reports 0)
    z = jnp.where(valid & ~lost & (z > 0), z, 0.0).astype(jnp.float32)
    return render.replace(depth=z, seg=erode_masks(render.seg, noise.mask_erosion))
