"""Key-frame benchmark: every non-walk clip in ../shared/demos, retargeted to G1 (cached).

Per clip: dense frames, key frames, compression (dense / key), and the
playback error from the key frames against the dense motion, the worst
joint's RMS and the largest error of any joint at any frame (degrees).
Three methods side by side:

* ``lowe+art+refine``: the default (:class:`KeyframeOptions`), the paper's
  Lowe + Fuzzy ART followed by the error-bounded refinement;
* ``lowe+art``: the paper's method alone (``refine=False``);
* ``dp+art``: Douglas-Peucker at a fixed tolerance (``--dp-tolerance``, deg)
  instead of Lowe, with the same Fuzzy ART, no refinement.

Targets: compression >= 8x with RMS <= 3 deg and max <= 8 deg on every joint.

    python bench/bench_keyframes.py [--robot g1] [--cache DIR] [--dp-tolerance 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mscript.demos import SUPPORTED_EXTENSIONS, read_demo  # noqa: E402
from mscript.keyframes import KeyframeOptions, extract_keyframes  # noqa: E402
from mscript.retarget import Cache, retarget  # noqa: E402
from mscript.robots import load_robot  # noqa: E402

DEMOS = REPO.parent / "shared" / "demos"
#: Walks (by the MANIFEST's description): excluded, as the brief says.
WALKS = ("dataset-1_walk_normal_001.bvh", "neutral_01_000.bvh", "131_01.bvh")
TARGET_COMPRESSION, TARGET_RMS, TARGET_MAX = 8.0, 3.0, 8.0


def clips() -> list[Path]:
    return sorted(p for p in DEMOS.rglob("*") if p.suffix.lower() in SUPPORTED_EXTENSIONS
                  and p.suffix.lower() == ".bvh" and p.name not in WALKS)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--cache", default=None, help="retarget cache folder (default: the user cache)")
    ap.add_argument("--dp-tolerance", type=float, default=3.0, help="Douglas-Peucker tolerance, deg")
    args = ap.parse_args(argv)
    robot = load_robot(args.robot)
    cache = Cache(Path(args.cache)) if args.cache else Cache.default()
    methods = {
        "lowe+art+refine": KeyframeOptions(),
        "lowe+art": KeyframeOptions(refine=False),
        "dp+art": KeyframeOptions(method="dp", floor=args.dp_tolerance, refine=False),
    }
    d = KeyframeOptions()
    print(f"robot {robot.name}; defaults: angular_speed {d.angular_speed} deg/s, floor {d.floor} deg, "
          f"window {d.window} s (vigilance = 1 - window/duration), alpha {d.alpha}, beta {d.beta}, "
          f"interpolation {d.interpolation}, tolerances {d.rms_tolerance}/{d.max_tolerance} deg; "
          f"DP tolerance {args.dp_tolerance} deg")
    head = f"{'clip':44s} {'frames':>6s}"
    for m in methods:
        head += f" | {m:>15s}: {'keys':>4s} {'x':>5s} {'rms':>5s} {'max':>5s}"
    print(head)
    totals = {m: [0, 0, 0] for m in methods}      # keys, clips meeting all targets, clips within error
    t0 = time.time()
    rows = 0
    for clip in clips():
        path = retarget(read_demo(clip), robot, cache=cache)
        line = f"{clip.parent.name + '/' + clip.name:44.44s} {path.n_frames:6d}"
        for name, opt in methods.items():
            motion = extract_keyframes(path, opt, source=str(clip))
            err = motion.error(path)
            within = err.worst_rms_deg <= TARGET_RMS + 1e-9 and err.worst_max_deg <= TARGET_MAX + 1e-9
            meets = within and motion.compression >= TARGET_COMPRESSION
            totals[name][0] += motion.n_keyframes
            totals[name][1] += meets
            totals[name][2] += within
            flag = "*" if meets else (" " if within else "!")
            line += (f" | {'':15s}  {motion.n_keyframes:4d} {motion.compression:5.1f} "
                     f"{err.worst_rms_deg:5.2f} {err.worst_max_deg:5.1f}{flag}")
        print(line)
        rows += 1
    print(f"({rows} clips, {time.time() - t0:.1f} s; * = meets all targets (>= {TARGET_COMPRESSION:g}x, "
          f"RMS <= {TARGET_RMS:g}, max <= {TARGET_MAX:g} deg), ! = error bound broken)")
    for name, (keys, meets, within) in totals.items():
        print(f"  {name:16s} {keys:5d} key frames in all; {meets}/{rows} clips meet all targets; "
              f"{within}/{rows} within the error bounds")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
