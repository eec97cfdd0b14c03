"""REPL: from ``play X`` of a cached action to the viewer page updated.

Target: under 300 ms (median).

    python bench/bench_repl.py [--repeats 10] [--robot g1]

The action's retargeted clip is in the on-disk cache (a first, untimed
``play`` warms it, loads the robot and its collision model). Each timed
repeat types ``play X`` into a Session and stops the clock when the viewer
server on 127.0.0.1 answers ``/version`` with the new version (fetched over
HTTP, as the page does). The trajectory memo is off, so every repeat runs
check, build, time and validate; the 3-D page (made afterwards in the
background, when the 3-D viewer is installed) is off too, and its time is
reported separately.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mscript.repl import Session  # noqa: E402

TARGET_S = 0.300
ACTION = 'action up from "demos/raise_left.bvh" using left arm'


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--robot", default="g1")
    args = ap.parse_args()
    os.chdir(tempfile.mkdtemp(prefix="mscript-bench-repl-"))
    s = Session(robot=args.robot, journal=False, three_d=False)
    assert s.handle(ACTION).kind == "ok"
    t = time.perf_counter()
    first = s.handle("play up")
    assert first.kind == "ok", first.text
    print(f"warm-up play (robot, collision model, clip from the cache): {time.perf_counter() - t:.2f} s")
    url = s.viewer.url
    s.memo = False
    totals, stages = [], {k: [] for k in ("check", "build", "time", "validate", "render", "publish")}
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out = s.handle("play up")
        while json.loads(urllib.request.urlopen(url + "version").read())["version"] != out.version:
            pass
        page = urllib.request.urlopen(url).read()
        totals.append(time.perf_counter() - t0)
        assert b"play up" in page
        for k in stages:
            stages[k].append(out.timings.get(k, 0.0))
    s.memo = True
    t0 = time.perf_counter()
    out = s.handle("play up")
    memo = time.perf_counter() - t0
    med = statistics.median(totals)
    print(f"play up -> viewer updated, {args.repeats} repeats on {args.robot}: median {med * 1e3:.0f} ms "
          f"(min {min(totals) * 1e3:.0f}, max {max(totals) * 1e3:.0f})")
    print("breakdown (medians): " + ", ".join(f"{k} {statistics.median(v) * 1e3:.1f} ms" for k, v in stages.items())
          + f", HTTP + rest {(med - sum(statistics.median(v) for v in stages.values())) * 1e3:.1f} ms")
    print(f"the same play again (trajectory memo hit): {memo * 1e3:.1f} ms")
    from mscript.repl import viewer as V

    if V.has_3d():
        t0 = time.perf_counter()
        V.render_3d(s.last_trajectory, s.interp.robot(args.robot))
        print(f"3-D page (published afterwards, in the background): {time.perf_counter() - t0:.2f} s")
    s.close()
    ok = med < TARGET_S
    print(f"{'under' if ok else 'OVER'} the {TARGET_S * 1e3:.0f} ms target")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
