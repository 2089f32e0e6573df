"""`negobs train` under torchrun: two CPU processes (gloo) stay in sync."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import yaml

from negobs.pipeline.training.checkpoint import read_checkpoint
from negobs.pipeline.training.toydata import make_toy_dataset


def test_two_cpu_processes_stay_in_sync(tmp_path) -> None:
    root = make_toy_dataset(tmp_path / "d", 8, 2, width=96, height=96)
    params = {"seed": 3, "train": {"family": "t", "families": {"t": {
        "input_size": 96, "batch_size": 2, "lr": 0.01, "epochs": 5, "threads": 1,
        "models": {"tinyyolo": {"arch": {"width": 0.25}}}}}}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    out = tmp_path / "out"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "NEGOBS_DEBUG": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
           "-m", "negobs.cli", "train", "--model", "tinyyolo", "--params",
           str(tmp_path / "params.yaml"), "--data-root", str(root), "--out", str(out),
           "--max-steps", "3", "--no-progress", "--device", "cpu"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=240)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["world_size"] == 2 and summary["steps"] == 3
    # each rank saw different images (DistributedSampler); all-reduced gradients keep
    # every parameter identical on both ranks
    assert summary["ddp_max_param_diff"] == 0.0
    ckpt = read_checkpoint(out / "last.pt")
    assert ckpt["step"] == 3 and "module." not in next(iter(ckpt["raw_model"]))
    assert proc.stdout.count("model tinyyolo") == 1  # only rank 0 logs
