"""The pictures: joint angles with key frames (paper figures 5-7) and wrist paths (figures 14, 16-18).

matplotlib is imported here only, lazily, with the Agg backend. Every
function returns the image as bytes; :func:`save` writes it atomically.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from mscript.errors import MscriptError
from mscript.plot.data import FRAME, MotionData, WristPath

__all__ = ["FORMATS", "check_output", "joint_figure", "wrist_figure", "save", "require_matplotlib"]

#: Image formats by extension.
FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}

_LIMB_TITLES = {"left_arm": "left arm", "right_arm": "right arm", "head": "head", "torso": "torso"}
_VARIANT_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                    "tab:olive", "tab:cyan", "tab:gray")


def require_matplotlib():
    """``matplotlib.pyplot`` on the Agg backend, or a clear :class:`MscriptError`."""
    try:
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError:
        raise MscriptError("plotting needs matplotlib, an optional extra",
                           hint="install it with: pip install 'mscript[plot]'  (or: pip install matplotlib)") from None
    return plt


def check_output(path) -> str:
    """The image format of ``path`` from its extension; :class:`MscriptError` otherwise."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise MscriptError(f"'{path}': unknown image format '{suffix or '(none)'}'",
                           hint="end the file name with .png, .svg or .pdf")
    return FORMATS[suffix]


def _short(joint: str) -> str:
    for cut in ("_joint",):
        if joint.endswith(cut):
            joint = joint[: -len(cut)]
    for pre in ("left_", "right_", "l_", "r_"):
        if joint.startswith(pre):
            return joint[len(pre):]
    return joint


def _label(label: str) -> str:
    """The short name of a piece: the innermost step as written (``wave_left repeat 2``, ``hold 1s``)."""
    parts = [p for p in label.split(" > ") if p]
    while len(parts) > 1 and parts[-2].startswith(parts[-1] + " "):
        parts.pop()
    return parts[-1] if parts else label


def _broken(times: np.ndarray, values: np.ndarray, segments) -> tuple[np.ndarray, np.ndarray]:
    """Times and values with a NaN between pieces, so a line is not drawn across a boundary."""
    if len(segments) <= 1:
        return times, values
    ts, vs = [], []
    for s in segments:
        ts.append(times[s.start:s.end])
        vs.append(values[s.start:s.end])
        ts.append(np.array([np.nan]))
        vs.append(np.full((1,) + values.shape[1:], np.nan))
    return np.concatenate(ts[:-1]), np.concatenate(vs[:-1])


def _render(fig, fmt: str, dpi: int) -> bytes:
    plt = require_matplotlib()
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=fmt, dpi=dpi, bbox_inches="tight",
                    metadata={"Software": "mscript"} if fmt == "png" else None)
    finally:
        plt.close(fig)
    return buf.getvalue()


def _boundaries(ax, segments, label: bool, width_in: float) -> None:
    """Dotted lines between pieces, holds shaded, and (``label``) each piece's name above the panel."""
    if len(segments) <= 1:
        return
    for g in segments[1:]:
        ax.axvline(g.t0, color="0.45", lw=0.8, ls=":", zorder=0)
    for g in segments:
        if g.hold:
            ax.axvspan(g.t0, g.t1, color="0.92", zorder=-1, lw=0)
    if not label:
        return
    total = max(segments[-1].t1 - segments[0].t0, 1e-9)
    room = [max((g.t1 - g.t0) / total * width_in * 72 / 4.2, 1.0) for g in segments]   # characters at 7 pt
    names = [_label(g.label) for g in segments]
    stagger = any(len(n) > r for n, r in zip(names, room))
    for i, (g, name) in enumerate(zip(segments, names)):
        budget = int(room[i] * (2 if stagger else 1))
        if len(name) > budget:
            name = name[: max(budget - 1, 1)] + "…"
        row = (i % 2) if stagger else 0
        ax.annotate(name, xy=((g.t0 + g.t1) / 2, 1.0), xycoords=("data", "axes fraction"),
                    xytext=(0, 3 + 10 * row), textcoords="offset points", ha="center", va="bottom", fontsize=7,
                    color="0.3", annotation_clip=False)


def joint_figure(data: MotionData, fmt: str = "png", *, title: str | None = None, dpi: int = 110) -> bytes:
    """Joint angles (degrees) against time, one panel per driven limb, key frames as triangles.

    The dense motion is a solid line per joint, the playback from the key
    frames a thin dashed line of the same colour, each key frame a triangle
    on every joint's line (paper figure 5). Pieces of a script's motion are
    separated by dotted lines and labelled.
    """
    plt = require_matplotlib()
    groups = data.limb_joints()
    if not groups:
        raise MscriptError(f"{data.source}: no driven joint to draw on {data.robot.name}")
    n = len(groups)
    width = float(np.clip(5.0 + data.times[-1] * 0.35, 7.0, 13.0))
    fig, axes = plt.subplots(n, 1, figsize=(width, 1.2 + 2.3 * n), sharex=True, squeeze=False)
    deg = np.degrees(data.q)
    rec = np.degrees(data.reconstruction)
    keys = data.key_index
    slopes = _key_slopes(data.times, rec, keys, data.segments)
    handles = np.full(len(keys), 0.012 * (data.times[-1] - data.times[0])) if len(keys) else np.zeros(0)
    cmap = plt.get_cmap("tab10")
    for r, (limb, joints) in enumerate(groups.items()):
        ax = axes[r, 0]
        for c, j in enumerate(joints):
            colour = cmap(c % 10)
            t, y = _broken(data.times, deg[:, j], data.segments)
            _, yr = _broken(data.times, rec[:, j], data.segments)
            ax.plot(t, y, color=colour, lw=1.4, label=_short(data.joint_names[j]))
            ax.plot(t, yr, color=colour, lw=0.8, ls=(0, (3, 2)), alpha=0.9)
            if len(handles):
                ax.plot(*_handles(data.times[keys], rec[keys, j], slopes[:, j], handles), color="black",
                        lw=0.7, alpha=0.8, zorder=3)
            ax.plot(data.times[keys], rec[keys, j], ls="none", marker="^", ms=5, mfc=colour, mec="black",
                    mew=0.5, zorder=4)
        _boundaries(ax, data.segments, label=(r == 0), width_in=width * 0.8)
        ax.set_ylabel(f"{_LIMB_TITLES.get(limb, limb)}\nangle (deg)", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, frameon=False, handlelength=1.5)
        ax.tick_params(labelsize=8)
    axes[-1, 0].set_xlabel("time (s, demonstrated)" if len(data.segments) > 1 else "time (s)", fontsize=9)
    axes[-1, 0].set_xlim(data.times[0], data.times[-1])
    # a legend for the line styles, under the plot
    from matplotlib.lines import Line2D

    styles = [Line2D([], [], color="0.2", lw=1.4, label="retargeted (dense)"),
              Line2D([], [], color="0.2", lw=0.8, ls=(0, (3, 2)), label="played back from key frames"),
              Line2D([], [], color="black", lw=0.7, marker="^", mfc="0.6", mec="black", mew=0.5,
                     label="key frame, with the tangent it carries")]
    fig.legend(handles=styles, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=3, fontsize=8, frameon=False)
    name = Path(data.source).name if ":" not in data.source else data.source
    top = title or (f"{name} on {data.robot.name}: {len(keys)} key frames of {data.n_frames} frames "
                    f"({data.n_frames / max(len(keys), 1):.1f}x)\nplayback error: worst joint RMS "
                    f"{data.worst_rms_deg:.2f}°, max {data.worst_max_deg:.2f}°")
    fig.suptitle(top, fontsize=10, y=1.0 + (0.03 if len(data.segments) > 1 else 0.0))
    fig.tight_layout()
    return _render(fig, fmt, dpi)


def _key_slopes(times: np.ndarray, rec: np.ndarray, keys: np.ndarray, segments) -> np.ndarray:
    """``(k, n_joints)`` deg/s: the playback's slope at each key frame (the velocity a key carries, or
    the spline's there), by the central difference of the played frames on each side within the key's
    piece (one-sided at a piece's ends; 0 where the piece has a single frame)."""
    t = np.asarray(times, float)
    lo = np.zeros(len(t), dtype=np.int64)
    hi = np.zeros(len(t), dtype=np.int64)
    for seg in segments:
        lo[seg.start:seg.end], hi[seg.start:seg.end] = seg.start, seg.end - 1
    keys = np.asarray(keys, dtype=np.int64)
    a, b = np.maximum(keys - 1, lo[keys]), np.minimum(keys + 1, hi[keys])
    dt = t[b] - t[a]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (rec[b] - rec[a]) / dt[:, None]
    out[~(dt > 0)] = 0.0
    return out


def _handles(t: np.ndarray, y: np.ndarray, slope: np.ndarray, half: np.ndarray):
    """x and y of short segments (``half`` s either side, NaN-separated) through ``(t, y)`` with ``slope``."""
    x = np.stack([t - half, t + half, np.full_like(t, np.nan)], axis=1).ravel()
    yy = np.stack([y - slope * half, y + slope * half, np.full_like(y, np.nan)], axis=1).ravel()
    return x, yy


def _moving_sides(path: WristPath, threshold: float = 0.03) -> list[str]:
    """The sides whose wrist moves (extent over ``threshold`` m); all of them if none does."""
    sides = list(path.positions)
    moving = [s for s in sides if np.ptp(path.positions[s], axis=0).max() > threshold]
    return moving or sides


def _equal_3d(ax, points: np.ndarray) -> None:
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.02) * 1.08
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    try:
        ax.set_box_aspect((1, 1, 1))
    except AttributeError:  # pragma: no cover - matplotlib < 3.3
        pass


def wrist_figure(paths: Sequence[WristPath], fmt: str = "png", *, title: str | None = None,
                 sides: Sequence[str] | None = None, dpi: int = 110) -> bytes:
    """The wrist path of the original and of each variant: 3-D, front view and top view.

    Key frames are squares (paper figure 16); every variant has its own
    colour and a legend entry (figures 17-18); the shoulder is a cross.
    """
    plt = require_matplotlib()
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401 - registers the 3-D projection

    if not paths:
        raise MscriptError("no wrist path to draw")
    fig = plt.figure(figsize=(12.5, 6.6))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.35, 1.0), wspace=0.18, hspace=0.32, bottom=0.14, top=0.92)
    ax3 = fig.add_subplot(grid[:, 0], projection="3d")
    front = fig.add_subplot(grid[0, 1])
    top = fig.add_subplot(grid[1, 1])
    every = []
    shoulders = {}
    has_targets = False
    style = {"left": "-", "right": (0, (4, 2))}
    by_piece = len(paths) == 1 and sum(not g.hold for g in paths[0].segments) > 1
    for v, path in enumerate(paths):
        chosen = [s for s in (sides or _moving_sides(path)) if s in path.positions]
        # strokes: (colour, label, frame range or None for the whole path with breaks between pieces)
        if by_piece:
            pieces = [g for g in path.segments if not g.hold]
            strokes = [(_VARIANT_COLOURS[i % len(_VARIANT_COLOURS)], _label(g.label), (g.start, g.end))
                       for i, g in enumerate(pieces)]
        else:
            strokes = [(_VARIANT_COLOURS[v % len(_VARIANT_COLOURS)], path.label, None)]
        keys = np.asarray(path.key_index, dtype=int)
        for s in chosen:
            shoulders.setdefault(s, path.shoulders[s])
            ls = style.get(s, "-")
            lw = 2.0 if v == 0 else 1.6
            for colour, name, span in strokes:
                label = name if len(chosen) == 1 else f"{name} ({s} wrist)"
                if span is None:
                    p = path.positions[s]
                    pb = _broken(path.times, p, path.segments)[1]
                    k = p[keys]
                    tg = None
                    if path.targets is not None and s in path.targets:
                        tg = _broken(path.times, path.targets[s], path.segments)[1]
                else:
                    a, b = span
                    p = pb = path.positions[s][a:b]
                    k = path.positions[s][keys[(keys >= a) & (keys < b)]]
                    tg = path.targets[s][a:b] if path.targets is not None and s in path.targets else None
                every.append(p)
                ax3.plot(pb[:, 0], pb[:, 1], pb[:, 2], color=colour, lw=lw, ls=ls, label=label)
                ax3.scatter(k[:, 0], k[:, 1], k[:, 2], marker="s", s=16, color=colour, edgecolors="black",
                            linewidths=0.4, depthshade=False)
                front.plot(pb[:, 1], pb[:, 2], color=colour, lw=lw, ls=ls)
                front.plot(k[:, 1], k[:, 2], ls="none", marker="s", ms=3.5, color=colour, mec="black", mew=0.4)
                top.plot(pb[:, 1], pb[:, 0], color=colour, lw=lw, ls=ls)
                top.plot(k[:, 1], k[:, 0], ls="none", marker="s", ms=3.5, color=colour, mec="black", mew=0.4)
                if tg is not None:
                    kw = dict(color=colour, lw=0.9, ls=(0, (1, 1.5)), alpha=0.75)
                    ax3.plot(tg[:, 0], tg[:, 1], tg[:, 2], **kw)
                    front.plot(tg[:, 1], tg[:, 2], **kw)
                    top.plot(tg[:, 1], tg[:, 0], **kw)
                    every.append(tg[np.isfinite(tg[:, 0])])
                    has_targets = True
                ax3.scatter(*p[0], marker="o", s=30, color=colour, edgecolors="black", linewidths=0.6,
                            depthshade=False)
    for s, sh in shoulders.items():
        ax3.scatter(*sh, marker="x", s=40, color="black")
        for ax, (i, j) in ((front, (1, 2)), (top, (1, 0))):
            ax.plot(sh[i], sh[j], marker="x", color="black", ms=6, ls="none")
    pts = np.concatenate(every + [np.array(list(shoulders.values()))])
    _equal_3d(ax3, pts)
    ax3.set_xlabel("x forward (m)", fontsize=8)
    ax3.set_ylabel("y left (m)", fontsize=8)
    ax3.set_zlabel("z up (m)", fontsize=8)
    ax3.tick_params(labelsize=7)
    ax3.view_init(elev=15, azim=35)       # from in front of the robot, a little to its left and above
    for ax, ylabel, name in ((front, "z up (m)", "front view (facing the robot: its left is on your right)"),
                             (top, "x forward (m)", "top view (from above, forward is up)")):
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("y left (m)", fontsize=8)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
    from matplotlib.lines import Line2D

    handles, labels = ax3.get_legend_handles_labels()
    if has_targets:
        handles.append(Line2D([], [], color="0.4", lw=0.9, ls=(0, (1, 1.5)),
                              label="target (the demonstration on this arm)"))
    handles += [Line2D([], [], color="0.5", marker="s", ls="none", mec="black", mew=0.4, label="key frame"),
                Line2D([], [], color="0.5", marker="o", ls="none", mec="black", mew=0.6, label="start"),
                Line2D([], [], color="black", marker="x", ls="none", label="shoulder")]
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, -0.01), ncol=min(len(handles), 5),
               fontsize=8, frameon=False)
    fig.suptitle(title or "wrist path", fontsize=10, y=0.995)
    fig.text(0.5, 0.958, FRAME, fontsize=7, color="0.4", ha="center")
    return _render(fig, fmt, dpi)


def save(image: bytes, path) -> Path:
    """Write ``image`` to ``path`` atomically (whole or not at all)."""
    from mscript.export import write_atomic

    path = Path(path)
    try:
        write_atomic(path, image)
    except OSError as exc:
        raise MscriptError(f"cannot write '{path}': {exc.strerror or exc}") from None
    try:                                  # the temporary file was private (0600): an image is not
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(path, 0o666 & ~umask)
    except OSError:
        pass
    return path
