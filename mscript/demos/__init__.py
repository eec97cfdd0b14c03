"""Demo readers: every supported file format in, one canonical :class:`Demo` out.

>>> from mscript.demos import read_demo                      # doctest: +SKIP
>>> demo = read_demo("walk.bvh")                             # doctest: +SKIP
>>> demo.joint("l_wrist").shape                              # doctest: +SKIP
(195, 3)

Formats, by extension (see ``docs/demos.md``):

* ``.bvh`` — :func:`read_bvh` (any skeleton the automatic mapping or a
  ``.map.toml`` file can map; units inferred; Y up turned to Z up);
* ``.mvnx`` — :func:`read_mvnx` (Xsens MVN XML);
* ``.csv`` — the paper's wearable interface (:func:`read_wearable`), or an
  Xsens segment-position CSV ``frame_idx, ms, <Segment>_x, ...``
  (:func:`read_position_csv`), told apart by the header.
"""

from __future__ import annotations

from pathlib import Path

from mscript.errors import DemoError

from ._source import read_text, span_of_line
from .bvh import read_bvh
from .emokine import looks_like_position_csv, read_position_csv
from .mvnx import read_mvnx
from .skeleton import read_map_file
from .types import JOINT_INDEX, JOINTS, Demo
from .wearable import looks_like_wearable_csv, read_wearable, write_wearable_csv

__all__ = [
    "Demo", "JOINTS", "JOINT_INDEX", "read_demo", "read_bvh", "read_mvnx", "read_wearable",
    "read_position_csv", "write_wearable_csv", "read_map_file", "SUPPORTED_EXTENSIONS",
]

#: extension -> what it is read as
SUPPORTED_EXTENSIONS: dict[str, str] = {
    ".bvh": "BVH motion capture",
    ".mvnx": "Xsens MVNX",
    ".csv": "wearable-interface CSV, or Xsens position CSV (frame_idx, ms, <Segment>_x, ...)",
}


def _read_csv(path: str | Path) -> Demo:
    src = read_text(path, what="CSV file")
    first = next((n for n, t in enumerate(src.lines) if t.strip() and not t.lstrip().startswith("#")), None)
    if first is not None and looks_like_position_csv(src.lines[first]):
        return read_position_csv(path, src)
    if looks_like_wearable_csv(src):
        return read_wearable(path, src)
    raise DemoError(f"'{src.file}' is neither a wearable CSV nor an Xsens position CSV",
                    span_of_line(src, (first or 0) + 1),
                    "expected a header 'time,l_shoulder_x,...,l_wrist_x,...' (wearable) or "
                    "'frame_idx,ms,Pelvis_x,...' (Xsens positions); see docs/demos.md")


def read_demo(path: str | Path) -> Demo:
    """Read any supported demo file, chosen by its extension.

    Raises:
        DemoError: an unknown extension (listing the supported ones) or any
            problem in the file, with the line where it went wrong.
    """
    ext = Path(path).suffix.lower()
    if ext == ".bvh":
        return read_bvh(path)
    if ext == ".mvnx":
        return read_mvnx(path)
    if ext == ".csv":
        return _read_csv(path)
    supported = "; ".join(f"{e} ({what})" for e, what in SUPPORTED_EXTENSIONS.items())
    raise DemoError(f"cannot read '{path}': unknown demo format '{ext or '(no extension)'}'", None,
                    f"supported: {supported}")
