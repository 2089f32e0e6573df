"""Benchmark: YOLO label validation speed (goal: >= 20,000 files per second end to end).

Generates N small YOLO files and their images in a temp folder, then times, in one process:

* ``validate_dir(fmt="yolo")`` end to end with every image header read cold (EXIF
  orientation included; the in-process size cache emptied), in this process (``workers=1``)
  and with ``workers=0`` (this process and one pool worker per other core, sharing chunks by
  work stealing): **the goal**;
* the baseline a competent user writes: Ultralytics' label parser (read the file, split the
  lines, ``np.array(float32)``, shape and range checks) with the image size from PIL's lazy
  header (``Image.open(path).size`` plus Ultralytics' ``exif_size``), one file after the
  other in this process: the ratio is against this one;
* Ultralytics' own ``verify_image_label`` (PIL open +
  ``verify`` + ``exif_size`` + JPEG end check, then the label parsed with ``str.split`` and
  ``np.array(float32)``, 5 columns, normalised, non-negative, class < nc, duplicate rows by
  ``np.unique``), re-implemented faithfully below because ultralytics is not a dependency;
  Ultralytics runs it in a ``ThreadPool`` of ``min(8, cpu_count - 1)`` threads, so it does
  here too;
* a naive baseline with one ``np.loadtxt`` per file plus numpy checks (known sizes);
* ``validate_dir(fmt="yolo", image_sizes=...)``: parsing and checking only (known sizes),
  and end to end with the size cache warm.

Run: ``.venv/bin/python benchmarks/bench_labels.py [N]``. Prints a table (wall and CPU time,
CPU of the worker processes included), the ratios and the goal check; exits 0.
"""

from __future__ import annotations

import io
import os
import random
import resource
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from PIL import Image

from negobs.labels.validate import _SIZE_CACHE, validate_dir

GOAL_FILES_PER_S = 20_000
W, H = 412, 309


def make_data(root: Path, n: int, seed: int = 0) -> dict[str, tuple[int, int]]:
    rng = random.Random(seed)
    labels, images = root / "labels", root / "images"
    labels.mkdir()
    images.mkdir()
    buf = io.BytesIO()
    Image.new("RGB", (W, H), (100, 100, 100)).save(buf, "JPEG", quality=50)
    jpeg = buf.getvalue()
    (labels / "classes.txt").write_text("pothole\n")
    for i in range(n):
        lines = []
        for _ in range(rng.randint(0, 4)):
            w, h = rng.uniform(0.02, 0.5), rng.uniform(0.02, 0.5)
            cx, cy = rng.uniform(w / 2, 1 - w / 2), rng.uniform(h / 2, 1 - h / 2)
            lines.append(f"0 {cx:.6f} {cy:.6f} {w:.6f} {h:.6f}\n")
        (labels / f"img{i:06d}.txt").write_text("".join(lines))
        (images / f"img{i:06d}.jpg").write_bytes(jpeg)
    return {f"img{i:06d}": (W, H) for i in range(n)}


def naive(labels: Path, sizes: dict[str, tuple[int, int]]) -> int:
    """Per-file np.loadtxt plus the same range checks in numpy."""
    bad = 0
    for path in sorted(labels.glob("*.txt")):
        if path.name == "classes.txt":
            continue
        w, h = sizes[path.stem]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # loadtxt warns on empty files
            a = np.loadtxt(path, ndmin=2)
        if a.size == 0:
            continue
        if a.shape[1] != 5 or not np.isfinite(a).all():
            bad += 1
            continue
        cls, cx, cy, bw, bh = a.T
        ok = ((cls == np.round(cls)) & (cls >= 0) & (cls < 1) & (bw > 0) & (bh > 0)
              & (cx - bw / 2 >= -1e-4) & (cx + bw / 2 <= 1 + 1e-4)
              & (cy - bh / 2 >= -1e-4) & (cy + bh / 2 <= 1 + 1e-4))
        bad += int(not ok.all())
        _ = np.stack([(cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w,
                      (cy + bh / 2) * h], 1)
    return bad


def _exif_size(img: Image.Image) -> tuple[int, int]:
    """ultralytics.data.utils.exif_size."""
    s = img.size
    if img.format == "JPEG":
        try:
            if (exif := img.getexif()) and exif.get(274, None) in {6, 8}:
                s = s[1], s[0]
        except Exception:
            pass
    return s


def verify_image_label(args: tuple[str, str, int]) -> tuple:
    """ultralytics.data.utils.verify_image_label for detection labels (no keypoints,
    segments or the corrupt-JPEG re-save, which writes into the dataset)."""
    im_file, lb_file, num_cls = args
    nm = nf = ne = nc = 0
    try:
        im = Image.open(im_file)
        im.verify()
        shape = _exif_size(im)
        shape = (shape[1], shape[0])
        assert (shape[0] > 9) & (shape[1] > 9), f"image size {shape} <10 pixels"
        assert im.format.lower() in {"jpg", "jpeg", "png", "webp", "tif", "tiff", "mpo"}
        if im.format.lower() in {"jpg", "jpeg"}:
            with open(im_file, "rb") as f:
                f.seek(-2, 2)
                assert f.read() == b"\xff\xd9", "corrupt JPEG"
        if os.path.isfile(lb_file):
            nf = 1
            with open(lb_file) as f:
                lb = [x.split() for x in f.read().strip().splitlines() if len(x)]
                lb = np.array(lb, dtype=np.float32)
            if nl := len(lb):
                assert lb.shape[1] == 5, f"labels require 5 columns, {lb.shape[1]} detected"
                points = lb[:, 1:]
                assert points.max() <= 1, "non-normalized or out of bounds coordinates"
                assert lb.min() >= 0, "negative label values"
                assert lb[:, 0].max() < num_cls, "label class exceeds the dataset classes"
                _, i = np.unique(lb, axis=0, return_index=True)
                if len(i) < nl:
                    lb = lb[i]
            else:
                ne = 1
                lb = np.zeros((0, 5), dtype=np.float32)
        else:
            nm = 1
            lb = np.zeros((0, 5), dtype=np.float32)
        return im_file, lb[:, :5], shape, nm, nf, ne, nc, ""
    except Exception as e:
        return None, None, None, nm, nf, ne, 1, f"{im_file}: ignoring corrupt image/label: {e}"


def lazy_header_baseline(labels: Path, images: Path, num_cls: int = 1) -> int:
    """Ultralytics' label parser with PIL's lazy header for the size (no ``verify``, no
    thread pool): what a competent user writes for "check every label against its image"."""
    bad = 0
    for im_file in sorted(images.glob("*.jpg")):
        try:
            with Image.open(im_file) as im:
                w, h = _exif_size(im)
            assert w > 9 and h > 9, f"image size {(w, h)} <10 pixels"
            with open(labels / f"{im_file.stem}.txt") as f:
                lb = [x.split() for x in f.read().strip().splitlines() if len(x)]
            lb = np.array(lb, dtype=np.float32)
            if len(lb):
                assert lb.shape[1] == 5, f"labels require 5 columns, {lb.shape[1]} detected"
                assert lb[:, 1:].max() <= 1, "non-normalized or out of bounds coordinates"
                assert lb.min() >= 0, "negative label values"
                assert lb[:, 0].max() < num_cls, "label class exceeds the dataset classes"
                _, i = np.unique(lb, axis=0, return_index=True)
                lb = lb[i]
        except Exception:
            bad += 1
    return bad


def ultralytics_baseline(labels: Path, images: Path) -> int:
    """What ``YOLODataset.cache_labels`` does: verify every pair in a thread pool."""
    from multiprocessing.pool import ThreadPool

    pairs = [(str(p), str(labels / f"{p.stem}.txt"), 1) for p in sorted(images.glob("*.jpg"))]
    threads = min(8, max(1, (os.cpu_count() or 1) - 1))
    bad = 0
    with ThreadPool(threads) as pool:
        for r in pool.imap(verify_image_label, pairs):
            bad += r[6]
    return bad


def _cpu() -> float:
    """CPU seconds of this process and of its finished child processes (the workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def timed(fn, *args, **kw):
    """``((wall s, cpu s), result)``: CPU time is what this process and its workers used (the
    machine may be shared: wall time then includes waiting for a core)."""
    t, c = time.perf_counter(), _cpu()
    out = fn(*args, **kw)
    return (time.perf_counter() - t, _cpu() - c), out


def best(fn, *args, repeat: int = 3, **kw):
    return min((timed(fn, *args, **kw)[0] for _ in range(repeat)), key=lambda tc: tc[0])


def _cold(labels: Path, images: Path, n: int, **kw):
    """``timed`` ``validate_dir`` with the image size cache emptied first."""
    _SIZE_CACHE.clear()
    t, report = timed(validate_dir, labels, images, fmt="yolo", **kw)
    assert report.files_checked == n and report.ok, report.problems[:3]
    return t


def _print(n: int, t_gen: float, runs: list[tuple[str, tuple[float, float]]]) -> None:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"YOLO label validation, {n} files ({os.cpu_count()} CPUs visible, load average "
          f"{load[0]:.1f} {load[1]:.1f} {load[2]:.1f}; data generated in {t_gen:.1f} s)")
    print(f"{'run':<44} {'wall s':>7} {'files/s':>8} {'cpu s':>7} {'files/cpu-s':>11} "
          f"{'vs goal':>8}")
    for name, (wall, cpu) in runs:
        print(f"{name:<44} {wall:7.3f} {n / wall:8.0f} {cpu:7.3f} {n / cpu:11.0f} "
              f"{n / wall / GOAL_FILES_PER_S:7.2f}x")


def main(argv: list[str]) -> int:
    n = int(argv[1]) if len(argv) > 1 else 20_000
    with tempfile.TemporaryDirectory(prefix="bench-labels-") as tmp:
        root = Path(tmp)
        t_gen, sizes = timed(make_data, root, n)
        labels, images = root / "labels", root / "images"
        validate_dir(labels, images, fmt="yolo", image_sizes=sizes)  # warm the OS file cache
        t_known = best(validate_dir, labels, images, fmt="yolo", image_sizes=sizes)
        t_naive, bad = timed(naive, labels, sizes)
        assert bad == 0
        t_lazy, bad = timed(lazy_header_baseline, labels, images)
        assert bad == 0
        t_ultra, bad = timed(ultralytics_baseline, labels, images)
        assert bad == 0
        t_cold = _cold(labels, images, n, workers=1)
        t_pool = _cold(labels, images, n, workers=0)
        t_warm = best(validate_dir, labels, images, fmt="yolo")
    _print(n, t_gen[0], [
        ("end to end, image headers cold, workers=1", t_cold),
        ("  the same, workers=0 (the default: goal)", t_pool),
        ("baseline: Ultralytics parser + lazy PIL size", t_lazy),
        ("Ultralytics verify_image_label (ThreadPool)", t_ultra),
        ("naive: np.loadtxt, known sizes", t_naive),
        ("parse+check only, known image sizes", t_known),
        ("end to end, size cache warm", t_warm),
    ])
    for name, (wall, cpu) in (("Ultralytics parser + lazy PIL size", t_lazy),
                              ("Ultralytics verify_image_label", t_ultra)):
        print(f"end to end (cold) vs {name}, same process: wall {wall / t_cold[0]:.2f}x, "
              f"CPU {cpu / t_cold[1]:.2f}x faster")
    for name, (wall, cpu) in (("one process, workers=1", t_cold),
                              ("the default, workers=0", t_pool)):
        rate = n / wall
        verdict = "meets" if rate >= GOAL_FILES_PER_S else "MISSES"
        print(f"goal {GOAL_FILES_PER_S} files/s end to end with cold image headers ({name}): "
              f"{rate:.0f} files/s wall ({n / cpu:.0f} per CPU-second), ratio "
              f"{rate / GOAL_FILES_PER_S:.2f} -> {verdict} the goal (on a shared machine the "
              "wall figure depends on the load)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
