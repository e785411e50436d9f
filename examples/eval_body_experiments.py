"""Two evaluations of the body prior that `phorhum evaluate` has no option for (README, "Evaluation").

    .venv/bin/python examples/eval_body_experiments.py carve 0.025 [CKPT] -- EVALUATE_ARGS...
    .venv/bin/python examples/eval_body_experiments.py refit [CKPT] -- EVALUATE_ARGS...

``carve C``: evaluate CKPT (default: the shipped weights) as if its config had ``body_carve=C``
(f may take at most C metres off the fitted body; the weights are unchanged).
``refit``: a two-pass body: fit to the picture, reconstruct at 128^3, turn the fitted bones so
the body lies in that mesh (``avatar.refine.refine_pose``, the avatar rig's refit), and
evaluate around the refitted body. Writes OUT.refine.json beside --out with the refit's stats.
"""
from __future__ import annotations

import dataclasses
import json
import sys


def main() -> None:
    argv = sys.argv[1:]
    if "--" not in argv or not argv or argv[0] not in ("carve", "refit"):
        sys.exit(__doc__)
    head, rest = argv[:argv.index("--")], argv[argv.index("--") + 1:]
    mode = head[0]
    carve = float(head[1]) if mode == "carve" else None
    ckpt = (head[2:] if mode == "carve" else head[1:]) or [None]
    ckpt = ckpt[0]

    import numpy as np

    import phorhum_cli.eval.runner as runner
    from phorhum_cli.io import checkpoints

    real_load = checkpoints.load_model

    def load(path=None, device="cpu"):
        model = real_load(path, device)
        if carve is not None:
            cfg = dataclasses.replace(model.cfg, body_carve=carve)
            model.cfg = model.field.cfg = cfg
        return model

    checkpoints.load_model = load
    stats = []
    if mode == "refit":
        import cv2

        from phorhum_cli import camera
        from phorhum_cli.avatar.refine import RefineConfig, refine_pose
        from phorhum_cli.body.field import body_sdf
        from phorhum_cli.body.model import get_body
        from phorhum_cli.body.photo import fit_crop
        from phorhum_cli.geometry.octree import MeshConfig
        from phorhum_cli.pipeline import reconstruct_image

        model = load(ckpt)

        def example_body(ex, how="fit", device="cpu"):
            body = get_body(device)
            img = cv2.resize(ex.image, (512, 512), interpolation=cv2.INTER_LINEAR)
            fit, _, _ = fit_crop(body, img, None, ex.name)
            net_in = np.where(ex.mask.astype(bool)[..., None], ex.image, np.uint8(255))
            model.field.residual_scale = 1.0
            rec = reconstruct_image(model, net_in, MeshConfig(resolution=128), device, body=body_sdf(body, fit.params))
            scale = camera.SUBJECT_DISTANCE / float(np.asarray(fit.params.translation)[2])
            params, st = refine_pose(body, fit.params, rec.vertices, rec.faces, scale, RefineConfig())
            stats.append({"example": ex.name, **st})
            return body_sdf(body, params)

        runner.example_body = example_body
    from phorhum_cli.cli.app import app

    sys.argv = ["phorhum", "evaluate", *([] if ckpt is None else ["-c", ckpt]), *rest]
    try:
        app()
    finally:
        if stats and "--out" in rest:
            out = rest[rest.index("--out") + 1]
            with open(out.rstrip("/") + ".refine.json", "w") as fh:
                json.dump(stats, fh, indent=1)


if __name__ == "__main__":
    main()
