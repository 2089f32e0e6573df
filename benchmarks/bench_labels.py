"""Benchmark: YOLO label validation speed (goal: >= 20,000 files per second).

Generates N small YOLO files and their images in a temp folder, then times

* ``validate_dir(fmt="yolo", image_sizes=...)``: list, read, parse and check every label
  against known image sizes (the goal is about this: parsing and checking labels);
* a naive baseline doing the same with one ``np.loadtxt`` per file plus numpy checks;
* ``validate_dir(fmt="yolo")`` end to end, reading every image header (EXIF orientation
  included) cold, then again with the in-process size cache warm.

Run: ``.venv/bin/python benchmarks/bench_labels.py [N]``. Prints a table and the ratio vs goal;
exits 0.
"""

from __future__ import annotations

import io
import os
import random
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


def timed(fn, *args, **kw):
    """``((wall s, cpu s), result)``: CPU time is what this process used (the machine may be
    shared: wall time then includes waiting for a core)."""
    t, c = time.perf_counter(), time.process_time()
    out = fn(*args, **kw)
    return (time.perf_counter() - t, time.process_time() - c), out


def best(fn, *args, repeat: int = 3, **kw):
    return min((timed(fn, *args, **kw)[0] for _ in range(repeat)), key=lambda tc: tc[0])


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
        _SIZE_CACHE.clear()
        t_cold, report = timed(validate_dir, labels, images, fmt="yolo")
        assert report.files_checked == n and report.ok, report.problems[:3]
        del report
        t_warm = best(validate_dir, labels, images, fmt="yolo")
    runs = [
        ("parse+check, known image sizes (goal)", t_known),
        ("naive baseline: np.loadtxt per file", t_naive),
        ("end to end, image headers read (cold)", t_cold),
        ("end to end, size cache warm", t_warm),
    ]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"YOLO label validation, {n} files, 1 process ({os.cpu_count()} CPUs visible, "
          f"load average {load:.1f}; data generated in {t_gen[0]:.1f} s)")
    print(f"{'run':<40} {'wall s':>7} {'files/s':>8} {'cpu s':>7} {'files/cpu-s':>11} "
          f"{'vs goal':>8}")
    for name, (wall, cpu) in runs:
        print(f"{name:<40} {wall:7.3f} {n / wall:8.0f} {cpu:7.3f} {n / cpu:11.0f} "
              f"{n / wall / GOAL_FILES_PER_S:7.2f}x")
    print(f"speed-up over the naive baseline (wall): {t_naive[0] / t_known[0]:.1f}x")
    rate, cpu_rate = n / t_known[0], n / t_known[1]
    verdict = "meets" if rate >= GOAL_FILES_PER_S else "MISSES"
    print(f"goal {GOAL_FILES_PER_S} files/s (parse+check, known sizes): {rate:.0f} files/s "
          f"wall ({cpu_rate:.0f} per CPU-second), ratio {rate / GOAL_FILES_PER_S:.2f} -> "
          f"{verdict} the goal")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
