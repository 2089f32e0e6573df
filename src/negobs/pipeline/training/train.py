"""The training loop shared by the detectors (``negobs train --model NAME``).

``--model darknet`` trains a Darknet cfg (:mod:`negobs.pipeline.training.darknet`), started from a
Darknet ``.weights`` file when one is given (``--weights``; heads re-made for our classes,
the loaded layers optionally frozen for ``freeze_epochs``), its own box decoding in the loss.

AdamW or SGD, linear warm-up then cosine decay, EMA weights, per-epoch validation AP
(:func:`negobs.pipeline.metrics.average_precision` on the EMA model), best (EMA) and last
checkpoints, resume, deterministic seeds, early stopping, a time budget, dvclive logging and
DistributedDataParallel under ``torchrun``.

Learning-rate progress is ``max(step / total_steps, elapsed / time_budget)``: with a time budget
the cosine anneals over the budget, so a short run still ends at a low learning rate.
Determinism: every epoch reseeds torch, the sampler and the augmentations with
``seed + epoch``, so a run resumed from ``last.pt`` repeats the uninterrupted one (with the
same threads and device; a time budget makes the schedule depend on speed).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.progress import Progress

from negobs.core.errors import InputError, ModelError, UsageError
from negobs.core.io import atomic_write_json, usable_cores
from negobs.pipeline.dataset import class_names
from negobs.pipeline.metrics import average_precision
from negobs.pipeline.training import darknet
from negobs.pipeline.training import distributed as ddp
from negobs.pipeline.training.anchors import box_sizes, compute_anchors, wh_iou
from negobs.pipeline.training.augment import Augment
from negobs.pipeline.training.checkpoint import read_checkpoint, save_checkpoint
from negobs.pipeline.training.config import TrainConfig, given
from negobs.pipeline.training.darknet import DarknetDetector, cfg_anchors, init_label
from negobs.pipeline.training.dataset import (
    DetectionDataset,
    collate,
    dataset_version,
    load_samples,
)
from negobs.pipeline.training.detector import (
    STRIDES,
    Detector,
    count_gflops,
    count_parameters,
)
from negobs.pipeline.training.loss import YoloLoss
from negobs.pipeline.training.predict import predict_samples

ANCHOR_METHODS = ("data", "yolov4-tiny", "cfg")

NORMALIZATION = {"scale": 1 / 255, "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]}
LETTERBOX = {"pad_value": 114, "centred": True}

def machine_threads() -> int:
    """CPU cores this process may use."""
    return usable_cores()


def busy_cores(samples: int = 5, interval: float = 0.05) -> float:
    """Cores other processes keep busy now: runnable tasks in ``/proc/loadavg`` minus this one.

    The median of a few samples (the 1-minute load average lags by minutes); falls back to the
    load average where ``/proc`` is absent.
    """
    counts = []
    for i in range(samples):
        try:
            running = Path("/proc/loadavg").read_text().split()[3].split("/")[0]
            counts.append(max(0, int(running) - 1))
        except (OSError, IndexError, ValueError):
            try:
                return float(os.getloadavg()[0])
            except OSError:  # pragma: no cover
                return 0.0
        if i + 1 < samples:
            time.sleep(interval)
    return float(np.median(counts))


def training_threads(local_world_size: int = 1) -> int:
    """Threads for torch: this process's share of the cores, less those others keep busy.

    On a shared machine more OpenMP threads than free cores is many times slower (threads
    spin at barriers), so busy cores are subtracted. ``threads`` in params.yaml overrides it.
    """
    cores = machine_threads()
    share = max(1, cores // max(1, local_world_size))
    return max(1, min(share, int(cores - busy_cores() + 0.5)))


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


class ModelEMA:
    """Exponential moving average of the weights with YOLOv5's warm-up of the decay.

    ``decay_t = decay * (1 - exp(-t / tau))``: early weights are forgotten quickly.
    """

    def __init__(self, model: torch.nn.Module, decay: float, tau: float, updates: int = 0) -> None:
        self.module = copy.deepcopy(model).eval()
        for p in self.module.parameters():
            p.requires_grad_(False)
        self.decay, self.tau, self.updates = decay, tau, updates

    def update(self, model: torch.nn.Module) -> None:
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / self.tau))
        msd = model.state_dict()
        with torch.no_grad():
            for k, v in self.module.state_dict().items():
                if v.dtype.is_floating_point:
                    v.mul_(d).add_(msd[k].detach(), alpha=1 - d)
                else:
                    v.copy_(msd[k])


def _param_groups(model: torch.nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    """Weight decay on conv/linear weights only (not on biases or norm layers)."""
    decay, no_decay = [], []
    for module in model.modules():
        for name, p in module.named_parameters(recurse=False):
            is_norm = isinstance(module, torch.nn.modules.batchnorm._NormBase)
            (no_decay if name == "bias" or is_norm else decay).append(p)
    return [{"params": decay, "weight_decay": weight_decay},
            {"params": no_decay, "weight_decay": 0.0}]


def build_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    groups = _param_groups(model, float(cfg.weight_decay))
    lr = float(cfg.lr)
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(groups, lr=lr, momentum=float(cfg.momentum), nesterov=True)
    return torch.optim.AdamW(groups, lr=lr, betas=(float(cfg.momentum), 0.999))


def learning_rate(cfg: TrainConfig, step: int, warmup_steps: int, progress: float) -> float:
    """Linear warm-up over ``warmup_steps``, then cosine from ``lr`` to ``lr * final_lr_ratio``."""
    lr0, final = float(cfg.lr), float(cfg.final_lr_ratio)
    warm = min(1.0, (step + 1) / max(1, warmup_steps))
    cos = final + (1 - final) * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))
    return lr0 * warm * cos


def params_hash(cfg: TrainConfig) -> str:
    """sha256 of the run's settings (:meth:`TrainConfig.record`)."""
    return hashlib.sha256(json.dumps(cfg.record(), sort_keys=True, default=str).encode()
                          ).hexdigest()


def _device(requested: str | None) -> str:
    if requested:
        if requested.startswith("cuda") and not torch.cuda.is_available():
            raise UsageError(f"device {requested!r} requested but CUDA is not available")
        return requested
    return "cuda" if torch.cuda.is_available() else "cpu"


def validation_metrics(model: torch.nn.Module, samples: list, cfg: TrainConfig,
                       device: str) -> dict[str, float]:
    """Validation AP50 and AP70 (COCO 101-point) of ``model`` on letterboxed samples."""
    preds = predict_samples(model, samples, conf_threshold=float(cfg.conf_threshold_val),
                            nms_iou=float(cfg.nms_iou), device=device)
    gt = [s.annotation for s in samples]
    out = {}
    for name, thr in (("ap50", 0.5), ("ap70", 0.7)):
        ap = average_precision(gt, preds, thr)
        out[name] = 0.0 if not np.isfinite(ap) else float(ap)
    return out


@dataclass
class TrainRun:
    """Everything one training run holds between its steps (setup, epochs, validation)."""

    model_name: str
    family: str
    cfg: TrainConfig
    out: Path
    dev: str
    info: Any  # distributed.DistInfo
    say: Callable[[str], None]
    threads: int
    size: int
    seed: int
    budget_s: float | None
    max_steps: int | None
    progress_bar: bool
    val_samples: list
    model: torch.nn.Module
    net: torch.nn.Module
    criterion: torch.nn.Module
    optimizer: torch.optim.Optimizer
    ema: ModelEMA
    augment: Any
    dataset: Any
    sampler: Any
    batch: int
    steps_per_epoch: int
    total_steps: int
    warmup_steps: int
    meta: dict[str, Any]
    n_params: int
    gflops: float
    live: Any = None
    start_epoch: int = 0
    step: int = 0
    best: float = -1.0
    stale: int = 0
    t0: float = 0.0
    lr: float = 0.0
    history: list[dict[str, Any]] = field(default_factory=list)
    stop_reason: str = "epochs"

    @property
    def last_path(self) -> Path:
        return self.out / "last.pt"

    @property
    def best_path(self) -> Path:
        return self.out / "best.pt"


def train(
    model_name: str,
    config: TrainConfig,
    *,
    family: str = "cpu",
    data_root: str | Path = ".",
    out_dir: str | Path | None = None,
    resume: bool = False,
    seed: int = 0,
    device: str | None = None,
    max_steps: int | None = None,
    train_split: str | Path | None = None,
    val_split: str | Path | None = None,
    log: Callable[[str], None] = print,
    progress_bar: bool = True,
) -> dict[str, Any]:
    """Train one detector with ``config`` (:func:`negobs.pipeline.training.config.model_config`
    of ``family``, the command line's overrides applied); returns the training summary (also
    written as ``summary.json``).

    The steps, as in Ultralytics' trainer: :func:`setup_run` (data, model, optimizer,
    resume), :func:`train_epoch` per epoch, :func:`validate_and_save` (val AP50 picks
    ``best.pt`` and drives early stopping), :func:`finish_run` (summary)."""
    run = setup_run(model_name, config, family=family, data_root=data_root, out_dir=out_dir,
                    resume=resume, seed=seed, device=device, max_steps=max_steps,
                    train_split=train_split, val_split=val_split, log=log,
                    progress_bar=progress_bar)
    epoch = run.start_epoch - 1
    try:
        for epoch in range(run.start_epoch, int(run.cfg.epochs)):
            record, stop = train_epoch(run, epoch)
            last_epoch = stop or epoch + 1 >= int(run.cfg.epochs)
            validate = last_epoch or (epoch + 1) % max(1, int(run.cfg.val_interval)) == 0
            if run.info.is_main and not validate:
                run.history.append(record)
                _log_live(run.live, record)
            elif run.info.is_main:
                validate_and_save(run, epoch, record)
            patience = math.ceil(int(run.cfg.patience) / max(1, int(run.cfg.val_interval)))
            early = run.info.is_main and run.stale >= patience
            if ddp.broadcast_flag(early, run.info, run.dev) and not stop:
                stop = True
                run.stop_reason = f"early stopping (no AP50 gain in {run.cfg.patience} epochs)"
            if stop:
                break
        sync = ddp.max_parameter_difference(run.model, run.info)
    finally:
        if run.live is not None:
            run.live.end()
    return finish_run(run, epoch, sync)


def _resolve_config(cfg: TrainConfig, model_name: str, family: str) -> TrainConfig:
    """``cfg`` checked for ``model_name``; a darknet model's cfg read (its text goes into the
    checkpoint) and its weights file checked before any data loads."""
    field = f"train.families.{family}"
    if cfg.anchors not in ANCHOR_METHODS or (cfg.anchors == "cfg"
                                                 and model_name != "darknet"):
        raise InputError(f"anchors {cfg.anchors!r}: expected data or yolov4-tiny (cfg: "
                         "darknet only)", path="params.yaml", field=f"{field}.anchors")
    if model_name != "darknet":
        if cfg.weights:
            raise UsageError(f"--weights (a Darknet file) needs --model darknet, not "
                             f"{model_name}")
        return cfg

    cfg = replace(cfg, arch=darknet.resolve_arch(cfg.arch, f"{field}.models.darknet.arch"))
    if cfg.weights:
        darknet.check_weights(cfg.weights, cfg.arch)
    elif cfg.require_weights:
        raise UsageError(f"family {family!r} fine-tunes pretrained weights: pass --weights "
                         f"PATH (a Darknet .weights file of {cfg.arch['cfg_file']})")
    return cfg


def _resume_state(last_path: Path, model_name: str, cfg: TrainConfig, size: int
                  ) -> dict[str, Any]:
    """The checkpoint to resume from, refused when it is another model or architecture."""
    if not last_path.is_file():
        raise UsageError(f"--resume: no checkpoint to resume from at {last_path}")
    state = read_checkpoint(last_path)
    if state["meta"]["model"] != model_name:
        raise ModelError(f"checkpoint is a {state['meta']['model']}, not a {model_name}",
                         path=last_path)
    old = state["meta"]
    if old.get("config") != cfg.arch or int(old["input_size"]) != size:
        raise ModelError("checkpoint was trained with another architecture or input size "
                         f"({old.get('config')}, {old['input_size']} px) than params.yaml "
                         f"now gives ({cfg.arch}, {size} px): start without --resume",
                         path=last_path)
    return state


def setup_run(model_name: str, config: TrainConfig, *, family: str,
              data_root: str | Path, out_dir: str | Path | None, resume: bool, seed: int,
              device: str | None, max_steps: int | None, train_split: str | Path | None,
              val_split: str | Path | None, log: Callable[[str], None],
              progress_bar: bool) -> TrainRun:
    """Data, anchors, model, loss, optimizer, EMA, sampler and logger of a run (resumed
    from ``last.pt`` with ``resume``)."""
    cfg = _resolve_config(config, model_name, family)
    budget = cfg.time_budget_minutes
    root = Path(data_root)
    out = Path(out_dir) if out_dir is not None else Path("training") / model_name
    train_split = Path(train_split) if train_split else root / "data" / "splits" / "train.txt"
    val_split = Path(val_split) if val_split else root / "data" / "splits" / "val.txt"
    dev = _device(device)
    info = ddp.setup(dev)
    if info.enabled and dev.startswith("cuda"):
        dev = f"cuda:{info.local_rank}"
        torch.cuda.set_device(dev)
    say = log if info.is_main else (lambda _msg: None)
    if info.enabled and cfg.freeze_epochs:
        raise UsageError("freeze_epochs is not supported under torchrun (DDP needs every "
                         "parameter's gradient): set it to 0")
    threads = int(cfg.threads or training_threads(info.local_world_size))
    torch.set_num_threads(threads)
    size = int(cfg.input_size)

    names = class_names(root)
    t_load = time.perf_counter()
    train_samples = load_samples(train_split, root, size, len(names))
    val_samples = load_samples(val_split, root, size, len(names)) if info.is_main else []
    say(f"data: {len(train_samples)} training and {len(val_samples)} validation images "
        f"letterboxed to {size} px ({time.perf_counter() - t_load:.1f} s)")

    state = _resume_state(out / "last.pt", model_name, cfg, size) if resume else None
    if state is not None:
        anchors = state["meta"]["anchors"]
        avg_iou = state["meta"].get("anchor_iou", 0.0)
    else:
        anchors, avg_iou = _anchors(cfg, train_samples, size, seed)
    how = "k-means, IoU distance" if cfg.anchors == "data" else cfg.anchors
    say(f"anchors ({how}; mean best IoU {avg_iou:.3f}): {anchors}")
    run = _build_run(model_name, family, cfg, out, dev, info, say, threads, size, seed, names,
                     anchors, avg_iou, train_samples, val_samples, train_split, root)
    run.budget_s = float(budget) * 60 if budget else None
    run.max_steps, run.progress_bar = max_steps, progress_bar
    if state is not None:
        _restore(run, state)
    if info.enabled:  # wrapped after the resumed weights are in
        run.net = torch.nn.parallel.DistributedDataParallel(
            run.model, device_ids=[info.local_rank] if dev.startswith("cuda") else None)
    if info.is_main:
        from dvclive import Live  # lazy: optional extra [train]

        run.live = Live(dir=str(out / "dvclive"), resume=resume, save_dvc_exp=False,
                        dvcyaml=None, report=None)
    run.lr = float(cfg.lr)
    run.t0 = time.perf_counter() - run.t0  # t0 holds the resumed elapsed time until here
    return run


def _anchors(cfg: TrainConfig, train_samples: list, size: int, seed: int
             ) -> tuple[list, float]:
    """Anchors of a new run (k-means of the training boxes, yolov4-tiny's, or the Darknet
    cfg's own) and their mean best IoU with the training boxes."""
    heads, per_head = 2, int(cfg.anchors_per_stride)
    if "darknet_cfg" in cfg.arch:
        own = cfg_anchors(cfg.arch)
        heads, per_head = len(own), len(own[0])
        if cfg.anchors == "cfg":
            wh = box_sizes([s.annotation for s in train_samples], size)
            flat = np.asarray(own, dtype=np.float64).reshape(-1, 2)
            iou = float(wh_iou(wh, flat).max(axis=1).mean()) if len(wh) else 0.0
            return own, iou
    return compute_anchors([s.annotation for s in train_samples], size, num_strides=heads,
                           per_stride=per_head, seed=seed, method=cfg.anchors)


def _make_model(model_name: str, cfg: TrainConfig, num_classes: int, anchors: Any,
                size: int, say: Callable[[str], None]) -> tuple[torch.nn.Module, str, Any]:
    """The detector of a new run, a darknet one initialised from ``cfg.weights`` when
    given; returns it, what it was initialised from, and the load report."""
    if model_name != "darknet":
        return Detector(model_name, cfg.arch, num_classes, anchors, size, STRIDES), \
            "scratch", None

    arch = cfg.arch
    model = DarknetDetector(arch["darknet_cfg"], num_classes, size, anchors,
                            cfg_name=arch["cfg_file"])
    report = model.load_darknet(cfg.weights) if cfg.weights else None
    if report:
        say(f"initialised from {report['file']}: {report['conv_layers_loaded']} of "
            f"{report['conv_layers_total']} convolutional layers loaded (the file's first "
            f"{report['layers']} layers; heads re-made for {num_classes} class(es): "
            f"{len(model.remade)}); {report['sha256']}")
    else:
        say(f"initialised from scratch ({arch['cfg_file']})")
    return model, init_label(report), report


def _build_run(model_name: str, family: str, cfg: TrainConfig, out: Path, dev: str,
               info: Any, say: Callable[[str], None], threads: int, size: int, seed: int,
               names: list[str], anchors: Any, avg_iou: float, train_samples: list,
               val_samples: list, train_split: Path, root: Path) -> TrainRun:
    """Model, loss, optimizer, EMA, augmentation, sampler and checkpoint metadata."""
    seed_everything(seed)
    model, init, init_report = _make_model(model_name, cfg, len(names), anchors, size, say)
    strides = tuple(getattr(model, "strides", STRIDES))
    n_params, gflops = count_parameters(model), count_gflops(model, size)
    say(f"model {model_name} ({family}): {n_params:,} parameters, {gflops:.2f} GFLOPs at "
        f"{size} px; device {dev}, {threads} threads, world size {info.world_size}")
    model.to(dev)
    criterion = YoloLoss(model.anchors, strides, len(names), **given(cfg.loss),
                         box_param=getattr(model, "box_param", None)).to(dev)
    optimizer = build_optimizer(model, cfg)
    ema = ModelEMA(model, float(cfg.ema_decay), float(cfg.ema_tau))
    augment = Augment(size, cfg.augment, seed=seed)
    dataset = DetectionDataset(train_samples, augment)
    batch = min(int(cfg.batch_size), len(dataset))
    sampler = (torch.utils.data.distributed.DistributedSampler(dataset, seed=seed, drop_last=True)
               if info.enabled else None)
    steps_per_epoch = max(1, (len(sampler) if sampler else len(dataset)) // batch)
    meta = {
        "model": model_name, "family": family, "config": cfg.arch, "input_size": size,
        "class_names": names, "anchors": anchors, "anchor_iou": avg_iou, "strides": list(strides),
        "normalization": NORMALIZATION, "letterbox": LETTERBOX, "params_hash": params_hash(cfg),
        "dataset_version": dataset_version(train_split, root), "params": n_params,
        "gflops": gflops, "epoch": -1, "metrics": {}, "init": init,
        "init_detail": _plain(init_report),
    }
    return TrainRun(
        model_name=model_name, family=family, cfg=cfg, out=out, dev=dev, info=info, say=say,
        threads=threads, size=size, seed=seed, budget_s=None, max_steps=None,
        progress_bar=True, val_samples=val_samples, model=model, net=model,
        criterion=criterion, optimizer=optimizer, ema=ema, augment=augment, dataset=dataset,
        sampler=sampler, batch=batch, steps_per_epoch=steps_per_epoch,
        total_steps=steps_per_epoch * int(cfg.epochs),
        warmup_steps=int(float(cfg.warmup_epochs) * steps_per_epoch), meta=meta,
        n_params=n_params, gflops=gflops)


def _plain(report: dict[str, Any] | None) -> dict[str, Any] | None:
    """A load report as checkpoint-safe plain values (``weights_only=True`` loads them)."""
    return None if report is None else json.loads(json.dumps(report, default=str))


def _restore(run: TrainRun, state: dict[str, Any]) -> None:
    """Weights, EMA, optimizer and counters of a resumed run."""
    run.model.load_state_dict(state["raw_model"])
    run.ema.module.load_state_dict(state["model"])
    run.ema.updates = int(state["ema_updates"])
    run.optimizer.load_state_dict(state["optimizer"])
    run.start_epoch, run.step = int(state["epoch"]) + 1, int(state["step"])
    run.best, run.stale = float(state["best_fitness"]), int(state["stale_epochs"])
    run.t0 = float(state["elapsed"])
    old = state["meta"]
    run.meta.update(init=old.get("init", "scratch"), init_detail=old.get("init_detail"))
    if hasattr(run.model, "pretrained") and old.get("init_detail"):
        run.model.pretrained = list(old["init_detail"].get("loaded_layers", []))
    run.say(f"resumed from {run.last_path} after epoch {run.start_epoch} (step {run.step})")


def train_epoch(run: TrainRun, epoch: int) -> tuple[dict[str, Any], bool]:
    """One epoch of updates (reseeded with ``seed + epoch``); returns its record and whether
    the time budget or ``max_steps`` ended training."""
    cfg, info = run.cfg, run.info
    if not cfg.threads and epoch > run.start_epoch:
        torch.set_num_threads(training_threads(info.local_world_size))  # load changes
    freeze = float(cfg.freeze_epochs or 0)
    if freeze and callable(getattr(run.model, "freeze", None)):
        run.model.freeze(epoch < freeze)
        if epoch in (run.start_epoch, math.ceil(freeze)):
            run.say(f"epoch {epoch + 1}: pretrained layers "
                    f"{'frozen' if epoch < freeze else 'thawed'}")
    seed_everything(run.seed + epoch)
    run.augment.reseed(run.seed + epoch)
    if run.sampler is not None:
        run.sampler.set_epoch(epoch)
    gen = torch.Generator().manual_seed(run.seed + epoch)
    loader = torch.utils.data.DataLoader(
        run.dataset, batch_size=run.batch, shuffle=run.sampler is None, sampler=run.sampler,
        drop_last=True, collate_fn=collate, num_workers=0, generator=gen)
    run.net.train()
    sums = {"loss": 0.0, "box": 0.0, "obj": 0.0, "cls": 0.0}
    n_batches, stop = 0, False
    bar = _progress(run.progress_bar and info.is_main, f"epoch {epoch + 1}", run.steps_per_epoch)
    for images, targets in loader:
        _train_step(run, images, targets, sums)
        n_batches += 1
        bar.advance(f"loss {sums['loss'] / n_batches:.4f} lr {run.lr:.2e}")
        over_time = bool(run.budget_s) and time.perf_counter() - run.t0 >= run.budget_s
        over_steps = run.max_steps is not None and run.step >= run.max_steps
        if ddp.any_rank(over_time or over_steps, info, run.dev):
            stop = True
            run.stop_reason = "time budget" if over_time else "max steps"
            break
    bar.close()
    record = {"epoch": epoch + 1, "step": run.step, "lr": run.lr,
              **{f"train/{k}": v / max(1, n_batches) for k, v in sums.items()},
              "elapsed_s": time.perf_counter() - run.t0}
    return record, stop


def multi_scale(images: torch.Tensor, targets: torch.Tensor, factors: Any, size: int
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """The batch resized (bilinear) to ``size`` x a factor drawn in ``factors``, rounded to a
    multiple of 32 (YOLOv3's ``random=1``, Ultralytics' ``multi_scale``); boxes follow."""
    if not factors:
        return images, targets
    lo, hi = (float(f) for f in factors)
    factor = lo + (hi - lo) * float(torch.rand(()))
    new = max(32, int(round(size * factor / 32)) * 32)
    if new == images.shape[-1]:
        return images, targets
    scaled = targets.clone()
    scaled[:, 2:6] *= new / images.shape[-1]
    images = torch.nn.functional.interpolate(images, size=(new, new), mode="bilinear",
                                             align_corners=False)
    return images, scaled


def _train_step(run: TrainRun, images: torch.Tensor, targets: Any,
                sums: dict[str, float]) -> None:
    """One optimizer update at the scheduled learning rate, EMA included."""
    cfg = run.cfg
    progress = run.step / max(1, run.total_steps)
    if run.budget_s:
        progress = max(progress, (time.perf_counter() - run.t0) / run.budget_s)
    run.lr = learning_rate(cfg, run.step, run.warmup_steps, progress)
    for group in run.optimizer.param_groups:
        group["lr"] = run.lr
    images, targets = multi_scale(images, targets, cfg.multi_scale, run.size)
    loss, parts = run.criterion(run.net(images.to(run.dev, non_blocking=True)), targets)
    if not torch.isfinite(loss):
        raise ModelError(f"training diverged: loss is {float(loss)} at step {run.step} "
                         "(lower train.lr)", path=run.out)
    run.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if cfg.grad_clip:
        torch.nn.utils.clip_grad_norm_(run.model.parameters(), float(cfg.grad_clip))
    run.optimizer.step()
    run.ema.update(run.model)
    run.step += 1
    sums["loss"] += float(loss.detach()) / images.shape[0]
    for k, v in parts.items():
        sums[k] += v


def validate_and_save(run: TrainRun, epoch: int, record: dict[str, Any]) -> None:
    """Val AP50 of the EMA model: ``best.pt`` when it improved (else one more stale
    validation), ``last.pt`` always (with what resuming needs)."""
    val = validation_metrics(run.ema.module, run.val_samples, run.cfg, run.dev)
    record.update({f"val/{k}": v for k, v in val.items()})
    improved = val["ap50"] > run.best
    if improved:
        run.best, run.stale = val["ap50"], 0
    else:
        run.stale += 1
    record["elapsed_s"] = time.perf_counter() - run.t0  # validation included
    run.history.append(record)
    _log_live(run.live, record)
    run.say(f"epoch {epoch + 1}/{run.cfg.epochs}: loss {record['train/loss']:.4f} "
            f"val AP50 {val['ap50']:.3f} AP70 {val['ap70']:.3f} "
            f"(best {run.best:.3f}) {record['elapsed_s']:.0f} s")
    run.meta.update(epoch=epoch, metrics=val)
    ckpt = {"model": run.ema.module.state_dict(), "meta": dict(run.meta)}
    if improved:
        save_checkpoint(run.best_path, ckpt)
    save_checkpoint(run.last_path, {
        **ckpt, "raw_model": run.model.state_dict(), "optimizer": run.optimizer.state_dict(),
        "ema_updates": run.ema.updates, "epoch": epoch, "step": run.step,
        "best_fitness": run.best, "stale_epochs": run.stale,
        "elapsed": time.perf_counter() - run.t0,
    })


def finish_run(run: TrainRun, epoch: int, sync: Any) -> dict[str, Any]:
    """The run's summary (``summary.json`` on the main process)."""
    train_seconds = time.perf_counter() - run.t0
    summary = {
        "model": run.model_name, "family": run.family, "epochs_run": epoch + 1,
        "steps": run.step, "stop_reason": run.stop_reason,
        "train_seconds": round(train_seconds, 1),
        "time_budget_minutes": run.cfg.time_budget_minutes, "best_val_ap50": run.best,
        "params": run.n_params, "gflops": round(run.gflops, 3), "input_size": run.size,
        "init": run.meta.get("init", "scratch"),
        "threads": run.threads, "device": run.dev, "world_size": run.info.world_size,
        "ddp_max_param_diff": sync,
        "last_epoch": run.history[-1] if run.history else None,
    }
    if run.info.is_main:
        atomic_write_json(run.out / "summary.json", summary)
        run.say(f"done: {run.stop_reason} after {epoch + 1} epochs / {run.step} steps in "
                f"{train_seconds:.0f} s; best val AP50 {run.best:.3f} -> {run.best_path}")
    ddp.cleanup(run.info)
    return summary


def _log_live(live, record: dict[str, Any]) -> None:  # noqa: ANN001
    if live is None:
        return
    for key, value in record.items():
        if key not in ("epoch", "step") and isinstance(value, float | int):
            live.log_metric(key, value)
    live.next_step()


class _progress:
    """A rich progress bar over one epoch's steps (silent when disabled or not a terminal)."""

    def __init__(self, enabled: bool, title: str, total: int) -> None:
        self.p = None
        if enabled and sys.stderr.isatty():
            self.p = Progress(transient=True)
            self.task = self.p.add_task(title, total=total)
            self.p.start()

    def advance(self, text: str) -> None:
        if self.p is not None:
            self.p.update(self.task, advance=1, description=text)

    def close(self) -> None:
        if self.p is not None:
            self.p.stop()
