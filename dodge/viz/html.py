"""A self-contained HTML animation of a motion and an attack (no CDN, works offline).

One HTML file with the frames as inline JSON and a ~100-line canvas viewer:
skeleton as lines, the attack spheres that exist at the current time as
circles, a ground grid, play/pause, a time slider and drag-to-orbit.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .._atomic import atomic_open

_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>%(title)s</title>
<style>
body{font-family:system-ui,sans-serif;margin:0;background:#f4f4f0;color:#222}
#bar{padding:6px 10px;display:flex;gap:10px;align-items:center}
canvas{display:block;background:#fff;border-top:1px solid #ccc;border-bottom:1px solid #ccc}
#info{font-size:13px;color:#555}
</style></head><body>
<div id="bar"><button id="play">pause</button>
<input id="slider" type="range" min="0" max="0" value="0" style="flex:1">
<span id="time">0.00 s</span></div>
<canvas id="c" width="%(width)d" height="%(height)d"></canvas>
<div id="bar"><span id="info">%(caption)s</span></div>
<script>
const D = %(data)s;
const cv = document.getElementById('c'), g = cv.getContext('2d');
const slider = document.getElementById('slider'), tlab = document.getElementById('time');
const btn = document.getElementById('play');
slider.max = D.frames.length - 1;
let frame = 0, playing = true, yaw = D.view_yaw, pitch = 0.35, last = null;
const cx = D.centre;
function proj(p){
  const x = p[0]-cx[0], y = p[1], z = p[2]-cx[2];
  const c = Math.cos(yaw), s = Math.sin(yaw);
  const xr = c*x - s*z, zr = s*x + c*z;
  const cp = Math.cos(pitch), sp = Math.sin(pitch);
  const yr = cp*(y-1.0) - sp*zr, d = sp*(y-1.0) + cp*zr;
  const f = D.scale / (1 + d*0.08);
  return [cv.width/2 + f*xr, cv.height*0.58 - f*yr, f];
}
function draw(){
  g.clearRect(0,0,cv.width,cv.height);
  g.strokeStyle = '#ddd'; g.lineWidth = 1;
  for (let k=-4;k<=4;k++){
    let a=proj([cx[0]+k*0.5,0,cx[2]-2]), b=proj([cx[0]+k*0.5,0,cx[2]+2]);
    g.beginPath(); g.moveTo(a[0],a[1]); g.lineTo(b[0],b[1]); g.stroke();
    a=proj([cx[0]-2,0,cx[2]+k*0.5]); b=proj([cx[0]+2,0,cx[2]+k*0.5]);
    g.beginPath(); g.moveTo(a[0],a[1]); g.lineTo(b[0],b[1]); g.stroke();
  }
  const P = D.frames[frame], t = frame / D.fps;
  g.strokeStyle = D.dodge && D.dodge[0] <= t && t <= D.dodge[1] ? '#c0392b' : '#2c3e50';
  g.lineWidth = 3;
  for (let j=1;j<P.length;j++){
    const a = proj(P[D.parents[j]]), b = proj(P[j]);
    g.beginPath(); g.moveTo(a[0],a[1]); g.lineTo(b[0],b[1]); g.stroke();
  }
  const hp = proj(P[D.head]);
  g.beginPath(); g.arc(hp[0], hp[1]-0.1*hp[2], 0.1*hp[2], 0, 7); g.stroke();
  g.fillStyle = 'rgba(230,126,34,0.25)';            // the attack's whole path, faint
  for (const s of D.attack){
    const q = proj(s); g.beginPath(); g.arc(q[0], q[1], 1.5, 0, 7); g.fill();
  }
  for (const s of D.attack){
    if (Math.abs(s[4]-t) > 0.5/D.fps) continue;
    const q = proj(s); g.fillStyle = 'rgba(230,126,34,0.85)';
    g.beginPath(); g.arc(q[0], q[1], Math.max(2, s[3]*q[2]), 0, 7); g.fill();
  }
  tlab.textContent = t.toFixed(2) + ' s';
  slider.value = frame;
}
function tick(ts){
  if (playing){
    if (last === null) last = ts;
    const adv = Math.floor((ts-last)*D.fps/1000);
    if (adv > 0){ frame = (frame + adv) %% D.frames.length; last = ts; }
  }
  draw(); requestAnimationFrame(tick);
}
btn.onclick = () => {
  playing = !playing; btn.textContent = playing ? 'pause' : 'play'; last = null;
};
slider.oninput = () => { frame = +slider.value; playing = false; btn.textContent = 'play'; };
let drag = null;
cv.onmousedown = e => drag = [e.clientX, e.clientY, yaw, pitch];
window.onmouseup = () => drag = null;
window.onmousemove = e => { if (!drag) return; yaw = drag[2] + (e.clientX-drag[0])*0.01;
  pitch = Math.max(-1.2, Math.min(1.2, drag[3] + (e.clientY-drag[1])*0.01)); };
frame = D.start_frame;
// "#t=1.25" opens at 1.25 s, paused (links to a moment; screenshots); "&yaw=0.6" sets the view
const m = /t=([0-9.]+)/.exec(location.hash), my = /yaw=(-?[0-9.]+)/.exec(location.hash);
if (m){ frame = Math.min(D.frames.length-1, Math.round(+m[1]*D.fps)); playing = false;
        btn.textContent = 'play'; }
if (my) yaw = +my[1];
draw(); requestAnimationFrame(tick);
</script></body></html>
"""


def animation_html(clip, attack=None, dodge_window=None, title="dodge", caption="",
                   width=720, height=480, start_frame=0) -> str:
    """The HTML text of an animation of ``clip`` (world frame) with ``attack`` spheres.

    ``attack`` is an :class:`~dodge.Attack` or ``(K, 5)`` array whose times
    are seconds from the clip's first frame; ``dodge_window`` ``(t0, t1)``
    seconds colours the skeleton red while the dodge plays.  The attack's
    whole path is drawn faintly, the spheres of the current frame solid.
    Opened as ``file.html#t=1.25&yaw=0.6`` the page starts paused at 1.25 s,
    seen from yaw 0.6 rad.
    """
    pos = clip.positions()
    att = np.zeros((0, 5)) if attack is None else np.asarray(getattr(attack, "spheres", attack))
    head = next((j for j, n in enumerate(clip.skeleton.names) if "head" in n.lower()),
                clip.skeleton.n_joints - 1)
    centre = pos[:, 0].mean(axis=0)
    data = dict(fps=clip.fps, parents=clip.skeleton.parents.tolist(), head=int(head),
                frames=np.round(pos, 4).tolist(), attack=np.round(att, 4).tolist(),
                centre=[float(centre[0]), 0.0, float(centre[2])], scale=height / 2.6,
                view_yaw=0.6, start_frame=int(start_frame),
                dodge=None if dodge_window is None else [float(v) for v in dodge_window])
    return _TEMPLATE % dict(title=title, width=width, height=height, caption=caption,
                            data=json.dumps(data, separators=(",", ":")))


def write_animation(path, clip, attack=None, **kw) -> Path:
    """Write :func:`animation_html` to ``path`` atomically; returns the path."""
    return _write_text(path, animation_html(clip, attack, **kw))


class NotebookAnimation:
    """An animation that Jupyter shows inline (an ``<iframe srcdoc>``), offline like the file.

    ``html`` is the full document of :func:`animation_html`; ``save(path)``
    writes it.  No IPython import is needed: Jupyter calls ``_repr_html_``.
    """

    def __init__(self, html: str, width: int, height: int):
        self.html = html
        self.width = int(width)
        self.height = int(height)

    def _repr_html_(self) -> str:
        import html as _html
        return (f'<iframe srcdoc="{_html.escape(self.html, quote=True)}" '
                f'width="{self.width + 20}" height="{self.height + 90}" '
                'style="border:1px solid #ccc" sandbox="allow-scripts"></iframe>')

    def save(self, path) -> Path:
        """Write the document to ``path`` atomically; returns the path."""
        return _write_text(path, self.html)

    def __repr__(self) -> str:
        return f"<NotebookAnimation {len(self.html)} bytes of self-contained HTML>"


def notebook_animation(clip, attack=None, width=720, height=480, **kw) -> NotebookAnimation:
    """:func:`animation_html` wrapped for display in a notebook (offline: no CDN, no widget)."""
    return NotebookAnimation(animation_html(clip, attack, width=width, height=height, **kw),
                             width, height)


def _write_text(path, text: str) -> Path:
    path = Path(path)
    with atomic_open(path) as f:
        f.write(text)
    return path
