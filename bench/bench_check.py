"""Benchmark: how light ``mscript check`` is (issue 2).

    python bench/bench_check.py

Prints, against the targets:
- ``mscript check`` of a 200-line script in a cold process (median of 15),
  target < 0.4 s;
- the parse alone of a 2,000-line script, in process (median of 15 after a
  warm-up), target < 100 ms;
- the full check (parse + resolution + every check) of the 2,000 lines.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DEMOS = ["raise_left", "wave", "handshake", "introduce", "heart", "infinity", "dance_a", "dance_b"]


def make_script(lines: int) -> str:
    """A valid script of about ``lines`` lines using every construct."""
    out = ["# generated for the benchmark", "robot g1", ""]
    i = 0
    while len(out) < lines:
        d = DEMOS[i % len(DEMOS)]
        out += [
            f'action a{i} from "demos/{d}.bvh" using left arm trim 0.5s..1.5s rotate 10deg',
            f"action b{i} = a{i} mirror speed 120%",
            f"behaviour g{i}:  # a behaviour",
            f"    a{i} repeat 2",
            "    hold 500ms",
            "    together:",
            f"        a{i}",
            f"        b{i} scale 1.2",
            f"    a{i} reversed lasting 2s",
            f"scenario s{i}:",
            f"    g{i}",
            f"    b{i} rotate 5deg about x",
            "",
        ]
        i += 1
    out.append(f"play s{i - 1}")
    return "\n".join(out) + "\n"


def median_time(fn, n: int = 15) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> int:
    from mscript import check_text, parse

    folder = Path(tempfile.mkdtemp(prefix="mscript-bench-"))
    small = folder / "small.motion"
    small.write_text(make_script(200))
    big_text = make_script(2000)
    n_small = small.read_text().count("\n")
    n_big = big_text.count("\n")

    cmd = [sys.executable, "-m", "mscript", "check", str(small)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    cold = median_time(lambda: subprocess.run(cmd, capture_output=True))

    parse(big_text, "big.motion")  # warm: grammar loaded
    t_parse = median_time(lambda: parse(big_text, "big.motion"))
    t_check = median_time(lambda: check_text(big_text, str(folder / "big.motion")), n=5)

    ok1, ok2 = cold < 0.4, t_parse < 0.100
    print(f"mscript check, {n_small}-line script, cold process: {cold * 1000:7.1f} ms  "
          f"(target < 400 ms)  {'PASS' if ok1 else 'FAIL'}")
    print(f"parse, {n_big}-line script, in process:          {t_parse * 1000:7.1f} ms  "
          f"(target < 100 ms)  {'PASS' if ok2 else 'FAIL'}")
    print(f"full check, {n_big}-line script, in process:     {t_check * 1000:7.1f} ms")
    print(f"parse throughput: {n_big / t_parse:,.0f} lines/s")
    return 0 if ok1 and ok2 else 1


if __name__ == "__main__":
    raise SystemExit(main())
