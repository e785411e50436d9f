"""README picture: avatars of two held-out generated people (examples/pictures/avatar_generated.png).

Per row: the input picture, the avatar in its photo pose, then re-posed to the A-pose, the
walking step and the T-pose (front), the A-pose from behind and the walking step from the side
(textured, the atlas looked up per pixel). A check that the cut of fused arms does not tear
people other than the README photo.

Run: .venv/bin/phorhum reconstruct IMAGE... -o /tmp/genrec --texture   (pictures of data/test)
     .venv/bin/python examples/make_avatar_generated_picture.py /tmp/genrec/<stem> ...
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

    body = get_body()
    rows = []
    for r in sys.argv[1:]:
        av = rig_result(Path(r), body)
        print(r, av.stats["cut"])
        vs, _, _ = repose(av, [NAMED_POSES[p] for p in ("a-pose", "walk", "t-pose")], body)
        c, uv, tex = av.vertex_colors(), av.uv, av.texture()
        frames = [av.vertices] + vs
        ext = np.max([f.max(0) - f.min(0) for f in frames], 0)
        crop = np.asarray(Image.open(Path(r) / "input.png").convert("RGB").resize((200, 200)))
        pics = [crop] + [render_view(v, av.faces, c, "front", 200, ext, uv, tex) for v in frames]
        pics += [render_view(vs[0], av.faces, c, "back", 200, ext, uv, tex),
                 render_view(vs[1], av.faces, c, "side", 200, ext, uv, tex)]
        rows.append(np.concatenate(pics, 1))
    out = Path(__file__).resolve().parent / "pictures" / "avatar_generated.png"
    Image.fromarray(np.concatenate(rows, 0)).save(out)
    print(out)


if __name__ == "__main__":
    main()
