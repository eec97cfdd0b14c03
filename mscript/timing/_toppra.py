"""toppra, imported on demand: only :func:`mscript.timing.parameterize.toppra_optimal_duration`
(the reference figure of benchmarks and tests) uses it; timing a motion does not."""

from __future__ import annotations


def import_toppra():
    """The ``toppra`` package (about 1 s to import: it imports matplotlib.pyplot
    and scipy.interpolate)."""
    import toppra
    import toppra.algorithm  # noqa: F401
    import toppra.constraint  # noqa: F401

    return toppra
