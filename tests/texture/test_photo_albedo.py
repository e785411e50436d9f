"""Photo albedo (texture/photo_albedo.py): de-lighting I / s(n, l), visibility, colour matching
of the unseen side, the matte edge, the full-resolution crop, and its use by reconstruct/bake."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from phorhum_cli import camera
from phorhum_cli.errors import ConfigError, MeshError
from phorhum_cli.render import sh as SH
from phorhum_cli.render.raycast import RayCaster
from phorhum_cli.texture.photo_albedo import (PhotoAlbedo, PhotoAlbedoConfig, crop_photo, delight, is_greyscale,
                                              sample_bilinear, surface_albedo)

DATA = Path(__file__).resolve().parents[1] / "data" / "heldout_test_ex000000.npz"
CENTRE = np.array([0.0, 0.0, camera.SUBJECT_DISTANCE])
LIGHT = np.array([0.3, -0.5, -1.0]) / np.linalg.norm([0.3, -0.5, -1.0])


def lambert(n):
    """A smooth test shading s(n): (N, 3) -> (N, 3)."""
    s = 0.35 + 0.9 * np.clip(np.asarray(n) @ LIGHT, 0.0, None)
    return np.repeat(s[:, None], 3, 1).astype(np.float32)


def sphere(radius=0.5, sub=4):
    m = trimesh.creation.icosphere(subdivisions=sub, radius=radius)
    return m.vertices + CENTRE, m.faces, m.vertex_normals.astype(np.float32)


def render_photo(albedo_fn, R=256, radius=0.5, sub=3, background=1.0):
    """Supersampled photo of a sphere: (R, R, 3) float, coverage (R, R) float (the true matte)."""
    v, f, _ = sphere(radius, 5)
    caster = RayCaster(v, f)
    off = (np.arange(sub) + 0.5) / sub - 0.5
    img = np.zeros((R, R, 3))
    cov = np.zeros((R, R))
    jj, ii = np.meshgrid(np.arange(R), np.arange(R))
    for oy in off:
        for ox in off:
            u = (2.0 * (jj + 0.5 + ox) / R - 1.0).ravel()
            w = (2.0 * (ii + 0.5 + oy) / R - 1.0).ravel()
            d = np.stack([u / camera.FOCAL, w / camera.FOCAL, np.ones_like(u)], 1)
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            h = caster.first_hits(np.zeros_like(d), d)
            p = d[h.hit] * h.t[h.hit][:, None]
            n = (p - CENTRE) / radius
            col = np.full((len(d), 3), background)
            col[h.hit] = np.clip(albedo_fn(p) * lambert(n), 0, 1)
            img += col.reshape(R, R, 3)
            cov += h.hit.reshape(R, R)
    return (img / sub ** 2).astype(np.float32), (cov / sub ** 2).astype(np.float32)


def test_delight_returns_the_true_albedo_of_a_generated_example():
    """The formula on a generated picture with its true shading: a = I / s back within 1/255."""
    z = np.load(DATA)
    img, alb, mask = z["image"], z["albedo_front"].astype(np.float32) / 255.0, z["mask"] > 0
    s = SH.shading(z["normal_front"].astype(np.float32), z["sh9"])
    a = delight(img, s, floor=1e-3)
    import cv2

    inner = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)  # no antialiased edge
    sel = inner & (img.max(-1) < 250) & (s.min(-1) > 0.08)  # not clipped, not in deep shadow
    err = np.abs(a - alb)[sel]
    assert sel.sum() > 4000
    assert err.mean() < 1.0 / 255 and np.percentile(err, 99) < 4.0 / 255, (err.mean() * 255, np.percentile(err, 99) * 255)


def test_photo_albedo_on_the_true_mesh_and_shading_of_a_generated_example():
    """End to end through visibility, projection and per-vertex shading: the true surface and
    true light give back the true front albedo where the photo is trusted and not clipped
    (PSNR >= 25 dB; 22 % of this sunny picture is clipped, where I / s is only a lower bound).
    The light is the true one, so it is not refitted: the refit measures the light against the
    network's albedo, and this one is a constant 0.5 that says nothing (with it the refit costs
    7 dB here, README "Photo albedo")."""
    z = np.load(DATA)
    v, f = z["mesh_vertices"], z["mesh_faces"]
    vn = np.asarray(trimesh.Trimesh(v, f, process=False).vertex_normals, np.float32)
    pa = PhotoAlbedo(v, f, vn, SH.shading(vn, z["sh9"]).astype(np.float32), np.full((len(v), 3), 0.5, np.float32),
                     z["image"], (z["mask"] > 0).astype(np.float32), PhotoAlbedoConfig(light_refit=False))
    R = z["image"].shape[0]
    dirs = camera.ray_directions(R, R).reshape(-1, 3)
    h = RayCaster(v, f).first_hits(np.zeros_like(dirs), dirs)
    out, w = pa.query(dirs[h.hit] * h.t[h.hit][:, None])
    gt = z["albedo_front"].reshape(-1, 3)[h.hit] / 255.0
    trusted = (w > 0.9) & (z["image"].reshape(-1, 3)[h.hit].max(1) < 251)
    assert trusted.mean() > 0.3
    psnr = 10 * np.log10(1.0 / np.mean((out[trusted] - gt[trusted]) ** 2))
    assert psnr >= 25.0, psnr


def test_sphere_front_is_de_lit_and_a_dark_suit_stays_dark_behind():
    """Photo of a dark (0.1) sphere, network albedo a wrong grey 0.5: the seen side comes back
    at 0.1 and the unseen back, colour-matched, too."""
    photo, cov = render_photo(lambda p: np.full((len(p), 3), 0.1))
    v, f, n = sphere()
    pa = PhotoAlbedo(v, f, n, lambert(n), np.full((len(v), 3), 0.5, np.float32), photo, cov)
    alb = pa.vertex_albedo()
    facing = -np.einsum("vd,vd->v", n, v / np.linalg.norm(v, axis=1, keepdims=True))
    front, back = facing > 0.7, v[:, 2] > CENTRE[2] + 0.3
    assert np.abs(alb[front] - 0.1).max() < 0.02
    assert np.abs(alb[back] - 0.1).max() < 0.02, alb[back].max()
    assert (pa.vertex_weight[back] == 0).all()


def test_unseen_side_takes_the_seen_hue_and_keeps_the_network_luminance():
    """A grey (0.4) sphere whose network albedo is grey in front but blue-green blotches behind:
    with unseen_hue 1 the back comes out grey (the photo's hue) at the matched network's own
    luminance; with 0 it keeps the network's hue. (The rendered photo is grey, which would make
    it a greyscale photo: that rule is off here, as for a colour photo of a grey garment.)"""
    photo, cov = render_photo(lambda p: np.full((len(p), 3), 0.4))
    v, f, n = sphere()
    back = v[:, 2] > CENTRE[2] + 0.3
    net = np.full((len(v), 3), 0.4, np.float32)
    blotch = 1.0 + 0.3 * np.sin(10.0 * v[back, 0])[:, None]
    net[back] = (np.array([0.3, 0.45, 0.5]) * blotch).astype(np.float32)
    luma = np.asarray(SH.LUMA, np.float32)
    kept = PhotoAlbedo(v, f, n, lambert(n), net, photo, cov, PhotoAlbedoConfig(unseen_hue=0.0, greyscale_chroma=0.0)).vertex_albedo()
    grey = PhotoAlbedo(v, f, n, lambert(n), net, photo, cov, PhotoAlbedoConfig(unseen_hue=1.0, greyscale_chroma=0.0)).vertex_albedo()
    assert (kept[back, 2] - kept[back, 0]).min() > 0.1  # blue-green, as the network has it
    spread = grey[back].max(1) - grey[back].min(1)
    assert spread.max() < 0.01, spread.max()
    assert np.abs(grey[back] @ luma - kept[back] @ luma).max() < 2e-3
    assert (grey[back] @ luma).std() > 0.02  # the network's luminance variation is kept


def test_greyscale_photo_gives_a_grey_albedo_under_a_coloured_light():
    """A grey (0.4) sphere photographed in greyscale, with a bluish estimated light and a reddish
    network albedo: divided as it is, the grey photo comes out yellow (chroma > 0.05); as a
    greyscale photo it comes out grey all round (chroma 0), the seen side at 0.4."""
    photo, cov = render_photo(lambda p: np.full((len(p), 3), 0.4))
    photo = np.repeat(photo.mean(-1, keepdims=True), 3, axis=-1)
    v, f, n = sphere()
    tint = np.array([0.9, 1.0, 1.2], np.float32)
    net = np.tile(np.array([0.55, 0.4, 0.35], np.float32), (len(v), 1))
    off = PhotoAlbedo(v, f, n, lambert(n) * tint, net, photo, cov, PhotoAlbedoConfig(greyscale_chroma=0.0))
    on = PhotoAlbedo(v, f, n, lambert(n) * tint, net, photo, cov)
    assert not off.greyscale and on.greyscale
    chroma = lambda a: a.max(1) - a.min(1)
    assert chroma(off.vertex_albedo()).mean() > 0.05
    alb = on.vertex_albedo()
    assert chroma(alb).max() < 1e-6, chroma(alb).max()
    front = on.vertex_weight > 0.95
    assert front.sum() > 200 and np.abs(alb[front, 0] - 0.4).max() < 0.02, np.abs(alb[front, 0] - 0.4).max()
    pts = v[::7] * 1.001
    assert chroma(on.query(pts, network_albedo=net[::7])[0]).max() < 1e-6  # bake's per-texel query too


def test_greyscale_detection_reads_the_person_not_the_background():
    rng = np.random.default_rng(0)
    grey = np.repeat(rng.random((64, 64, 1)), 3, axis=-1).astype(np.float32)
    jpeg_noise = np.clip(grey + rng.integers(-1, 2, grey.shape) / 255.0, 0, 1)  # a JPEG's 1-level chroma noise
    assert is_greyscale(grey, None) and is_greyscale(jpeg_noise, None)
    skin = grey.copy()
    skin[20:40, 20:40] *= np.array([1.0, 0.85, 0.75], np.float32)  # a face: tens of levels from grey
    assert not is_greyscale(skin, None)
    matte = np.zeros((64, 64), np.float32)
    matte[10:50, 10:50] = 1.0
    coloured_wall = grey.copy()
    coloured_wall[:5] = [0.2, 0.5, 0.9]  # outside the person's matte
    assert is_greyscale(coloured_wall, matte) and not is_greyscale(coloured_wall, None)
    assert not is_greyscale(grey, None, chroma=0.0)


def figure():
    """A standing 1.7 m figure in the camera frame (y down): a cylinder body and a sphere head
    (radius 0.11 m, centre 0.12 m below the top). -> (vertices, faces, normals, head centre)."""
    top = -0.85
    head_c = CENTRE + np.array([0.0, top + 0.11, 0.0])
    body = trimesh.creation.cylinder(radius=0.16, height=1.45, sections=48)
    body.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    body.apply_translation(CENTRE + np.array([0.0, top + 0.22 + 0.725, 0.0]))
    head = trimesh.creation.icosphere(subdivisions=4, radius=0.11)
    head.apply_translation(head_c)
    body = body.subdivide().subdivide()
    m = trimesh.util.concatenate([body, head])
    return m.vertices, m.faces, m.vertex_normals.astype(np.float32), head_c


def test_back_of_the_head_takes_the_colour_of_its_top_not_of_the_face():
    """A figure facing the camera whose photo shows dark hair (0.08) on the top of its head above
    a skin-coloured face (0.6), and a network that makes the whole head skin-coloured: with
    back_of_head 1 the back of the head comes out hair-dark (within 0.05 of 0.08), the face and
    the grey body stay as the photo shows them; with 0 the back keeps the face's colour (> 0.4).
    Had the fit found the person facing away, the hidden side would be their face: left as is;
    and without a facing (a body-free result) the rule is off."""
    v, f, n, hc = figure()
    hair = lambda p: (p[:, 1] < hc[1] - 0.04) & (np.linalg.norm(p - hc, axis=1) < 0.115)  # noqa: E731
    face = lambda p: (np.linalg.norm(p - hc, axis=1) < 0.115) & ~hair(p)  # noqa: E731

    def albedo(p):
        a = np.full((len(p), 3), 0.4)
        a[face(p)] = 0.6
        a[hair(p)] = 0.08
        return a

    R = 256
    caster = RayCaster(v, f)
    d = camera.ray_directions(R, R).reshape(-1, 3)
    h = caster.first_hits(np.zeros_like(d), d)
    p = d[h.hit] * h.t[h.hit][:, None]
    fn = trimesh.Trimesh(v, f, process=False).face_normals[h.face[h.hit]]
    photo = np.ones((R * R, 3), np.float32)
    photo[h.hit] = np.clip(albedo(p) * lambert(fn), 0, 1)
    photo, cov = photo.reshape(R, R, 3), h.hit.reshape(R, R).astype(np.float32)
    net = np.full((len(v), 3), 0.4, np.float32)
    on_head = np.linalg.norm(v - hc, axis=1) < 0.115
    net[on_head] = 0.6
    back = on_head & (v[:, 2] > hc[2] + 0.06) & (v[:, 1] < hc[1] + 0.03)
    front_face = on_head & (v[:, 2] < hc[2] - 0.08) & (v[:, 1] > hc[1] - 0.02)
    trunk = (~on_head) & (v[:, 2] < CENTRE[2] - 0.1) & (np.abs(v[:, 1]) < 0.3)
    def albedo_with(share, forward):
        return PhotoAlbedo(v, f, n, lambert(n), net, photo, cov, PhotoAlbedoConfig(back_of_head=share),
                           forward=forward).vertex_albedo()

    towards, away = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])
    on, off = albedo_with(1.0, towards), albedo_with(0.0, towards)
    assert np.abs(albedo_with(1.0, away)[back] - off[back]).max() < 1e-6
    assert np.abs(albedo_with(1.0, None) - off).max() < 1e-6
    assert back.sum() > 50 and front_face.sum() > 20 and trunk.sum() > 100
    assert np.median(off[back]) > 0.4, np.median(off[back])
    assert abs(np.median(on[back]) - 0.08) < 0.05, np.median(on[back])
    assert abs(np.median(on[front_face]) - 0.6) < 0.05 and abs(np.median(on[trunk]) - 0.4) < 0.05
    assert np.abs(on[trunk] - off[trunk]).max() < 1e-6  # the rule stays on the head


def test_result_facing_comes_from_its_body_json(tmp_path, caplog):
    """A result folder's body.json gives the facing (Anny faces -Y: rotated into the camera frame);
    no body.json (a body-free result) gives None, a broken one None and a warning."""
    from phorhum_cli.body.model import ANNY_TO_CAMERA
    from phorhum_cli.body.params import BodyParams
    from phorhum_cli.texture.photo_albedo import result_forward

    assert result_forward(tmp_path) is None
    body = BodyParams(phenotype={"gender": 0.5}, bone_rotvecs={}, rotation=ANNY_TO_CAMERA)
    (tmp_path / "body.json").write_text(json.dumps(body.to_json()))
    fwd = result_forward(tmp_path)
    assert np.allclose(fwd, body.forward) and fwd[2] < -0.99  # facing the camera: toward -z
    (tmp_path / "body.json").write_text("{not json")
    assert result_forward(tmp_path) is None and "body.json" in caplog.text


def test_network_colour_trust_moves_a_wrongly_coloured_light_toward_the_network():
    """A sphere of albedo 0.4 photographed under the test light, estimated light too blue
    (shading x (0.8, 1.0, 1.25)), network albedo right in colour: trusted 0 the de-lit front is
    off by the light's error (0.5, 0.4, 0.32); trusted 1 the light's gain is undone (0.4 all
    round, within 0.02); halfway it lies between, at the geometric mean. (A colour photo's
    case: the greyscale rule, which the grey render would trigger, is off.)"""
    photo, cov = render_photo(lambda p: np.full((len(p), 3), 0.4))
    v, f, n = sphere()
    wrong = lambert(n) * np.array([0.8, 1.0, 1.25], np.float32)
    net = np.full((len(v), 3), 0.4, np.float32)
    facing = -np.einsum("vd,vd->v", n, v / np.linalg.norm(v, axis=1, keepdims=True)) > 0.7
    got = {}
    for trust in (0.0, 0.5, 1.0):
        pa = PhotoAlbedo(v, f, n, wrong, net, photo, cov, PhotoAlbedoConfig(network_colour_trust=trust, greyscale_chroma=0.0))
        got[trust] = np.median(pa.vertex_albedo()[facing], 0)
    assert np.abs(got[0.0] - 0.4 / np.array([0.8, 1.0, 1.25])).max() < 0.02, got
    assert np.abs(got[1.0] - 0.4).max() < 0.02, got
    assert np.abs(got[0.5] - np.sqrt(got[0.0] * got[1.0])).max() < 0.02, got


def test_gains_at_anchor_vertices_match_the_gains_at_every_vertex():
    """A half-dark sphere (the network sees it grey): gains averaged at ~300 anchor vertices and
    interpolated give the same albedo as gains at all 2,562 vertices, within 2/255 on average."""
    photo, cov = render_photo(lambda p: np.where(p[:, :1] > 0, 0.8, 0.15).repeat(3, 1))
    v, f, n = sphere()
    net = np.full((len(v), 3), 0.5, np.float32)
    full = PhotoAlbedo(v, f, n, lambert(n), net, photo, cov, PhotoAlbedoConfig(gain_anchors=0))
    fast = PhotoAlbedo(v, f, n, lambert(n), net, photo, cov, PhotoAlbedoConfig(gain_anchors=300))
    d = np.abs(full.vertex_albedo() - fast.vertex_albedo())
    assert float(d.mean()) < 2 / 255 and float(np.abs(full.gain - 1).max()) > 0.3  # the gains do vary


def test_photo_query_grid_follows_the_photo_resolution():
    """16 texels per person pixel, as a power of two within [512, atlas size]."""
    from types import SimpleNamespace

    from phorhum_cli.texture.bake import photo_query_size

    def pa(pixels):
        return SimpleNamespace(weight_map=np.arange(4096 * 4096).reshape(4096, 4096) < pixels)

    assert photo_query_size(pa(36_405), 2048) == 1024  # sqrt(16 * 36k) = 763
    assert photo_query_size(pa(1_000), 2048) == 512
    assert photo_query_size(pa(600_000), 2048) == 2048  # capped by the atlas
    assert photo_query_size(pa(600_000), 4096) == 4096


def test_photo_detail_is_kept_per_query_point():
    """A stripe print finer than the mesh: queried at points between vertices it comes back
    (the photo is sampled per point, not interpolated from vertices)."""
    def print_(p):
        on = np.floor((p[:, 0] + 1.0) / 0.02).astype(int) % 2 == 0  # 1 cm stripes
        return np.where(on[:, None], 0.7, 0.1)

    photo, cov = render_photo(print_, R=512)
    v, f, n = sphere(sub=3)  # ~6 cm between vertices
    pa = PhotoAlbedo(v, f, n, lambert(n), np.full((len(v), 3), 0.4, np.float32), photo, cov)
    R = 512
    dirs = camera.ray_directions(R, R).reshape(-1, 3)
    h = RayCaster(v, f).first_hits(np.zeros_like(dirs), dirs)
    p = dirs[h.hit] * h.t[h.hit][:, None]
    out, w = pa.query(p)
    sel = w > 0.95
    assert sel.sum() > 5000
    truth = print_(p[sel])
    assert np.abs(out[sel] - truth).mean() < 0.06
    assert (out[sel, 0] < 0.2).mean() > 0.3 and (out[sel, 0] > 0.6).mean() > 0.3  # both stripes, sharp


def test_matte_edge_does_not_bleed_the_background():
    """Reconstruction 2 cm too big and a white background: without the silhouette, angle and
    matte weights the rim takes the background's white; with them it stays dark."""
    photo, cov = render_photo(lambda p: np.full((len(p), 3), 0.1))
    v, f, n = sphere(radius=0.52)
    net = np.full((len(v), 3), 0.1, np.float32)
    alb = PhotoAlbedo(v, f, n, lambert(n), net, photo, cov).vertex_albedo()
    naive = PhotoAlbedoConfig(edge_band=0.0, matte_erode=0.0, cos_lo=-1.0, cos_hi=-0.99, saturation=0.999)
    bled = PhotoAlbedo(v, f, n, lambert(n), net, photo, None, naive).vertex_albedo()
    assert bled.max() > 0.8  # the test can fail: the naive division does bleed
    assert alb.max() < 0.2, alb.max()


def test_crop_photo_keeps_the_full_resolution_window():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (800, 1000, 3), dtype=np.uint8)
    tf = {"scale": 512 / 600, "offset": [-100 * 512 / 600, -50 * 512 / 600], "window": [100.0, 50.0, 600.0], "size": 512}
    photo, matte = crop_photo(image, tf, np.ones((512, 512), np.float32))
    assert photo.shape == (600, 600, 3) and matte.shape == (600, 600)
    assert np.array_equal(photo[10:700, 10:590][:500], image[60:560, 110:690][:, :580])
    small, _ = crop_photo(image, tf, None, max_side=300)
    assert small.shape == (300, 300, 3)
    # no transform (pre-cropped input): padded to a square at its own size
    sq, _ = crop_photo(image[:, :600], None)
    assert sq.shape == (800, 800, 3) and np.array_equal(sq[:, 100:700], image[:, :600])


def test_projection_samples_the_pixel_a_point_projects_to():
    P = 300
    img = np.zeros((P, P, 3), np.float32)
    img[123, 45] = (1.0, 0.5, 0.25)
    u, w = (2 * 45 + 1) / P - 1, (2 * 123 + 1) / P - 1
    p = np.array([[u / camera.FOCAL * 2.7, w / camera.FOCAL * 2.7, 2.7]])
    assert np.allclose(sample_bilinear(img, camera.project_np(p)), [[1.0, 0.5, 0.25]], atol=1e-5)


def test_config_and_sources_are_checked():
    with pytest.raises(ConfigError, match="cos_lo"):
        PhotoAlbedoConfig(cos_lo=0.7, cos_hi=0.5)
    old = {"albedo": np.zeros((4, 3))}
    assert surface_albedo(old, "network") is old["albedo"]
    with pytest.raises(MeshError, match="--albedo network"):
        surface_albedo(old, "photo")
    with pytest.raises(ConfigError, match="photo, network"):
        surface_albedo(old, "painted")


def test_bake_photo_atlas_carries_the_photo_print(tmp_path):
    """bake --albedo photo on a result folder: the atlas holds the photo's 1 cm checker; the
    network bake of the same folder does not; result.json records the source."""
    from phorhum_cli.io.images import save_png
    from phorhum_cli.texture import bake_result_dir

    sys.path.insert(0, str(Path(__file__).parent))
    from result_fixture import make_result_dir

    d = make_result_dir(tmp_path, sub=4)
    with np.load(d / "surface.npz") as z:
        surf = {k: z[k] for k in z.files}
    surf["shading"] = np.ones_like(surf["shading"])
    surf["albedo_network"] = surf["albedo"]
    np.savez(d / "surface.npz", **surf)
    P = 512
    jj, ii = np.meshgrid(np.arange(P), np.arange(P))
    checker = ((jj // 8 + ii // 8) % 2).astype(np.float32)
    save_png(d / "photo.png", np.repeat((0.05 + 0.75 * checker)[..., None], 3, -1))
    bake_result_dir(d, size=256, albedo="photo")
    from phorhum_cli.io.images import load_image

    tex = load_image(d / "mesh_textured.png").astype(np.float32) / 255.0
    assert json.loads((d / "result.json").read_text())["atlas_albedo"] == "photo"
    dark, light = (tex[..., 0] < 0.15).mean(), (tex[..., 0] > 0.7).mean()
    assert dark > 0.05 and light > 0.05, (dark, light)
    bake_result_dir(d, size=256, albedo="network")
    net = load_image(d / "mesh_textured.png").astype(np.float32) / 255.0
    assert json.loads((d / "result.json").read_text())["atlas_albedo"] == "network"
    assert not ((net[..., 0] < 0.15).mean() > 0.05 and (net[..., 0] > 0.7).mean() > 0.05)


PHORHUM = [sys.executable, "-m", "phorhum_cli"]


def run(*args):
    return subprocess.run([*PHORHUM, *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


def test_reconstruct_keeps_both_albedos_and_records_the_choice(tmp_path, tiny_checkpoint, person_image):
    r = run("reconstruct", person_image, "-c", tiny_checkpoint, "--no-detect", "-o", tmp_path / "a", "-r", "64")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "a" / "person"
    rec = json.loads((out / "result.json").read_text())
    assert rec["albedo"] == "photo" and rec["files"]["photo"] == "photo.png"
    from PIL import Image

    assert Image.open(out / "photo.png").size == (96, 96)  # the input's own resolution, not 32²
    s = np.load(out / "surface.npz")
    assert np.array_equal(s["albedo"], s["albedo_photo"]) and s["albedo_network"].shape == s["albedo"].shape
    r = run("reconstruct", person_image, "-c", tiny_checkpoint, "--no-detect", "-o", tmp_path / "b", "-r", "64",
            "--albedo", "network")
    assert r.returncode == 0, r.stderr
    s = np.load(tmp_path / "b" / "person" / "surface.npz")
    assert np.array_equal(s["albedo"], s["albedo_network"])
    assert json.loads((tmp_path / "b" / "person" / "result.json").read_text())["albedo"] == "network"


@pytest.mark.parametrize("cmd", ["reconstruct", "bake", "relight"])
def test_bad_albedo_source_is_one_line_and_exit_2(tmp_path, tiny_checkpoint, person_image, cmd):
    if cmd == "reconstruct":
        args = (person_image, "-c", tiny_checkpoint, "--no-detect", "-o", tmp_path)
    elif cmd == "bake":
        args = (tmp_path,)
    else:
        args = (tmp_path, "--light", tmp_path / "l.json")
    r = run(cmd, *args, "--albedo", "painted")
    assert r.returncode == 2, r.stderr
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and "photo, network" in lines[0], r.stderr


@pytest.mark.parametrize("grey", [False, True])
def test_reconstructs_photo_albedo_is_the_one_bake_rebuilds_from_the_folder(tmp_path, grey):
    """``reconstruct --texture`` bakes with the PhotoAlbedo it made the vertex albedo with; it
    must equal the one ``phorhum bake`` rebuilds later from photo.png / photo_matte.png /
    surface.npz (the matte is quantised as the PNG stores it), texel for texel; a greyscale
    photo too."""
    from types import SimpleNamespace

    from phorhum_cli.io.images import save_png
    from phorhum_cli.texture.photo_albedo import (BODY_CANONICAL_KEY, MATTE_FILE, PHOTO_FILE, attach_photo_albedo,
                                                  photo_albedo_of_result)

    v, f, n = sphere(0.5, 3)
    rng = np.random.default_rng(3)
    shading = lambert(n)
    rec = SimpleNamespace(vertices=v.astype(np.float32), faces=f, normals=n, shading=shading,
                          albedo=rng.random((len(v), 3)).astype(np.float32), timings={})
    photo = (rng.random((120, 120, 3)) * 255).astype(np.uint8)
    if grey:
        photo[:] = photo[..., :1]
        rec.shading = shading = shading * np.array([0.9, 1.0, 1.2], np.float32)  # a bluish light
        rec.shaded = None
    jj, ii = np.meshgrid(np.arange(120), np.arange(120))
    mask = np.clip(1.3 - np.hypot(jj - 60, ii - 60) / 40.0, 0, 1).astype(np.float32)  # soft edge
    c = v - CENTRE  # the fitted body's rest-pose coordinates, kept in surface.npz
    rest = np.stack([c[:, 0], c[:, 2], -c[:, 1]], 1).astype(np.float32)
    parts = attach_photo_albedo(rec, photo, None, mask, body_canonical=rest)
    save_png(tmp_path / PHOTO_FILE, parts["photo"])
    save_png(tmp_path / MATTE_FILE, np.repeat(parts["matte"][..., None], 3, axis=-1))
    assert parts["photo_albedo"].greyscale == grey
    if grey:  # grey albedo and grey shaded colours; the estimated light's own shading is kept
        assert np.ptp(rec.albedo, axis=1).max() == 0 and np.ptp(rec.shaded, axis=1).max() == 0
        assert np.array_equal(rec.shading, shading)
    surf = {"vertices": rec.vertices, "faces": f.astype(np.int32), "normals": n, "shading": rec.shading,
            "albedo": parts["albedo_photo"], "albedo_network": parts["albedo_network"], BODY_CANONICAL_KEY: rest}
    again = photo_albedo_of_result(tmp_path, surf)
    pts = v[rng.choice(len(v), 500)] + rng.normal(0, 0.003, (500, 3))
    assert np.array_equal(parts["photo_albedo"](pts), again(pts))
    assert np.array_equal(parts["photo_albedo"].vertex_albedo(), again.vertex_albedo())


def test_light_refit_corrects_a_wrongly_directed_light():
    """A 0.4 sphere photographed under the test light, the network's shading lit from 50° away,
    its albedo right: dividing by the wrong shading leaves the light's direction in the front's
    albedo (0.31-0.65 between the 5th and 95th percentiles); refitting the light's directional
    part to the photo makes the front uniform again (relative spread 0.24 -> < 0.02) and keeps
    its level, which is the network light's strength (median within 2 % of the un-refitted
    one). With the right light the refit changes the albedo by less than 0.005."""
    photo, cov = render_photo(lambda p: np.full((len(p), 3), 0.4))
    v, f, n = sphere()
    c, s_ = np.cos(np.radians(50)), np.sin(np.radians(50))
    wrong_dir = np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]]) @ LIGHT
    wrong = np.repeat((0.35 + 0.9 * np.clip(n @ wrong_dir, 0.0, None))[:, None], 3, 1).astype(np.float32)
    net = np.full((len(v), 3), 0.4, np.float32)
    facing = -np.einsum("vd,vd->v", n, v / np.linalg.norm(v, axis=1, keepdims=True)) > 0.7
    got = {}
    for on in (False, True):
        # the refit alone: the flattening (default on) evens a uniform sphere out by itself
        pa = PhotoAlbedo(v, f, n, wrong, net, photo, cov, PhotoAlbedoConfig(light_refit=on, flatten_edge=0.0))
        a = pa.vertex_albedo()[facing]
        got[on] = (float(np.median(a)), float(a.std() / np.median(a)))
        assert (pa.light_refit is not None) == on
    assert got[False][1] > 0.15 and got[True][1] < 0.02, got
    assert abs(got[True][0] / got[False][0] - 1.0) < 0.02, got
    right = {on: PhotoAlbedo(v, f, n, lambert(n), net, photo, cov,
                             PhotoAlbedoConfig(light_refit=on, flatten_edge=0.0)).vertex_albedo()
             for on in (False, True)}
    assert np.abs(right[True][facing] - right[False][facing]).mean() < 0.005


def test_light_refit_needs_enough_seen_surface():
    """Too few confidently seen vertices: no refit, the network's shading is used as it is."""
    photo, cov = render_photo(lambda p: np.full((len(p), 3), 0.4))
    v, f, n = sphere()
    pa = PhotoAlbedo(v, f, n, lambert(n), np.full((len(v), 3), 0.4, np.float32), photo, cov,
                     PhotoAlbedoConfig(light_refit_min_vertices=10 ** 6))
    assert pa.light_refit is None
    with pytest.raises(ConfigError):
        PhotoAlbedoConfig(light_refit_order=5)


def test_flattening_removes_a_wrong_shading_and_keeps_the_albedo_edge():
    """A sphere whose left half is 0.2 and right half 0.45, photographed under the test light,
    de-lit with a shading lit from 50° away (no light refit: the flattening alone). Dividing by
    the wrong shading leaves the light's direction in each half's albedo (relative spread 0.13
    within a half, the halves' ratio 3.5 instead of 2.25); the Retinex flattening
    (``flatten_edge``) evens each half out (measured 0.03) and keeps the edge between them (the
    ratio 2.47, within 15 % of the truth)."""
    left = lambda p: (p[:, 0] < CENTRE[0])  # noqa: E731
    photo, cov = render_photo(lambda p: np.where(left(p)[:, None], 0.2, 0.45) * np.ones((1, 3)))
    v, f, n = sphere(sub=5)
    c, s_ = np.cos(np.radians(50)), np.sin(np.radians(50))
    wrong_dir = np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]]) @ LIGHT
    wrong = np.repeat((0.35 + 0.9 * np.clip(n @ wrong_dir, 0.0, None))[:, None], 3, 1).astype(np.float32)
    net = np.full((len(v), 3), 0.5, np.float32)
    facing = -np.einsum("vd,vd->v", n, v / np.linalg.norm(v, axis=1, keepdims=True)) > 0.7
    # away from the edge between the halves (the photo's pixels there mix both)
    halves = [facing & left(v) & (np.abs(v[:, 0] - CENTRE[0]) > 0.05), facing & ~left(v) & (np.abs(v[:, 0] - CENTRE[0]) > 0.05)]
    got = {}
    for edge in (0.0, 0.1):
        pa = PhotoAlbedo(v, f, n, wrong, net, photo, cov, PhotoAlbedoConfig(light_refit=False, flatten_edge=edge))
        a = pa.vertex_albedo()[:, 0]
        med = [float(np.median(a[h])) for h in halves]
        spread = max(float(a[h].std() / np.median(a[h])) for h in halves)
        got[edge] = (med, spread)
        assert (pa.flatten is not None) == (edge > 0)
    assert got[0.0][1] > 0.1, got
    assert got[0.1][1] < 0.3 * got[0.0][1], got
    ratio = got[0.1][0][1] / got[0.1][0][0]
    assert abs(ratio / (0.45 / 0.2) - 1.0) < 0.15, got
    assert got[0.0][0][1] / got[0.0][0][0] > 0.45 / 0.2 * 1.4, got  # what it corrects
    with pytest.raises(ConfigError):
        PhotoAlbedoConfig(flatten_limit=0.5)
    with pytest.raises(ConfigError):
        PhotoAlbedoConfig(flatten_outside=0.0)


def test_unseen_back_is_matched_on_the_body_not_to_the_nearest_seen_side():
    """A sphere whose front has a dark (0.1) vertical stripe on a light (0.6) ground, the network
    a flat 0.4: given rest-pose coordinates (the sphere's own: across, front-back, up), the back
    behind the stripe takes the stripe's correction and comes out dark, the back beside it light;
    matched in 3D, the back's nearest seen vertices are the silhouette ring, light and dark
    mixed, and the stripe is lost behind. Without coordinates the 3D match is unchanged."""
    stripe = lambda p: np.where(np.abs(p[:, :1] - CENTRE[0]) < 0.15, 0.1, 0.6).repeat(3, 1)  # noqa: E731
    photo, cov = render_photo(stripe)
    v, f, n = sphere()
    net = np.full((len(v), 3), 0.4, np.float32)
    c = v - CENTRE
    rest = np.stack([c[:, 0], c[:, 2], -c[:, 1]], 1).astype(np.float32)  # Anny's frame: x across, y depth, z up
    cfg = PhotoAlbedoConfig(match_neighbours=32, greyscale_chroma=0.0, flatten_edge=0.0, light_refit=False)
    in_3d = PhotoAlbedo(v, f, n, lambert(n), net, photo, cov, cfg)
    on_body = PhotoAlbedo(v, f, n, lambert(n), net, photo, cov, cfg, body_canonical=rest)
    off = PhotoAlbedo(v, f, n, lambert(n), net, photo, cov, PhotoAlbedoConfig(
        match_neighbours=32, greyscale_chroma=0.0, flatten_edge=0.0, light_refit=False, body_match=False),
        body_canonical=rest)
    back = (c[:, 2] > 0.35) & (np.abs(c[:, 1]) < 0.25)
    behind, beside = back & (np.abs(c[:, 0]) < 0.06), back & (np.abs(c[:, 0]) > 0.25)
    a3, ab = in_3d.vertex_albedo(), on_body.vertex_albedo()
    assert (in_3d.vertex_weight[back] == 0).all()
    assert np.abs(ab[behind] - 0.1).max() < 0.03, ab[behind].max()
    assert np.abs(ab[beside] - 0.6).max() < 0.06, np.abs(ab[beside] - 0.6).max()
    assert a3[behind].mean() > ab[behind].mean() + 0.1, a3[behind].mean()  # 0.27: the stripe lost behind in 3D
    assert np.array_equal(off.vertex_albedo(), a3)
    # rows out of the body's reach (NaN) keep the 3D match; a wrong shape is refused
    far = rest.copy()
    far[back] = np.nan
    assert np.allclose(PhotoAlbedo(v, f, n, lambert(n), net, photo, cov, cfg, body_canonical=far).vertex_albedo()[behind],
                       a3[behind], atol=0.02)
    with pytest.raises(ConfigError, match="body_canonical"):
        PhotoAlbedo(v, f, n, lambert(n), net, photo, cov, cfg, body_canonical=rest[:10])


def test_a_part_the_photo_never_shows_keeps_the_network_guess_not_the_nearest_garment():
    """A tall capsule-like figure photographed from the top only (a portrait: its lower half below
    the frame): a dark navy top (0.05, 0.06, 0.15) seen, below it legs the network guessed pale
    (0.6). Matched as before, the pale legs took the navy's hue at their own luminance: a saturated
    lavender-blue. With ``match_same_garment`` (the network's legs are far lighter than the top it
    matched them to) they keep the network's pale grey; the unseen back of the top, which the
    network made as dark as its front, still takes the top's colour."""
    m = trimesh.creation.capsule(height=1.2, radius=0.25, count=[32, 32])
    v = np.asarray(m.vertices)[:, [0, 2, 1]] * np.array([1.0, -1.0, 1.0]) + CENTRE  # long axis along y (down)
    f = np.asarray(m.faces)
    n = trimesh.Trimesh(v, f, process=False).vertex_normals.astype(np.float32)
    y = v[:, 1] - CENTRE[1]
    navy = np.array([0.05, 0.06, 0.15], np.float32)
    top = y < 0.0
    net = np.where(top[:, None], np.float32(0.08), np.float32(0.6)).repeat(3, 1).astype(np.float32)
    R = 192
    dirs = camera.ray_directions(R, R).reshape(-1, 3)
    h = RayCaster(v, f).first_hits(np.zeros_like(dirs), dirs)
    p = dirs[h.hit] * h.t[h.hit][:, None]
    img = np.ones((R * R, 3), np.float32)
    nn = trimesh.Trimesh(v, f, process=False).face_normals[h.face[h.hit]]
    img[h.hit] = np.where((p[:, 1] - CENTRE[1] < 0.0)[:, None], navy, 0.6) * lambert(nn)
    img = img.reshape(R, R, 3)
    cov = h.hit.reshape(R, R).astype(np.float32)
    frame = np.arange(R)[:, None] < R // 2  # the photo shows the upper half only
    cov *= frame
    img[~frame[:, 0]] = 1.0
    base = PhotoAlbedoConfig(greyscale_chroma=0.0, flatten_edge=0.0, light_refit=False)
    import dataclasses

    old = PhotoAlbedo(v, f, n, lambert(n), net, img, cov, dataclasses.replace(base, match_same_garment=0.0))
    now = PhotoAlbedo(v, f, n, lambert(n), net, img, cov, base)
    legs = (y > 0.45) & (now.vertex_weight == 0)
    a_old, a_now = old.vertex_albedo()[legs], now.vertex_albedo()[legs]
    assert legs.sum() > 50
    assert (a_old[:, 2] - a_old[:, 0]).mean() > 0.2, (a_old[:, 2] - a_old[:, 0]).mean()  # blue-lavender before
    assert np.abs(a_now - 0.6).max() < 0.05, np.abs(a_now - 0.6).max()  # the network's pale grey now
    back = top & (y < -0.3) & (v[:, 2] > CENTRE[2] + 0.1) & (now.vertex_weight == 0)
    assert back.sum() > 20
    assert np.abs(now.vertex_albedo()[back] - navy).max() < 0.03, now.vertex_albedo()[back].mean(0)
