"""README pictures of avatars: a real photo's reconstruction re-posed to the A-pose and a
walking step, from the front, the side and the back (examples/pictures/avatar_poses.png), and the same
avatar in a T-pose and with raised arms rigged without and with the cut of fused arms
(examples/pictures/avatar_cut.png).

Run: .venv/bin/phorhum reconstruct examples/pifu_ryota.png -o /tmp/avatar_work --texture
     .venv/bin/python examples/make_avatar_pictures.py /tmp/avatar_work/pifu_ryota
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def main() -> None:
    from PIL import Image

    from phorhum_cli.avatar.pose import NAMED_POSES
    from phorhum_cli.avatar.render import render_view
    from phorhum_cli.avatar.rig import repose, rig_result
    from phorhum_cli.body.model import get_body

    result = Path(sys.argv[1])
    out = Path(__file__).resolve().parent / "pictures"
    body = get_body()
    av = rig_result(result, body)
    (a_pose, walk), _, _ = repose(av, [NAMED_POSES["a-pose"], NAMED_POSES["walk"]], body)
    colors, uv, tex = av.vertex_colors(), av.uv, av.texture()
    frames = [av.vertices, a_pose, walk]
    ext = np.max([f.max(0) - f.min(0) for f in frames], 0)
    crop = np.asarray(Image.open(result / "input.png").convert("RGB").resize((360, 360)))
    top = [crop] + [render_view(f, av.faces, colors, "front", 360, ext, uv, tex) for f in frames]
    blank = np.full_like(crop, 255)
    side = [blank] + [render_view(f, av.faces, colors, "side", 360, ext, uv, tex) for f in frames]
    back = [blank] + [render_view(f, av.faces, colors, "back", 360, ext, uv, tex) for f in frames]
    Image.fromarray(np.concatenate([np.concatenate(r, 1) for r in (top, side, back)], 0)).save(out / "avatar_poses.png")
    print(out / "avatar_poses.png")

    from phorhum_cli.avatar.cut import CutConfig

    plain = rig_result(result, body, cut=CutConfig(enabled=False))
    rows = []
    for a in (plain, av):
        vs, _, _ = repose(a, [NAMED_POSES["t-pose"], NAMED_POSES["arms-up"]], body)
        c, uv, tex = a.vertex_colors(), a.uv, a.texture()
        rows.append(np.concatenate([render_view(v, a.faces, c, view, 300, None, uv, tex)
                                    for v in vs for view in ("front", "side")], 1))
    Image.fromarray(np.concatenate(rows, 0)).save(out / "avatar_cut.png")
    print(out / "avatar_cut.png")


if __name__ == "__main__":
    main()
