"""The self-contained HTML page: Meshcat's viewer, the scene, and an overlay.

The page inlines Meshcat's own viewer bundle (``meshcat/viewer/dist/main.min.js``,
the file ``Visualizer.static_html()`` inlines), then applies the packed
scene commands in order, synchronously (base64 in a JSON block; no
``fetch``), so nothing is requested when the file is opened.

The overlay (plain JavaScript, below) drives and reads Meshcat's animation
object ``viewer.animator``: its play/pause button calls ``play()`` /
``pause()``, its scrubber calls ``seek(t)``, its speed menu sets
``mixer.timeScale``; every animation frame it reads the current time (the
largest ``time`` of the animator's actions, which is what Meshcat's own
panel shows) and shows the script line that produced the motion at that
time, from the trajectory's source map. Meshcat's control panel (top
right) stays available too.

The URL fragment sets the start: ``#t=3.5`` opens paused at 3.5 s (for
screenshots and links to a moment), ``#t=3.5&play`` plays from there,
``#empty`` hides the robot and skeleton (the background alone, for tests),
``#noui`` hides the overlay.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

__all__ = ["page_html", "meshcat_bundle"]


#: (path, mtime, size) -> the inline-safe bundle text (read once per process).
_BUNDLE: dict[tuple, str] = {}


def meshcat_bundle() -> str:
    """Meshcat's viewer JavaScript (the bundle its static HTML inlines)."""
    import meshcat

    path = Path(meshcat.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size)
    text = _BUNDLE.get(key)
    if text is None:
        # Inline-safe: a literal '</script' would end the script element.
        text = _BUNDLE[key] = path.read_text(encoding="utf-8").replace("</script", "<\\/script")
    return text


def _json_script(value) -> str:
    text = json.dumps(value, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


#: The page may load nothing from anywhere: everything it needs is inline
#: (the browser enforces this, so an opened file makes no request).
CSP = ("default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; style-src 'unsafe-inline'; "
       "img-src data: blob:; media-src data: blob:; connect-src data: blob:; font-src data:; "
       "worker-src blob:")

_CSS = """
html, body { margin: 0; height: 100%; overflow: hidden; background: #202428; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#ms-title { position: fixed; left: 12px; top: 10px; color: #fff; font: 600 15px/1.3 system-ui, sans-serif;
  text-shadow: 0 1px 2px #000; pointer-events: none; }
#ms-title small { font-weight: 400; opacity: .85; }
#ms-bar { position: fixed; left: 0; right: 0; bottom: 0; padding: 8px 12px 10px;
  background: rgba(20, 24, 28, .82); color: #eee; font: 14px/1.35 system-ui, sans-serif; }
#ms-line { font: 600 15px/1.35 ui-monospace, "DejaVu Sans Mono", monospace; color: #ffd866;
  white-space: nowrap; overflow: hidden; text-overflow: ellipsis; }
#ms-line .lbl { color: #e8e8e8; font-weight: 400; }
#ms-src { font: 14px/1.35 ui-monospace, "DejaVu Sans Mono", monospace; color: #9fd8ff; white-space: pre;
  overflow: hidden; text-overflow: ellipsis; min-height: 1.35em; }
#ms-controls { display: flex; align-items: center; gap: 10px; margin-top: 6px; }
#ms-controls button { font: 600 14px system-ui, sans-serif; min-width: 64px; padding: 3px 10px; }
#ms-scrub { flex: 1; }
#ms-time { font: 13px ui-monospace, "DejaVu Sans Mono", monospace; min-width: 120px; text-align: right; }
#ms-warn { color: #ff8a80; font-weight: 600; }
"""

_OVERLAY_JS = r"""
(function () {
  var info = JSON.parse(document.getElementById("ms-info").textContent);
  var anim = viewer.animator;
  var params = {};
  location.hash.replace(/^#/, "").split("&").forEach(function (kv) {
    if (!kv) return;
    var i = kv.indexOf("=");
    params[decodeURIComponent(i < 0 ? kv : kv.slice(0, i))] = i < 0 ? "" : decodeURIComponent(kv.slice(i + 1));
  });
  function $(id) { return document.getElementById(id); }
  var playBtn = $("ms-play"), scrub = $("ms-scrub"), speed = $("ms-speed");
  scrub.max = info.duration;
  scrub.step = 1 / info.fps;

  // The camera: in front of the robot, a little above. Meshcat's camera
  // lives under a node turned Z-up -> Y-up: (x, y, z) is shown as (x, z, -y).
  function rot(p) { return [p[0], p[2], -p[1]]; }
  var c = rot(info.camera), tg = rot(info.target);
  viewer.camera.position.set(c[0], c[1], c[2]);
  viewer.controls.target.set(tg[0], tg[1], tg[2]);
  viewer.controls.update();
  if (viewer.gui && viewer.gui.close) viewer.gui.close();

  function now() {
    var t = 0;
    for (var i = 0; i < anim.actions.length; i++) t = Math.max(t, anim.actions[i].time);
    return t;
  }
  function intervalAt(t) {
    var iv = info.intervals;
    for (var i = 0; i < iv.length; i++) if (iv[i].start <= t && t < iv[i].end) return iv[i];
    return iv.length && t >= iv[iv.length - 1].end ? iv[iv.length - 1] : null;
  }
  function seek(t) {
    t = Math.max(0, Math.min(info.duration, t));
    anim.seek(t);
    anim.display_progress(t);
    show(t);
  }
  function play() {
    if (now() >= info.duration - 1e-3) seek(0);
    anim.play();
  }
  function pause() { anim.pause(); }
  var shown = null;
  function show(t) {
    if (document.activeElement !== scrub) scrub.value = t;
    $("ms-time").textContent = t.toFixed(2) + " / " + info.duration.toFixed(2) + " s";
    playBtn.textContent = anim.playing ? "Pause" : "Play";
    var iv = intervalAt(t);
    if (iv === shown) return;
    shown = iv;
    var line = $("ms-line"), src = $("ms-src");
    line.textContent = ""; src.textContent = "";
    if (!iv) return;
    var where = document.createElement("span");
    where.textContent = iv.file ? iv.file + ":" + iv.line + "  " : "";
    var lbl = document.createElement("span");
    lbl.className = "lbl";
    lbl.textContent = iv.label;
    line.appendChild(where); line.appendChild(lbl);
    src.textContent = iv.text ? String(iv.line).padStart(4) + " | " + iv.text : "";
    window.msCurrent = iv;
  }
  playBtn.addEventListener("click", function () { anim.playing ? pause() : play(); show(now()); });
  scrub.addEventListener("input", function () { pause(); seek(parseFloat(scrub.value)); });
  speed.addEventListener("change", function () { anim.mixer.timeScale = parseFloat(speed.value); });
  document.addEventListener("keydown", function (e) {
    if (e.key === " " && e.target === document.body) { e.preventDefault(); playBtn.click(); }
  });

  if ("empty" in params) {
    ["robot", "skeleton"].forEach(function (n) {
      var node = viewer.scene_tree.find(["meshcat", n]);
      if (node && node.object) node.object.visible = false;
    });
  }
  if ("noui" in params) { $("ms-bar").style.display = "none"; $("ms-title").style.display = "none"; }
  if (anim.actions.length) {
    anim.play();                    // schedule the actions ...
    if ("t" in params && !("play" in params)) { anim.pause(); seek(parseFloat(params.t) || 0); }
    else if ("t" in params) { seek(parseFloat(params.t) || 0); }
  }
  viewer.set_dirty();
  function tick() { show(now()); requestAnimationFrame(tick); }
  show(now());
  requestAnimationFrame(tick);
  window.msViewerReady = true;
  if ("audit" in params) {
    // For tests: what the page loaded and whether it drew (read with --dump-dom).
    var violations = [];
    document.addEventListener("securitypolicyviolation", function (e) { violations.push(e.blockedURI); });
    var pre = document.createElement("pre");
    pre.id = "ms-audit"; pre.style.display = "none";
    document.body.appendChild(pre);
    setInterval(function () {
      pre.textContent = JSON.stringify({
        ready: true, time: now(), line: shown ? (shown.file || "") + ":" + (shown.line || "") : null,
        resources: performance.getEntriesByType("resource").map(function (e) { return e.name; }),
        violations: violations, webgl: !!(viewer.renderer && viewer.renderer.getContext()),
        actions: anim.actions.length
      });
    }, 100);
  }
})();
"""

_APPLY_JS = r"""
(function () {
  var blobs = JSON.parse(document.getElementById("ms-scene").textContent);
  for (var i = 0; i < blobs.length; i++) {
    var s = atob(blobs[i]), b = new Uint8Array(s.length);
    for (var k = 0; k < s.length; k++) b[k] = s.charCodeAt(k);
    viewer.handle_command_bytearray(b);
  }
})();
"""


def page_html(scene, info: dict, title: str) -> str:
    """The whole page for a :class:`~mscript.view.scene.Scene` and the overlay's ``info``."""
    encoded = getattr(scene, "encoded", None) or {}
    blobs = [encoded.get(i) or base64.b64encode(c).decode("ascii") for i, c in enumerate(scene.commands)]
    info = dict(info)
    info.update(duration=scene.duration, fps=scene.fps, camera=[float(x) for x in scene.camera],
                target=[float(x) for x in scene.target])
    warn = info.get("warning") or ""
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>{html.escape(title)}</title>\n"
        "<meta name=\"generator\" content=\"mscript view (Meshcat viewer)\">\n"
        f"<meta http-equiv=\"Content-Security-Policy\" content=\"{CSP}\">\n"
        f"<style>{_CSS}</style>\n</head>\n<body>\n"
        "<div id=\"meshcat-pane\"></div>\n"
        f"<div id=\"ms-title\">{html.escape(title)}"
        + (f" <span id=\"ms-warn\">{html.escape(warn)}</span>" if warn else "")
        + "</div>\n"
        "<div id=\"ms-bar\"><div id=\"ms-line\"></div><div id=\"ms-src\"></div>\n"
        "<div id=\"ms-controls\"><button id=\"ms-play\" type=\"button\">Play</button>"
        "<input id=\"ms-scrub\" type=\"range\" min=\"0\" value=\"0\" aria-label=\"time\">"
        "<span id=\"ms-time\"></span>"
        "<label>speed <select id=\"ms-speed\" aria-label=\"speed\">"
        "<option value=\"0.25\">0.25x</option><option value=\"0.5\">0.5x</option>"
        "<option value=\"1\" selected>1x</option><option value=\"2\">2x</option></select></label>"
        "</div></div>\n"
        f"<script type=\"application/json\" id=\"ms-info\">{_json_script(info)}</script>\n"
        f"<script type=\"application/json\" id=\"ms-scene\">{_json_script(blobs)}</script>\n"
        f"<script>\n{meshcat_bundle()}\n</script>\n"
        "<script>\nvar viewer = new MeshCat.Viewer(document.getElementById(\"meshcat-pane\"));\n"
        f"{_APPLY_JS}\n{_OVERLAY_JS}\n</script>\n"
        "</body>\n</html>\n"
    )
