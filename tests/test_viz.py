"""Pictures and the HTML viewer (jfmaps.viz): colour transfer, error spreading, the up
axis, PNG files of the documented size, the viewer in a real headless browser."""

import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import assert_picture, read_png

from jfmaps import Correspondence, geodesic_errors
from jfmaps.mesh.record import make_mesh

pytest.importorskip("matplotlib")
from jfmaps import viz  # noqa: E402
from jfmaps.viz import orient, render  # noqa: E402

P = viz.PANEL_PX


def shuffled(n, seed=0, frac=0.1):
    """An identity map with ``frac`` of its entries sent to random vertices."""
    rng = np.random.default_rng(seed)
    p2p = np.arange(n)
    bad = rng.choice(n, int(frac * n), replace=False)
    p2p[bad] = rng.integers(0, n, bad.size)
    return p2p


def test_identity_map_transfers_colours_exactly(sample_pair):
    c1, c2 = viz.correspondence_colors(sample_pair.mesh1, np.arange(4344))
    np.testing.assert_array_equal(c1, c2)
    assert c1.shape == (4344, 3) and c1.min() >= 0.1 and c1.max() <= 0.9
    p2p = shuffled(4344)
    _, c2 = viz.correspondence_colors(sample_pair.mesh1, p2p)
    np.testing.assert_array_equal(c2, c1[p2p])
    assert not np.array_equal(c2, c1)


@pytest.mark.parametrize("p2p", [np.array([0, 4344]), np.array([-1, 0]), np.zeros((2, 2), int), np.zeros(3)])
def test_bad_maps_are_refused(sample_pair, p2p):
    with pytest.raises(ValueError, match="point map"):
        viz.correspondence_colors(sample_pair.mesh1, p2p)


def test_spread_errors(sphere):
    n = sphere.n_vertices
    errs = np.linspace(0.0, 1.0, n)
    np.testing.assert_array_equal(viz.spread_errors(sphere, errs, np.arange(n)), errs)
    # a vertex listed twice gets the mean of its errors
    np.testing.assert_allclose(
        viz.spread_errors(sphere, [1.0, 3.0] + [0.0] * (n - 1), np.r_[0, 0, np.arange(1, n)])[0], 2.0
    )
    idx = np.arange(0, n, 7)
    spread = viz.spread_errors(sphere, errs[idx], idx)
    np.testing.assert_array_equal(spread[idx], errs[idx])
    assert set(np.unique(spread)) <= set(errs[idx])
    # each vertex takes its nearest ground-truth point's error: the top's from the top
    top, bottom = np.argmax(sphere.vertices[:, 2]), np.argmin(sphere.vertices[:, 2])
    spread = viz.spread_errors(sphere, [5.0, 7.0], [top, bottom])
    assert (spread[sphere.vertices[:, 2] > 0.5] == 5.0).all() and (spread[sphere.vertices[:, 2] < -0.5] == 7.0).all()
    with pytest.raises(ValueError, match="errors for"):
        viz.spread_errors(sphere, [1.0], [0, 1])
    with pytest.raises(ValueError, match="vertices of shape 1"):
        viz.spread_errors(sphere, [1.0], [n])


def test_up_axis_follows_the_floor(sample_pair):
    m = sample_pair.mesh1
    assert viz.find_up_axis(m) == "+z"  # TOSCA animals stand on z = 0
    x, y, z = m.vertices.T
    assert viz.find_up_axis(make_mesh(np.stack([x, -z, y], 1), m.faces)) == "-y"
    assert viz.find_up_axis(make_mesh(np.stack([z, y, x], 1), m.faces)) == "+x"
    with pytest.raises(ValueError, match="up must be"):
        viz.plot_correspondence(m, m, np.arange(m.n_vertices), "x.png", up="z")


def test_back_faces_are_culled_only_on_closed_oriented_meshes(tmp_path, sphere, sample_pair):
    from conftest import grid

    assert viz.outward_sign(sphere) == 1.0
    assert viz.outward_sign(make_mesh(sphere.vertices, sphere.faces[:, ::-1])) == -1.0
    assert viz.outward_sign(grid()) == 0.0  # open
    flipped_one = sphere.faces.copy()
    flipped_one[0] = flipped_one[0, ::-1]
    assert viz.outward_sign(make_mesh(sphere.vertices, flipped_one)) == 0.0  # inconsistent
    # culling changes nothing visible: the faces it drops are hidden
    m = sample_pair.mesh1
    rgb = viz.coordinate_colors(m)
    rot = orient._rotation(orient._frame(m, "+z"), viz.DEFAULT_VIEWS[0])
    images = []
    for cull in (0.0, viz.outward_sign(m)):
        fig = render._figure(P, P)
        render._draw(render._px_axes(fig, 0, 0, P, P), render._centered(m), rgb, rot, cull, render._bounds([m], [rot]))
        images.append(read_png(render._save(fig, tmp_path / f"cull{cull}.png")))
    assert viz.outward_sign(m) == 1.0
    assert (np.abs(images[0] - images[1]).max(axis=-1) > 0.1).mean() < 0.002


def test_plot_functions_png(tmp_path, sample_pair):
    m1, m2 = sample_pair.mesh1, sample_pair.mesh2
    path = viz.plot_functions(
        [m1, m2], [m1.vertices[:, 2], m2.vertices[:, 2]], tmp_path / "f.png", titles=["height", "height"], label="z"
    )
    assert_picture(path, (2 * 2 * P + 90, P + 30))
    one_view = viz.plot_functions([m1], [m1.vertices[:, 0]], tmp_path / "g.png", views=[(0.0, 0.0)])
    assert_picture(one_view, (P + 90, P + 30))
    with pytest.raises(ValueError, match="values for a mesh"):
        viz.plot_functions([m1], [m1.vertices[:10, 0]], tmp_path / "h.png")
    with pytest.raises(ValueError, match="NaN"):
        viz.plot_functions([m1], [np.full(m1.n_vertices, np.nan)], tmp_path / "h.png")
    assert not (tmp_path / "h.png").exists()


def test_identity_correspondence_draws_both_shapes_alike(tmp_path, sample_pair):
    m = sample_pair.mesh1
    img = assert_picture(
        viz.plot_correspondence(m, m, np.arange(m.n_vertices), tmp_path / "c.png", titles=("same", "same")),
        (4 * P, P + 30),
    )
    np.testing.assert_array_equal(img[:, : 2 * P], img[:, 2 * P :])
    img = read_png(viz.plot_correspondence(m, m, shuffled(m.n_vertices), tmp_path / "d.png", titles=("same", "same")))
    assert np.abs(img[:, : 2 * P] - img[:, 2 * P :]).max() > 0.2


def test_error_pictures(tmp_path, sample_pair):
    p2p = shuffled(4344, frac=0.05)
    errs = geodesic_errors(sample_pair.mesh1, p2p, sample_pair.gt)
    assert_picture(
        viz.plot_error_map(sample_pair.mesh1, errs, sample_pair.gt, tmp_path / "e.png"), (2 * P + 90 + 460, P + 30)
    )
    sparse = Correspondence(idx1=np.arange(0, 4344, 10), idx2=np.arange(0, 4344, 10))
    sparse_errs = geodesic_errors(sample_pair.mesh1, p2p, sparse).direct
    assert_picture(viz.plot_error_map(sample_pair.mesh1, sparse_errs, sparse, tmp_path / "s.png"))
    img = read_png(viz.plot_error_curves({"map": errs.direct, "perfect": np.zeros(4344)}, tmp_path / "k.png"))
    assert img.shape[:2] == (480, 640) and img[..., :3].std() > 0.05
    with pytest.raises(ValueError, match="at least one"):
        viz.plot_error_curves({}, tmp_path / "k.png")


@pytest.mark.slow
def test_import_pays_for_no_plotting_or_training_library():
    code = (
        "import sys, jfmaps, jfmaps.cli, jfmaps.viz; "
        "assert not {'matplotlib', 'plotly', 'optax', 'jaxopt', 'tqdm'} & set(sys.modules), 'imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_missing_extra_names_the_install_command(monkeypatch, tmp_path, sample_pair):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    with pytest.raises(viz.VizDependencyError, match=r'pip install "jfmaps\[viz\]"'):
        viz.plot_functions([sample_pair.mesh1], [sample_pair.mesh1.vertices[:, 0]], tmp_path / "x.png")


# ---------------------------------------------------------------------------- viewer


@pytest.fixture(scope="module")
def viewer_page(tmp_path_factory, sample_pair):
    pytest.importorskip("plotly")
    path = tmp_path_factory.mktemp("viewer") / "match.html"
    return viz.write_viewer(sample_pair.mesh1, sample_pair.mesh2, shuffled(4344), path, gt=sample_pair.gt)


def test_viewer_is_self_contained(viewer_page, tmp_path, sample_pair):
    html = viewer_page.read_text()
    assert not re.search(r"<script[^>]*\bsrc=", html) and "plotly.js v" in html  # plotly.js is embedded
    assert html.count('"flatshading":false') == 4 and "geodesic error (mean" in html
    plain = viz.write_viewer(sample_pair.mesh1, sample_pair.mesh2, np.arange(4344), tmp_path / "p.html")
    assert plain.read_text().count('"flatshading":false') == 2 and "geodesic error" not in plain.read_text()


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        if shutil.which(name):
            return shutil.which(name)
    if os.environ.get("CI"):  # .ci/run installs it: a missing browser is a failure there
        pytest.fail("no Chromium to open the viewer in (CI installs Debian's chromium)")
    pytest.skip("no Chromium to open the viewer in")


@pytest.mark.slow
def test_viewer_draws_in_a_headless_browser(viewer_page, tmp_path):
    """The page loads without a JavaScript error and WebGL draws both shapes (software
    rendering, SwiftShader): each half of the screenshot holds many coloured pixels."""
    shot = tmp_path / "shot.png"
    r = subprocess.run(
        [
            _chromium(),
            "--headless",
            "--no-sandbox",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--window-size=1200,700",
            "--virtual-time-budget=15000",
            "--enable-logging=stderr",
            "--v=0",
            f"--screenshot={shot}",
            viewer_page.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    console = [ln for ln in r.stderr.splitlines() if ":CONSOLE" in ln]
    assert not [ln for ln in console if "Uncaught" in ln or "Error" in ln], console
    assert r.returncode == 0 and shot.is_file(), r.stderr[-2000:]
    rgb = read_png(shot)[..., :3]
    colourful = (rgb.max(axis=-1) - rgb.min(axis=-1)) > 0.15
    half = rgb.shape[1] // 2
    assert colourful[:, :half].mean() > 0.04 and colourful[:, half:].mean() > 0.04  # blank: < 0.01
