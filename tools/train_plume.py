"""gsl-train-plume: train the DDPM (knowledge/ddpm.py) on a gsl-plume-dataset dataset, seeded and
deterministic on the CPU, with early stopping on the validation sources; writes a checkpoint.

Training is reproducible bit for bit for the same dataset, seed and ``--threads`` (torch's
deterministic algorithms, one seeded generator for initialisation and one for shuffling); a
different thread count changes the order of floating-point sums and so the weights.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from knowledge.ddpm import (
    DEFAULT_CHECKPOINT,
    Checkpoint,
    DDPMConfig,
    encode_layout,
    ensemble,
    load_checkpoint,
    save_checkpoint,
    source_channel,
)
from swarm.errors import ConfigError, GslError
from tools.cli import ArgumentParser, out_folder
from tools.plume_dataset import (
    TRAIN,
    VAL,
    Dataset,
    DatasetParams,
    add_dataset_arguments,
    build_dataset,
    dataset_params,
)
from tools.progress import LineProgress
from world.wind import load_wind


@dataclass(frozen=True)
class TrainParams:
    """Optimiser and stopping rule (DeepCFD's AdamW, with a cosine schedule for a short CPU budget).

    lr, weight_decay: AdamW (DeepCFD: 1e-3, 0.005); lr decays by a cosine to lr_final_fraction·lr
        over max_epochs. batch: samples per step (DeepCFD: 32). patience: stop after this many
        epochs without a better validation loss; the best epoch's weights are kept.
    peak_weight: the loss weighs a cell by 1 + peak_weight·clip(1 + t/3, 0, 1) — up to
        1 + peak_weight at the field's maximum, 1 below a thousandth of it — so the plume, where
        the robots measure and the ranks are decided, counts more than the far field (0: plain MSE).
    near_weight: adds near_weight·s to a cell's weight, s the source channel (1 at the source,
        0.1 half a metre away): the steep fall-off next to the source, a few cells of ~4000, decides
        which neighbouring candidate wins and is otherwise smoothed away.
    """

    seed: int = 0
    max_epochs: int = 14
    batch: int = 32
    lr: float = 2e-3
    lr_final_fraction: float = 0.05
    weight_decay: float = 0.005
    patience: int = 3
    threads: int = 1
    peak_weight: float = 0.0
    near_weight: float = 0.0

    def __post_init__(self):
        for name in ("max_epochs", "batch", "patience", "threads"):
            if getattr(self, name) < 1:
                raise ConfigError("<train>", name, f"must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ConfigError("<train>", "lr", f"must be positive, got {self.lr}")
        for name in ("peak_weight", "near_weight"):
            if not getattr(self, name) >= 0:
                raise ConfigError("<train>", name, f"must be >= 0, got {getattr(self, name)}")


class _Samples:
    """The dataset as tensors: per-layout static channels and fluid masks, per-sample targets."""

    def __init__(self, dataset: Dataset, config: DDPMConfig, cache_dir=None):
        import torch

        self.config = config
        winds = [load_wind(lay.spec, cache_dir=cache_dir) if config.wind_channels else None for lay in dataset.layouts]
        self.encodings = [encode_layout(lay.spec, config, wind) for lay, wind in zip(dataset.layouts, winds)]
        grids = {(e.shape, e.padded_shape, e.offset) for e in self.encodings}
        if len(grids) != 1:
            raise ValueError(f"all layouts of a dataset must share one plume grid, got {sorted(grids)}")
        self.static = torch.from_numpy(np.stack([e.static for e in self.encodings]))
        self.fluid = torch.from_numpy(np.stack([~e.solid for e in self.encodings]))
        self.layout_of, self.source_of, self.split = [], [], []
        targets, sources = [], []
        for li, lay in enumerate(dataset.layouts):
            n = len(lay.sources_xy)
            self.layout_of.append(np.full(n, li))
            self.split.append(lay.split)
            targets.append(lay.targets)
            sources.append(lay.sources_xy)
        self.layout_of = np.concatenate(self.layout_of)
        self.split = np.concatenate(self.split)
        self.sources = np.concatenate(sources)
        self.targets = torch.from_numpy(np.concatenate(targets).astype(np.float32))

    def indices(self, split: int) -> np.ndarray:
        return np.flatnonzero(self.split == split)

    def batch(self, idx: np.ndarray):
        import torch

        lay = self.layout_of[idx]
        src = np.concatenate(
            [source_channel(self.encodings[j], self.sources[i][None], self.config) for i, j in zip(idx, lay)]
        )
        x = torch.cat([self.static[lay], torch.from_numpy(src)[:, None]], dim=1)
        return x, self.targets[idx], self.fluid[lay]

    def source(self, x):
        """The (cropped) source channel of a batch's input."""
        return self.crop(x[:, -1])

    def crop(self, y):
        j0, i0 = self.encodings[0].offset
        ny, nx = self.encodings[0].shape
        return y[..., j0 : j0 + ny, i0 : i0 + nx]


def cell_weights(target, mask, peak_weight: float, source=None, near_weight: float = 0.0):
    """The loss weight of each cell: fluid mask × (1 + peak_weight·clip(1 + t/3, 0, 1)
    + near_weight·s), s the source channel (1 at the source, 1/d beyond the floor radius)."""
    w = mask.to(target.dtype)
    if peak_weight:
        w = w * (1.0 + peak_weight * (1.0 + target / 3.0).clamp(0.0, 1.0))
    if near_weight:
        w = w + mask * near_weight * source
    return w


def _weighted_mse(pred, target, weight):
    return (((pred - target) ** 2) * weight).sum() / weight.sum()


def evaluate(
    net, samples: _Samples, idx: np.ndarray, batch: int = 64, peak_weight: float = 0.0, near_weight: float = 0.0
) -> tuple[float, float]:
    """Mean squared log10 error over the fluid cells of the samples ``idx``: (cells weighted as in
    training, :func:`cell_weights`; every fluid cell alike), from one pass over the samples."""
    import torch

    total, weights, plain, cells = 0.0, 0.0, 0.0, 0.0
    with torch.no_grad():
        for s in range(0, len(idx), batch):
            part = idx[s : s + batch]
            x, t, m = samples.batch(part)
            sq = (samples.crop(net(x)[:, 0]) - t) ** 2
            w = cell_weights(t, m, peak_weight, samples.source(x), near_weight)
            total += float((sq * w).sum())
            weights += float(w.sum())
            plain += float((sq * m).sum())
            cells += float(m.sum())
    return total / max(weights, 1.0), plain / max(cells, 1.0)


def widen_state(state: dict, old: DDPMConfig, new: DDPMConfig) -> dict:
    """Weights of a network as the equal network with wind channels and/or the source skip added:
    the first convolution gets zero weights for u and v (inserted before the source channel), the
    skip a zero scale, so the widened network computes exactly the old function until training
    teaches it to use them."""
    import torch

    added = [f for f in ("wind_channels", "source_skip") if getattr(new, f) and not getattr(old, f)]
    removed = [f for f in ("wind_channels", "source_skip") if getattr(old, f) and not getattr(new, f)]
    if removed or not added or replace(old, wind_channels=new.wind_channels, source_skip=new.source_skip) != new:
        raise ValueError(
            "a checkpoint can only be widened to the same config with wind channels or the source skip added"
        )
    out = dict(state)
    if "wind_channels" in added:
        key = "encoders.0.0.weight"
        w = state[key]
        extra = torch.zeros((w.shape[0], new.in_channels - old.in_channels) + tuple(w.shape[2:]), dtype=w.dtype)
        out[key] = torch.cat([w[:, : old.n_static], extra, w[:, old.n_static :]], dim=1)
    if "source_skip" in added:
        out["skip_scale"] = torch.zeros(1)
    return out


def _initialise(net, samples: _Samples, train_idx: np.ndarray, config: DDPMConfig, init: Checkpoint | None) -> None:
    """Load ``init``'s weights (widened to ``config`` if need be), or start the output at the mean target."""
    import torch

    if init is not None:
        state = init.state
        if init.config != config:
            try:
                state = widen_state(init.state, init.config, config)
            except ValueError:
                raise ValueError(f"{init.path}: its config differs from the one being trained") from None
        net.load_state_dict(state)
    else:
        with torch.no_grad():  # start the output at the mean target instead of 0 (t is ≈ −3 on average)
            mask = samples.fluid[samples.layout_of[train_idx]]
            last = [m for m in net.modules() if isinstance(m, torch.nn.ConvTranspose2d)][-1]
            last.bias.fill_(float((samples.targets[train_idx] * mask).sum() / mask.sum()))


def _train_epoch(
    net, opt, sched, samples: _Samples, train_idx: np.ndarray, shuffle, params: TrainParams, bar, epoch: int
) -> tuple[float, int]:
    """One pass over the training sources in a seeded order; the summed batch loss and the batch count."""
    import torch

    net.train()
    order = train_idx[torch.randperm(len(train_idx), generator=shuffle).numpy()]
    n_batches = math.ceil(len(order) / params.batch)
    running = 0.0
    for bi in range(n_batches):
        idx = order[bi * params.batch : (bi + 1) * params.batch]
        x, t, m = samples.batch(idx)
        y = samples.crop(net(x)[:, 0])
        loss = _weighted_mse(y, t, cell_weights(t, m, params.peak_weight, samples.source(x), params.near_weight))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        running += loss.item()
        if bar:
            bar.update(f"epoch {epoch + 1} loss {running / (bi + 1):.4f}")
    return running, n_batches


def _training_record(
    params: TrainParams,
    history: list,
    best: tuple,
    train_idx,
    val_idx,
    dataset: Dataset,
    net,
    init: Checkpoint | None,
    t0: float,
) -> dict:
    """What a checkpoint says of its training (every stage of a schedule, the epochs' losses)."""
    training = {
        "params": asdict(params),
        "history": history,
        "best_epoch": best[1],
        "best_val_mse": best[0],
        "train_sources": int(len(train_idx)),
        "val_sources": int(len(val_idx)),
        "dataset": dataset.params,
        "wall_s": round(time.perf_counter() - t0, 1),
        "n_parameters": int(sum(p.numel() for p in net.parameters())),
        "stages": [
            *(init.training.get("stages", [init.training]) if init is not None else []),
            {
                "params": asdict(params),
                "best_epoch": best[1],
                "best_val_mse": best[0],
                "wall_s": round(time.perf_counter() - t0, 1),
            },
        ],
    }
    if init is not None:
        training["history"] = [*init.training.get("history", []), *history]
    return training


def train(
    dataset: Dataset,
    config: DDPMConfig = DDPMConfig(),
    params: TrainParams = TrainParams(),
    progress: bool = True,
    init: Checkpoint | None = None,
    cache_dir=None,
) -> Checkpoint:
    """Train a DDPM on the TRAIN sources of ``dataset`` with early stopping on its VAL sources.

    ``init``: start from these weights (a stage of a longer schedule; same config and data, or the
    same config without wind channels, see :func:`widen_state`) instead of a seeded
    initialisation. ``cache_dir``: where the layouts' winds are cached (wind channels only)."""
    import torch

    from knowledge.ddpm import build_network

    saved_threads = torch.get_num_threads()
    saved_det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(params.threads)
    torch.use_deterministic_algorithms(True)
    try:
        torch.manual_seed(params.seed)
        samples = _Samples(dataset, config, cache_dir)
        net = build_network(config)
        train_idx, val_idx = samples.indices(TRAIN), samples.indices(VAL)
        if len(train_idx) == 0:
            raise ValueError("the dataset has no training sources")
        _initialise(net, samples, train_idx, config, init)
        opt = torch.optim.AdamW(net.parameters(), lr=params.lr, weight_decay=params.weight_decay)
        steps_per_epoch = math.ceil(len(samples.indices(TRAIN)) / params.batch)
        total_steps = steps_per_epoch * params.max_epochs
        floor = params.lr_final_fraction

        def lr_at(step: int) -> float:
            return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * min(step, total_steps) / total_steps))

        sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_at)
        shuffle = torch.Generator().manual_seed(params.seed + 1)
        best = (math.inf, -1, None)
        history = []
        t0 = time.perf_counter()
        bar = LineProgress(total_steps, "steps", every=100) if progress else None
        for epoch in range(params.max_epochs):
            running, n_batches = _train_epoch(net, opt, sched, samples, train_idx, shuffle, params, bar, epoch)
            net.eval()
            val, val_plain = (
                evaluate(net, samples, val_idx, peak_weight=params.peak_weight, near_weight=params.near_weight)
                if len(val_idx)
                else (running / n_batches, None)
            )
            entry = {
                "epoch": epoch + 1,
                "train_mse": round(running / n_batches, 6),
                "val_mse": round(val, 6),
                "wall_s": round(time.perf_counter() - t0, 1),
            }
            if (params.peak_weight or params.near_weight) and val_plain is not None:
                entry["val_mse_unweighted"] = round(val_plain, 6)
            history.append(entry)
            if bar:
                extra = f"  (unweighted {entry['val_mse_unweighted']:.4f})" if "val_mse_unweighted" in entry else ""
                bar.stream.write(
                    f"\nepoch {epoch + 1}: train mse {running / n_batches:.4f}  val mse {val:.4f}{extra}\n"
                )
            if val < best[0]:
                best = (val, epoch + 1, {k: v.detach().clone() for k, v in net.state_dict().items()})
            elif epoch + 1 - best[1] >= params.patience:
                break
        if bar:
            bar.close()
        training = _training_record(params, history, best, train_idx, val_idx, dataset, net, init, t0)
        return Checkpoint(config=config, state=best[2], data_hash=dataset.data_hash, training=training)
    finally:
        torch.set_num_threads(saved_threads)
        torch.use_deterministic_algorithms(saved_det)


def _write_ensemble(paths: list[str], out: str) -> int:
    try:
        ckpt = ensemble([load_checkpoint(p) for p in paths])
    except GslError as exc:
        print(f"gsl-train-plume: --ensemble: {exc}", file=sys.stderr)
        return 2
    print(f"gsl-train-plume: ensemble of {len(ckpt.states)} networks", file=sys.stderr)
    print(save_checkpoint(out, ckpt))
    return 0


def build_parser() -> ArgumentParser:
    t = TrainParams()
    parser = ArgumentParser(prog="gsl-train-plume", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out",
        type=out_folder(DEFAULT_CHECKPOINT.name),
        default=str(DEFAULT_CHECKPOINT),
        help=f"folder of the checkpoint {DEFAULT_CHECKPOINT.name} (a path ending in .pt: that file)",
    )
    parser.add_argument("--seed", type=int, default=t.seed, help="training seed (initialisation and shuffling)")
    parser.add_argument("--max-epochs", type=int, default=t.max_epochs, help="most epochs to train")
    parser.add_argument(
        "--patience", type=int, default=t.patience, help="stop after this many epochs without a better validation loss"
    )
    parser.add_argument("--batch", type=int, default=t.batch, help="samples per optimiser step")
    parser.add_argument("--lr", type=float, default=t.lr, help="learning rate (AdamW, cosine decay)")
    parser.add_argument("--threads", type=int, default=t.threads, help="torch threads (changes the weights)")
    parser.add_argument(
        "--peak-weight",
        type=float,
        default=t.peak_weight,
        help="extra loss weight of the plume's high-concentration cells (0: plain MSE; see TrainParams)",
    )
    parser.add_argument(
        "--near-weight",
        type=float,
        default=t.near_weight,
        help="extra loss weight next to the source (times the source channel; see TrainParams)",
    )
    parser.add_argument(
        "--source-skip",
        action="store_true",
        help="add the learned near-source cusp to the network (DDPMConfig.source_skip); with "
        "--init from a checkpoint without it, it starts at 0",
    )
    parser.add_argument(
        "--wind",
        action="store_true",
        help="give the network the map's wind (u, v) as two more inputs; with --init from a "
        "checkpoint without them, its weights are widened with zeros",
    )
    add_dataset_arguments(parser, seed_flag="--data-seed")  # gsl-plume-dataset's options; its --seed is --data-seed
    parser.add_argument(
        "--init",
        default=None,
        metavar="CHECKPOINT",
        help="continue from this checkpoint's weights (the next stage of a longer schedule; "
        "it must be trained on the same dataset)",
    )
    parser.add_argument(
        "--ensemble",
        nargs="+",
        default=None,
        metavar="CHECKPOINT",
        help="train nothing: write one checkpoint whose model is the mean of these "
        "checkpoints' predictions (same config and dataset)",
    )
    parser.add_argument("--cache-dir", default=None, help="cache (default: $GSL_SWARM_CACHE or ~/.cache/gsl-swarm)")
    return parser


def _train_params(args: argparse.Namespace) -> tuple[TrainParams, DatasetParams]:
    """The training and dataset parameters of the flags; raises GslError on a bad value."""
    params = TrainParams(
        seed=args.seed,
        max_epochs=args.max_epochs,
        patience=args.patience,
        batch=args.batch,
        lr=args.lr,
        threads=args.threads,
        peak_weight=args.peak_weight,
        near_weight=args.near_weight,
    )
    return params, dataset_params(args)


def _train_and_save(args: argparse.Namespace, params: TrainParams, dparams: DatasetParams, t0: float) -> int:
    """Build the dataset, train (from --init's weights, if given), write the checkpoint."""
    dataset = build_dataset(dparams, cache_dir=args.cache_dir)
    init = None
    if args.init:
        try:
            init = load_checkpoint(args.init, expect_data_hash=dataset.data_hash)
        except GslError as exc:
            print(f"gsl-train-plume: --init: {exc}", file=sys.stderr)
            return 2
    config = init.config if init else DDPMConfig()
    if args.wind:
        config = replace(config, wind_channels=True)
    if args.source_skip:
        config = replace(config, source_skip=True)
    ckpt = train(dataset, config, params, init=init, cache_dir=args.cache_dir)
    path = save_checkpoint(
        args.out, replace(ckpt, training={**ckpt.training, "total_wall_s": round(time.perf_counter() - t0, 1)})
    )
    print(
        f"gsl-train-plume: best epoch {ckpt.training['best_epoch']} val mse {ckpt.training['best_val_mse']:.4f} "
        f"(log10²), {time.perf_counter() - t0:.0f} s",
        file=sys.stderr,
    )
    print(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        params, dparams = _train_params(args)
    except GslError as exc:
        print(f"gsl-train-plume: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    if args.ensemble:
        return _write_ensemble(args.ensemble, args.out)
    return _train_and_save(args, params, dparams, t0)


if __name__ == "__main__":
    sys.exit(main())
