"""The Meshcat animation: one standalone HTML file that a browser plays."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fjr_drake.output.animation import LINK_COLOURS, frame_indices, write_animation
from fjr_drake.scenario.scenario import Scenario
from fjr_drake.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]


#: The final pose of the paper's trajectory, (q1, q2) = (pi, pi/2): link 1 points left,
#: link 2 straight down. The trajectory reaches it at t = 2 s.
T_END = 2.2


@pytest.fixture(scope="module")
def run_npz(tmp_path_factory):
    out = tmp_path_factory.mktemp("anim")
    return simulate(Scenario(t_end=T_END)).save_npz(out / "runs" / "proposed_nominal.npz")


@pytest.fixture(scope="module")
def html(run_npz):
    return write_animation(run_npz, run_npz.parent.parent / "animation.html")


def _chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    if os.environ.get("CI") == "true":
        pytest.fail("headless Chromium is missing in CI: .ci/run installs Debian's chromium")
    pytest.skip("chromium is not on PATH (apt-get install chromium); CI runs this test")


#: s: one headless Chromium screenshot (~8 s for the Panda's 16 MB page on 2 loaded cores);
#: and how many times to try: Chromium 156's --virtual-time-budget now and then never
#: expires (measured here: 4 hangs in 17 runs of the Panda's page, the same flags and
#: page passing on the next run), so a hung attempt is killed and run again.
SCREENSHOT_TIMEOUT, SCREENSHOT_ATTEMPTS = 60, 3


def screenshot(html: Path, png: Path, profile: Path, virtual_ms: int = 10_000) -> None:
    """Headless Chromium loads `html` from disk and saves an 800 x 600 screenshot
    after `virtual_ms` of virtual time (the page's timers, animation included)."""
    for attempt in range(SCREENSHOT_ATTEMPTS):
        try:
            subprocess.run(
                [
                    _chromium(),
                    "--headless",
                    "--no-sandbox",
                    "--disable-gpu",
                    "--disable-quic",
                    "--no-first-run",
                    "--disable-background-networking",
                    "--disable-component-update",
                    "--disable-sync",
                    f"--user-data-dir={profile}_{attempt}",
                    f"--virtual-time-budget={virtual_ms}",
                    "--window-size=800,600",
                    f"--screenshot={png}",
                    html.resolve().as_uri(),
                ],
                check=True,
                capture_output=True,
                timeout=SCREENSHOT_TIMEOUT,
            )
            return
        except subprocess.TimeoutExpired:
            if attempt + 1 == SCREENSHOT_ATTEMPTS:
                raise


def _pixels_of(image: np.ndarray, rgba) -> np.ndarray:
    """(row, column) of the pixels within a small distance of the colour `rgba`."""
    target = np.asarray(rgba[:3]) * 255.0
    return np.argwhere(np.abs(image[:, :, :3] - target).sum(axis=2) < 60.0)


def test_frame_indices_pick_the_nearest_sample():
    t = np.arange(0.0, 1.0 + 1e-9, 0.001)
    times, idx = frame_indices(t, fps=64.0)
    assert times[0] == 0.0 and times[-1] <= t[-1] + 0.5 / 64
    assert len(times) == 65
    np.testing.assert_array_less(np.abs(t[idx] - times), 0.0005 + 1e-12)


def test_animation_is_one_standalone_html_file(html):
    text = html.read_text()
    assert text.lstrip().lower().startswith("<!doctype html") or "<html" in text[:500]
    # the viewer (three.js inside meshcat.js) is inlined: no script loads from the network
    assert not re.search(r"<script[^>]*\bsrc=", text)
    assert "MeshCat" in text
    assert html.stat().st_size > 500_000


def test_fjr_run_html(tmp_path):
    scenario = tmp_path / "short.yaml"
    scenario.write_text("name: short\nt_end: 0.2\n")
    out = tmp_path / "o"
    args = ["run", "--scenario", scenario, "--out", out, "--html"]
    proc = subprocess.run(
        [sys.executable, "-m", "fjr_drake.cli", *args],
        cwd=ROOT,
        env={**os.environ, "MPLBACKEND": "Agg"},
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "animation.html").stat().st_size > 500_000
    assert "animation" in proc.stdout


@pytest.mark.browser
def test_animation_renders_in_chromium(html, tmp_path):
    from PIL import Image

    png = tmp_path / "shot.png"
    screenshot(html, png, tmp_path / "profile")
    image = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    assert image.shape == (600, 800, 3)
    # not blank: many pixels differ from the background (the top-left corner's colour)
    background = image[5, 5]
    assert np.count_nonzero(np.abs(image - background).sum(axis=2) > 30) > 2000
    # both links are drawn in their colours ...
    link1, link2 = (_pixels_of(image, c) for c in LINK_COLOURS)
    assert len(link1) > 300 and len(link2) > 300
    # ... at the final pose, which only the recorded animation reaches (the scene
    # without it has both links at q = 0, pointing right): link 1 runs left of the
    # shoulder at the centre of the view, link 2 hangs below the elbow
    shoulder = np.array([300.0, 400.0])  # (row, column)
    (r1, c1), (r2, c2) = link1.mean(axis=0), link2.mean(axis=0)
    assert c1 < shoulder[1] - 30 and abs(r1 - shoulder[0]) < 20
    assert c2 < c1 and r2 > shoulder[0] + 30
