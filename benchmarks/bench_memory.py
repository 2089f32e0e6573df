"""Benchmark: peak memory of `negobs add` / ingest / `release verify` on worst-case inputs.

Each case runs in a fresh subprocess: after its imports the kernel's peak-RSS counter is
reset (``/proc/self/clear_refs``), and the peak (``VmHWM``) after the work minus the RSS
before it is what the work added (Linux only). Worst cases:

* a zip bomb (a few KB holding 1 GiB of zeros as ``bomb.jpg``) read by `negobs add`;
* a 16-bit grey PNG of 6000x4000 (24 MP, under the pixel limit; 55 KB) decoded
  for ingest, against the same decode without the reduce-first path (full-size conversion,
  as before issue 12) in the same run;
* a 4000x3000 RGBA PNG, the same comparison;
* `release verify` of a 300 MB archive (streamed) against reading every member into memory
  (``read_members``, what verify did before).

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_memory.py``. Prints one table.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
from PIL import Image

PRELUDE = """
import sys
def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) / 1024
import numpy as np
from PIL import Image
import negobs.core.imageio, negobs.pipeline.release.add
import negobs.pipeline.release.verify, negobs.pipeline.release.archive
open("/proc/self/clear_refs", "w").write("5")  # reset the peak (VmHWM) to the current RSS
before = status("VmRSS:")
"""
CASES = {
    "add: zip bomb (1 GiB of zeros in a few KB)": """
from pathlib import Path
from negobs.pipeline.release.incoming import Limits, read_inputs
from negobs.pipeline.release.problems import Problems
p, notes = Problems(), []
import tempfile
with tempfile.TemporaryDirectory() as t:
    # a per-file limit above the bomb: the compression-ratio cap is what refuses it
    read_inputs([Path(sys.argv[1]) / "bomb.zip"], Path(t), Limits(2 << 30, 5000, 4 << 30, 100),
                p, notes)
assert p and "compression ratio" in p[0][1], p
""",
    "ingest decode: 16-bit PNG 24 MP, reduce first": """
negobs.core.imageio.load_rgb(sys.argv[1] + "/deep.png")
""",
    "ingest decode: 16-bit PNG 24 MP, full-size conversion (before)": """
img = Image.open(sys.argv[1] + "/deep.png"); img.load()
small = negobs.core.imageio._to_rgb8(img, "white").resize((618, 412), Image.Resampling.LANCZOS)
""",
    "ingest decode: RGBA PNG 12 MP, reduce first": """
negobs.core.imageio.load_rgb(sys.argv[1] + "/rgba.png")
""",
    "ingest decode: RGBA PNG 12 MP, full-size conversion (before)": """
img = Image.open(sys.argv[1] + "/rgba.png"); img.load()
small = negobs.core.imageio._to_rgb8(img, "white").resize((549, 412), Image.Resampling.LANCZOS)
""",
    "release verify: 300 MB archive, streamed": """
from negobs.pipeline.release.verify import verify_release
r = verify_release(__import__("pathlib").Path(sys.argv[1]) / "rel.tar.gz")
assert not r["problems"], r
""",
    "release verify: 300 MB archive, members in memory (before)": """
files = negobs.pipeline.release.archive.read_members(sys.argv[1] + "/rel.tar.gz")
import hashlib; [hashlib.sha256(v).hexdigest() for v in files.values()]
""",
}


def make_inputs(work: Path) -> None:
    with zipfile.ZipFile(work / "bomb.zip", "w", zipfile.ZIP_DEFLATED, compresslevel=9) as zf, \
            zf.open("bomb.jpg", "w", force_zip64=True) as fh:
        block = b"\0" * (1 << 20)
        for _ in range(1024):
            fh.write(block)
    ramp = np.tile(np.linspace(0, 65535, 6000).astype(np.uint16), (4000, 1))
    Image.fromarray(ramp).save(work / "deep.png")
    rgba = np.zeros((3000, 4000, 4), np.uint8)
    rgba[..., 0], rgba[..., 3] = 200, np.tile(np.linspace(0, 255, 4000).astype(np.uint8),
                                             (3000, 1))
    Image.fromarray(rgba, "RGBA").save(work / "rgba.png")
    make_release(work)


def make_release(work: Path) -> None:
    """A release folder of 300 x 1 MB incompressible 'images', packed like negobs does."""
    from negobs.pipeline.release.archive import build_archive
    from negobs.pipeline.release.contents import CHECKSUMS, checksums_text

    rel = work / "rel"
    (rel / "images/train").mkdir(parents=True)
    rng = np.random.default_rng(0)
    files: dict[str, bytes | Path] = {}
    for i in range(300):
        p = rel / f"images/train/{i:04d}.jpg"
        p.write_bytes(rng.bytes(1 << 20))
        files[f"images/train/{i:04d}.jpg"] = p
    (rel / CHECKSUMS).write_text(checksums_text(files))
    build_archive(rel, work / "rel.tar.gz", prefix="negobs-dataset-0.0.0")


def run_case(code: str, work: Path) -> tuple[float, float]:
    script = PRELUDE + code + "\nprint(before, status('VmHWM:'))\n"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    proc = subprocess.run([sys.executable, "-c", script, str(work)], capture_output=True,
                          text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-2000:])
    before, after = (float(v) for v in proc.stdout.split()[-2:])
    return before, after


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as tmp:
        work = Path(tmp)
        make_inputs(work)
        sizes = {p.name: p.stat().st_size for p in work.iterdir() if p.is_file()}
        print("peak memory (MiB: RSS before the work, peak RSS during it, added; a fresh process "
              "per case; the machine is shared, memory does not depend on its load)")
        print("inputs: " + ", ".join(f"{k} {v / 1024:.0f} KiB" for k, v in sorted(sizes.items())))
        print(f"{'case':<64} {'before':>8} {'peak':>8} {'added':>8}")
        for name, code in CASES.items():
            before, after = run_case(code, work)
            print(f"{name:<64} {before:8.0f} {after:8.0f} {after - before:8.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
