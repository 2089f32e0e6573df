"""Benchmark: synthetic photo generation (goal: the default 300-photo set in <= 120 s of CPU).

Generates the first N photos of the default ``synth:`` config (params.yaml defaults, 4032x3024
output) into a temp folder and measures CPU time (``time.process_time``: all threads of this
process, so a busy shared machine does not inflate it; HEIC encoding may use several threads).
The baseline, measured in the same process, is the floor every photo pays whatever the
renderer does: upscaling a 1008x756 image to 4032x3024 and encoding it as JPEG.

Run: ``.venv/bin/python benchmarks/bench_synth.py [N]`` (default 40). Prints a table and the
ratio vs goal; exits 0.
"""

from __future__ import annotations

import dataclasses
import io
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from negobs.pipeline.synth.photos import SynthConfig, generate_photos

GOAL_CPU_S = 120.0


def encode_floor(n: int, cfg: SynthConfig) -> float:
    """CPU seconds per photo to upscale a working image and JPEG-encode it."""
    rng = np.random.default_rng(0)
    work = cv2.GaussianBlur(rng.integers(0, 255, (cfg.work_size[1], cfg.work_size[0], 3),
                                         dtype=np.uint8), (0, 0), 2)
    start = time.process_time()
    for _ in range(n):
        big = cv2.resize(work, cfg.size, interpolation=cv2.INTER_LINEAR)
        Image.fromarray(big).save(io.BytesIO(), "JPEG", quality=90)
    return (time.process_time() - start) / n


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 40
    cv2.setNumThreads(1)
    default = SynthConfig()
    # an n-photo set with the default fractions (about the same per-photo mix)
    cfg = dataclasses.replace(default, count=n)
    floor = encode_floor(10, default)
    with tempfile.TemporaryDirectory(prefix="bench_synth.") as tmp:
        start, wall = time.process_time(), time.perf_counter()
        summary = generate_photos(Path(tmp) / "out", cfg)
        cpu, wall = time.process_time() - start, time.perf_counter() - wall
    per_photo = cpu / summary["count"]
    projected = per_photo * default.count
    print(f"{'measure':<44}{'value':>12}")
    print(f"{'photos generated':<44}{summary['count']:>12d}")
    print(f"{'CPU s per photo (render + encode + write)':<44}{per_photo:>12.3f}")
    print(f"{'wall s per photo (shared machine)':<44}{wall / summary['count']:>12.3f}")
    print(f"{'baseline: CPU s per upscale + JPEG encode':<44}{floor:>12.3f}")
    print(f"{'ratio photo / baseline':<44}{per_photo / floor:>12.2f}")
    print(f"{'projected CPU s for ' + str(default.count) + ' photos':<44}{projected:>12.1f}")
    print(f"ratio vs goal ({GOAL_CPU_S:.0f} s): {projected / GOAL_CPU_S:.2f} "
          f"({'meets' if projected <= GOAL_CPU_S else 'misses'} the goal; <= 1 is good)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
