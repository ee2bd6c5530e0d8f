"""The page of :func:`dodge.viz.html.animation_html`: HTML, CSS and a canvas viewer in one string.

Kept apart from the Python that fills it (``__TITLE__``, ``__CAPTION__``,
``__WIDTH__``, ``__HEIGHT__``, ``__DATA__`` are replaced), so each file
reads on its own.  Nothing is fetched: no CDN, no font, no image.

The viewer (issue 15): orbit (drag), pan (shift-drag or right-drag), zoom
(wheel, about the cursor; + and -), playback speed (buttons, [ and ]),
frame stepping (buttons, ← and →, shift for 10 frames), space to play or
pause, ``r`` to reset the view; bones coloured by side (left blue, right
green, middle dark, red while the dodge plays); a ground grid of 0.5 m
squares (darker every metre) and a scale bar; a timeline with the dodge
window; the initial view frames every joint of every frame and the attack
spheres of the clip's time span (``fit``).  The URL hash sets the start:
``#t=1.25&yaw=0.6&pitch=0.3&zoom=2&speed=0.5``; ``#selftest`` runs the
checks of ``tests/test_viewer.py`` in the browser and writes them, as
JSON, into ``<pre id="selftest">``.
"""

TEMPLATE = r"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
body{font-family:system-ui,sans-serif;margin:0;background:#f4f4f0;color:#222}
.bar{padding:5px 10px;display:flex;gap:8px;align-items:center;font-size:13px}
.bar button{font-size:13px;min-width:2.2em}
canvas{display:block;background:#fff;border-top:1px solid #ccc;border-bottom:1px solid #ccc;
cursor:grab}
#info{color:#333}
#help{color:#777;font-size:12px}
.key{display:inline-block;width:10px;height:10px;margin:0 3px 0 8px;vertical-align:middle}
pre#selftest{display:none}
</style></head><body>
<div class="bar">
<button id="back" title="one frame back (&#8592;)">&#9664;&#9646;</button>
<button id="play" title="play / pause (space)">pause</button>
<button id="fwd" title="one frame on (&#8594;)">&#9646;&#9654;</button>
<input id="slider" type="range" min="0" max="0" value="0" style="flex:1">
<span id="time">0.00 s</span>
<label>speed <select id="speed" title="playback speed ([ and ])">
<option>0.1</option><option>0.25</option><option>0.5</option><option selected>1</option>
<option>2</option></select></label>
<button id="reset" title="reset the view (r)">reset view</button>
</div>
<canvas id="c" width="__WIDTH__" height="__HEIGHT__"></canvas>
<div class="bar"><span id="info">__CAPTION__</span></div>
<div class="bar"><span id="help">drag: orbit &middot; shift-drag or right-drag: pan &middot;
wheel, + / &minus;: zoom &middot; space: play &middot; &#8592; &#8594;: step (shift: 10) &middot;
[ ]: speed &middot; r: reset
<span class="key" style="background:#2f6fd6"></span>left
<span class="key" style="background:#1a9e55"></span>right
<span class="key" style="background:#c0392b"></span>while the dodge plays
<span class="key" style="background:#e67e22"></span>attack</span></div>
<pre id="selftest"></pre>
<script>
const D = __DATA__;
const cv = document.getElementById('c'), g = cv.getContext('2d');
const slider = document.getElementById('slider'), tlab = document.getElementById('time');
const btn = document.getElementById('play'), sel = document.getElementById('speed');
const N = D.frames.length, DUR = (N - 1) / D.fps, C = D.centre, R = D.radius;
const SPEEDS = [0.1, 0.25, 0.5, 1, 2], SIDE = ['#2c3e50', '#2f6fd6', '#1a9e55'];
const TL = 16;                                     // timeline height (px) at the bottom
slider.max = N - 1;
let frame = Math.min(N - 1, D.start_frame), playing = true, acc = 0, last = null, speed = 1;
let V = {yaw: D.view_yaw, pitch: 0.3, zoom: 1, px: 0, py: 0, scale: 100};
// world point -> [screen x, screen y, pixels per metre]; depth grows away from the camera
function proj(p, v){
  v = v || V;
  const x = p[0]-C[0], y = p[1]-C[1], z = p[2]-C[2];
  const c = Math.cos(v.yaw), s = Math.sin(v.yaw);
  const xr = c*x - s*z, zr = s*x + c*z;
  const cp = Math.cos(v.pitch), sp = Math.sin(v.pitch);
  const u = cp*y + sp*zr, d = -sp*y + cp*zr;
  const f = v.scale * v.zoom / (1 + 0.15*d/R);
  return [cv.width/2 + v.px + f*xr, (cv.height-TL)/2 + v.py - f*u, f];
}
function visiblePoints(){                          // what the initial view must hold
  const pts = [];
  for (const P of D.frames) for (const p of P) pts.push(p);
  for (const s of D.attack) if (s[4] >= -0.5/D.fps && s[4] <= DUR + 0.5/D.fps) pts.push(s);
  return pts;
}
const PTS = visiblePoints();
function fit(){                                    // scale and centre so that PTS fill the view
  const v = {yaw: D.view_yaw, pitch: 0.3, zoom: 1, px: 0, py: 0, scale: 1};
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const p of PTS){
    const q = proj(p, v), r = (p.length > 3 ? p[3] : 0) * q[2];
    x0 = Math.min(x0, q[0]-r); x1 = Math.max(x1, q[0]+r);
    y0 = Math.min(y0, q[1]-r); y1 = Math.max(y1, q[1]+r);
  }
  const m = 24, w = cv.width - 2*m, h = cv.height - TL - 2*m;
  const sc = Math.min(w / Math.max(x1-x0, 1e-3), h / Math.max(y1-y0, 1e-3));
  // proj is linear in scale about the canvas centre: centre the box
  const cx0 = cv.width/2, cy0 = (cv.height-TL)/2;
  V = {yaw: v.yaw, pitch: v.pitch, zoom: 1, scale: sc,
       px: -sc*((x0+x1)/2 - cx0), py: -sc*((y0+y1)/2 - cy0)};
}
function line(a, b){ g.beginPath(); g.moveTo(a[0],a[1]); g.lineTo(b[0],b[1]); g.stroke(); }
function inDodge(t){ return D.dodge && D.dodge[0] <= t && t <= D.dodge[1]; }
function drawGrid(){
  const G = D.grid;                                // [x0, x1, z0, z1] whole metres
  for (let k = 0; k <= 2*(G[1]-G[0]); k++){
    const x = G[0] + k/2;
    g.strokeStyle = k % 2 ? '#eee' : '#d4d4d4'; g.lineWidth = k % 2 ? 1 : 1.3;
    line(proj([x,0,G[2]]), proj([x,0,G[3]]));
  }
  for (let k = 0; k <= 2*(G[3]-G[2]); k++){
    const z = G[2] + k/2;
    g.strokeStyle = k % 2 ? '#eee' : '#d4d4d4'; g.lineWidth = k % 2 ? 1 : 1.3;
    line(proj([G[0],0,z]), proj([G[1],0,z]));
  }
}
function drawScale(){                              // a bar of 0.5, 1 or 2 m at the centre depth
  const f = V.scale * V.zoom;
  let m = 1; if (f < 40) m = 2; if (f > 220) m = 0.5;
  const L = f*m, x = 14, y = cv.height - TL - 14;
  g.strokeStyle = '#222'; g.lineWidth = 2;
  line([x, y], [x+L, y]); line([x, y-5], [x, y+5]); line([x+L, y-5], [x+L, y+5]);
  g.fillStyle = '#222'; g.font = '12px system-ui,sans-serif';
  g.fillText(m + ' m  (grid: 0.5 m squares)', x + L + 8, y + 4);
}
function drawTimeline(t){
  const y = cv.height - TL, w = cv.width;
  g.fillStyle = 'rgba(240,240,236,0.95)'; g.fillRect(0, y, w, TL);
  if (D.dodge){
    const a = Math.max(0, D.dodge[0]/DUR), b = Math.min(1, D.dodge[1]/DUR);
    g.fillStyle = 'rgba(192,57,43,0.55)'; g.fillRect(a*w, y+3, Math.max(2,(b-a)*w), TL-6);
  }
  if (D.closest !== null){
    g.fillStyle = '#e67e22'; g.fillRect(D.closest/DUR*w - 1, y, 3, TL);
  }
  g.fillStyle = '#222'; g.fillRect(t/DUR*w - 1, y, 2, TL);
}
function draw(){
  g.clearRect(0, 0, cv.width, cv.height);
  drawGrid();
  const P = D.frames[frame], t = frame / D.fps, dodging = inDodge(t);
  g.fillStyle = 'rgba(230,126,34,0.3)';            // the attack's whole path, faint
  for (const s of D.attack){ const q = proj(s); g.beginPath(); g.arc(q[0], q[1], 1.5, 0, 7);
    g.fill(); }
  g.lineWidth = 3; g.lineCap = 'round';
  for (let j = 1; j < P.length; j++){
    const sd = D.sides[j];
    g.strokeStyle = sd === 0 && dodging ? '#c0392b' : SIDE[sd];
    line(proj(P[D.parents[j]]), proj(P[j]));
  }
  const hp = proj(P[D.head]);
  g.strokeStyle = dodging ? '#c0392b' : SIDE[0];
  g.beginPath(); g.arc(hp[0], hp[1] - 0.1*hp[2], 0.1*hp[2], 0, 7); g.stroke();
  g.fillStyle = 'rgba(230,126,34,0.9)';
  for (const s of D.attack){
    if (Math.abs(s[4]-t) > 0.5/D.fps) continue;
    const q = proj(s); g.beginPath(); g.arc(q[0], q[1], Math.max(2, s[3]*q[2]), 0, 7); g.fill();
  }
  if (dodging){ g.fillStyle = '#c0392b'; g.font = 'bold 14px system-ui,sans-serif';
    g.fillText('dodge', cv.width - 60, 22); }
  drawScale(); drawTimeline(t);
  tlab.textContent = t.toFixed(2) + ' / ' + DUR.toFixed(2) + ' s';
  slider.value = frame;
}
function setPlaying(on){ playing = on; btn.textContent = on ? 'pause' : 'play'; last = null;
  acc = 0; }
function step(k){ setPlaying(false); frame = Math.max(0, Math.min(N-1, frame + k)); draw(); }
function setSpeed(x){ speed = x; sel.value = String(x); }
function faster(k){ const i = SPEEDS.indexOf(speed) + k;
  setSpeed(SPEEDS[Math.max(0, Math.min(SPEEDS.length-1, i))]); }
function zoomAt(k, sx, sy){                        // zoom by k about the screen point (sx, sy)
  const ox = cv.width/2 + V.px, oy = (cv.height-TL)/2 + V.py, z0 = V.zoom;
  V.zoom = Math.max(0.1, Math.min(40, z0*k));
  const kk = V.zoom / z0;
  V.px = sx - (sx - ox)*kk - cv.width/2; V.py = sy - (sy - oy)*kk - (cv.height-TL)/2;
  draw();
}
function tick(ts){
  if (playing){
    if (last !== null){
      acc += (ts - last) / 1000 * D.fps * speed;
      const adv = Math.floor(acc);
      if (adv > 0){ frame = (frame + adv) % N; acc -= adv; }
    }
    last = ts;
  }
  draw(); requestAnimationFrame(tick);
}
btn.onclick = () => setPlaying(!playing);
document.getElementById('back').onclick = () => step(-1);
document.getElementById('fwd').onclick = () => step(1);
document.getElementById('reset').onclick = () => { fit(); draw(); };
sel.onchange = () => setSpeed(+sel.value);
slider.oninput = () => { frame = +slider.value; setPlaying(false); draw(); };
let drag = null;
cv.oncontextmenu = e => e.preventDefault();
cv.addEventListener('mousedown', e => { drag = {x: e.clientX, y: e.clientY, pan: e.shiftKey ||
  e.button !== 0, yaw: V.yaw, pitch: V.pitch, px: V.px, py: V.py}; });
window.addEventListener('mouseup', () => { drag = null; });
window.addEventListener('mousemove', e => {
  if (!drag) return;
  const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
  if (drag.pan){ V.px = drag.px + dx; V.py = drag.py + dy; }
  else { V.yaw = drag.yaw + dx*0.01;
         V.pitch = Math.max(-1.4, Math.min(1.4, drag.pitch + dy*0.01)); }
  draw();
});
cv.addEventListener('wheel', e => { e.preventDefault();
  const r = cv.getBoundingClientRect();
  zoomAt(Math.exp(-e.deltaY*0.0015), e.clientX - r.left, e.clientY - r.top); },
  {passive: false});
window.addEventListener('keydown', e => {
  const k = e.key, n = e.shiftKey ? 10 : 1;
  if (k === ' '){ setPlaying(!playing); }
  else if (k === 'ArrowRight'){ step(n); } else if (k === 'ArrowLeft'){ step(-n); }
  else if (k === ']'){ faster(1); } else if (k === '['){ faster(-1); }
  else if (k === '+' || k === '='){ zoomAt(1.25, cv.width/2, (cv.height-TL)/2); }
  else if (k === '-'){ zoomAt(0.8, cv.width/2, (cv.height-TL)/2); }
  else if (k === 'r'){ fit(); } else return;
  e.preventDefault(); draw();
});
function hashArg(name){ const m = new RegExp('[#&]' + name + '=(-?[0-9.]+)').exec(location.hash);
  return m ? +m[1] : null; }
fit();
const h = {t: hashArg('t'), yaw: hashArg('yaw'), pitch: hashArg('pitch'), zoom: hashArg('zoom'),
           speed: hashArg('speed')};
if (h.t !== null){ frame = Math.max(0, Math.min(N-1, Math.round(h.t*D.fps))); setPlaying(false); }
if (h.yaw !== null || h.pitch !== null){
  if (h.yaw !== null) D.view_yaw = h.yaw;
  fit(); if (h.pitch !== null) V.pitch = h.pitch;
}
if (h.zoom !== null) zoomAt(h.zoom, cv.width/2, (cv.height-TL)/2);
if (h.speed !== null) setSpeed(h.speed);
function selftest(){                               // run by "#selftest": see the module doc
  const out = {frames: N, fps: D.fps};
  fit(); setPlaying(false);
  let worst = Infinity;                            // smallest margin to the canvas edge (px)
  for (const p of PTS){ const q = proj(p);
    worst = Math.min(worst, q[0], cv.width - q[0], q[1], cv.height - TL - q[1]); }
  out.margin = worst;
  const key = (k, sh) => window.dispatchEvent(new KeyboardEvent('keydown', {key: k,
    shiftKey: !!sh}));
  frame = 0; key('ArrowRight'); out.step1 = frame; key('ArrowRight', true); out.step11 = frame;
  key('ArrowLeft'); out.back = frame; document.getElementById('fwd').click();
  out.button_step = frame; out.playing = playing;
  key(' '); out.play_key = playing; key(' ');
  setSpeed(1); key('['); key('['); out.slower = speed; key(']'); key(']'); key(']');
  out.faster = speed;
  const r = cv.getBoundingClientRect(), z0 = V.zoom;
  // zoom about a point keeps that point still
  const P = D.frames[frame][D.head], a = proj(P);
  cv.dispatchEvent(new WheelEvent('wheel', {deltaY: -200, clientX: r.left + a[0],
    clientY: r.top + a[1], bubbles: true, cancelable: true}));
  const b = proj(P);
  out.zoom = V.zoom / z0; out.zoom_fixed_px = Math.hypot(a[0]-b[0], a[1]-b[1]);
  const mouse = (type, x, y, opt) => (type === 'mousedown' ? cv : window).dispatchEvent(
    new MouseEvent(type, Object.assign({clientX: x, clientY: y, bubbles: true}, opt || {})));
  const y0 = V.yaw; mouse('mousedown', 100, 100, {button: 0}); mouse('mousemove', 150, 100);
  mouse('mouseup', 150, 100); out.orbit = V.yaw - y0;
  const px0 = V.px, py0 = V.py;
  mouse('mousedown', 100, 100, {button: 0, shiftKey: true}); mouse('mousemove', 130, 90);
  mouse('mouseup', 130, 90); out.pan = [V.px - px0, V.py - py0];
  key('r'); out.reset_zoom = V.zoom;
  out.sides = [0, 1, 2].map(s => D.sides.filter(x => x === s).length);
  out.caption = document.getElementById('info').textContent;
  document.getElementById('selftest').textContent = JSON.stringify(out);
}
if (/selftest/.test(location.hash)) selftest();
draw(); requestAnimationFrame(tick);
</script></body></html>
"""
