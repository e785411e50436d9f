"""Avatars (`phorhum rig`, `phorhum animate`): seconds to rig and to animate one result.

    python benchmarks/avatar.py RESULT_DIR [--repeats 3]

RESULT_DIR is a `phorhum reconstruct --texture` result (e.g. of examples/pifu_ryota.png).
Prints a Markdown table (README "Avatars"): median of the repeats for the pose refit, the
weight transfer, writing avatar.glb, building the clip (photo pose -> A-pose -> two walk
cycles, 100 keyframes) and rendering the 12-picture strip; Anny is built once beforehand and
not counted. torch on 1 thread.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("result", type=Path)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    from phorhum_cli.avatar.animation import ClipConfig, clip_frames
    from phorhum_cli.avatar.export import avatar_glb, clip
    from phorhum_cli.avatar.render import strip
    from phorhum_cli.avatar.rig import repose, rig_result
    from phorhum_cli.body.model import get_body

    body = get_body()
    cfg = ClipConfig()
    rows: dict[str, list[float]] = {}

    def timed(name, fn):
        t = time.perf_counter()
        out = fn()
        rows.setdefault(name, []).append(time.perf_counter() - t)
        return out

    for _ in range(args.repeats):
        av = timed("rig (refit + transfer)", lambda: rig_result(args.result, body))
        rows.setdefault("  of which pose refit", []).append(av.stats["refine_seconds"])
        rows.setdefault("  of which weight transfer", []).append(av.stats["rig_seconds"])
        timed("write avatar.glb", lambda: avatar_glb(av))
        times, poses, placements, W, _ = timed("animate: clip keyframes", lambda: clip_frames(av, body, {}, cfg))
        timed("animate: animation.glb", lambda: avatar_glb(av, [clip(av, "c", times, W, placements)]))
        picks = list(range(0, len(times), max(1, len(times) // cfg.strip_frames)))[:cfg.strip_frames]
        frames = timed("animate: re-pose 6 frames", lambda: repose(av, [poses[i] for i in picks], body,
                                                                       [placements[i] for i in picks])[0])
        timed("animate: render strip", lambda: strip(frames, av.faces, av.vertex_colors(), size=cfg.strip_size))
    print(f"| step ({len(av.vertices):,} vertices, {len(av.faces):,} faces) | seconds (median of {args.repeats}) |")
    print("|---|---|")
    for k, v in rows.items():
        print(f"| {k} | {statistics.median(v):.2f} |")


if __name__ == "__main__":
    main()
