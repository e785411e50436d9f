"""quiet_native_stderr nests across threads: the reconstruction's prefetch thread starts Warp
(which prints from C to fd 2) while the main thread runs MediaPipe under the same silencing.

Run in a subprocess whose fd 2 is a real file: under pytest sys.stderr is captured and the
context manager does nothing."""
import subprocess
import sys

SCRIPT = r"""
import os, threading
from phorhum_cli.io.native import quiet_native_stderr

a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()

def a():
    with quiet_native_stderr():
        a_in.set(); b_in.wait()
        os.write(2, b"A-inside\n")
    a_out.set()

def b():
    a_in.wait()
    with quiet_native_stderr():
        b_in.set(); a_out.wait()
        os.write(2, b"B-inside-after-A-left\n")

ta, tb = threading.Thread(target=a), threading.Thread(target=b)
ta.start(); tb.start(); ta.join(); tb.join()
os.write(2, b"after-both\n")
with quiet_native_stderr():
    with quiet_native_stderr():
        os.write(2, b"nested\n")
    os.write(2, b"outer-after-inner\n")
os.write(2, b"end\n")
"""


def test_overlapping_blocks_silence_until_the_last_one_leaves_and_then_restore(tmp_path):
    err = tmp_path / "stderr.txt"
    with open(err, "wb") as fh:
        subprocess.run([sys.executable, "-c", SCRIPT], stderr=fh, check=True)
    lines = err.read_text().split()
    # Each block restoring fd 2 on its own would print B's line (A put the terminal back while
    # B was still inside) and lose every line after it (B put A's /dev/null back).
    assert lines == ["after-both", "end"]


def test_warp_starts_without_a_word_for_a_mesh_query():
    """The mesh queries (IoU, synth) start Warp themselves now that the body is built without it:
    its banner and CUDA note must stay off stdout and stderr."""
    code = ("import numpy as np; from phorhum_cli.geometry.meshquery import MeshQuery; "
            "v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32); "
            "f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]); "
            "q = MeshQuery(v, f); print(int(q.inside(np.array([[0.1, 0.1, 0.1], [2, 2, 2]], np.float32)).sum()))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "1"
    assert "Warp" not in r.stdout + r.stderr
