"""The HTML viewer (issue 15): sides, caption in words, framing, and its controls in Chromium.

The page's own ``#selftest`` (dodge/viz/_viewer.py) runs in headless
Chromium and reports what the controls did (frame steps, play, speed,
zoom about the cursor, orbit, pan, reset) and the smallest margin between
the canvas edge and any joint or attack sphere of the clip at the first
view; a screenshot must show the left and right bone colours and the ball.
Without Chromium (``apt-get install chromium``) those two tests skip.
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from dodge.viz.html import animation_html, caption_for, joint_sides, write_animation

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars"]


@pytest.fixture(scope="module")
def small():
    """A small synthetic graph, an engine and one real dodge (result, state, ball, clip)."""
    from dodge.datasets import synthetic_boxer
    from dodge.datasets.synthetic import SyntheticConfig
    from dodge.demo import random_queries
    from dodge.graph.build import build_graph
    from dodge.search.engine import Engine
    ms = synthetic_boxer(seed=0, fps=30, config=SyntheticConfig(n_clips=2, clip_seconds=25))
    g = build_graph(ms)
    eng = Engine(g, backend="numba")
    states, balls = random_queries(g, 80, seed=3, distance=(5, 8), speed=(4, 7), radius=0.06)
    for st, b in zip(states, balls):
        r = eng.dodge(st, b)
        if r.found and r.kind == "dodge":
            return g, eng, r, st, b, eng.synthesize(st, r)
    raise AssertionError("no dodge among the seeded balls")


def _data(html: str) -> dict:
    return json.loads(re.search(r"const D = (\{.*?\});\n", html).group(1))


def test_joint_sides():
    names = ["Hips", "LeftUpLeg", "RightArm", "root", "lowerback", "lfemur", "rfemur", "lhand",
             "Bip01 L Thigh", "Bip01 R Thigh", "L_Arm", "R_Arm", "LThigh", "RThigh", "Spine",
             "rhand", "rtoes"]
    assert joint_sides(names).tolist() == [0, 1, 2, 0, 0, 1, 2, 1, 1, 2, 1, 2, 1, 2, 0, 2, 0]


def test_caption_in_words(small):
    g, _, r, _, _, _ = small
    act = g.actions[int(g.arrays["edge_dodge"][r.dodge_edge])]
    c = caption_for(r, g)
    assert f"{act['subtype']} from {act['clip']}" in c
    assert f"passes {r.min_distance * 100:.1f} cm" in c
    assert f"the dodge plays {r.dodge_window[0]:.2f}" in c
    assert str(r.dodge_edge) not in c.split("(")[0]            # no raw edge id
    assert "played" in c or "own speed" in c
    assert "passes 3.0 cm" in caption_for(r, g, clearance=0.03)
    from dodge.search.result import DodgeResult
    assert caption_for(DodgeResult(False, reason="nothing fits")) == "no safe path: nothing fits"


def test_page_data_frames_the_clip_and_attack(small, tmp_path):
    g, _, r, _, ball, clip = small
    html = animation_html(clip, ball, result=r, graph=g, title="t <1>")
    assert "src=" not in html and "http" not in html and "<title>t &lt;1&gt;</title>" in html
    d = _data(html)
    assert d["dodge"] == list(r.dodge_window)                 # the result's window by default
    assert d["sides"] == joint_sides(clip.skeleton.names).tolist()
    pos = clip.positions()
    dur = (clip.n_frames - 1) / clip.fps
    live = ball.spheres[(ball.spheres[:, 4] >= 0) & (ball.spheres[:, 4] <= dur)]
    pts = np.concatenate([pos.reshape(-1, 3), live[:, :3]])
    dist = np.linalg.norm(pts - np.array(d["centre"]), axis=1)
    assert dist.max() <= d["radius"] + 1e-3
    assert d["grid"][0] <= pts[:, 0].min() and pts[:, 0].max() <= d["grid"][1]
    assert d["grid"][2] <= pts[:, 2].min() and pts[:, 2].max() <= d["grid"][3]
    assert 0 <= d["closest"] <= (clip.n_frames - 1) / clip.fps
    p = write_animation(tmp_path / "a.html", clip, ball, result=r, graph=g)
    assert caption_for(r, g) in p.read_text(encoding="utf-8")
    with pytest.raises(ValueError, match=r"\(K, 5\)"):
        animation_html(clip, np.zeros((3, 4)))


def _chromium(args, tmp_path):
    if CHROMIUM is None:
        pytest.skip("headless Chromium not installed (apt-get install chromium)")
    prof = tmp_path / "profile"
    prof.mkdir(exist_ok=True)
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={prof}", *args],
                          capture_output=True, text=True, timeout=120, check=False)


def test_controls_in_headless_chromium(small, tmp_path):
    g, _, r, _, ball, clip = small
    p = write_animation(tmp_path / "a.html", clip, ball, result=r, graph=g)
    out = _chromium(["--dump-dom", "--virtual-time-budget=1000", p.as_uri() + "#selftest"],
                    tmp_path)
    m = re.search(r'<pre id="selftest">(.*?)</pre>', out.stdout, re.S)
    assert m and m.group(1), out.stderr[-2000:]
    s = json.loads(m.group(1))
    assert s["frames"] == clip.n_frames
    assert s["margin"] > 0                      # every joint and sphere of the clip in view
    assert (s["step1"], s["step11"], s["back"], s["button_step"]) == (1, 11, 10, 11)
    assert s["playing"] is False and s["play_key"] is True
    assert s["slower"] == 0.25 and s["faster"] == 2
    assert s["zoom"] > 1.2 and s["zoom_fixed_px"] < 1.5   # zoom about the cursor
    assert s["orbit"] == pytest.approx(0.5) and s["pan"] == [30, -10]
    assert s["reset_zoom"] == 1
    assert s["sides"][1] > 0 and s["sides"][1] == s["sides"][2]
    assert s["caption"] == caption_for(r, g)


def test_screenshot_shows_both_sides_and_the_ball(small, tmp_path):
    mpimg = pytest.importorskip("matplotlib.image")
    g, _, r, _, ball, clip = small
    p = write_animation(tmp_path / "a.html", clip, ball, result=r, graph=g)
    png = tmp_path / "a.png"
    t = float(r.dodge_window[0]) + 0.05
    out = _chromium(["--window-size=740,640", f"--screenshot={png}",
                     "--virtual-time-budget=2000", p.as_uri() + f"#t={t:.3f}"], tmp_path)
    assert png.is_file(), out.stderr[-2000:]
    img = (mpimg.imread(png)[..., :3] * 255).round().astype(int)
    img = img[40:480]                              # the canvas only (not the legend below it)

    def count(rgb, tol=30):
        return int((np.abs(img - np.array(rgb)).max(axis=-1) <= tol).sum())
    assert count((0x2f, 0x6f, 0xd6)) > 60          # left bones (blue)
    assert count((0x1a, 0x9e, 0x55)) > 60          # right bones (green)
    assert count((0xe6, 0x7e, 0x22)) > 20          # the ball
