"""Supervised training of ROI-ScoreNet / ScoreNet: Adam, MSE, early stopping, resumable.

A run directory holds ``epoch_XXXX.{msgpack,json}`` (full train state after that epoch, the last
two kept) and ``best.{msgpack,json}`` (the model with the lowest validation RMSE, with its
metrics). Shuffling is keyed by (seed, epoch), so a run resumed from an epoch checkpoint makes
the same updates as an uninterrupted one (bit-identical on the same device and XLA version); a
kill inside an epoch repeats that epoch. A damaged latest checkpoint falls back to the one
before it. One process at a time writes a run directory (``fileio.folder_lock``).
"""

from __future__ import annotations

import functools
import glob
import math
import os
import re
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from tqdm.auto import tqdm

from lgas_jax._src.runtime import distributed, fileio
from lgas_jax._src.runtime.checks import check_choice, check_int, check_number
from lgas_jax._src.data import samples as samples_lib
from lgas_jax._src.models.checkpoint import (CheckpointError, read_checkpoint, read_meta,
                                      restore_into, save_checkpoint, variables_template)
from lgas_jax._src.models.nets import NETS, NetConfig, init_variables, make_net

TARGETS = {"roi": "coverage", "scene": "scene_coverage"}


@struct.dataclass
class TrainConfig:
    """lr: Adam step; batch: training batch (last partial batch dropped: static shapes, and
    BatchNorm needs a real batch); epochs: maximum; patience: epochs without a better
    validation RMSE before stopping; seed: init and shuffling; schedule: "constant" lr, or
    "cosine" decay from lr to lr/100 over ``epochs`` (a small step at the end lets the net settle
    into a minimum instead of hopping around it); weight_decay: decoupled (AdamW) decay."""

    lr: float = struct.field(pytree_node=False, default=1e-3)
    batch: int = struct.field(pytree_node=False, default=64)
    epochs: int = struct.field(pytree_node=False, default=60)
    patience: int = struct.field(pytree_node=False, default=8)
    seed: int = struct.field(pytree_node=False, default=0)
    schedule: str = struct.field(pytree_node=False, default="constant")
    weight_decay: float = struct.field(pytree_node=False, default=0.0)

    def __post_init__(self):
        check_number("TrainConfig", "lr", self.lr, 0, lo_open=True)
        for name in ("batch", "epochs", "patience"):
            check_int("TrainConfig", name, getattr(self, name), 1)
        check_choice("TrainConfig", "schedule", self.schedule, ("constant", "cosine"))
        check_number("TrainConfig", "weight_decay", self.weight_decay, 0, 1, hi_open=True)
        check_int("TrainConfig", "seed", self.seed, 0)

    def resume_key(self) -> dict:
        """Settings a resumed run must share with the original (epochs may grow)."""
        key = {"lr": self.lr, "batch": self.batch, "patience": self.patience, "seed": self.seed}
        if self.schedule != "constant" or self.weight_decay:  # older runs resume as before
            key.update(schedule=self.schedule, epochs=self.epochs, weight_decay=self.weight_decay)
        return key

    def optimizer(self, steps_per_epoch: int):
        """The optax transformation: Adam (or AdamW) with this config's schedule."""
        lr = self.lr
        if self.schedule == "cosine":
            lr = optax.cosine_decay_schedule(self.lr, self.epochs * steps_per_epoch, alpha=0.01)
        if self.weight_decay:
            return optax.adamw(lr, weight_decay=self.weight_decay)
        return optax.adam(lr)


def rankdata(a) -> np.ndarray:
    """Ranks 1..n with ties given their average rank (as scipy.stats.rankdata)."""
    a = np.asarray(a, np.float64).ravel()
    order = np.argsort(a, kind="mergesort")
    s = a[order]
    first = np.r_[True, s[1:] != s[:-1]]
    group = np.cumsum(first) - 1
    starts = np.r_[np.nonzero(first)[0], len(a)]
    avg = 0.5 * (starts[:-1] + starts[1:] - 1) + 1
    ranks = np.empty(len(a))
    ranks[order] = avg[group]
    return ranks


def spearman(a, b) -> float:
    """Spearman rank correlation; 0.0 when either side is constant (it ranks nothing)."""
    ra, rb = rankdata(a), rankdata(b)
    ra, rb = ra - ra.mean(), rb - rb.mean()
    den = math.sqrt(float((ra * ra).sum() * (rb * rb).sum()))
    return float((ra * rb).sum() / den) if den > 0 else 0.0


def regression_metrics(pred, target, mean_baseline: float | None = None) -> dict:
    """RMSE and MAE in coverage points (×100), Spearman rank correlation, sample count; with
    ``mean_baseline`` also the RMSE of always predicting it (the bar to beat)."""
    pred, target = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    err = pred - target
    out = {"n": int(len(target)), "rmse_points": 100 * float(np.sqrt(np.mean(err ** 2))),
           "mae_points": 100 * float(np.mean(np.abs(err))), "spearman": spearman(pred, target)}
    if mean_baseline is not None:
        out["mean_baseline_rmse_points"] = 100 * float(
            np.sqrt(np.mean((target - mean_baseline) ** 2)))
    return out


def _device_data(s: samples_lib.Samples, kind: str, use_roi: bool, mesh=None) -> dict:
    """The dataset as device arrays; with a mesh, a full copy on every device, so that each
    device gathers its own slice of a batch locally (no exchange of samples between devices;
    the default 10k-sample set is ~1.4 GB per copy)."""
    host = {"grid": np.asarray(s.grid, np.int8), "roi": np.asarray(s.roi, bool) if use_roi
            else None, "view": np.asarray(s.view, np.float32),
            "origin": np.asarray(s.origin, np.float32),
            "target": np.asarray(getattr(s, TARGETS[kind]), np.float32)}
    if mesh is None:
        return jax.tree_util.tree_map(jnp.asarray, host)
    return distributed.replicate(host, mesh)


def _take(data, idx):
    return jax.tree_util.tree_map(lambda a: jnp.take(a, idx, axis=0), data)


@jax.jit
def gather(data, idx):
    """The batch ``idx`` (B,) of device-resident ``data``; a separate jit so that the train
    step's compile does not depend on the dataset size."""
    return _take(data, idx)


@functools.lru_cache(maxsize=8)
def sharded_gather(mesh):
    """``gather`` for a dataset replicated over ``mesh``: the batch comes out split over the
    mesh, each device taking its rows from its own copy."""
    return jax.jit(_take, out_shardings=distributed.batch_sharding(mesh))


def _check_batch(batch: int, mesh) -> None:
    if mesh is not None and batch % mesh.size:
        raise ValueError(f"batch {batch} must be a multiple of the {mesh.size} devices (each "
                         f"device takes batch / devices samples)")


@functools.lru_cache(maxsize=16)
def make_step_fns(net, lr, mesh=None):
    """(tx, step, predict) for ``net``; cached so that repeated fits reuse the compiles.

    step(params, batch_stats, opt_state, batch) -> (params, batch_stats, opt_state, loss);
    predict(variables, batch) -> (B,) with BatchNorm in inference mode.
    mesh: data parallel over it (GSPMD): the batch (B a multiple of mesh.size) split over the
    devices, params, BatchNorm statistics and optimizer state replicated. The loss and the
    BatchNorm moments are means over the whole batch, so XLA all-reduces them and the gradients
    are averaged over devices: the same update as on one device, up to float rounding.
    """
    tx = lr if isinstance(lr, optax.GradientTransformation) else optax.adam(lr)

    def loss_fn(params, batch_stats, b):
        pred, upd = net.apply({"params": params, "batch_stats": batch_stats}, b["grid"], b["roi"],
                              b["view"], b["origin"], train=True, mutable=["batch_stats"])
        return jnp.mean((pred - b["target"]) ** 2), upd["batch_stats"]

    def step(params, batch_stats, opt_state, b):
        (loss, batch_stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(
            params, batch_stats, b)
        updates, opt_state = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), batch_stats, opt_state, loss

    def predict(variables, b):
        return net.apply(variables, b["grid"], b["roi"], b["view"], b["origin"], train=False)

    donate = () if jax.default_backend() == "cpu" else (0, 1, 2)  # CPU ignores donation, warns
    if mesh is None:
        return tx, jax.jit(step, donate_argnums=donate), jax.jit(predict)
    rep, split = distributed.replicated(mesh), distributed.batch_sharding(mesh)
    # replicated outputs (loss, predictions) read back on every host without a gather
    step = jax.jit(step, in_shardings=(rep, rep, rep, split), out_shardings=rep,
                   donate_argnums=donate)
    return tx, step, jax.jit(predict, in_shardings=(rep, split), out_shardings=rep)


def predict_all(predict, variables, data, batch: int, mesh=None) -> np.ndarray:
    """Predictions for every sample of ``data``, in fixed-size batches (one compile).

    mesh: ``data`` and ``variables`` replicated over it and ``predict`` made with it
    (``make_step_fns``); batch must be a multiple of its size.
    """
    _check_batch(batch, mesh)
    take = gather if mesh is None else sharded_gather(mesh)
    n = int(data["target"].shape[0])
    out = []
    for start in range(0, n, batch):
        idx = np.minimum(np.arange(start, start + batch), n - 1).astype(np.int32)
        out.append(np.asarray(predict(variables, take(data, jnp.asarray(idx))))[: n - start])
    return np.concatenate(out)[:n]


def _epoch_ckpts(out_dir):
    found = []
    for p in glob.glob(os.path.join(out_dir, "epoch_*.json")):
        m = re.fullmatch(r"epoch_(\d+)\.json", os.path.basename(p))
        if m:
            found.append((int(m.group(1)), p[: -len(".json")]))
    return sorted(found)


def _check_samples(s, name, net_cfg):
    if not isinstance(s, samples_lib.Samples):
        raise TypeError(f"{name} must be a Samples, got {type(s).__name__}")
    if tuple(s.grid.shape[1:]) != net_cfg.grid_shape:
        raise ValueError(f"{name} grids are {tuple(s.grid.shape[1:])}, the net expects "
                         f"{net_cfg.grid_shape}")
    return samples_lib.to_numpy(s)


RUN_FILES = re.compile(r"(epoch_\d+|best)\.(json|msgpack)")


def _clear_run(out_dir, log) -> None:
    """Delete the checkpoints of a training run in ``out_dir`` (restart)."""
    gone = [f for f in os.listdir(out_dir) if RUN_FILES.fullmatch(f)]
    for f in gone:
        os.unlink(os.path.join(out_dir, f))
    if gone:
        log(f"restart: deleted {len(gone)} checkpoint files in {out_dir}")


def _resume_point(ckpts, check, log):
    """(stem, meta, raw) of the newest epoch checkpoint that reads back intact, falling back
    over damaged ones (told to ``log``), or None. ``check(stem, meta)`` raises on a run of
    other settings (not a fallback: that run is not this one)."""
    for _, stem in reversed(ckpts):
        try:
            meta, raw = read_checkpoint(stem)
        except CheckpointError as e:
            log(f"{os.path.basename(stem)} is damaged ({' '.join(str(e).split())}); falling "
                f"back to the checkpoint before it")
            continue
        check(stem, meta)
        return stem, meta, raw
    if ckpts:
        log("no intact epoch checkpoint is left; starting from epoch 0")
    return None


def _batch_message(n_train: int, batch: int) -> str:
    return (f"{n_train} training samples is fewer than one batch ({batch}): use a batch of "
            f"{n_train} or less (--batch {n_train}), or a larger dataset")


def fit(train, val, out_dir, kind: str, net_cfg: NetConfig, cfg: TrainConfig = TrainConfig(),
        test=None, data_checksum: str | None = None, extra_meta: dict | None = None,
        resume: bool = True, progress: bool = True, devices: int | None = None,
        mesh=None, restart: bool = False, log=None, init: str | None = None) -> dict:
    """Train ``kind`` ("roi" | "scene") on Samples ``train``, select on ``val``; returns the
    best model's metadata (val metrics, and test metrics when ``test`` is given).

    init: start from these weights instead of a random net (fine-tuning): a checkpoint path
    (``load_checkpoint``), or "shipped" for the weights in lgas_jax/weights/; the net must have
    this net_cfg's shapes.
    With ``resume`` a run directory that already holds epoch checkpoints continues from the
    latest (its settings and data checksum must match); without it such a directory is an error.
    devices / mesh: data-parallel over this many devices (``distributed.make_mesh``) or over
    ``mesh`` (see ``make_step_fns``); cfg.batch is the global batch and must be a multiple of
    the device count. Results equal the single-device run within float rounding, and a run may
    resume on another device count. A damaged latest checkpoint falls back to the previous one
    (all damaged: epoch 0), said to ``log`` (callable(str); default nothing). restart: delete
    the run in ``out_dir`` first. A second process writing ``out_dir`` raises FolderBusyError.
    """
    with fileio.folder_lock(out_dir, "train"):
        return _fit(train, val, out_dir, kind, net_cfg, cfg, test, data_checksum, extra_meta,
                    resume, progress, devices, mesh, restart, log or (lambda m: None), init)


def _initial_variables(net, kind: str, key, init, mean_target: float):
    """(variables, sha256 of the weights started from or None): random, or ``init``'s."""
    if init is None:
        variables = init_variables(net, key)
        # start at the predict-the-mean baseline: output bias = logit(mean target)
        m = min(max(mean_target, 0.01), 0.99)
        variables["params"]["head_net"]["out"]["bias"] = jnp.full(
            (1,), math.log(m / (1 - m)), jnp.float32)
        return variables, None
    from lgas_jax._src.models.checkpoint import (WEIGHT_FILES, load_checkpoint, load_scorenet,
                                                 weights_dir)

    if init == "shipped":
        start, variables = load_scorenet(kind)
        meta = read_meta(os.path.join(weights_dir(), WEIGHT_FILES[kind]))
    else:
        start, variables = load_checkpoint(init)
        meta = read_meta(init)
    if meta.get("kind") != kind or start.cfg != net.cfg:
        raise ValueError(f"init weights {init!r} are a {meta.get('kind')!r} net with "
                         f"{start.cfg.to_dict()}, not the {kind!r} net {net.cfg.to_dict()} "
                         f"this run trains")
    return jax.tree_util.tree_map(jnp.asarray, variables), meta.get("sha256")


def _fit(train, val, out_dir, kind, net_cfg, cfg, test, data_checksum, extra_meta, resume,
         progress, devices, mesh, restart, log, init=None) -> dict:
    mesh = distributed.resolve_mesh(devices, mesh)
    _check_batch(cfg.batch, mesh)
    net = make_net(kind, net_cfg)
    train, val = _check_samples(train, "train", net_cfg), _check_samples(val, "val", net_cfg)
    if len(train) < cfg.batch:
        raise ValueError(_batch_message(len(train), cfg.batch))
    if len(val) < 1:
        raise ValueError("the validation set is empty")
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    if restart:
        _clear_run(out_dir, log)
    for f in os.listdir(out_dir):  # weights whose metadata (written last) never came: no
        stem = os.path.join(out_dir, f[: -len(".msgpack")])  # checkpoint, remove them
        if f.startswith("epoch_") and f.endswith(".msgpack") and not os.path.exists(
                stem + ".json"):
            os.unlink(stem + ".msgpack")
    tx, step, predict = make_step_fns(net, cfg.optimizer(len(train) // cfg.batch)
                                      if cfg.schedule != "constant" or cfg.weight_decay
                                      else float(cfg.lr), mesh)
    take = gather if mesh is None else sharded_gather(mesh)
    d_train = _device_data(train, kind, net.use_roi, mesh)
    d_val = _device_data(val, kind, net.use_roi, mesh)
    mean_target = float(np.mean(getattr(train, TARGETS[kind])))
    base_meta = dict(extra_meta or {}, kind=kind, net_config=net_cfg.to_dict(),
                     train_config=cfg.resume_key(), data_checksum=data_checksum,
                     train_mean_target=mean_target, devices=1 if mesh is None else mesh.size)

    key = jax.random.PRNGKey(cfg.seed)
    variables, init_sha = _initial_variables(net, kind, jax.random.fold_in(key, 0), init,
                                             mean_target)
    if init_sha is not None:
        base_meta["init_weights"] = init_sha
    params, batch_stats = variables["params"], variables["batch_stats"]
    opt_state = tx.init(params)
    best = jax.device_get({"params": params, "batch_stats": batch_stats})  # host copy: the
    # device buffers of params are donated to the first step on accelerators
    st = {"epoch": 0, "best_epoch": 0, "best_val_rmse": None, "bad_epochs": 0, "history": [],
          "stopped_early": False}

    ckpts = _epoch_ckpts(out_dir)
    if ckpts and not resume:
        raise CheckpointError(f"{out_dir} already holds a training run; resume it, or delete it "
                              f"and start over with restart=True (lgas train --restart), or "
                              f"use a new --out")

    def same_run(stem, meta):
        for k in ("kind", "net_config", "train_config", "data_checksum"):
            if meta.get(k) != base_meta[k]:
                raise CheckpointError(f"{stem}.json was trained with a different {k} "
                                      f"({meta.get(k)!r} vs {base_meta[k]!r}); rerun with the "
                                      f"original settings to continue it, or delete it and "
                                      f"start over with restart=True (lgas train --restart), "
                                      f"or use a new --out")

    found = _resume_point(ckpts, same_run, log)
    if found is not None:
        stem, meta, raw = found
        log(f"resuming {out_dir} after epoch {meta['epoch']} ({os.path.basename(stem)})")
        tmpl = {"model": variables_template(net), "best": variables_template(net),
                "opt_state": jax.eval_shape(tx.init, params)}
        tree = restore_into(tmpl, raw, stem + ".msgpack")
        params, batch_stats = tree["model"]["params"], tree["model"]["batch_stats"]
        opt_state, best = tree["opt_state"], tree["best"]
        st = {k: meta[k] for k in st}
    if mesh is not None:  # committed to the mesh up front: the sharded step requires it
        params, batch_stats, opt_state = distributed.replicate((params, batch_stats, opt_state),
                                                               mesh)

    def save_best(meta_extra=None):
        save_checkpoint(os.path.join(out_dir, "best"), best, dict(
            base_meta, epoch=st["best_epoch"], val=st["history"][st["best_epoch"] - 1]["val"],
            **(meta_extra or {})))

    if st["best_epoch"]:
        save_best()  # heals a best.* pair torn by a kill between its two writes
    shuffle_key = jax.random.fold_in(key, 1)
    steps = len(train) // cfg.batch
    t_start = time.perf_counter()  # wall seconds of this process's training, compile included
    bar = tqdm(total=cfg.epochs, initial=min(st["epoch"], cfg.epochs), unit="epoch",
               desc=f"train {kind}", disable=not progress)
    while st["epoch"] < cfg.epochs and not st["stopped_early"]:
        epoch = st["epoch"]
        perm = np.asarray(jax.random.permutation(jax.random.fold_in(shuffle_key, epoch),
                                                 len(train))).astype(np.int32)
        losses = []
        for s in tqdm(range(steps), leave=False, desc=f"epoch {epoch + 1}", disable=not progress):
            params, batch_stats, opt_state, loss = step(
                params, batch_stats, opt_state,
                take(d_train, jnp.asarray(perm[s * cfg.batch:(s + 1) * cfg.batch])))
            losses.append(loss)
        variables = {"params": params, "batch_stats": batch_stats}
        pred = predict_all(predict, variables, d_val, cfg.batch, mesh)
        val_m = regression_metrics(pred, getattr(val, TARGETS[kind]), mean_target)
        st["epoch"] = epoch + 1
        st["history"].append({"epoch": epoch + 1, "val": val_m,
                              "wall_s": time.perf_counter() - t_start,
                              "train_rmse_points": 100 * float(np.sqrt(np.mean(
                                  np.asarray(jax.device_get(losses)))))})
        if st["best_val_rmse"] is None or val_m["rmse_points"] < st["best_val_rmse"]:
            st.update(best_epoch=epoch + 1, best_val_rmse=val_m["rmse_points"], bad_epochs=0)
            best = jax.device_get(variables)
            improved = True
        else:
            st["bad_epochs"] += 1
            improved = False
        st["stopped_early"] = st["bad_epochs"] >= cfg.patience
        stem = os.path.join(out_dir, f"epoch_{epoch + 1:04d}")
        save_checkpoint(stem, {"model": variables, "best": best, "opt_state": opt_state},
                        dict(base_meta, **st), type_="train_state")
        if improved:
            save_best()
        for _, old in _epoch_ckpts(out_dir)[:-2]:  # keep the last two epoch checkpoints
            for ext in (".json", ".msgpack"):  # json first: an orphan msgpack is never read
                if os.path.exists(old + ext):
                    os.unlink(old + ext)
        bar.update(1)
        bar.set_postfix(val_rmse=f"{val_m['rmse_points']:.2f}", rho=f"{val_m['spearman']:.3f}",
                        best=st["best_epoch"])
    bar.close()
    if not st["best_epoch"]:
        raise ValueError("no epoch was trained (epochs must exceed the resumed epoch)")
    extra = {"epochs_run": st["epoch"], "stopped_early": st["stopped_early"]}
    if test is not None:
        test = _check_samples(test, "test", net_cfg)
        d_test = _device_data(test, kind, net.use_roi, mesh)
        best_dev = best if mesh is None else distributed.replicate(best, mesh)
        pred = predict_all(predict, best_dev, d_test, cfg.batch, mesh)
        extra["test"] = regression_metrics(pred, getattr(test, TARGETS[kind]), mean_target)
    save_best(extra)
    return read_meta(os.path.join(out_dir, "best"))


def train_from_dir(data_dir, out_dir, kind: str, cfg: TrainConfig = TrainConfig(),
                   net_overrides: dict | None = None, **kw) -> dict:
    """Load the train/val/test splits of a dataset directory and ``fit``; the net's grid shape
    and voxel come from the dataset manifest, other NetConfig fields from ``net_overrides``;
    ``kw`` goes to ``fit`` (e.g. ``devices=4`` or ``mesh=``, ``resume``, ``restart``, ``log``,
    ``progress``). A batch larger than the train split is refused before anything loads."""
    if kind not in TARGETS:
        raise ValueError(f"kind must be one of {sorted(TARGETS)}, got {kind!r}")
    manifest = samples_lib.load_manifest(data_dir)
    if not manifest.get("complete"):
        samples_lib.load_split(data_dir, "train")  # raises with why and how to finish it
    n_train = int((manifest.get("counts") or {}).get("train", cfg.batch))
    if n_train < cfg.batch:
        raise ValueError(_batch_message(n_train, cfg.batch))
    over = {k: (tuple(v) if isinstance(v, list) else v) for k, v in (net_overrides or {}).items()}
    try:
        net_cfg = NetConfig(**dict(over, grid_shape=tuple(manifest["grid_shape"]),
                                   voxel=float(manifest["config"]["voxel"])))
    except TypeError as e:
        raise ValueError(f"bad NetConfig overrides {sorted(over)}: {e}") from e
    with fileio.folder_lock(out_dir, "train"):  # before the data loads: a second run fails fast
        splits = {k: samples_lib.load_split(data_dir, k) for k in samples_lib.SPLITS}
        return fit(splits["train"], splits["val"], out_dir, kind, net_cfg, cfg,
                   test=splits["test"], data_checksum=samples_lib.manifest_checksum(data_dir),
                   **kw)


def heldout_metrics(data_dir, kind: str, weights="shipped", split: str = "test",
                    batch: int = 64) -> dict:
    """``regression_metrics`` of trained weights on one split of a dataset directory, against
    the train split's mean: how shipped (``"shipped"``) or fine-tuned nets (a checkpoint path)
    do on another task's held-out scenes, without training. ``split="all"``: every sample of
    the dataset, for a dataset none of whose scenes the weights were trained on (another
    seed)."""
    from lgas_jax._src.models.checkpoint import load_checkpoint, load_scorenet

    check_choice("heldout_metrics", "kind", kind, tuple(TARGETS))
    check_choice("heldout_metrics", "split", split, samples_lib.SPLITS + ("all",))
    net, variables = load_scorenet(kind) if weights == "shipped" else load_checkpoint(weights)
    if not isinstance(net, NETS[kind]):
        raise ValueError(f"weights {weights!r} are a {type(net).__name__}, not a {kind!r} net")
    parts = {k: samples_lib.load_split(data_dir, k) for k in samples_lib.SPLITS
             if split in (k, "all") or k == "train"}
    data = _check_samples(parts[split] if split != "all" else samples_lib.concat_samples(
        parts[k] for k in samples_lib.SPLITS), split, net.cfg)
    mean_target = float(np.mean(getattr(parts["train"], TARGETS[kind])))
    _, _, predict = make_step_fns(net, 1e-3)
    pred = predict_all(predict, jax.tree_util.tree_map(jnp.asarray, variables),
                       _device_data(data, kind, net.use_roi), batch)
    return dict(regression_metrics(pred, getattr(data, TARGETS[kind]), mean_target),
                kind=kind, split=split, weights=str(weights))


__all__ = ["TrainConfig", "fit", "train_from_dir", "heldout_metrics", "regression_metrics", "spearman",
           "rankdata", "predict_all"]
