"""The :class:`Report` value: what validation found, and how to tell the user.

``Report.diagnostics()`` turns every violation into an
:class:`mscript.errors.Diagnostic` with the span of the script construct that
produced the offending time (from the trajectory's source map)::

    wave.motion:3:5: error: left_elbow_joint exceeds its velocity limit 6 rad/s by 12% at t = 1.20 s (inside 'wave')
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from mscript.errors import Diagnostic, MscriptError
from mscript.timing.trajectory import SourceInterval
from mscript.validate.balance import BalanceCheck, SupportPolygon
from mscript.validate.collision import CollisionCheck
from mscript.validate.limits import UNITS, JointMargin

__all__ = ["Violation", "Report", "ValidationError", "VIOLATION_KINDS"]

VIOLATION_KINDS: tuple[str, ...] = ("position", "velocity", "acceleration", "jerk", "collision", "balance")


class ValidationError(MscriptError):
    """A trajectory that is not safe to send to the robot (see :class:`Report`)."""


def _where(source: SourceInterval | None) -> str:
    if source is None:
        return ""
    if source.span is not None:
        return f" (inside '{source.label}')"
    return f" (in {source.label})" if source.label else ""


@dataclass(frozen=True)
class Violation:
    """One limit, collision or balance violation: a run of consecutive samples.

    Attributes:
        kind: one of :data:`VIOLATION_KINDS`.
        subject: ``(joint,)`` for limits, ``(body_a, body_b)`` (link names)
            for collisions, ``("centre of mass",)`` for balance.
        time: seconds, the worst sample of the run.
        value: at ``time``: the position (rad), |velocity| (rad/s),
            |acceleration| (rad/s^2), |jerk| (rad/s^3); for a collision the
            signed distance (metres, negative = penetration, coal's estimate);
            for balance the centre of mass' signed distance to the support
            polygon's edge (metres, negative = outside).
        limit: the bound crossed (rad for position), the limit, the
            collision margin (m) or the required balance margin (m).
        source: the script construct that produced ``time``, or None.
        start, end: seconds, first and last sample of the run.
    """

    kind: str
    subject: tuple[str, ...]
    time: float
    value: float
    limit: float
    source: SourceInterval | None
    start: float
    end: float

    @property
    def joint(self) -> str | None:
        return self.subject[0] if self.kind in UNITS else None

    @property
    def bodies(self) -> tuple[str, str] | None:
        return (self.subject[0], self.subject[1]) if self.kind == "collision" else None

    @property
    def span(self):
        return self.source.span if self.source is not None else None

    def message(self) -> str:
        """One line, e.g. ``left_elbow_link and torso_link collide at t = 3.42 s (inside 'handshake')``."""
        at = f"at t = {self.time:.2f} s{_where(self.source)}"
        if self.kind == "position":
            excess = abs(self.value - self.limit)
            side = "lower" if self.value < self.limit else "upper"
            return (f"{self.subject[0]} goes past its {side} position limit {self.limit:.3g} rad "
                    f"by {excess:.3g} rad {at}")
        if self.kind in UNITS:
            pct = (self.value / self.limit - 1) * 100 if self.limit > 0 else np.inf
            pct_text = f"{pct:.0f}%" if pct >= 1 else f"{pct:.2g}%"
            return (f"{self.subject[0]} exceeds its {self.kind} limit {self.limit:g} {UNITS[self.kind]} "
                    f"by {pct_text} {at}")
        if self.kind == "collision":
            a, b = self.subject
            if self.limit > 0 and self.value > 0:
                return f"{a} and {b} come within {self.limit:g} m of each other {at}"
            return f"{a} and {b} collide {at}"
        if self.value < 0:
            return f"the centre of mass leaves the support polygon by {-self.value * 100:.1f} cm {at}"
        return (f"the centre of mass comes within {self.value * 100:.1f} cm of the support polygon's "
                f"edge (required {self.limit * 100:.1f} cm) {at}")

    def hint(self) -> str | None:
        if self.kind in ("velocity", "acceleration", "jerk") and self.limit > 0 and self.value > self.limit:
            power = {"velocity": 1, "acceleration": 2, "jerk": 3}[self.kind]
            s = np.floor(100 * (self.limit / self.value) ** (1 / power)) / 100
            return f"slow this part down, e.g. 'speed {max(s, 0.01):.2f}'"
        if self.kind == "collision":
            return "change the motion (e.g. 'scale' or 'rotate') so the two bodies stay apart"
        if self.kind == "balance":
            return "lean less, or keep the arms closer to the body"
        return None

    def diagnostic(self) -> Diagnostic:
        msg = self.message()
        if self.end - self.start >= 0.005:
            msg += f"; from t = {self.start:.2f} to {self.end:.2f} s"
        return Diagnostic(msg, self.span, self.hint(), "error")


@dataclass(frozen=True, eq=False)
class Report:
    """What validation found for one trajectory on one robot.

    Attributes:
        robot: the robot's name.
        duration: seconds; rate: Hz (of the trajectory).
        margins: per trajectory joint, the worst limit ratios
            (:class:`~mscript.validate.limits.JointMargin`).
        violations: every violation, in time order.
        collision: the self-collision check's details, or None if skipped.
        balance: the balance check's details, or None if skipped.
        support: the support polygon used, or None.
        warnings: things the user should know that are not violations.
        seconds: stage -> wall time (limits, collision, balance, total).
        sources: the trajectory's source map (to place times in the script).
    """

    robot: str
    duration: float
    rate: float
    margins: tuple[JointMargin, ...]
    violations: tuple[Violation, ...]
    collision: CollisionCheck | None
    balance: BalanceCheck | None
    support: SupportPolygon | None
    warnings: tuple[Diagnostic, ...]
    seconds: Mapping[str, float]
    times: np.ndarray = field(repr=False)
    sources: tuple[SourceInterval, ...] = ()

    @property
    def ok(self) -> bool:
        """True when nothing is violated (warnings do not count)."""
        return not self.violations

    def margin(self, joint: str) -> JointMargin:
        for m in self.margins:
            if m.joint == joint:
                return m
        raise KeyError(joint)

    def of_kind(self, kind: str) -> tuple[Violation, ...]:
        return tuple(v for v in self.violations if v.kind == kind)

    def _source(self, t: float | None) -> SourceInterval | None:
        if t is None:
            return None
        for iv in self.sources:
            if iv.start <= t < iv.end:
                return iv
        return self.sources[-1] if self.sources and t >= self.sources[-1].end else None

    @property
    def min_distance(self) -> float:
        """Metres: the closest two candidate bodies came (``inf`` if unchecked)."""
        return self.collision.min_distance if self.collision else float("inf")

    @property
    def min_distance_bodies(self) -> tuple[str, str] | None:
        return self.collision.min_bodies if self.collision else None

    @property
    def min_distance_time(self) -> float | None:
        c = self.collision
        return float(self.times[c.min_index]) if c and c.min_index is not None else None

    @property
    def min_distance_source(self) -> SourceInterval | None:
        return self._source(self.min_distance_time)

    @property
    def balance_margin(self) -> float:
        """Metres: the smallest distance of the centre of mass inside the
        support polygon (negative outside; ``inf`` if unchecked)."""
        return self.balance.min_margin if self.balance else float("inf")

    @property
    def balance_time(self) -> float | None:
        return float(self.times[self.balance.min_index]) if self.balance and len(self.times) else None

    @property
    def balance_source(self) -> SourceInterval | None:
        return self._source(self.balance_time)

    def diagnostics(self) -> tuple[Diagnostic, ...]:
        """Errors for violations (time order), then warnings."""
        return tuple(v.diagnostic() for v in self.violations) + self.warnings

    def error(self) -> ValidationError | None:
        """A :class:`ValidationError` holding every diagnostic, or None if ok."""
        if self.ok:
            return None
        return ValidationError(diagnostics=self.diagnostics())

    def raise_if_failed(self) -> None:
        err = self.error()
        if err is not None:
            raise err

    def summary(self) -> str:
        """A few lines for the command line."""
        lines = [f"{self.robot}: {self.duration:.2f} s at {self.rate:g} Hz, "
                 f"{'ok' if self.ok else f'{len(self.violations)} violation(s)'}"]
        if self.margins:
            for kind in ("position", "velocity", "acceleration", "jerk"):
                m = max(self.margins, key=lambda m: m.ratio(kind))
                lines.append(f"  {kind:12s} worst {m.ratio(kind) * 100:6.1f}% of limit ({m.joint}, "
                             f"t = {m.time(kind):.2f} s)")
        if self.collision:
            c = self.collision
            where = "-"
            if c.min_bodies:
                where = f"{c.min_bodies[0]} / {c.min_bodies[1]} at t = {self.min_distance_time:.2f} s"
            lines.append(f"  collision    min distance {c.min_distance * 1000:.1f} mm ({where}); "
                         f"{c.n_moving} of {c.n_candidates} pairs move")
        if self.balance:
            lines.append(f"  balance      min margin {self.balance_margin * 100:.1f} cm "
                         f"at t = {self.balance_time:.2f} s")
        return "\n".join(lines)
