"""Benchmark of `negobs ingest` against a naive baseline, in the same process.

Generates N phone-like 12 MP JPEGs (4032x3024, every third one a portrait stored sideways
with EXIF Orientation 6) in /tmp, then measures images/second of

* baseline: PIL open, ``ImageOps.exif_transpose`` (full decode), LANCZOS resize to the same
  output size, save JPEG at the same quality - one image after another;
* negobs ingest with 1 worker and with one worker per CPU core (the whole stage: scan,
  sha256, reduced-size decode, resize, hashes, labels, manifest, report);

and the PSNR of each negobs output against the baseline output. Goals: >= 5x the baseline
(all cores), PSNR >= 35 dB. Run: ``.venv/bin/python benchmarks/bench_ingest.py [--n 16]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps

from negobs.core.io import OUTPUT_MARKER, is_negobs_output

GOAL_RATIO = 5.0
GOAL_PSNR = 35.0


def phone_photo(seed: int) -> Image.Image:
    """A 4032x3024 road-like picture: smooth shading, blobs, fine grain (sensor noise)."""
    rng = np.random.default_rng(seed)
    h, w = 3024, 4032
    small_h, small_w = 189, 252  # 1/16 scale, upsampled: smooth structures
    base = rng.normal(120, 35, (small_h, small_w, 1)) + rng.normal(0, 12, (small_h, small_w, 3))
    y, x = np.mgrid[0:small_h, 0:small_w]
    for _ in range(12):
        cx, cy, r = rng.uniform(0, small_w), rng.uniform(0, small_h), rng.uniform(4, 25)
        base[(x - cx) ** 2 + ((y - cy) * 1.6) ** 2 < r * r] *= rng.uniform(0.3, 0.8)
    img = Image.fromarray(base.clip(0, 255).astype(np.uint8)).resize(
        (w, h), Image.Resampling.BICUBIC)
    grain = rng.normal(0, 4, (h, w, 1)).astype(np.float32)
    arr = np.asarray(img, np.float32) + grain
    return Image.fromarray(arr.clip(0, 255).astype(np.uint8))


def generate(folder: Path, n: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        if (folder / f"IMG_{i:04d}.jpg").exists():  # --dir given twice: reuse the photos
            continue
        img = phone_photo(i)
        exif = Image.Exif()
        exif[0x010F] = "BenchPhone"
        exif.get_ifd(0x8769)[0x9003] = "2024:06:01 12:00:00"
        if i % 3 == 2:
            exif[0x0112] = 6  # displayed as a portrait
        img.save(folder / f"IMG_{i:04d}.jpg", quality=92, exif=exif)
        (folder / f"IMG_{i:04d}.txt").write_text("0 0.5 0.5 0.2 0.1\n")


def cpu_seconds() -> float:
    """CPU time of this process and its finished children (robust on a shared machine)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def baseline(src: Path, out: Path, size: int, quality: int) -> tuple[float, float]:
    from negobs.core.imageio import output_size

    out.mkdir(parents=True, exist_ok=True)
    files = sorted(src.glob("*.jpg"))
    t, c = time.perf_counter(), cpu_seconds()
    for f in files:
        with Image.open(f) as im:
            up = ImageOps.exif_transpose(im)
            up = up.resize(output_size(*up.size, size), Image.Resampling.LANCZOS)
            up.save(out / f.name, quality=quality)
    return time.perf_counter() - t, cpu_seconds() - c


def psnr(a: Path, b: Path) -> float:
    x = np.asarray(Image.open(a).convert("RGB"), np.float64)
    y = np.asarray(Image.open(b).convert("RGB"), np.float64)
    if x.shape != y.shape:
        return float("nan")
    mse = float(np.mean((x - y) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=16, help="number of 12 MP photos")
    parser.add_argument("--dir", type=Path, default=None, help="work folder (default: /tmp)")
    args = parser.parse_args(argv)

    from negobs.pipeline.data.ingest import IngestParams, ingest

    params = IngestParams()
    work = args.dir or Path(tempfile.mkdtemp(prefix="negobs-bench-ingest-", dir="/tmp"))
    src = work / "photos"
    try:
        t = time.perf_counter()
        generate(src, args.n)
        gen_s = time.perf_counter() - t
        base_s, base_cpu = baseline(src, work / "baseline", params.size, params.jpeg_quality)
        runs, cpus = {}, {}
        cores = os.cpu_count() or 1
        for workers in sorted({1, cores}):
            out = work / f"negobs-{workers}"
            if out.exists() and not is_negobs_output(out):
                raise SystemExit(f"{out}: not an ingest output (no {OUTPUT_MARKER}): "
                                 "give another --dir")
            shutil.rmtree(out, ignore_errors=True)  # measure a full, not an incremental, run
            t, c = time.perf_counter(), cpu_seconds()
            result = ingest([src], out, params, workers=workers)
            runs[workers] = time.perf_counter() - t
            cpus[workers] = cpu_seconds() - c
            assert result.report["counts"]["processed"] == args.n, result.problems
        values = [psnr(work / f"negobs-{cores}" / "images" / f.name, work / "baseline" / f.name)
                  for f in sorted(src.glob("*.jpg"))]
    finally:
        if args.dir is None:
            shutil.rmtree(work, ignore_errors=True)

    n = args.n
    base_ips = n / base_s
    print(f"negobs ingest benchmark: {n} photos 4032x3024 JPEG (1/3 EXIF-rotated) -> "
          f"{params.size} px {params.side} side, {cores} CPU cores (generated in {gen_s:.1f} s)")
    print(f"{'method':<34}{'seconds':>9}{'img/s':>9}{'ratio':>8}{'CPU ms/img':>12}{'ratio':>8}")
    print(f"{'baseline (full decode + LANCZOS)':<34}{base_s:>9.2f}{base_ips:>9.2f}{1.0:>8.2f}"
          f"{1000 * base_cpu / n:>12.0f}{1.0:>8.2f}")
    for workers, secs in runs.items():
        label = f"negobs ingest --workers {workers}"
        print(f"{label:<34}{secs:>9.2f}{n / secs:>9.2f}{base_s / secs:>8.2f}"
              f"{1000 * cpus[workers] / n:>12.0f}{base_cpu / cpus[workers]:>8.2f}")
    ratio = base_s / runs[cores]
    finite = [v for v in values if np.isfinite(v)]
    mean_psnr = float(np.mean(finite)) if finite else float("nan")
    min_psnr = float(np.min(finite)) if finite else float("nan")
    print(f"speed-up (wall clock, all cores) {ratio:.2f}x, goal >= {GOAL_RATIO:.0f}x: "
          f"{'met' if ratio >= GOAL_RATIO else 'NOT met'}; CPU time per image "
          f"{base_cpu / cpus[1]:.2f}x less (1 worker; less sensitive to other load)")
    print(f"PSNR vs baseline: mean {mean_psnr:.1f} dB, min {min_psnr:.1f} dB, goal >= "
          f"{GOAL_PSNR:.0f} dB: {'met' if min_psnr >= GOAL_PSNR else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
