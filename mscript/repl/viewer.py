"""The pages the REPL's viewer shows for a trajectory.

Two renderers: the 3-D viewer (:func:`mscript.view.render_html`: the robot's
meshes, a few seconds and megabytes per page) and a light summary page of
our own (the positions of the joints that move as an inline SVG plot, and
the script lines that produced each part: milliseconds). With ``auto`` the
REPL publishes the summary at once and the 3-D page when it is ready (in a
background thread), so the viewer answers a ``play`` well under 300 ms and
then shows the robot. Switching is the one line ``RENDERER`` below (or the
``MSCRIPT_VIEWER`` environment variable).
"""

from __future__ import annotations

import html as _html
import os

import numpy as np

__all__ = ["render", "render_3d", "has_3d", "summary_page", "RENDERER"]

#: "auto": the summary page at once, then the 3-D page when ``mscript.view``
#: exists; "3d": only the 3-D page (synchronously); "summary": only the summary.
RENDERER = os.environ.get("MSCRIPT_VIEWER", "auto")


def has_3d() -> bool:
    """Whether the 3-D viewer is installed (``mscript.view`` and meshcat)."""
    import importlib.util

    try:
        return (importlib.util.find_spec("mscript.view") is not None
                and importlib.util.find_spec("meshcat") is not None)
    except (ImportError, ValueError):
        return False


def render_3d(trajectory, robot, title: str = "") -> str:
    """The 3-D page (slow: meshes)."""
    from mscript.view import render_html

    return render_html(trajectory, robot, title=title or None)

_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
            "#bcbd22", "#17becf")


def render(trajectory, robot, title: str = "", source: str = "", later: bool = False) -> str:
    """The page to publish at once for ``trajectory`` on ``robot``;
    ``later`` says a 3-D page will follow."""
    if RENDERER == "3d":
        return render_3d(trajectory, robot, title)
    return summary_page(trajectory, robot, title, source, later)


def _plot(traj, width=900, height=360) -> str:
    q = np.asarray(traj.q)
    t = np.asarray(traj.times)
    if q.size == 0:
        return ""
    moving = [j for j in range(q.shape[1]) if np.ptp(q[:, j]) > 1e-3]
    lo, hi = (float(q[:, moving].min()), float(q[:, moving].max())) if moving else (-1.0, 1.0)
    if hi - lo < 1e-9:
        lo, hi = lo - 1, hi + 1
    pad, right = 50, 230
    w, h = width - pad - right, height - 2 * pad
    dur = max(float(t[-1]), 1e-9)
    step = max(1, len(t) // 600)

    def xy(i, j):
        return f"{pad + w * t[i] / dur:.1f},{pad + h * (1 - (q[i, j] - lo) / (hi - lo)):.1f}"

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
             f'font-family="sans-serif" font-size="12">',
             f'<rect x="{pad}" y="{pad}" width="{w}" height="{h}" fill="none" stroke="#999"/>',
             f'<text x="{pad}" y="{pad - 8}">{hi:.2f} rad</text>',
             f'<text x="{pad}" y="{pad + h + 16}">{lo:.2f} rad, 0 s</text>',
             f'<text x="{pad + w - 40}" y="{pad + h + 16}">{dur:.2f} s</text>']
    for n, j in enumerate(moving):
        colour = _COLOURS[n % len(_COLOURS)]
        pts = " ".join(xy(i, j) for i in range(0, len(t), step))
        pts += " " + xy(len(t) - 1, j)
        parts.append(f'<polyline fill="none" stroke="{colour}" stroke-width="1.5" points="{pts}"/>')
        parts.append(f'<text x="{pad + w + 10}" y="{pad + 14 * n + 10}" fill="{colour}">'
                     f'{_html.escape(traj.joint_names[j])}</text>')
    parts.append("</svg>")
    return "".join(parts)


def summary_page(trajectory, robot, title: str = "", source: str = "", later: bool = False) -> str:
    """A self-contained page: joint positions over time and the source map."""
    esc = _html.escape
    rows = "".join(
        f"<tr><td>{iv.start:.2f}</td><td>{iv.end:.2f}</td><td>{esc(iv.label)}</td>"
        f"<td>{esc(str(iv.span)) if iv.span else ''}</td></tr>" for iv in trajectory.source_map)
    report = trajectory.meta.get("report") or {}
    ok = report.get("ok")
    verdict = "safe: validation passed" if ok else ("NOT SAFE" if ok is False else "")
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>{esc(title or 'mscript')}</title>
<style>body{{font-family:sans-serif;margin:1.5em}} td,th{{padding:2px 10px;text-align:left}}
pre{{background:#f4f4f4;padding:8px}}</style></head><body>
<h1>{esc(title)}</h1>
<p id="summary">{esc(trajectory.robot)}: {trajectory.duration:.2f} s, {trajectory.n_samples} samples at
{trajectory.rate:g} Hz, {len(trajectory.joint_names)} joints. {esc(verdict)}</p>
{'<p id="later"><em>The 3-D view of the robot replaces this page in a few seconds.</em></p>' if later else ''}
<pre>{esc(source)}</pre>
{_plot(trajectory)}
<h2>What plays when</h2>
<table><tr><th>from (s)</th><th>to (s)</th><th>what</th><th>where</th></tr>{rows}</table>
</body></html>"""
