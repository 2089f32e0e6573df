"""The training loop shared by the three detectors (``negobs train --model NAME``).

AdamW or SGD, linear warm-up then cosine decay, EMA weights, per-epoch validation AP
(:func:`negobs.metrics.average_precision` on the EMA model), best (EMA) and last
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
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from negobs.errors import InputError, ModelError, UsageError
from negobs.io import atomic_write_json
from negobs.training import distributed as ddp
from negobs.training.detector import MODEL_NAMES, STRIDES, Detector, count_gflops, count_parameters

NORMALIZATION = {"scale": 1 / 255, "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]}
LETTERBOX = {"pad_value": 114, "centred": True}

#: Training settings and their defaults (params.yaml ``train.families.<family>`` overrides).
DEFAULTS: dict[str, Any] = {
    "input_size": 320,
    "batch_size": 16,
    "epochs": 100,
    "time_budget_minutes": None,
    "optimizer": "adamw",
    "lr": 1e-3,
    "final_lr_ratio": 0.05,
    "momentum": 0.937,
    "weight_decay": 5e-4,
    "warmup_epochs": 1.0,
    "ema_decay": 0.9999,
    "ema_tau": 2000,
    "patience": 30,
    "val_interval": 1,  # validate (and consider best.pt) every N epochs, and at the end
    "grad_clip": 10.0,
    "anchors_per_stride": 3,
    "conf_threshold_val": 0.001,
    "nms_iou": 0.45,
    "loss": {},
    "augment": {},
    "threads": None,
}


def model_config(train_params: dict[str, Any], model: str, family: str) -> dict[str, Any]:
    """Merged settings of ``model`` in ``family``: defaults < family < family.models.<model>.

    The architecture is the model entry's ``arch`` mapping.
    """
    if model not in MODEL_NAMES:
        raise UsageError(f"unknown model {model!r}: expected one of {', '.join(MODEL_NAMES)}")
    families = train_params.get("families", {})
    if family not in families:
        known = ", ".join(families) or "none"
        raise UsageError(f"unknown family {family!r} in params.yaml train.families "
                         f"(known: {known})")
    fam = {k: v for k, v in families[family].items() if k != "models"}
    entry = dict(families[family].get("models", {}).get(model, {}))
    cfg = {**DEFAULTS, **fam, **{k: v for k, v in entry.items() if k != "arch"}}
    cfg["arch"] = dict(entry.get("arch", {}))
    for key in ("loss", "augment"):
        cfg[key] = {**fam.get(key, {}), **entry.get(key, {})}
    size = int(cfg["input_size"])
    if size <= 0 or size % 32:
        raise InputError(f"input_size {size} is not a positive multiple of 32",
                         path="params.yaml", field=f"train.families.{family}.input_size")
    if cfg["optimizer"] not in ("adamw", "sgd"):
        raise InputError(f"optimizer must be adamw or sgd, got {cfg['optimizer']!r}",
                         path="params.yaml", field=f"train.families.{family}.optimizer")
    return cfg


def machine_threads() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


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
    import random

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


def build_optimizer(model: torch.nn.Module, cfg: dict[str, Any]) -> torch.optim.Optimizer:
    groups = _param_groups(model, float(cfg["weight_decay"]))
    lr = float(cfg["lr"])
    if cfg["optimizer"] == "sgd":
        return torch.optim.SGD(groups, lr=lr, momentum=float(cfg["momentum"]), nesterov=True)
    return torch.optim.AdamW(groups, lr=lr, betas=(float(cfg["momentum"]), 0.999))


def learning_rate(cfg: dict[str, Any], step: int, warmup_steps: int, progress: float) -> float:
    """Linear warm-up over ``warmup_steps``, then cosine from ``lr`` to ``lr * final_lr_ratio``."""
    lr0, final = float(cfg["lr"]), float(cfg["final_lr_ratio"])
    warm = min(1.0, (step + 1) / max(1, warmup_steps))
    cos = final + (1 - final) * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))
    return lr0 * warm * cos


def params_hash(cfg: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()


def _device(requested: str | None) -> str:
    if requested:
        if requested.startswith("cuda") and not torch.cuda.is_available():
            raise UsageError(f"device {requested!r} requested but CUDA is not available")
        return requested
    return "cuda" if torch.cuda.is_available() else "cpu"


def validation_metrics(model: torch.nn.Module, samples: list, cfg: dict[str, Any],
                       device: str) -> dict[str, float]:
    """Validation AP50 and AP70 (COCO 101-point) of ``model`` on letterboxed samples."""
    from negobs.metrics import average_precision
    from negobs.training.predict import predict_samples

    preds = predict_samples(model, samples, conf_threshold=float(cfg["conf_threshold_val"]),
                            nms_iou=float(cfg["nms_iou"]), device=device)
    gt = [s.annotation for s in samples]
    out = {}
    for name, thr in (("ap50", 0.5), ("ap70", 0.7)):
        ap = average_precision(gt, preds, thr)
        out[name] = 0.0 if not np.isfinite(ap) else float(ap)
    return out


def train(
    model_name: str,
    train_params: dict[str, Any],
    *,
    family: str = "cpu",
    data_root: str | Path = ".",
    out_dir: str | Path | None = None,
    epochs: int | None = None,
    time_budget_minutes: float | None = None,
    resume: bool = False,
    seed: int = 0,
    device: str | None = None,
    max_steps: int | None = None,
    train_split: str | Path | None = None,
    val_split: str | Path | None = None,
    log: Callable[[str], None] = print,
    progress_bar: bool = True,
) -> dict[str, Any]:
    """Train one detector; returns the training summary (also written as ``summary.json``)."""
    from negobs.dataset import class_names
    from negobs.training.anchors import compute_anchors
    from negobs.training.augment import Augment
    from negobs.training.checkpoint import read_checkpoint, save_checkpoint
    from negobs.training.dataset import DetectionDataset, collate, dataset_version, load_samples
    from negobs.training.loss import YoloLoss

    cfg = model_config(train_params, model_name, family)
    if epochs is not None:
        cfg["epochs"] = int(epochs)
    if time_budget_minutes is not None:
        cfg["time_budget_minutes"] = float(time_budget_minutes)
    budget = cfg["time_budget_minutes"]
    budget_s = float(budget) * 60 if budget else None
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
    threads = int(cfg["threads"] or training_threads(info.local_world_size))
    torch.set_num_threads(threads)
    size = int(cfg["input_size"])

    names = class_names(root)
    t_load = time.perf_counter()
    train_samples = load_samples(train_split, root, size, len(names))
    val_samples = load_samples(val_split, root, size, len(names)) if info.is_main else []
    say(f"data: {len(train_samples)} training and {len(val_samples)} validation images "
        f"letterboxed to {size} px ({time.perf_counter() - t_load:.1f} s)")

    last_path, best_path = out / "last.pt", out / "best.pt"
    state: dict[str, Any] | None = None
    if resume:
        if not last_path.is_file():
            raise UsageError(f"--resume: no checkpoint to resume from at {last_path}")
        state = read_checkpoint(last_path)
        if state["meta"]["model"] != model_name:
            raise ModelError(f"checkpoint is a {state['meta']['model']}, not a {model_name}",
                             path=last_path)
        old = state["meta"]
        if old.get("config") != cfg["arch"] or int(old["input_size"]) != size:
            raise ModelError("checkpoint was trained with another architecture or input size "
                             f"({old.get('config')}, {old['input_size']} px) than params.yaml "
                             f"now gives ({cfg['arch']}, {size} px): start without --resume",
                             path=last_path)
        anchors = state["meta"]["anchors"]
        avg_iou = state["meta"].get("anchor_iou", 0.0)
    else:
        anchors, avg_iou = compute_anchors([s.annotation for s in train_samples], size,
                                           per_stride=int(cfg["anchors_per_stride"]), seed=seed)
    say(f"anchors (k-means, IoU distance; mean best IoU {avg_iou:.3f}): {anchors}")

    seed_everything(seed)
    model = Detector(model_name, cfg["arch"], len(names), anchors, size, STRIDES)
    n_params, gflops = count_parameters(model), count_gflops(model, size)
    say(f"model {model_name} ({family}): {n_params:,} parameters, {gflops:.2f} GFLOPs at "
        f"{size} px; device {dev}, {threads} threads, world size {info.world_size}")
    model.to(dev)
    criterion = YoloLoss(model.anchors, STRIDES, len(names), **cfg["loss"]).to(dev)
    optimizer = build_optimizer(model, cfg)
    ema = ModelEMA(model, float(cfg["ema_decay"]), float(cfg["ema_tau"]))

    start_epoch, step, best, stale, elapsed = 0, 0, -1.0, 0, 0.0
    if state is not None:
        model.load_state_dict(state["raw_model"])
        ema.module.load_state_dict(state["model"])
        ema.updates = int(state["ema_updates"])
        optimizer.load_state_dict(state["optimizer"])
        start_epoch, step = int(state["epoch"]) + 1, int(state["step"])
        best, stale = float(state["best_fitness"]), int(state["stale_epochs"])
        elapsed = float(state["elapsed"])
        say(f"resumed from {last_path} after epoch {start_epoch} (step {step})")

    net: torch.nn.Module = model
    if info.enabled:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[info.local_rank] if dev.startswith("cuda") else None)

    augment = Augment(size, cfg["augment"], seed=seed)
    dataset = DetectionDataset(train_samples, augment)
    batch = min(int(cfg["batch_size"]), len(dataset))
    sampler = (torch.utils.data.distributed.DistributedSampler(dataset, seed=seed, drop_last=True)
               if info.enabled else None)
    steps_per_epoch = max(1, (len(sampler) if sampler else len(dataset)) // batch)
    total_steps = steps_per_epoch * int(cfg["epochs"])
    warmup_steps = int(float(cfg["warmup_epochs"]) * steps_per_epoch)

    meta = {
        "model": model_name, "family": family, "config": cfg["arch"], "input_size": size,
        "class_names": names, "anchors": anchors, "anchor_iou": avg_iou, "strides": list(STRIDES),
        "normalization": NORMALIZATION, "letterbox": LETTERBOX, "params_hash": params_hash(cfg),
        "dataset_version": dataset_version(train_split, root), "params": n_params,
        "gflops": gflops, "epoch": -1, "metrics": {},
    }

    live = None
    if info.is_main:
        from dvclive import Live

        live = Live(dir=str(out / "dvclive"), resume=resume, save_dvc_exp=False, dvcyaml=None,
                    report=None)
    history: list[dict[str, Any]] = []
    stop_reason = "epochs"
    epoch = start_epoch - 1
    lr = float(cfg["lr"])
    t0 = time.perf_counter() - elapsed
    try:
        for epoch in range(start_epoch, int(cfg["epochs"])):
            if not cfg["threads"] and epoch > start_epoch:
                torch.set_num_threads(training_threads(info.local_world_size))  # load changes
            seed_everything(seed + epoch)
            augment.reseed(seed + epoch)
            if sampler is not None:
                sampler.set_epoch(epoch)
            gen = torch.Generator().manual_seed(seed + epoch)
            loader = torch.utils.data.DataLoader(
                dataset, batch_size=batch, shuffle=sampler is None, sampler=sampler,
                drop_last=True, collate_fn=collate, num_workers=0, generator=gen)
            net.train()
            sums = {"loss": 0.0, "box": 0.0, "obj": 0.0, "cls": 0.0}
            n_batches, stop = 0, False
            bar = _progress(progress_bar and info.is_main, f"epoch {epoch + 1}", steps_per_epoch)
            for images, targets in loader:
                progress = step / max(1, total_steps)
                if budget_s:
                    progress = max(progress, (time.perf_counter() - t0) / budget_s)
                lr = learning_rate(cfg, step, warmup_steps, progress)
                for group in optimizer.param_groups:
                    group["lr"] = lr
                loss, parts = criterion(net(images.to(dev, non_blocking=True)), targets)
                if not torch.isfinite(loss):
                    raise ModelError(f"training diverged: loss is {float(loss)} at step {step} "
                                     "(lower train.lr)", path=out)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if cfg["grad_clip"]:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), float(cfg["grad_clip"]))
                optimizer.step()
                ema.update(model)
                step += 1
                n_batches += 1
                sums["loss"] += float(loss.detach()) / images.shape[0]
                for k, v in parts.items():
                    sums[k] += v
                bar.advance(f"loss {sums['loss'] / n_batches:.4f} lr {lr:.2e}")
                over_time = bool(budget_s) and time.perf_counter() - t0 >= budget_s
                over_steps = max_steps is not None and step >= max_steps
                if ddp.any_rank(over_time or over_steps, info, dev):
                    stop = True
                    stop_reason = "time budget" if over_time else "max steps"
                    break
            bar.close()
            record = {"epoch": epoch + 1, "step": step, "lr": lr,
                      **{f"train/{k}": v / max(1, n_batches) for k, v in sums.items()},
                      "elapsed_s": time.perf_counter() - t0}
            improved = False
            last_epoch = stop or epoch + 1 >= int(cfg["epochs"])
            validate = last_epoch or (epoch + 1) % max(1, int(cfg["val_interval"])) == 0
            if info.is_main and not validate:
                history.append(record)
                _log_live(live, record)
            elif info.is_main:
                val = validation_metrics(ema.module, val_samples, cfg, dev)
                record.update({f"val/{k}": v for k, v in val.items()})
                improved = val["ap50"] > best
                if improved:
                    best, stale = val["ap50"], 0
                else:
                    stale += 1
                record["elapsed_s"] = time.perf_counter() - t0  # validation included
                history.append(record)
                _log_live(live, record)
                say(f"epoch {epoch + 1}/{cfg['epochs']}: loss {record['train/loss']:.4f} "
                    f"val AP50 {val['ap50']:.3f} AP70 {val['ap70']:.3f} "
                    f"(best {best:.3f}) {record['elapsed_s']:.0f} s")
                meta.update(epoch=epoch, metrics=val)
                ckpt = {"model": ema.module.state_dict(), "meta": dict(meta)}
                if improved:
                    save_checkpoint(best_path, ckpt)
                save_checkpoint(last_path, {
                    **ckpt, "raw_model": model.state_dict(), "optimizer": optimizer.state_dict(),
                    "ema_updates": ema.updates, "epoch": epoch, "step": step,
                    "best_fitness": best, "stale_epochs": stale,
                    "elapsed": time.perf_counter() - t0,
                })
            patience = math.ceil(int(cfg["patience"]) / max(1, int(cfg["val_interval"])))
            early = info.is_main and stale >= patience
            if ddp.broadcast_flag(early, info, dev) and not stop:
                stop = True
                stop_reason = f"early stopping (no AP50 gain in {cfg['patience']} epochs)"
            if stop:
                break
        sync = ddp.max_parameter_difference(model, info)
    finally:
        if live is not None:
            live.end()
    train_seconds = time.perf_counter() - t0
    summary = {
        "model": model_name, "family": family, "epochs_run": epoch + 1, "steps": step,
        "stop_reason": stop_reason, "train_seconds": round(train_seconds, 1),
        "time_budget_minutes": budget, "best_val_ap50": best, "params": n_params,
        "gflops": round(gflops, 3), "input_size": size, "threads": threads,
        "device": dev, "world_size": info.world_size, "ddp_max_param_diff": sync,
        "last_epoch": history[-1] if history else None,
    }
    if info.is_main:
        atomic_write_json(out / "summary.json", summary)
        say(f"done: {stop_reason} after {epoch + 1} epochs / {step} steps in "
            f"{train_seconds:.0f} s; best val AP50 {best:.3f} -> {best_path}")
    ddp.cleanup(info)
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
        if enabled:
            import sys

            if sys.stderr.isatty():
                from rich.progress import Progress

                self.p = Progress(transient=True)
                self.task = self.p.add_task(title, total=total)
                self.p.start()

    def advance(self, text: str) -> None:
        if self.p is not None:
            self.p.update(self.task, advance=1, description=text)

    def close(self) -> None:
        if self.p is not None:
            self.p.stop()
