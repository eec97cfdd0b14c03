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
    I = np.column_stack([x, 1.0 - x])                     # complement coding, |I| = 1
    W = np.zeros((0, 2))
    labels = np.full(len(x), -1)
    done = 0
    for done in range(1, epochs + 1):
        changed = False
        for i in order:
            inp = I[i]
            if len(W):
                match = np.minimum(inp, W).sum(axis=1)       # |I ^ w_j|
                choice = match / (alpha + W.sum(axis=1))
                ok = match >= vigilance - 1e-12               # resonance (|I| = 1)
                if ok.any():
                    cand = np.where(ok, choice, -np.inf)
                    j = int(np.argmax(cand))
                else:
                    j = -1
            else:
                j = -1
            if j < 0:
                W = np.vstack([W, inp])
                j = len(W) - 1
            else:
                W[j] = beta * np.minimum(inp, W[j]) + (1.0 - beta) * W[j]
            if labels[i] != j:
                labels[i] = j
                changed = True
        if not changed:
            break
    # drop categories that lost all their inputs, renumber by first appearance in sorted order
    used = []
    for i in order:
        if labels[i] not in used:
            used.append(int(labels[i]))
    remap = {old: new for new, old in enumerate(used)}
    labels = np.array([remap[int(l)] for l in labels], dtype=int)
    W = W[used]
    W.setflags(write=False)
    labels.setflags(write=False)
    return FuzzyART(weights=W, labels=labels, vigilance=float(vigilance), alpha=float(alpha),
                    beta=float(beta), epochs=done)
