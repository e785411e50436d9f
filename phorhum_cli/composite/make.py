"""``phorhum composite`` end to end: subjects (result folders or photos) + scene -> group picture."""
from __future__ import annotations

import logging
import shutil
import tempfile
from pathlib import Path
from typing import Callable

from ..errors import ConfigError, OutputError
from .group import compose, load_subject, parse_layout, auto_layout, write_group

log = logging.getLogger(__name__)
ProgressFn = Callable[[str, int, int], None]
IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".webp", ".bmp", ".tif", ".tiff"}


def make_group_picture(scene: str | Path, subjects: list[str | Path], out: str | Path,
                       layout: str | Path | None = None, checkpoint: str | Path | None = None,
                       light: str | Path | None = None, device: str = "auto", resolution: int = 256,
                       backend: str = "auto", overwrite: bool = False,
                       progress: ProgressFn | None = None, albedo: str | None = None,
                       exposure: float | None = None, light_from: str = "auto") -> dict[str, Path]:
    """Compose ``subjects`` into ``scene`` and write ``out`` (.png) and its companions.

    ``albedo``: ``photo`` or ``network`` for every subject (None: each result's own choice;
    photos reconstructed on the fly use ``photo``).

    Photos among ``subjects`` are reconstructed on the fly (into a temporary folder). The light
    is the scene's code (read as ``light_from`` says: ``pipeline.photo_light``) unless ``light`` (a
    light file) is given; ``exposure`` the factor on its
    shading (None: ``light.code.exposure_gain``, which brings a light brighter than any in the
    training data into its range). Returns name -> path.
    """
    from ..io.checkpoints import load_model, resolve_device
    from ..io.images import check_writable_dir, load_image
    from ..light import load_light
    from ..light.code import resolve_exposure
    from ..texture.bake import resolve_model, read_result_dir

    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ConfigError(f"-o {out}: the group picture is written as PNG; give a .png path")
    check_writable_dir(out.parent if str(out.parent) else Path("."))
    if out.exists() and not overwrite:
        raise OutputError(f"{out} already exists; pass --overwrite or choose another -o")
    from ..light.code import check_exposure
    from ..pipeline import check_light_from

    check_exposure(exposure)
    check_light_from(light_from)
    scene_rgb = load_image(scene)
    dev = resolve_device(device)
    if not subjects:
        raise ConfigError("pass at least one SUBJECT (a result directory or a photo)")
    if albedo is not None:
        from ..texture.photo_albedo import check_source

        check_source(albedo)
    group = None
    if any((Path(s) / "group.json").is_file() for s in subjects):
        # a `reconstruct --all` group folder: its people, where they stood in the group photo
        from .placement import read_group

        if len(subjects) != 1:
            raise ConfigError("a group folder (with group.json) must be the only SUBJECT; "
                              "composite its people one by one to mix them with others")
        group, subjects = read_group(subjects[0])
    dirs, photos = [], []
    for s in subjects:
        s = Path(s)
        if s.is_file() and s.suffix.lower() in IMAGE_SUFFIXES:
            photos.append(s)
        else:
            read_result_dir(s)  # MeshError now, before any work, for a folder without a mesh
            dirs.append(s)
    first_ck = None
    for d in dirs:
        rec, _ = read_result_dir(d)
        first_ck = first_ck or rec.get("checkpoint")
    model = resolve_model({"checkpoint": first_ck}, checkpoint, dev, None) or load_model(None, dev)
    if light is not None:
        code, kind = load_light(light, model.cfg.illum_dim), None
    else:
        from ..pipeline import photo_light

        code, kind = photo_light(model, scene_rgb, str(scene), dev, light_from)
    gain, exposure_record = resolve_exposure(model, code, exposure, dev)
    work = Path(tempfile.mkdtemp(prefix=".phorhum-subjects-")) if photos else None
    try:
        order = []
        for s in subjects:
            s = Path(s)
            if s in photos:
                from ..pipeline import reconstruct

                rec = reconstruct(s, work, checkpoint=checkpoint, resolution=resolution, device=str(dev),
                                  progress=progress, model=model, albedo=albedo or "photo")
                order.append(Path(rec["out_dir"]))
            else:
                order.append(s)
        subs = [load_subject(d, albedo) for d in order]
        from ..io.memory import resume_gc

        resume_gc()  # the start-up is over (the executable paused the collector for it)
        names = [s.name for s in subs]
        if len(set(names)) != len(names):
            for i, s in enumerate(subs):
                s.name = f"{i}_{s.name}"
            names = [s.name for s in subs]
        H, W = scene_rgb.shape[:2]
        from .group import MIN_SCENE_SIDE
        if min(H, W) < MIN_SCENE_SIDE:
            from ..errors import InputImageError
            raise InputImageError(f"scene {scene} is only {W}x{H} pixels; a group picture needs at least "
                                  f"{MIN_SCENE_SIDE}x{MIN_SCENE_SIDE}")
        if group is not None:
            from .placement import group_layout

            same = _same_file(scene, group.get("image")) or _sha256(scene) == group.get("image_sha256")
            lay = group_layout(group, subs, W, H, same_photo=same)
            log.info("group layout from %s (%s)", group.get("image"),
                     "its own photo: everyone where they stood" if same else "another scene: relative placement kept")
        else:
            lay = auto_layout(subs, W, H)
        if layout is not None:
            lay = parse_layout(Path(layout), subs, lay)
        pic = compose(scene_rgb, subs, model, code, lay, dev, backend=backend, gain=gain)
        extra_group = {} if group is None else {"group": group.get("image"), "group_same_photo": same}
        return write_group(pic, out, names, extra={**extra_group, "scene": str(scene),
                                                   "light": str(light) if light else "from scene",
                                                   "light_from": kind,
                                                   "albedo": [_albedo_of(d, albedo) for d in order],
                                                   "code": [float(c) for c in code],
                                                   "greyscale_scene": pic.greyscale,
                                                   "exposure": exposure_record})
    finally:
        if work is not None:
            shutil.rmtree(work, ignore_errors=True)


def _same_file(a, b) -> bool:
    """Whether paths ``a`` and ``b`` name one existing file."""
    try:
        return b is not None and Path(a).resolve().samefile(Path(b).resolve())
    except OSError:
        return False


def _sha256(path) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _albedo_of(result_dir, albedo: str | None) -> str:
    """The albedo source a subject was composited with."""
    if albedo is not None:
        return albedo
    from ..texture.bake import read_result_dir

    return read_result_dir(result_dir)[0].get("albedo", "network")
