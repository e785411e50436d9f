"""phorhum: one photo of a dressed person to a complete 3D human (PHORHUM, CVPR 2022).

The Python API mirrors the command line; the CLI is a thin layer over these functions.
"""
import os

__version__ = "0.1.0"

# numpy's (and scipy's) OpenBLAS on one thread, unless the caller chose otherwise; this runs
# before anything of phorhum imports numpy. Why: OpenBLAS's idle worker threads busy-wait in
# sched_yield for a while after every BLAS call, and phorhum's numpy work is many small products
# (transforms, 3x3 solves, SH fits) interleaved with torch, whose own threads do the heavy
# algebra. On the 2-core machine that spinning was a third of `reconstruct`'s system time and
# took a core from torch (benchmarks/reconstruct.py: system time 1.0-1.3 s -> 0.8-0.9 s).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__all__ = ["__version__", "reconstruct", "load_model"]


def __getattr__(name: str):
    # Lazy imports keep ``import phorhum_cli`` (and ``phorhum --help``) fast.
    if name == "reconstruct":
        from .pipeline import reconstruct
        return reconstruct
    if name == "load_model":
        from .io.checkpoints import load_model
        return load_model
    raise AttributeError(name)
