"""Reconstruction cost on this CPU: whole `phorhum reconstruct` runs and their stages, now and
at a previous version, measured in one run; prints Markdown tables (see README).

    python benchmarks/reconstruct.py                       # example photo, 3 runs, vs issue 17's base
    python benchmarks/reconstruct.py --runs 1 --baseline none
    python benchmarks/reconstruct.py --presets small,paper # + random-weight network table

1. fp32 matmul peak of this process (2048^2 matmuls, torch's thread count); bfloat16's beside it
   (``reconstruct`` meshes in bfloat16 where the CPU multiplies it natively: MeshConfig.precision).
2. Whole processes, for this tree and for ``--baseline`` (a git revision, checked out into a
   temporary worktree and run from there with the same virtual environment): ``--runs`` runs of
   ``phorhum reconstruct IMAGE`` untextured and with ``--texture``, interleaved (run 1 of every
   version and mode, then run 2, ...); median wall, user and system seconds (from ``wait4``),
   minor page faults, and each cell's min - max wall.
3. One in-process run per version with ``--texture`` whose stages (detect, fit, encode, octree,
   floaters, colour, previews, photo albedo, light fit, avatar rig, bake, the rest = loading and writing)
   are timed with
   ``getrusage`` (all threads): wall, user, system. The octree row also gives the SDF queries
   and their throughput in GFLOP/s of f's MLP, beside the matmul peak of step 1 (f's second
   evaluations near the body parts' seams, ``ModelConfig.body_blend``, count as MLP work), and
   beside the mean of two more peaks, measured just before and just after the octree (outside
   its timing). ``floaters``
   (the mesh's connected components) holds the run's first ``import trimesh``, ~0.6 s, which a
   later stage would pay otherwise; it used to count as octree time.

Timings on a loaded machine mean little; the query counts, the system-time share and the
ratios against the peak and the baseline of the same run are what to compare then.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASELINE = "51b4faf~1"
"""The tree before issue 17 (speed): reused query buffers, surface following, body band, quadric bake."""
STAGES = [("phorhum_cli.pipeline", "find_person_crop", "detect"),
          ("phorhum_cli.body.model", "get_body", "fit"),
          ("phorhum_cli.body.photo", "fit_crop", "fit"),
          ("phorhum_cli.body.field", "body_sdf", "fit"),
          ("phorhum_cli.geometry.octree", "extract_mesh", "octree"),
          ("phorhum_cli.pipeline", "drop_floaters", "floaters"),
          ("phorhum_cli.pipeline", "_batched_query", "colour"),
          ("phorhum_cli.pipeline", "render_previews", "previews"),
          ("phorhum_cli.texture.photo_albedo", "attach_photo_albedo", "photo albedo"),
          ("phorhum_cli.light", "save_fitted_light", "light fit"),
          ("phorhum_cli.avatar.animation", "rig_result_dir", "avatar"),
          ("phorhum_cli.texture", "bake_result_dir", "bake")]
"""(module, function, stage): what each stage of the in-process run is made of (the outermost
wrapped call counts, so the encode inside bake counts as bake)."""
ROWS = ["detect", "fit", "encode", "octree", "floaters", "colour", "previews", "photo albedo", "light fit", "avatar", "bake",
        "rest", "total"]


def _usage() -> tuple[float, float, float]:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return time.perf_counter(), r.ru_utime, r.ru_stime


def matmul_peak(n: int = 2048, reps: int = 5, dtype=None) -> tuple[float, float]:
    """fp32 (or ``dtype``) GFLOP/s of an n x n matmul (smaller where one is slow) in this process: per wall second, and per
    CPU second (user + system over all threads: on a loaded machine the ratio to this one still
    means something)."""
    import torch

    # Where the CPU has no kernel for ``dtype`` (bfloat16 on an AMD EPYC without AVX512-BF16 runs
    # at ~0.3 GFLOP/s) six 2048² products take six minutes: grow n from 256 only while one product
    # stays under 0.25 s, so such a dtype is measured on a smaller matrix in a second or two.
    m = 256
    while True:
        a, b = torch.randn(m, m, dtype=dtype), torch.randn(m, m, dtype=dtype)
        t = time.perf_counter()
        a @ b
        if m >= n or 8 * (time.perf_counter() - t) > 0.25:  # the next size costs 8 times this one
            break
        m *= 2
    n = m
    t0 = _usage()
    for _ in range(reps):
        a @ b
    t1 = _usage()
    flop = 2 * n ** 3 * reps / 1e9
    return flop / (t1[0] - t0[0]), flop / (t1[1] + t1[2] - t0[1] - t0[2])


def mlp_flops_per_point(cfg, in_dim: int | None = None) -> float:
    """FLOPs of f's MLP for one point (``in_dim``: its input width, default without body inputs)."""
    d_in = in_dim if in_dim is not None else cfg.feature_dim + 3 + 6 * cfg.pe_freqs
    macs, d = 0, d_in
    for i in range(cfg.mlp_depth):
        if i == cfg.mlp_depth // 2:
            d += d_in
        macs += d * cfg.mlp_width
        d = cfg.mlp_width
    macs += d * 4
    return 2.0 * macs


# ------------------------------------------------------------------------- in-process stages
def stages(image: str, texture: bool, cli_args: list[str]) -> dict:
    """One reconstruct in this process, stage by stage: name -> [wall, user, sys] seconds."""
    import importlib
    import inspect

    import phorhum_cli  # first, as in the CLI: it keeps numpy's OpenBLAS on one thread
    import torch  # noqa: F401  (imported before timing starts, like the CLI's start-up)

    from phorhum_cli import pipeline

    acc = {k: [0.0, 0.0, 0.0] for k in ROWS}
    depth = [0]

    def wrap(fn, stage):
        def inner(*a, **kw):
            depth[0] += 1
            t0 = _usage()
            try:
                return fn(*a, **kw)
            finally:
                depth[0] -= 1
                if depth[0] == 0:
                    for i, (x, y) in enumerate(zip(_usage(), t0)):
                        acc[stage][i] += x - y
        return inner

    for mod, name, stage in STAGES:
        try:  # a stage a version does not have stays at 0
            m = importlib.import_module(mod)
            setattr(m, name, wrap(getattr(m, name), stage))
        except (ImportError, AttributeError):
            pass
    # the fp32 matmul peak just before and just after the octree (outside its timing): this
    # machine's speed drifts within seconds, so a peak taken at the end of the run (the other
    # one reported) can belong to another spell than the octree it is compared with
    around = []
    from phorhum_cli.geometry import octree as _octree

    timed_octree = _octree.extract_mesh

    def octree_between_peaks(*a, **kw):
        around.append(matmul_peak())
        try:
            return timed_octree(*a, **kw)
        finally:
            around.append(matmul_peak())

    _octree.extract_mesh = octree_between_peaks
    from phorhum_cli.io.checkpoints import load_model, resolve_device

    model = load_model(None, resolve_device("auto"))
    model.encode = wrap(model.encode, "encode")
    kw = {}
    if "--albedo" in cli_args and "albedo" in inspect.signature(pipeline.reconstruct).parameters:
        kw["albedo"] = cli_args[cli_args.index("--albedo") + 1]
    out = tempfile.mkdtemp(prefix="phorhum-bench-")
    t0 = _usage()
    rec = pipeline.reconstruct(image, out, texture=texture, overwrite=True, model=model, **kw)
    total = [x - y for x, y in zip(_usage(), t0)]
    acc["total"] = total
    acc["rest"] = [t - sum(acc[k][i] for k in ROWS[:-2]) for i, t in enumerate(total)]
    stats = rec.get("stats", {})
    cfg = model.cfg
    return {"stages": acc, "queries": stats.get("queries"), "faces": stats.get("faces"),
            "blend_queries": stats.get("blend_queries", 0),
            "flops_per_query": mlp_flops_per_point(cfg, model.field.in_dim), "module": phorhum_cli.__file__,
            "threads": torch.get_num_threads(), "peak": matmul_peak(),
            "peak_around_octree": [statistics.mean(p[i] for p in around) for i in range(2)] if around else None,
            "peak_bf16": matmul_peak(dtype=torch.bfloat16), "precision": stats.get("precision", "fp32")}


# ---------------------------------------------------------------------------- whole process
def whole_process(root: Path, image: str, args: list[str]) -> dict:
    """One `phorhum reconstruct` process run from ``root``: wall, user, sys seconds, page faults."""
    out = tempfile.mkdtemp(prefix="phorhum-bench-")
    # the executable's entry point (``run``; trees before it have ``main`` only)
    code = ("import sys; import phorhum_cli.cli.app as a; sys.argv[0] = 'phorhum'; "
            "(getattr(a, 'run', None) or a.main)()")
    cmd = [sys.executable, "-c", code, "reconstruct", image, "--out", out, "--overwrite", *args]
    t = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=root, env=_env(root), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t
    err = p.stderr.read().decode()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed in {root}:\n{err}")
    return {"wall": wall, "user": ru.ru_utime, "sys": ru.ru_stime, "faults": ru.ru_minflt}


def _env(root: Path) -> dict:
    env = dict(os.environ)
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    env["PYTHONPATH"] = str(root)  # that tree's phorhum_cli first, whatever the venv installed
    return env


def worktree(rev: str) -> Path:
    """A detached checkout of ``rev`` in a temporary folder (git worktree)."""
    path = Path(tempfile.mkdtemp(prefix="phorhum-base-")) / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(path), rev], check=True)
    return path


# ------------------------------------------------------------------------ random-weight nets
def presets_table(presets: list[str], peak: float) -> None:
    """Per preset, random weights: parameters, encode, one 64^3 no-grad batch and its GFLOP/s,
    and the octree's queries on an analytic capsule person (a person's query pattern)."""
    import torch

    sys.path.insert(0, str(ROOT / "tests" / "geometry"))
    from test_octree import person  # the analytic capsule person

    from phorhum_cli.config import MeshConfig, ModelConfig
    from phorhum_cli.geometry.octree import extract_mesh
    from phorhum_cli.model.phorhum import build_model, count_parameters

    print("| preset | params | encode s | 64³ batch s | SDF GFLOP/s (% of peak) | 256³ octree queries (% of 257³) | 512³ octree queries (% of 513³) |")
    print("|---|---|---|---|---|---|---|")
    for name in presets:
        cfg = ModelConfig.preset(name)
        torch.manual_seed(0)
        model = build_model(cfg).eval()
        x = torch.rand(1, 3, cfg.image_size, cfg.image_size)
        with torch.no_grad():
            model.encode(x)
            t = time.perf_counter()
            enc = model.encode(x)
            t_enc = time.perf_counter() - t
            n = 64 ** 3
            pts = (torch.rand(1, n, 3) - 0.5) * 2 + torch.tensor([0, 0, 2.8])
            t = time.perf_counter()
            model.query_sdf(enc, pts)
            t_batch = time.perf_counter() - t
        gf = mlp_flops_per_point(cfg, model.field.in_dim) * n / t_batch / 1e9
        q = {res: extract_mesh(lambda p: person(p), MeshConfig(resolution=res)).stats.queries for res in (256, 512)}
        print(f"| {name} | {count_parameters(model) / 1e6:.1f} M | {t_enc:.2f} | {t_batch:.2f} | {gf:.1f} ({100 * gf / peak:.0f} %) "
              f"| {q[256]:,} ({100 * q[256] / 257 ** 3:.2f} %) | {q[512]:,} ({100 * q[512] / 513 ** 3:.2f} %) |")


# ---------------------------------------------------------------------------------- report
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--image", default="examples/pifu_ryota.png")
    ap.add_argument("--runs", type=int, default=3, help="whole-process runs per version and mode (median)")
    ap.add_argument("--baseline", default=BASELINE, help="git revision to compare with, or 'none'")
    ap.add_argument("--stage-runs", type=int, default=1, help="in-process stage runs per version (median per stage)")
    ap.add_argument("--presets", default="", help="also the random-weight table for these presets (e.g. small,paper)")
    ap.add_argument("--cli-args", default="", help="extra arguments for every `phorhum reconstruct` (e.g. '--albedo network')")
    ap.add_argument("--stages-json", default=None, help=argparse.SUPPRESS)  # internal: one in-process stage run
    args = ap.parse_args()
    image = str(Path(args.image).resolve())
    cli_args = args.cli_args.split()
    if args.stages_json:
        Path(args.stages_json).write_text(json.dumps(stages(image, True, cli_args)))
        return

    import torch

    peak, peak_cpu = matmul_peak()
    print(f"machine load (1 / 5 / 15 min): {' / '.join(f'{x:.1f}' for x in os.getloadavg())}; "
          f"{os.cpu_count()} CPUs; fp32 matmul peak of this process {peak:.1f} GFLOP/s "
          f"({peak_cpu:.1f} per CPU second), bfloat16 {matmul_peak(dtype=torch.bfloat16)[0]:.1f} GFLOP/s\n")
    versions = [("now", ROOT)]
    if args.baseline != "none":
        versions.insert(0, (f"before ({args.baseline})", worktree(args.baseline)))
    whole, st, spread = {}, {}, {}
    try:
        # interleaved (run 1 of each version and mode, then run 2, ...): this machine's speed
        # drifts by tens of percent over minutes, which all-before-then-all-after turns into a bias
        runs = {(name, tex): [] for name, _ in versions for tex in (False, True)}
        for _ in range(args.runs):
            for tex in (False, True):
                for name, root in versions:
                    runs[name, tex].append(whole_process(root, image, cli_args + (["--texture"] if tex else [])))
        for key, rs in runs.items():
            whole[key] = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
            spread[key] = (min(r["wall"] for r in rs), max(r["wall"] for r in rs))
        stage_runs = {name: [] for name, _ in versions}
        for _ in range(args.stage_runs):  # interleaved too; per stage the median of each column
            for name, root in versions:
                out = Path(tempfile.mkdtemp(prefix="phorhum-bench-")) / "stages.json"
                subprocess.run([sys.executable, str(ROOT / "benchmarks" / "reconstruct.py"), "--image", image,
                                "--cli-args", args.cli_args, "--stages-json", str(out)], cwd=root, env=_env(root),
                               check=True, stdout=subprocess.DEVNULL)
                stage_runs[name].append(json.loads(out.read_text()))
        for name, rs in stage_runs.items():
            st[name] = dict(rs[len(rs) // 2])
            if all(r.get("peak_around_octree") for r in rs):
                st[name]["peak_around_octree"] = [statistics.median(r["peak_around_octree"][i] for r in rs)
                                                  for i in range(2)]
            st[name]["stages"] = {row: [statistics.median(r["stages"][row][i] for r in rs) for i in range(3)]
                                  for row in rs[0]["stages"]}
    finally:
        for name, root in versions:
            if root != ROOT:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(root)], check=False)

    print(f"`phorhum reconstruct {args.image} {args.cli_args}` at 256³, whole process, median of {args.runs}:\n")
    print("| version | untextured: wall s | user s | system s (% of wall, % of CPU) | page faults "
          "| `--texture`: wall s | user s | system s (% of wall, % of CPU) | page faults |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, _ in versions:
        cells = []
        for tex in (False, True):
            r = whole[name, tex]
            cells.append(f"{r['wall']:.1f} | {r['user']:.1f} | {r['sys']:.1f} ({100 * r['sys'] / r['wall']:.0f} %, "
                         f"{100 * r['sys'] / (r['user'] + r['sys']):.0f} %) | {r['faults'] / 1e6:.2f} M")
        print(f"| {name} | " + " | ".join(cells) + " |")
    if len(versions) == 2:
        n0, n1 = versions[0][0], versions[1][0]
        print(f"| speed-up | {whole[n0, False]['wall'] / whole[n1, False]['wall']:.2f}x | | | | "
              f"{whole[n0, True]['wall'] / whole[n1, True]['wall']:.2f}x | | | |")
    print("\nRun-to-run wall seconds (min - max; runs interleaved): " + "; ".join(
        f"{name} {'--texture' if tex else 'untextured'} {lo:.1f} - {hi:.1f}" for (name, tex), (lo, hi) in spread.items()))

    print(f"\nStages of in-process runs with `--texture` (wall / user / system seconds, median of "
          f"{args.stage_runs} per stage):\n")
    print("| stage | " + " | ".join(name for name, _ in versions) + (" | wall ratio |" if len(versions) == 2 else " |"))
    print("|---|" + "---|" * len(versions) + ("---|" if len(versions) == 2 else ""))
    for row in ROWS:
        cells = [" / ".join(f"{x:.2f}" for x in st[name]["stages"][row]) for name, _ in versions]
        ratio = ""
        if len(versions) == 2:
            w0, w1 = st[versions[0][0]]["stages"][row][0], st[versions[1][0]]["stages"][row][0]
            ratio = f" | {w0 / w1:.2f}x" if w1 > 1e-3 else " | "
        print(f"| {row} | " + " | ".join(cells) + ratio + " |")
    print()
    for name, _ in versions:
        s = st[name]
        q, (oct_wall, oct_user, oct_sys) = s["queries"], s["stages"]["octree"]
        bq = s.get("blend_queries") or 0  # f's second evaluations for the parts' blend: MLP work too
        gf = s["flops_per_query"] * (q + bq) / oct_wall / 1e9
        gf_cpu = s["flops_per_query"] * (q + bq) / (oct_user + oct_sys) / 1e9
        pk, pk_cpu = s["peak"]
        around = s.get("peak_around_octree")
        if around:
            near = (f"; against the mean of the peaks just before and just after the octree, "
                    f"{around[0]:.1f} GFLOP/s: **{100 * gf / around[0]:.0f} %**")
        else:
            near = ""
        blend = f" (+ {bq:,} second evaluations of f for the parts' blend, counted)" if bq else ""
        print(f"- {name}: {q:,} SDF queries{blend} ({100 * q / 257 ** 3:.2f} % of 257³), {s['faces']:,} faces; octree stage "
              f"{gf:.1f} GFLOP/s of f's MLP = {100 * gf / pk:.0f} % of that process's matmul peak "
              f"({pk:.1f} GFLOP/s at the end of the run, {s['threads']} threads){near}; per CPU second {gf_cpu:.1f} = {100 * gf_cpu / pk_cpu:.0f} % "
              f"of {pk_cpu:.1f}; the MLP in {s.get('precision', 'fp32')}, beside a bfloat16 matmul peak of "
              f"{s['peak_bf16'][0]:.1f} GFLOP/s ({100 * gf / s['peak_bf16'][0]:.0f} % of it); "
              f"code from {Path(s['module']).parent.parent}")
    if args.presets:
        print()
        presets_table(args.presets.split(","), peak)


if __name__ == "__main__":
    main()
