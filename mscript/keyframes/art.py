r"""Fuzzy ART (Carpenter, Grossberg & Rosen 1991) on 1-D values in [0, 1]: clusters of frame indices.

Each input ``x`` is complement coded, ``I = (x, 1 - x)``, so ``|I| = 1``.
A category ``j`` has weights ``w_j = (u_j, 1 - v_j)``: with fast learning it
is the interval ``[u_j, v_j]`` of the inputs it has coded, and ``|w_j| = 1 -
(v_j - u_j)``. For each input, in order:

* **choice** ``T_j = |I ^ w_j| / (alpha + |w_j|)`` (``^`` the fuzzy AND, the
  component-wise minimum); categories are tried in decreasing ``T_j``;
* **vigilance**: category ``j`` resonates when ``|I ^ w_j| / |I| >= rho``.
  For 1-D complement-coded inputs, ``|I ^ w_j| = 1 - width`` of the interval
  grown to include ``x``. So ``rho`` bounds a cluster's width: no cluster
  spans more than ``1 - rho`` of the normalized range. ``rho = 1`` gives one
  cluster per distinct value;
* **learning** ``w_j <- beta (I ^ w_j) + (1 - beta) w_j``. ``beta = 1``
  (fast learning) grows the interval just enough to include ``x``;
* if nothing resonates, a new category is made with ``w = I``.

The inputs are presented in increasing order, and passes repeat until no
input changes category (at most ``epochs``), so the result is deterministic.
``alpha`` (the choice parameter) is small, 0.001 (the "conservative limit":
among intervals containing ``x``, the smallest wins).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FuzzyART", "fuzzy_art"]


@dataclass(frozen=True)
class FuzzyART:
    """A trained Fuzzy ART on 1-D inputs.

    Attributes:
        weights: ``(k, 2)`` category weights ``(u, 1 - v)``.
        labels: ``(n,)`` category of each input, in input order (``0 .. k-1``,
            numbered by first appearance in increasing input order).
        vigilance, alpha, beta: the parameters used.
        epochs: passes made.
    """

    weights: np.ndarray
    labels: np.ndarray
    vigilance: float
    alpha: float
    beta: float
    epochs: int

    @property
    def n_categories(self) -> int:
        return int(self.weights.shape[0])

    @property
    def intervals(self) -> np.ndarray:
        """``(k, 2)`` the ``[u, v]`` interval each category stands for."""
        return np.column_stack([self.weights[:, 0], 1.0 - self.weights[:, 1]])


def _settled(x: np.ndarray, labels: list[int], a_w: list[float], b_w: list[float], vigilance: float,
             alpha: float, width: float) -> bool:
    """Whether one more pass would change nothing: every input inside its own category's interval (so
    learning leaves the weights as they are) and choosing it again. With the weights fixed, every input's
    choice is one array operation over the categories that can resonate with it."""
    a = np.array(a_w)
    b = np.array(b_w)
    lab = np.array(labels)
    if np.any((x < a[lab]) | (1.0 - x > b[lab])):
        return False
    order = np.argsort(a, kind="stable")
    lo = np.searchsorted(a[order], x - width - 1e-12, side="left")
    hi = np.searchsorted(a[order], x + width + 1e-12, side="right")
    band = int((hi - lo).max(initial=0))
    if band == 0:
        return False
    idx = lo[:, None] + np.arange(band)[None, :]
    valid = idx < hi[:, None]
    j = order[np.minimum(idx, len(order) - 1)]                  # (n, band) category numbers
    aa, bb = a[j], b[j]
    match = np.minimum(x[:, None], aa) + np.minimum(1.0 - x[:, None], bb)
    choice = np.where(valid & (match >= vigilance - 1e-12), match / (alpha + (aa + bb)), -np.inf)
    best = choice.max(axis=1)
    # the lowest category number among the best choices (as the sequential pass breaks ties)
    winner = np.where(choice == best[:, None], j, len(a)).min(axis=1)
    return bool(np.all(winner == lab))


def fuzzy_art(values: np.ndarray, vigilance: float, alpha: float = 1e-3, beta: float = 1.0,
              epochs: int = 10) -> FuzzyART:
    """Cluster ``(n,)`` values in [0, 1] with Fuzzy ART (module docstring).

    >>> fuzzy_art(np.array([0.0, 0.01, 0.02, 0.5, 0.51, 1.0]), vigilance=0.9).labels.tolist()
    [0, 0, 0, 1, 1, 2]
    """
    x = np.asarray(values, dtype=float)
    if x.ndim != 1 or np.any((x < 0) | (x > 1)) or not np.all(np.isfinite(x)):
        raise ValueError("fuzzy_art needs (n,) values in [0, 1]")
    if not 0 <= vigilance <= 1 or not alpha > 0 or not 0 < beta <= 1:
        raise ValueError(f"bad Fuzzy ART parameters: vigilance {vigilance}, alpha {alpha}, beta {beta}")
    order = np.argsort(x, kind="stable")
    xs = x.tolist()
    # Only a category whose interval, grown to take x, is at most 1 - rho wide can
    # resonate; its lower end u is then within 1 - rho of x. So categories are kept
    # in buckets of that width by u, and an input looks at three buckets: the same
    # choice as over all categories (ties: the lowest category number), without a
    # numpy call per input.
    width = 1.0 - vigilance + 1e-12
    size = max(width, 1e-9)
    a_w: list[float] = []                      # w_j = (a_j, b_j) = (u_j, 1 - v_j)
    b_w: list[float] = []
    bucket_of: list[int] = []
    buckets: dict[int, list[int]] = {}
    labels = [-1] * len(xs)
    done = 0
    resonance = vigilance - 1e-12
    fast = beta == 1.0          # beta (min) + (1 - beta) w is the min itself, exactly
    get = buckets.get
    none = ()
    in_order = order.tolist()
    for done in range(1, epochs + 1):
        changed = False
        for i in in_order:
            xi = xs[i]
            ci = 1.0 - xi
            home = int(xi // size)
            best, best_choice = -1, -math.inf
            for bk in (home - 1, home, home + 1):
                for j in get(bk, none):
                    a = a_w[j]
                    b = b_w[j]
                    match = (xi if xi < a else a) + (ci if ci < b else b)   # |I ^ w_j|, |I| = 1
                    if match >= resonance:
                        choice = match / (alpha + (a + b))
                        if choice > best_choice or (choice == best_choice and j < best):
                            best, best_choice = j, choice
            if best < 0:
                a_w.append(xi)
                b_w.append(ci)
                best = len(a_w) - 1
                bucket_of.append(home)
                buckets.setdefault(home, []).append(best)
            else:
                a, b = a_w[best], b_w[best]
                if fast:
                    a_w[best] = xi if xi < a else a
                    b_w[best] = ci if ci < b else b
                else:
                    a_w[best] = beta * (xi if xi < a else a) + (1.0 - beta) * a
                    b_w[best] = beta * (ci if ci < b else b) + (1.0 - beta) * b
                nb = int(a_w[best] // size)
                if nb != bucket_of[best]:
                    buckets[bucket_of[best]].remove(best)
                    buckets.setdefault(nb, []).append(best)
                    bucket_of[best] = nb
            if labels[i] != best:
                labels[i] = best
                changed = True
        if not changed or (beta == 1.0 and done < epochs and _settled(x, labels, a_w, b_w, vigilance, alpha, width)):
            # (fast learning) a pass that would change nothing, checked at once: it is the last pass
            done += changed
            break
    W = np.column_stack([np.array(a_w, dtype=float), np.array(b_w, dtype=float)]).reshape(-1, 2)
    labels = np.array(labels, dtype=int)
    # drop categories that lost all their inputs, renumber by first appearance in sorted order
    in_order = labels[order]
    _, first = np.unique(in_order, return_index=True)
    used = in_order[np.sort(first)]
    remap = np.zeros(len(W), dtype=int)
    remap[used] = np.arange(len(used))
    labels = remap[labels]
    W = W[used]
    W.setflags(write=False)
    labels.setflags(write=False)
    return FuzzyART(weights=W, labels=labels, vigilance=float(vigilance), alpha=float(alpha),
                    beta=float(beta), epochs=done)
