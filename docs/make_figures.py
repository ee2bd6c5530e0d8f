"""Regenerate the pictures under docs/ (run from the repository root).

    python docs/make_figures.py [--mocap ../shared/mocap] [--chromium /usr/bin/chromium]

* ``docs/animation.png``: the self-contained HTML animation of a real dodge
  (CMU boxing box-1 + box-2 mirrored, one seeded 6 cm ball at 4–7 m/s),
  rendered offline in headless Chromium (Debian's ``chromium`` package) at
  the moment of closest approach (the page's ``#t=`` anchor).  The HTML is
  kept beside it as ``docs/animation.html``.
* ``docs/coverage.png`` (+ ``.json``): ``dodge coverage`` on the same graph
  with the default sweep (the paper's 6 m, 4–7 m/s, 6 cm balls; 16 idle poses).

Nothing here runs in the tests; the tests check the functions these call.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

DOCS = Path(__file__).resolve().parent


def _boxing_graph(mocap: Path):
    """The real boxing graph of ``dodge bench batch`` (cached by :func:`dodge.demo.graph_for`)."""
    from dodge.demo import graph_for
    from dodge.motionset import load_motion_set
    box = mocap / "cmu-boxing"
    files = [box / "box-1.bvh", box / "box-2.bvh"]
    key = dict(files=[str(f.resolve()) for f in files], ann="annotations.json", scale=0.01,
               mirror=True, bench="batch")
    return graph_for(lambda: load_motion_set(files, annotations=box / "annotations.json",
                                             scale=0.01, mirror=True, retarget_to="box-1"),
                     key, progress=False), files


def animation(mocap: Path, chromium: str) -> None:
    from dodge.check import capsule_clearance
    from dodge.demo import random_queries
    from dodge.search.engine import Engine
    from dodge.viz.html import caption_for, write_animation

    graph, _ = _boxing_graph(mocap)
    engine = Engine(graph, backend="numba")
    states, balls = random_queries(graph, 200, seed=11, distance=(5, 8), speed=(4, 7),
                                   radius=0.06)
    for st, ball in zip(states, balls):
        r = engine.dodge(st, ball)
        if not (r.found and r.kind == "dodge"):
            continue
        clip = engine.synthesize(st, r)
        gap, t_close = capsule_clearance(clip, ball)
        if gap < 0.02:
            continue
        break
    else:
        raise SystemExit("no dodge found among 200 balls")
    win = r.dodge_window
    caption = (caption_for(r, graph, clearance=gap).removesuffix(".")
               + f" (exact capsule check); a {ball.spheres[0, 3] * 100:.0f} cm ball.")
    html = write_animation(DOCS / "animation.html", clip, ball, result=r, graph=graph,
                           title="dodge: a real dodge", caption=caption)
    # seen across the ball's flight (its direction along the screen), just before it passes,
    # while the dodge still plays (red)
    d = ball.spheres[-1, :3] - ball.spheres[0, :3]
    yaw = float(np.arctan2(-d[2], d[0]))
    t_show = max(float(win[0]), min(t_close, float(win[1])) - 0.05)
    with tempfile.TemporaryDirectory() as prof:
        cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
               "--no-first-run", "--disable-background-networking", "--disable-component-update",
               "--disable-sync", f"--user-data-dir={prof}", "--hide-scrollbars",
               "--window-size=720,640", f"--screenshot={DOCS / 'animation.png'}",
               "--virtual-time-budget=2000", f"{html.as_uri()}#t={t_show:.3f}&yaw={yaw:.3f}"]
        subprocess.run(cmd, check=True, timeout=120, capture_output=True)
    print(f"wrote {DOCS / 'animation.png'} ({caption})")


def coverage(mocap: Path) -> None:
    from dodge.cli import main
    graph, _ = _boxing_graph(mocap)
    with tempfile.TemporaryDirectory() as tmp:
        gpath = Path(tmp) / "boxing.dodge"
        graph.save(gpath)
        rc = main(["coverage", "--graph", str(gpath), "--out", str(Path(tmp) / "coverage"),
                   "--no-progress", "--title",
                   "CMU boxing graph (box-1+2, mirrored): 6 cm balls from 6 m at 4-7 m/s, "
                   "16 idle poses"])
        if rc:
            raise SystemExit(rc)
        for ext in (".png", ".json"):
            shutil.copy(Path(tmp) / f"coverage{ext}", DOCS / f"coverage{ext}")
    print(f"wrote {DOCS / 'coverage.png'}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", default=str(DOCS.parent.parent / "shared" / "mocap"))
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    ap.add_argument("--only", choices=("animation", "coverage"), default=None)
    a = ap.parse_args()
    if a.only in (None, "animation"):
        animation(Path(a.mocap), a.chromium)
    if a.only in (None, "coverage"):
        coverage(Path(a.mocap))
    return 0


if __name__ == "__main__":
    sys.exit(main())
