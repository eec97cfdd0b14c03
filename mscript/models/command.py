"""``mscript graph FILE NAME -o graph.png`` and ``mscript graph DEMO --robot NAME -o graph.png``.

Draws a stochastic model's transition graph (paper figure 11): one node per
cluster, its area proportional to the cluster's population (key frames),
one arrow per learned transition, its width proportional to the transition
probability and labelled with it; the start clusters are ringed, dead ends
drawn hollow. Nodes sit on a circle in cluster order (cluster 0, the first
key frame's, at the top), so the same model gives the same picture.

With a demo file (``.bvh``, ``.mvnx``, ``.csv``) the command retargets it to
``--robot`` (cached), extracts its key frames and learns the model itself.
A script ``FILE NAME`` needs the interpreter's pipeline to build the
stochastic definition ``NAME``; that side calls :func:`graph_figure` with
the learned model.

matplotlib is an optional extra, imported only when a picture is drawn.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

import numpy as np

from mscript.errors import MscriptError
from mscript.models.stochastic import DEFAULT_GAMMA, DEFAULT_VIGILANCE, StochasticModel, learn

__all__ = ["add_arguments", "run", "graph_figure", "model_from_demo"]

DEMO_EXTENSIONS = (".bvh", ".mvnx", ".csv")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``graph`` command's arguments to ``parser``."""
    parser.add_argument("file", metavar="FILE", help="a .motion script, or a demo file (.bvh, .mvnx, .csv)")
    parser.add_argument("name", metavar="NAME", nargs="?", default=None,
                        help="the stochastic definition in FILE (not with a demo file)")
    parser.add_argument("--robot", default=None, metavar="NAME", help="robot for a demo file (g1, talos, ...)")
    parser.add_argument("--using", default="upper body", metavar="LIMBS",
                        help="limbs for a demo file: 'left arm', 'right arm', 'both arms', 'upper body' (default)")
    parser.add_argument("--vigilance", type=float, default=DEFAULT_VIGILANCE,
                        help=f"Gaussian ART vigilance for a demo file (default {DEFAULT_VIGILANCE})")
    parser.add_argument("--gamma", type=float, default=DEFAULT_GAMMA,
                        help=f"initial cluster standard deviation, in spreads of each joint (default {DEFAULT_GAMMA})")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.png", help="image to write (.png, .svg, .pdf)")
    parser.add_argument("--no-cache", action="store_true", help="retarget afresh")


def _require_matplotlib():
    from mscript.plot.draw import require_matplotlib

    return require_matplotlib()


def graph_figure(model: StochasticModel, path: str | Path, *, title: str | None = None) -> Path:
    """Draw ``model``'s transition graph to the image ``path`` (format from its extension); returns the path."""
    plt = _require_matplotlib()
    from matplotlib.patches import FancyArrowPatch

    k = model.k
    angle = np.pi / 2 - 2 * np.pi * np.arange(k) / max(k, 1)
    pos = np.column_stack([np.cos(angle), np.sin(angle)]) if k > 1 else np.zeros((1, 2))
    pop = model.populations.astype(float)
    spacing = 2 * np.sin(np.pi / k) if k > 1 else 2.0  # between neighbours, data units (radius 1)
    points_per_unit = 7.5 * 72 * 0.8 / 2.9
    max_area = min(2800.0, np.pi * (0.42 * spacing * points_per_unit) ** 2)
    area = max_area * (0.15 + 0.85 * pop / pop.max())  # points^2
    radius_pt = np.sqrt(area / np.pi)
    live = model.counts.sum(axis=1) > 0

    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    for i, j in zip(*np.nonzero(model.transitions)):
        p = float(model.transitions[i, j])
        width = 0.5 + 6.0 * p
        if i == j:
            out = pos[i] * (1.0 + 0.001) if k > 1 else np.array([0.0, 1.0])
            direction = out / (np.linalg.norm(out) or 1.0)
            a = pos[i] + 0.02 * np.array([-direction[1], direction[0]])
            b = pos[i] - 0.02 * np.array([-direction[1], direction[0]])
            arrow = FancyArrowPatch(a, b, connectionstyle="arc3,rad=-6", arrowstyle="-|>", mutation_scale=10,
                                    lw=width, color="0.35", shrinkA=radius_pt[i], shrinkB=radius_pt[i], zorder=1)
            label_at = pos[i] + direction * 0.22
        else:
            arrow = FancyArrowPatch(pos[i], pos[j], connectionstyle="arc3,rad=0.15", arrowstyle="-|>",
                                    mutation_scale=12, lw=width, color="0.35", shrinkA=radius_pt[i],
                                    shrinkB=radius_pt[j], zorder=1)
            mid = (pos[i] + pos[j]) / 2
            normal = np.array([pos[j][1] - pos[i][1], pos[i][0] - pos[j][0]]) * 0.075
            label_at = mid + normal
        ax.add_patch(arrow)
        if k <= 8 or p >= 0.25:
            ax.text(*label_at, f"{p:.2f}", fontsize=7, ha="center", va="center", color="0.2", zorder=3)
    faces = np.where(live, "tab:blue", "white")
    ax.scatter(pos[:, 0], pos[:, 1], s=area, c=faces, edgecolors="tab:blue", linewidths=1.5, zorder=2)
    starts = np.flatnonzero(model.start > 0)
    ax.scatter(pos[starts, 0], pos[starts, 1], s=area[starts] * 1.6, facecolors="none", edgecolors="tab:orange",
               linewidths=2, zorder=2)
    for c in range(k):
        ax.text(*pos[c], str(c), fontsize=9, ha="center", va="center", zorder=4,
                color="white" if live[c] else "tab:blue", weight="bold")
    ax.set_xlim(-1.45, 1.45)
    ax.set_ylim(-1.45, 1.45)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title or f"{k} clusters, {int(model.counts.sum())} transitions "
                          f"(node area: key frames; edge width: probability; ringed: start)", fontsize=9)
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=120, bbox_inches="tight")
    except (OSError, ValueError) as exc:
        raise MscriptError(f"cannot write '{path}': {exc}") from None
    finally:
        plt.close(fig)
    return path


def model_from_demo(demo_path: str | Path, robot_name: str, using: str = "upper body", *,
                    vigilance: float = DEFAULT_VIGILANCE, gamma: float = DEFAULT_GAMMA,
                    cache: bool = True) -> StochasticModel:
    """Retarget a demo file onto a robot, take its key frames and learn a model (joint limits: the robot's)."""
    from mscript.demos import read_demo
    from mscript.retarget import Cache, limbs_for, retarget
    from mscript.robots import load_robot

    try:
        from mscript.keyframes.motion import DEMONSTRATED_POSTURES, extract_keyframes
    except ImportError:  # pragma: no cover - the key-frame stage is part of the package
        raise MscriptError("key-frame extraction (mscript.keyframes) is not available") from None
    robot = load_robot(robot_name)
    path = retarget(read_demo(demo_path), robot, limbs_for(using), cache=Cache.default() if cache else None)
    # the demonstrated postures at the key frames, as for a script's stochastic sources
    keys = extract_keyframes(path, DEMONSTRATED_POSTURES, source=str(demo_path),
                             position_limits=(robot.lower, robot.upper))
    return learn([keys], vigilance, gamma=gamma, lower=robot.lower, upper=robot.upper)


def run(args: argparse.Namespace, stdout: TextIO | None = None) -> int:
    """Run the command; raises :class:`MscriptError` on user errors, returns 0 on success."""
    stdout = stdout or sys.stdout
    file = Path(args.file)
    if file.suffix.lower() not in DEMO_EXTENSIONS:
        raise MscriptError(f"'{file}': graphs of a script's stochastic definitions are drawn by the interpreter",
                           hint="for a demonstration pass the demo file: mscript graph DEMO.bvh --robot g1 -o graph.png")
    if args.name is not None:
        raise MscriptError(f"'{file}' is a demo file: it has no definitions to name ('{args.name}')",
                           hint=f"mscript graph {file} --robot NAME -o {args.output}")
    if not args.robot:
        raise MscriptError("a demo file needs --robot NAME to be retargeted", hint="e.g. --robot g1")
    model = model_from_demo(file, args.robot, args.using, vigilance=args.vigilance, gamma=args.gamma,
                            cache=not getattr(args, "no_cache", False))
    out = graph_figure(model, args.output, title=f"{file.name} on {args.robot}: {model.k} clusters "
                                                 f"(vigilance {model.vigilance:g}, gamma {model.gamma:g} spreads)")
    print(f"{model.k} clusters, {int(model.counts.sum())} transitions, dead ends: "
          f"{', '.join(map(str, model.dead_ends)) or 'none'}", file=stdout)
    print(f"wrote {out}", file=stdout)
    return 0
