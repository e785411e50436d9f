"""keep_freed_memory: repeated query batches stop faulting their pages in (counted, not timed)."""
from __future__ import annotations

import resource
import sys

import pytest
import torch

from phorhum_cli.io.memory import keep_freed_memory


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc only")
def test_freed_blocks_are_reused_by_the_next_batch():
    assert keep_freed_memory() is True
    assert keep_freed_memory() is True  # idempotent
    x = torch.ones(4096, 2048)  # 32 MB: mmapped by default glibc, and unmapped on free
    for _ in range(3):  # warm up: the heap grows once
        y = x * 2.0
        del y

    def faults_of_ten() -> int:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(10):
            y = x * 2.0
            del y
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    # without it: 10 x 8192 pages faulted in again; with it, the block is reused. The best of
    # three rounds: run first in a fresh process, torch's worker threads start during the first
    # products and their own blocks can land above the freed one once (16k-25k faults in one
    # round, about half the time)
    faults = min(faults_of_ten() for _ in range(3))
    assert faults < 2000, faults


def _restore_gc():
    import gc

    from phorhum_cli.io import memory

    memory._gc_paused = False
    gc.unfreeze()
    gc.enable()


def test_pause_and_resume_gc():
    """pause_gc switches the collector off; resume_gc freezes what exists and switches it back
    on; resume_gc without a pause changes nothing (a library caller's collector is theirs)."""
    import gc

    from phorhum_cli.io.memory import pause_gc, resume_gc

    try:
        assert gc.isenabled()
        resume_gc()
        assert gc.isenabled() and gc.get_freeze_count() == 0
        pause_gc()
        assert not gc.isenabled()
        resume_gc()
        assert gc.isenabled() and gc.get_freeze_count() > 1000
        gc.unfreeze()
        gc.disable()  # the caller's own choice: pause_gc leaves it, resume_gc does not undo it
        pause_gc()
        resume_gc()
        assert not gc.isenabled() and gc.get_freeze_count() == 0
    finally:
        _restore_gc()


def test_the_executable_pauses_gc_for_reconstruct_and_the_pipeline_resumes_it(monkeypatch):
    import gc

    import numpy as np

    from phorhum_cli.cli import app as cli_app
    from phorhum_cli.config import MeshConfig, ModelConfig
    from phorhum_cli.model.phorhum import build_model
    from phorhum_cli.pipeline import reconstruct_image

    seen = []

    def fake_main():  # what the command would see; a failing exit, so run() does not os._exit
        seen.append(gc.isenabled())
        raise SystemExit(3)

    monkeypatch.setattr(cli_app, "main", fake_main)
    try:
        from phorhum_cli.io.memory import GC_PAUSED_COMMANDS

        assert {"reconstruct", "fit", "light", "relight", "bake", "rig"} <= GC_PAUSED_COMMANDS
        assert not {"train", "synth", "evaluate"} & GC_PAUSED_COMMANDS  # long runs keep it throughout
        for command, enabled in (("info", True), ("train", True), *((c, False) for c in sorted(GC_PAUSED_COMMANDS))):
            _restore_gc()
            monkeypatch.setattr(sys, "argv", ["phorhum", command])
            with pytest.raises(SystemExit) as exc:
                cli_app.run()
            assert exc.value.code == 3
            assert seen[-1] is enabled, command
        assert not gc.isenabled()
        torch.manual_seed(0)
        cfg = ModelConfig.tiny()
        img = (np.random.default_rng(0).random((cfg.image_size, cfg.image_size, 3)) * 255).astype(np.uint8)
        rec = reconstruct_image(build_model(cfg).eval(), img, MeshConfig(resolution=32, precision="fp32"))
        assert len(rec.faces) > 100
        assert gc.isenabled() and gc.get_freeze_count() > 1000
    finally:
        _restore_gc()
