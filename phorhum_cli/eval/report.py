"""Markdown reports of an evaluation: the per-subject results and the paper's Table 2 layout."""
from __future__ import annotations

import math

TABLE2_COLUMNS = [("ch", "Ch. ↓", 2), ("iou", "IoU ↑", 2), ("nc", "NC ↑", 2),
                  ("normals_ssim", "N SSIM ↑", 2), ("normals_lpips", "N LPIPS ↓", 2), ("normals_psnr", "N PSNR ↑", 2),
                  ("shaded_ssim", "S SSIM ↑", 2), ("shaded_lpips", "S LPIPS ↓", 2), ("shaded_psnr", "S PSNR ↑", 2),
                  ("albedo_ssim", "A SSIM ↑", 2), ("albedo_lpips", "A LPIPS ↓", 2), ("albedo_psnr", "A PSNR ↑", 2)]
"""(key, header, decimals): 3D metrics | rendered normals | shaded rendering | albedo rendering."""

ROUGHNESS_COLUMNS = [("roughness_pred_deg", "rough. pred °", 2), ("roughness_true_deg", "rough. true °", 2),
                     ("roughness_ratio", "rough. ratio", 2)]
"""Mean angle between neighbouring pixels' front normals: prediction, truth, their ratio (1 = as
smooth as the truth). Not in the paper's table."""

EXTRA_COLUMNS = [("chamfer_l1_cm", "Ch-L1 cm", 2), ("p2s_rec_to_gt_cm", "P2S r→g cm", 2),
                 ("p2s_gt_to_rec_cm", "P2S g→r cm", 2), ("back_normals_ssim", "back N SSIM", 2),
                 ("back_normals_psnr", "back N PSNR", 2), ("back_albedo_ssim", "back A SSIM", 2),
                 ("back_albedo_psnr", "back A PSNR", 2), ("icp_scale", "ICP scale", 3),
                 ("front_mask_iou", "front mask IoU", 3), ("front_missed", "missed", 3), ("front_extra", "extra", 3),
                 ("normals_psnr_both", "N PSNR both", 2), ("shaded_psnr_both", "S PSNR both", 2),
                 ("albedo_psnr_both", "A PSNR both", 2), ("albedo_psnr_true_vertex", "A PSNR true mesh", 2)]
"""After ICP scale: the front silhouettes' 2D IoU, the true-mask pixels the reconstruction misses and
its pixels outside it (shares of the true mask), N / S / A PSNR inside both masks, and the true
mesh's own vertex albedo scored like A PSNR (its ceiling)."""

_ = None
PAPER_ROWS = [
    # Table 2 of the paper (Ch. x1e-3), copied verbatim; "--": the method has no such output.
    ("PIFu", [3.21, 0.61, 0.77, 0.71, 0.17, 17.69, 0.83, 0.16, 24.57, _, _, _]),
    ("PIFuHD", [4.54, 0.62, 0.78, 0.78, 0.10, 20.15, _, _, _, _, _, _]),
    ("Geo-PIFu", [4.98, 0.54, 0.72, 0.68, 0.18, 17.25, _, _, _, _, _, _]),
    ("ARCH", [3.58, 0.57, 0.75, 0.68, 0.20, 15.51, 0.72, 0.23, 19.28, _, _, _]),
    ("ARCH++", [3.48, 0.59, 0.77, 0.70, 0.17, 16.24, 0.83, 0.17, 22.69, _, _, _]),
    ("PHORHUM w/o rendering", [1.14, 0.73, 0.84, 0.77, 0.12, 19.25, _, _, _, 0.82, 0.16, 20.51]),
    ("PHORHUM w/o shading", [1.29, 0.73, 0.85, 0.78, 0.11, 19.67, _, _, _, 0.85, 0.13, 22.02]),
    ("PHORHUM (paper)", [1.29, 0.73, 0.85, 0.78, 0.11, 19.60, 0.85, 0.13, 24.01, 0.85, 0.12, 22.23]),
]
"""Rows of the paper's Table 2, measured on the paper's own (RenderPeople-type) test set."""


def _fmt(v, decimals: int, missing: str = "n/a") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return missing
    if isinstance(v, (int, float)):
        return f"{v:.{decimals}f}"
    return str(v)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def results_markdown(record: dict) -> str:
    """results.md of an evaluation record (results.json): one row block per checkpoint."""
    cols = TABLE2_COLUMNS + ROUGHNESS_COLUMNS + EXTRA_COLUMNS
    lines = [f"# phorhum evaluate: {record.get('source', '')}", "",
             "Ch. = bidirectional Chamfer-L2 x1e-3 m² after similarity ICP; IoU volumetric; NC normal "
             "consistency. N / S / A = rendered normals / shaded / albedo, front view, inside the union "
             "of masks (PSNR dB). LPIPS n/a: no local weights. rough. = mean angle between "
             "neighbouring pixels' front normals inside both masks, predicted / true, and their ratio "
             "(mean row: ratio of the means).", ""]
    interps = {b["tag"]: b.get("feature_interp") for b in record["checkpoints"]}
    if any(interps.values()):
        lines += ["Feature interpolation: " + ", ".join(f"{t}: {m}" for t, m in interps.items()), ""]
    header = ["checkpoint", "example"] + [h for _, h, _ in cols]
    rows = []
    for b in record["checkpoints"]:
        for r in b["rows"] + [b["mean"]]:
            name = f"**{r['example']}**" if r["example"] == "mean" else str(r["example"])
            rows.append([b["tag"], name] + [_fmt(r.get(k), d) for k, _, d in cols])
    lines += _table(header, rows)
    lines.append("")
    lines.append(readme_table(record))
    return "\n".join(lines) + "\n"


def readme_table(record: dict | None = None, names: dict[str, str] | None = None) -> str:
    """Markdown table in the paper's Table 2 layout: the paper's rows (their test set) and the
    mean row of each checkpoint in ``record`` (our test set). ``names`` maps checkpoint tags to
    row labels."""
    cols = TABLE2_COLUMNS + ROUGHNESS_COLUMNS
    header = ["method", "test set"] + [h for _, h, _ in cols]
    rows = [[name, "theirs (paper)"] + [_fmt(v, 2, "--") for v in vals + [_] * len(ROUGHNESS_COLUMNS)]
            for name, vals in PAPER_ROWS]
    for b in (record or {}).get("checkpoints", []):
        label = (names or {}).get(b["tag"], f"ours: {b['tag']}")
        rows.append([label, f"ours ({record.get('source', '')}, n={len(b['rows'])})"]
                    + [_fmt(b["mean"].get(k), d) for k, _, d in cols])
    lines = ["3D metrics (Ch. ×10⁻³, IoU, NC) | rendered normals N | shaded rendering S | albedo "
             "rendering A | roughness of the front normals (not in the paper). Paper rows are copied "
             "from Table 2 of the paper and were measured on their test set, not ours.", ""]
    return "\n".join(lines + _table(header, rows))
