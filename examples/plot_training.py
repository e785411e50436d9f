"""Plot a training run's log and the held-out evaluation of its kept checkpoints.

    python examples/plot_training.py RUN/log.csv EVAL_CURVE_DIR OUT.png [--offset STEPS]

RUN/log.csv is written by `phorhum train`; EVAL_CURVE_DIR holds one `phorhum evaluate` output
folder per checkpoint, named step-XXXXXXX (results.json inside). ``--offset`` adds the steps the
run's --init weights had already been trained for, so the x axis counts the whole lineage.
"""
import argparse
import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def smooth(values: list[float], window: int = 50) -> list[float]:
    out, acc = [], []
    for v in values:
        acc.append(v)
        if len(acc) > window:
            acc.pop(0)
        out.append(sum(acc) / len(acc))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("log", type=Path)
    ap.add_argument("curve", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--offset", type=int, default=0)
    a = ap.parse_args()

    with open(a.log) as f:
        rows = [r for r in csv.DictReader(f) if r["total"]]
    steps = [int(r["step"]) + a.offset for r in rows]
    total = smooth([float(r["total"]) for r in rows])
    sign = smooth([float(r["l"]) for r in rows])

    evals = []
    for d in sorted(a.curve.glob("step-*")):
        res = d / "results.json"
        if not res.exists():
            continue
        mean = json.loads(res.read_text())["checkpoints"][0]["mean"]
        evals.append((int(d.name.split("-")[1]) + a.offset, mean["iou"], mean["nc"]))

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    ax1.plot(steps, total, label="total loss")
    ax1.plot(steps, sign, label="L_l (inside/outside)")
    ax1.set_xlabel("step (whole lineage)")
    ax1.set_yscale("log")
    ax1.legend()
    ax1.set_title("training loss (50-step mean)")
    if evals:
        x, iou, nc = zip(*evals)
        ax2.plot(x, iou, "o-", label="IoU")
        ax2.plot(x, nc, "s-", label="NC")
    ax2.set_xlabel("step (whole lineage)")
    ax2.set_ylim(0.3, 0.9)
    ax2.grid(alpha=0.3)
    ax2.legend()
    ax2.set_title("held-out test set (every 10th example)")
    fig.tight_layout()
    fig.savefig(a.out, dpi=100)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
