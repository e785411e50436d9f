"""The other commands' cost as a user pays it: whole `phorhum` processes, start to end, for this
tree and a previous version, interleaved; prints a Markdown table (README "Speed").

    python benchmarks/commands.py                      # 3 runs, against the thirtieth session's start
    python benchmarks/commands.py --runs 5 --baseline HEAD~3

One `phorhum reconstruct examples/pifu_ryota.png` (this tree) makes the result folder every command
reads; then each of `fit`, `light`, `relight --frames 8`, `bake`, `rig`, `animate --pose a-pose` and
`composite` (that result and the cameraman's, into examples/opencv_building.jpg) runs ``--runs``
times per version, versions alternating, each on a fresh copy of the result so nothing is reused.
Median wall, user and system seconds of the process (``wait4``). Commands a version does not have
fail there and are reported as such.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from reconstruct import _env, worktree  # noqa: E402  (the same worktree and environment handling)

BASELINE = "8e638bc"
"""The tree before the thirtieth session (the start-up's garbage collection)."""

PHOTO = ROOT / "examples" / "pifu_ryota.png"
SECOND = ROOT / "examples" / "skimage_camera.png"
SCENE = ROOT / "examples" / "opencv_building.jpg"


def commands(res: Path, res2: Path, out: Path) -> dict[str, list[str]]:
    """name -> the arguments after ``phorhum`` (``out`` a folder that does not exist yet)."""
    return {
        "fit": ["fit", str(PHOTO), "-o", str(out)],
        "light": ["light", str(PHOTO), "-o", str(out / "light.json")],
        "relight --frames 8": ["relight", str(res), "--light", str(res / "light.json"), "--out", str(out),
                               "--frames", "8"],
        "bake": ["bake", str(res), "--out", str(out)],
        "rig": ["rig", str(res), "--overwrite"],
        "animate --pose a-pose": ["animate", str(res), "--pose", "a-pose", "-o", str(out)],
        "composite (2 results)": ["composite", str(SCENE), str(res), str(res2), "-o", str(out / "group.png")],
    }


def run(root: Path, args: list[str]) -> dict | None:
    """One process of ``phorhum ARGS`` from ``root``: wall, user, sys seconds (None: it failed)."""
    code = ("import sys; import phorhum_cli.cli.app as a; sys.argv[0] = 'phorhum'; "
            "(getattr(a, 'run', None) or a.main)()")
    t = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-c", code, *args], cwd=root, env=_env(root),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t
    p.stderr.read()
    if os.waitstatus_to_exitcode(status) != 0:
        return None
    return {"wall": wall, "user": ru.ru_utime, "sys": ru.ru_stime}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline", default=BASELINE, help="git revision to compare with, or 'none'")
    args = ap.parse_args()
    versions = [("now", ROOT)]
    if args.baseline != "none":
        versions.insert(0, (f"before ({args.baseline})", worktree(args.baseline)))
    tmp = Path(tempfile.mkdtemp(prefix="phorhum-cmdbench-"))
    try:
        made = tmp / "made"
        for photo in (PHOTO, SECOND):
            r = run(ROOT, ["reconstruct", str(photo), "--out", str(made)])
            if r is None:
                raise SystemExit(f"phorhum reconstruct {photo} failed; run `make venv` first")
        times: dict = {}
        for i in range(args.runs):
            for name in commands(made, made, tmp):
                for vname, root in versions:
                    work = tmp / f"run-{i}-{vname[:3]}"
                    shutil.copytree(made, work)  # a fresh result for every process
                    cmds = commands(work / PHOTO.stem, work / SECOND.stem, work / "out")
                    times.setdefault((name, vname), []).append(run(root, cmds[name]))
                    shutil.rmtree(work)
    finally:
        for _, root in versions:
            if root != ROOT:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(root)], check=False)
        shutil.rmtree(tmp, ignore_errors=True)

    print(f"Whole `phorhum` processes on the README photo's result, median of {args.runs} "
          f"(versions interleaved; wall / user / system s):\n")
    print("| command | " + " | ".join(v for v, _ in versions) + (" | wall ratio |" if len(versions) == 2 else " |"))
    print("|---|" + "---|" * len(versions) + ("---|" if len(versions) == 2 else ""))
    for name in commands(tmp, tmp, tmp):
        cells, walls = [], []
        for vname, _ in versions:
            rs = times[name, vname]
            if any(r is None for r in rs):
                cells.append("failed")
                walls.append(None)
                continue
            med = {k: statistics.median(r[k] for r in rs) for k in ("wall", "user", "sys")}
            cells.append(f"{med['wall']:.2f} / {med['user']:.2f} / {med['sys']:.2f}")
            walls.append(med["wall"])
        ratio = ""
        if len(versions) == 2:
            ratio = f" | {walls[0] / walls[1]:.2f}x" if None not in walls else " | "
        print(f"| {name} | " + " | ".join(cells) + ratio + " |")


if __name__ == "__main__":
    main()
