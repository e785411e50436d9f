"""Two CPU processes under torchrun (gloo): training runs and the ranks stay in sync."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from safetensors.torch import load_file

SCRIPT = textwrap.dedent("""
    import json, os, sys, torch
    torch.set_num_threads(1)
    from phorhum_cli.config import ModelConfig
    from phorhum_cli.train.config import TrainConfig
    from phorhum_cli.train.trainer import train
    data, out = sys.argv[1], sys.argv[2]
    cfg = TrainConfig.tiny().replace(steps=3, batch_size=1, checkpoint_every=3)
    res = train(data, out, ModelConfig.tiny(), cfg, device="cpu")
    rank = int(os.environ["RANK"])
    # every rank reports its own parameters, so the test can check they agree
    state = {n: float(v.double().sum()) for n, v in res.model.state_dict().items()}
    json.dump({"rank": rank, "world": int(os.environ["WORLD_SIZE"]), "step": res.last["step"],
               "sums": state}, open(os.path.join(out, f"rank{rank}.json"), "w"))
""")


@pytest.mark.slow
def test_torchrun_two_cpu_processes_stay_in_sync(sphere_data, tmp_path):
    torchrun = Path(sys.executable).with_name("torchrun")
    if not torchrun.exists():
        pytest.skip("torchrun not installed beside the interpreter")
    script = tmp_path / "ddp_train.py"
    script.write_text(SCRIPT)
    out = tmp_path / "run"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    res = subprocess.run([str(torchrun), "--standalone", "--nproc_per_node", "2", str(script), str(sphere_data),
                          str(out)], capture_output=True, text=True, timeout=240, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    r0 = json.loads((out / "rank0.json").read_text())
    r1 = json.loads((out / "rank1.json").read_text())
    assert r0["world"] == r1["world"] == 2 and r0["step"] == r1["step"] == 3
    assert r0["sums"].keys() == r1["sums"].keys()
    for k in r0["sums"]:
        assert r0["sums"][k] == r1["sums"][k], k
    # rank 0 alone wrote the run, and its weights are the synced ones
    w = load_file(str(out / "last.safetensors"))
    assert abs(float(w["sharpness"].double().sum()) - r0["sums"]["sharpness"]) < 1e-12
    with open(out / "log.csv") as fh:
        assert len(fh.read().strip().splitlines()) == 1 + 3
