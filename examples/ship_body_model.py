"""Copy a small-body run's checkpoint into the package as the shipped body model (fp16), with
its lineage in the metadata. Run: .venv/bin/python examples/ship_body_model.py RUN/CKPT LINEAGE_NOTE [TRAINED_ON]

LINEAGE_NOTE continues the lineage after small-e (e.g. "small-body-a 2,300 steps (--init small-e, body
prior) -> small-body-c 1,700 steps (...)"); TRAINED_ON describes the data of the last run."""
from __future__ import annotations

import sys
from pathlib import Path

from phorhum_cli.io.checkpoints import BODY_WEIGHTS, load_model, read_metadata, save_model


def main() -> None:
    src, note = Path(sys.argv[1]), sys.argv[2]
    trained_on = sys.argv[3] if len(sys.argv) > 3 else (
        "phorhum synth --out data/train --count 4000 --seed 1 --resolution 256 (4,000 examples, "
        "true bodies perturbed like the fitter errs)")
    meta = read_metadata(src)
    model = load_model(src)
    extra = {k: v for k, v in meta.items() if k not in ("format", "model_config")}
    extra.update(trained_on=trained_on, shipped_from=str(src),
                 lineage="small-c 560 -> small-d 1,800 -> small-e 5,000 steps (ellipsoid prior, shipped as "
                         f"phorhum-small) -> {note}")
    save_model(model, BODY_WEIGHTS, extra=extra, half=True)
    print(BODY_WEIGHTS, BODY_WEIGHTS.stat().st_size)


if __name__ == "__main__":
    main()
