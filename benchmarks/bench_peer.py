"""Peer comparison: our `cpu` Tiny-YOLO vs Ultralytics YOLOv8n, same split, input and budget.

YOLOv8n is built from its yaml (``yolov8n.yaml``, ``pretrained=False``: no weights are
downloaded), trained fully offline on CPU on the same train split for the same wall-clock
budget as our tinyyolo (``train.families.<family>.models.tinyyolo.time_budget_minutes`` in
params.yaml, or ``--minutes``), exported to ONNX at the same input size, and then both
models are measured in this one run: AP50 on the same split with the same
letterbox, NMS (IoU 0.45) and AP code (:func:`negobs.pipeline.metrics.average_precision`), and
onnxruntime CPU throughput at batch 1 with the same threads.

Needs the optional extra ``peer`` (``pip install -e '.[peer]'``, i.e.
``ultralytics-opencv-headless``); without it the script prints a message and exits 0.

    .venv/bin/python benchmarks/bench_peer.py [--ours export/tinyyolo.onnx] [--minutes M]
        [--out eval/peer.json] [--threads 0]

Goals: ours >= 1.1 x YOLOv8n's AP50 (test split) and >= 1.5 x its throughput.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_real_photos import recorded_path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SPEED_GOAL = 1.5
AP50_GOAL = 1.1  # ours / YOLOv8n's AP50 on the test split, same budget and input


def _offline_environment(config_dir: Path) -> None:
    """Ultralytics quiet and offline: before it is imported (see docs/environment)."""
    os.environ["YOLO_OFFLINE"] = "True"
    os.environ["YOLO_AUTOINSTALL"] = "0"
    os.environ["YOLO_CONFIG_DIR"] = str(config_dir)
    os.environ.setdefault("YOLO_VERBOSE", "False")
    font_dir = config_dir / "Ultralytics"
    font_dir.mkdir(parents=True, exist_ok=True)
    import matplotlib

    ttf = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
    for name in ("Arial.ttf", "Arial.Unicode.ttf"):
        if not (font_dir / name).exists():
            shutil.copyfile(ttf, font_dir / name)


def _budget_minutes(family: str | None) -> float:
    """tinyyolo's training budget in ``family`` (params.yaml's family when None)."""
    from negobs.cli.params import project_params
    from negobs.pipeline.training.config import model_config

    train = project_params(REPO / "params.yaml").train
    budget = model_config(train, "tinyyolo", family or train.family).time_budget_minutes
    return float(budget if budget is not None else 5.0)


def _ultralytics_dataset(work: Path, train: Path, val: Path,
                         root: Path) -> tuple[Path, list[str]]:
    """An Ultralytics layout (images/{train,val} links, labels from labels/yolo) in ``work``."""
    from negobs.pipeline.dataset import class_names, label_path, read_split

    names = class_names(root)
    for split, lst in (("train", train), ("val", val)):
        (work / "images" / split).mkdir(parents=True)
        (work / "labels" / split).mkdir(parents=True)
        for img in read_split(lst, root):
            (work / "images" / split / img.name).symlink_to(img.resolve())
            label = label_path(img, root)
            shutil.copyfile(label, work / "labels" / split / f"{img.stem}.txt")
    yaml = work / "data.yaml"
    yaml.write_text(
        f"path: {work}\ntrain: images/train\nval: images/val\nnc: {len(names)}\n"
        "names:\n" + "".join(f"  {i}: {json.dumps(n)}\n" for i, n in enumerate(names)))
    return yaml, names


def _train_yolov8n(data: Path, work: Path, imgsz: int, minutes: float, seed: int) -> Path:
    from ultralytics import YOLO, settings

    quiet = {"sync": False, "dvc": False, "mlflow": False, "wandb": False, "tensorboard": False,
             "clearml": False, "comet": False, "neptune": False, "raytune": False, "hub": False}
    settings.update({k: v for k, v in quiet.items() if k in settings})
    model = YOLO("yolov8n.yaml")
    model.train(
        data=str(data), imgsz=imgsz, epochs=1000, time=minutes / 60.0, patience=1000,
        device="cpu", workers=0, batch=16, pretrained=False, amp=False, plots=False,
        project=str(work / "runs"), name="yolov8n", exist_ok=True, seed=seed,
        deterministic=False, verbose=False, cache=True,
    )
    best = work / "runs" / "yolov8n" / "weights" / "best.pt"
    exported = YOLO(str(best)).export(format="onnx", imgsz=imgsz, opset=17, dynamic=False,
                                      simplify=False, nms=False, batch=1)
    return Path(exported)


class PeerOnnx:
    """YOLOv8n ONNX (``output0`` [1, 4 + C, N]: cx cy w h, class scores) in the negobs format."""

    def __init__(self, path: Path, imgsz: int, threads: int) -> None:
        import onnxruntime as ort

        from negobs.deploy.runtime.detector import session_options

        self.session = ort.InferenceSession(str(path), sess_options=session_options(threads),
                                            providers=["CPUExecutionProvider"])
        self.size = imgsz

    def batch(self, image: np.ndarray) -> tuple[np.ndarray, object]:
        from negobs.deploy.runtime.letterbox import letterbox, to_tensor_layout

        canvas, lb = letterbox(image, self.size)
        return to_tensor_layout(canvas[None]), lb

    def run(self, batch: np.ndarray) -> np.ndarray:
        return self.session.run(None, {"images": batch})[0]

    def detect(self, image: np.ndarray, conf: float, iou: float) -> np.ndarray:
        from negobs.deploy.runtime.postprocess import select_detections

        batch, lb = self.batch(image)
        out = self.run(batch)[0].T  # [N, 4 + C]
        cx, cy, w, h = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
        decoded = np.concatenate(
            [np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1),
             np.ones((len(out), 1), np.float32), out[:, 4:]], axis=1)
        dets = select_detections(decoded, conf, iou)
        if len(dets):
            dets[:, :4] = lb.to_original(dets[:, :4])
        return dets


def _ap50(detect, val: Path, root: Path, num_classes: int) -> float:
    from negobs.deploy.runtime.media import read_image_rgb
    from negobs.pipeline.dataset import read_annotation, read_split
    from negobs.pipeline.metrics import average_precision

    gt, preds = [], []
    for path in read_split(val, root):
        rgb = read_image_rgb(path)
        gt.append(read_annotation(path, root, rgb.shape[1], rgb.shape[0], num_classes))
        preds.append(detect(rgb))
    return float(average_precision(gt, preds, 0.5))


def _ratio(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def markdown(result: dict) -> str:
    """The comparison as a table and one line of verdicts (``result`` as main() writes it)."""
    imgsz, minutes, ratio = result["input_size"], result["budget_minutes"], result["speed_ratio"]
    ours = f"negobs {result['ours']['name']} ({result['ours']['family']})"
    rows = [
        "| model | input | AP50 | FPS | p50 ms | p95 ms |", "|---|---|---|---|---|---|",
        *(f"| {name} | {imgsz} | {r['ap50']:.4f} | {r['fps']:.1f} | "
          f"{r['latency_ms_p50']:.2f} | {r['latency_ms_p95']:.2f} |"
          for name, r in ((ours, result["ours"]), ("YOLOv8n (from yaml)", result["peer"]))),
        "",
        f"AP50 on the test split ({result['scored_on']}); input {imgsz}, YOLOv8n trained "
        f"{minutes:g} min on CPU; measured in one run. AP50 ratio "
        f"{_ratio(result['ap50_ratio'])} (goal >= {AP50_GOAL}: "
        f"{'met' if result['ap50_goal_met'] else 'NOT met'}). Throughput ratio {ratio:.2f} "
        f"(goal >= {SPEED_GOAL}: "
        f"{'met' if result['speed_goal_met'] else 'NOT met'}); AP50 "
        f"{'not lower' if result['ap50_not_lower'] else 'LOWER'} than YOLOv8n's.",
    ]
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=REPO,
                    help="data root: split lists, images and labels/ are relative to it")
    ap.add_argument("--ours", type=Path, default=None, help="[<root>/export/tinyyolo.onnx]")
    ap.add_argument("--train", type=Path, default=None, help="[<root>/data/splits/train.txt]")
    ap.add_argument("--val", type=Path, default=None,
                    help="validation list of YOLOv8n's training [<root>/data/splits/val.txt]")
    ap.add_argument("--test", type=Path, default=None,
                    help="list both models are scored on [<root>/data/splits/test.txt]")
    ap.add_argument("--minutes", type=float, default=None,
                    help="YOLOv8n training budget [default: tinyyolo's time budget]")
    ap.add_argument("--family", default=None)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=5.0, help="timing per model")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="[<root>/eval/peer.json]")
    ap.add_argument("--keep", type=Path, default=None, help="keep the YOLOv8n run here")
    args = ap.parse_args(argv)
    root = args.root.resolve()
    args.ours = args.ours or root / "export" / "tinyyolo.onnx"
    args.train = args.train or root / "data" / "splits" / "train.txt"
    args.val = args.val or root / "data" / "splits" / "val.txt"
    args.test = args.test or root / "data" / "splits" / "test.txt"
    args.out = args.out or root / "eval" / "peer.json"

    if importlib.util.find_spec("ultralytics") is None:
        print("bench_peer: skipped - Ultralytics is not installed (optional extra `peer`: "
              "pip install -e '.[peer]', i.e. ultralytics-opencv-headless)")
        return 0
    for need in (args.ours, args.train, args.val, args.test):
        if not need.is_file():
            print(f"bench_peer: skipped - {need} not found (run `dvc repro export` first)")
            return 0

    from negobs.core.io import atomic_write_json
    from negobs.deploy.runtime.bench import sample_image, time_calls
    from negobs.deploy.runtime.detector import OnnxDetector

    ours = OnnxDetector(args.ours, threads=args.threads)
    imgsz = ours.input_size
    minutes = args.minutes if args.minutes is not None else _budget_minutes(args.family)
    work = Path(tempfile.mkdtemp(prefix="negobs-peer-"))
    try:
        _offline_environment(work / "config")
        data, names = _ultralytics_dataset(work / "data", args.train, args.val, root)
        t0 = time.perf_counter()
        peer_path = _train_yolov8n(data, work, imgsz, minutes, args.seed)
        train_s = time.perf_counter() - t0
        peer = PeerOnnx(peer_path, imgsz, args.threads)
        conf, iou = 0.001, 0.45
        result = {"ours": {"model": recorded_path(args.ours, root), "name": ours.meta.model,
                           "family": ours.meta.family}, "peer": {"model": "yolov8n.yaml"}}
        result["ours"]["ap50"] = _ap50(lambda im: ours.detect(im, conf, iou), args.test,
                                       root, len(names))
        result["peer"]["ap50"] = _ap50(lambda im: peer.detect(im, conf, iou), args.test,
                                       root, len(names))
        image = sample_image()
        ob, _ = ours.preprocess([image])
        pb, _ = peer.batch(image)
        timing = {"warmup": 10, "min_iterations": 50, "min_seconds": args.seconds}
        result["ours"].update(time_calls(lambda: ours.run_decoded(ob), **timing))
        result["peer"].update(time_calls(lambda: peer.run(pb), **timing))
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(peer_path, args.keep / "yolov8n.onnx")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    ratio = result["ours"]["fps"] / result["peer"]["fps"]
    result.update({
        "input_size": imgsz, "threads": args.threads, "budget_minutes": minutes,
        "peer_train_seconds_incl_export": round(train_s, 1),
        "nms_iou": iou, "ap_conf_threshold": conf, "speed_ratio": ratio,
        "speed_goal": SPEED_GOAL, "speed_goal_met": ratio >= SPEED_GOAL,
        "ap50_not_lower": result["ours"]["ap50"] >= result["peer"]["ap50"],
        "ap50_ratio": (result["ours"]["ap50"] / result["peer"]["ap50"]
                       if result["peer"]["ap50"] else None),
        "ap50_goal": AP50_GOAL, "scored_on": recorded_path(args.test, root),
    })
    result["ap50_goal_met"] = (result["ap50_ratio"] is not None
                               and result["ap50_ratio"] >= AP50_GOAL)
    result["markdown"] = markdown(result)
    atomic_write_json(args.out, result)
    print(result["markdown"])
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
