"""viewer.html in a real headless Chromium (SwiftShader WebGL), opened from file://.

Each page must load with no console error and no request outside the file, and draw the person:
the albedo, shaded and normal modes show the colours the meshes hold, and mouse drag / wheel
orbit and zoom. `make test` installs chromium and chromium-driver; without them these skip.
"""
from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from viewer_fixture import (ALBEDO_RGB, CHROME_FLAGS, CHROMEDRIVER, CHROMIUM, SHADED_RGB, TEXTURE_LEFT,  # noqa: E402
                            TEXTURE_RIGHT, VIEWPORT, make_textured_result, make_vertex_result, screenshot)

from phorhum_cli.view.page import BACKGROUND  # noqa: E402

BG = np.array([int(BACKGROUND[i:i + 2], 16) for i in (1, 3, 5)])


@pytest.fixture(scope="module")
def browser():
    """One headless Chromium for the module, driven by chromedriver (both from Debian)."""
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    chromium, driver_bin = shutil.which(CHROMIUM), shutil.which(CHROMEDRIVER)
    if chromium is None or driver_bin is None:
        pytest.skip("chromium / chromedriver not installed (`make test` installs them)")
    profile = tempfile.mkdtemp(prefix="phorhum-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for flag in [*CHROME_FLAGS, f"--user-data-dir={profile}"]:
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    # explicit binary and driver paths: selenium-manager never tries to download anything
    drv = webdriver.Chrome(options=opts, service=Service(driver_bin))
    drv.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                        {"width": VIEWPORT[0], "height": VIEWPORT[1], "deviceScaleFactor": 1, "mobile": False})
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def cli_view(result_dir: Path) -> Path:
    from typer.testing import CliRunner

    from phorhum_cli.cli.app import app

    r = CliRunner().invoke(app, ["view", str(result_dir)])
    assert r.exit_code == 0, r.output
    return result_dir / "viewer.html"


def open_page(drv, page: Path) -> None:
    """Load ``page`` from file:// and wait for its first frame; fail on any error or request."""
    from selenium.webdriver.support.ui import WebDriverWait

    drv.get_log("browser")  # drop what an earlier page logged
    drv.get(page.resolve().as_uri())
    WebDriverWait(drv, 90, poll_frequency=0.2).until(
        lambda d: d.execute_script("return document.documentElement.dataset.viewer") != "loading")
    state = drv.execute_script("return document.documentElement.dataset.viewer")
    errors = drv.execute_script("return window.viewerErrors")
    assert (state, errors) == ("ready", [])
    assert_clean_log(drv)
    # every resource the page loaded came from itself (data:/blob:) or the file
    urls = drv.execute_script("return performance.getEntries().map(e => e.name)")
    assert all(u.split(":", 1)[0] in ("data", "blob", "file") for u in urls if ":" in u), urls


def assert_clean_log(drv) -> None:
    severe = [e["message"] for e in drv.get_log("browser") if e["level"] == "SEVERE"]
    assert severe == []
    assert drv.execute_script("return window.viewerErrors") == []


def canvas(drv) -> np.ndarray:
    """The canvas's pixels as (H, W, 3) int from a screenshot of the viewport, with the
    controls drawn over it (mode buttons, hint) painted in the clear colour."""
    rects = drv.execute_script(
        "return ['view', 'modes', 'hint'].map(id => {"
        "  const r = document.getElementById(id).getBoundingClientRect();"
        "  return [r.left, r.top, r.right, r.bottom].map(Math.round); })")
    (x0, y0, x1, y1), overlays = rects[0], rects[1:]
    assert x1 - x0 > 300 and y1 - y0 > 300
    shot = screenshot(drv).astype(int)
    for a, b, c, d in overlays:
        shot[b:d + 1, a:c + 1] = BG
    return shot[y0:y1, x0:x1]


def person_mask(img: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels that are not the clear colour."""
    return np.abs(img - BG).sum(-1) > 24


def centre(img: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    return img[h // 4:3 * h // 4, w // 4:3 * w // 4]


def set_mode(drv, name: str) -> None:
    from selenium.webdriver.common.by import By

    drv.find_element(By.CSS_SELECTOR, f'#modes input[value="{name}"]').click()
    assert drv.execute_script("return document.documentElement.dataset.mode") == name


def test_vertex_coloured_result(browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin
    from selenium.webdriver.common.by import By

    page = cli_view(make_vertex_result(tmp_path))
    open_page(browser, page)
    photo = browser.execute_script("const i = document.getElementById('photo'); return [i.naturalWidth, i.complete]")
    assert photo == [64, True]

    img = canvas(browser)
    mask = person_mask(img)
    assert person_mask(centre(img)).mean() > 0.05
    assert 0.05 < mask.mean() < 0.5
    # unlit albedo: exactly the stored vertex colour
    np.testing.assert_allclose(np.median(img[mask], axis=0), ALBEDO_RGB, atol=6)

    set_mode(browser, "shaded")
    img = canvas(browser)
    np.testing.assert_allclose(np.median(img[person_mask(img)], axis=0), SHADED_RGB, atol=6)

    set_mode(browser, "normals")
    img = canvas(browser)
    h, w = img.shape[:2]
    # the middle of the capsule faces the camera: view-space normal (0, 0, 1) -> (128, 128, 255)
    np.testing.assert_allclose(img[h // 2 - 2:h // 2 + 3, w // 2 - 2:w // 2 + 3].reshape(-1, 3).mean(0),
                               (128, 128, 255), atol=12)
    spread = img[person_mask(img)].std(0)
    assert spread[0] > 20 and spread[1] > 20  # normals vary over the surface

    # wheel: zoom in, the person covers more of the canvas
    area = person_mask(img).mean()
    view = browser.find_element(By.ID, "view")
    for _ in range(6):
        ActionChains(browser).scroll_from_origin(ScrollOrigin.from_element(view), 0, -120).perform()
    zoomed = person_mask(canvas(browser)).mean()
    assert zoomed > 1.3 * area, (area, zoomed)
    assert_clean_log(browser)


def test_textured_result_and_orbit(browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    page = cli_view(make_textured_result(tmp_path))
    open_page(browser, page)

    def halves(img):
        mask = person_mask(img)
        w = img.shape[1]
        left, right = mask.copy(), mask.copy()
        left[:, w // 2:], right[:, :w // 2] = False, False
        return np.median(img[left], axis=0), np.median(img[right], axis=0)

    img = canvas(browser)
    assert person_mask(centre(img)).mean() > 0.05
    left, right = halves(img)
    np.testing.assert_allclose(left, TEXTURE_LEFT, atol=8)  # the atlas, unlit
    np.testing.assert_allclose(right, TEXTURE_RIGHT, atol=8)

    # drag half the canvas height to the right: OrbitControls turns 180 degrees about the vertical
    view = browser.find_element(By.ID, "view")
    h = browser.execute_script("return document.getElementById('view').clientHeight")
    ActionChains(browser).move_to_element(view).click_and_hold().move_by_offset(h // 2, 0).release().perform()
    left, right = halves(canvas(browser))
    np.testing.assert_allclose(left, TEXTURE_RIGHT, atol=8)  # we now see the back
    np.testing.assert_allclose(right, TEXTURE_LEFT, atol=8)

    # no mesh_shaded: "shaded" lights the atlas with a headlight instead: brightness now varies
    unlit = canvas(browser)
    set_mode(browser, "shaded")
    lit = canvas(browser)
    mask = person_mask(unlit) & person_mask(lit)
    assert mask.mean() > 0.05
    diff = np.abs(lit[mask] - unlit[mask]).sum(-1)  # (N,) summed over RGB
    assert diff.mean() > 30, diff.mean()
    set_mode(browser, "normals")
    assert person_mask(centre(canvas(browser))).mean() > 0.05
    assert_clean_log(browser)


def test_reconstruction_of_tiny_model(browser, tmp_path, tiny_checkpoint, person_image):
    """What `phorhum reconstruct` writes (tiny network, 32^3) opens and draws."""
    from typer.testing import CliRunner

    from phorhum_cli.cli.app import app

    r = CliRunner().invoke(app, ["reconstruct", str(person_image), "-c", str(tiny_checkpoint), "--no-detect",
                                 "-o", str(tmp_path), "-r", "32", "--device", "cpu"])
    assert r.exit_code == 0, r.output
    page = cli_view(tmp_path / "person")
    open_page(browser, page)
    for mode in ("albedo", "shaded", "normals"):
        set_mode(browser, mode)
        assert person_mask(centre(canvas(browser))).mean() > 0.05, mode
    assert_clean_log(browser)
