"""Gaussian ART clustering (Williamson 1996), the clustering of paper section 5.2.

Gaussian ART is the unsupervised half of Gaussian ARTMAP (J. R. Williamson,
"Gaussian ARTMAP: A neural network for fast incremental learning of noisy
multidimensional maps", Neural Networks 9(5), 1996). Every category ``j`` is
a Gaussian with a diagonal covariance: a mean ``mu_j`` ``(d,)``, standard
deviations ``sigma_j`` ``(d,)`` and a count ``n_j`` (how many samples it has
learned). One pass over the samples, in their order:

* **choice**: ``g_j(x) = n_j / prod_i sigma_ji * exp(-1/2 sum_i z_ji^2)`` with
  ``z_ji = (x_i - mu_ji) / sigma_ji``: the Gaussian likelihood of ``x``
  (the ``(2 pi)^(d/2)`` is common to all categories and dropped) weighted by
  the category's prior, its count (computed as a logarithm);
* **match**: ``m_j(x) = exp(-1/(2d) sum_i z_ji^2)``, the *per-dimension
  geometric mean* of the unnormalised Gaussian ``exp(-1/2 sum_i z_ji^2)``
  (its ``d``-th root), which must reach the vigilance ``rho``. Normalised so,
  a vigilance means the same in any dimension: ``rho`` accepts a sample whose
  mean squared z-score over the dimensions is at most ``-2 ln rho``
  (``rho = 0.75``: RMS z <= 0.76), whether 3 or 30 joints move.
  (Williamson's match is the plain Gaussian, whose useful vigilance shrinks
  like ``exp(-d/2)``.) Categories are searched in order of
  decreasing choice and the first that matches learns ``x``, i.e. ``x`` goes to
  the category with the largest choice among those with ``m_j >= rho``
  (ties: the lowest index);
* **learning** (that category): ``n_j += 1``,
  ``mu_j = (1 - 1/n_j) mu_j + x / n_j``,
  ``sigma_j^2 = (1 - 1/n_j) sigma_j^2 + (x - mu_j)^2 / n_j`` (with the new
  mean), so ``mu_j`` is exactly the mean of the samples it learned and
  ``sigma_j^2 = (gamma^2 + sum of squared deviations) / n_j``;
* **a new category** when nothing matches: ``mu = x``, ``sigma = gamma``,
  ``n = 1``.

Higher vigilance means a stricter match and more categories. The result
depends on the order of the samples (it is an on-line method) and on nothing
else: the same input gives the same :class:`Clusters`.

>>> import numpy as np
>>> x = np.array([[0.0, 0.0], [0.01, 0.0], [1.0, 1.0], [0.0, 0.01]])
>>> c = GaussianART(vigilance=0.5, gamma=0.1).fit(x)
>>> c.k, c.labels.tolist(), c.counts.tolist()
(2, [0, 0, 1, 0], [3, 1])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mscript.errors import MscriptError

__all__ = ["GaussianART", "Clusters"]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Clusters:
    """What Gaussian ART learned. Arrays are read-only.

    Attributes:
        means: ``(k, d)`` category means, in the units of the samples.
        variances: ``(k, d)`` diagonal variances (units squared), each at
            least ``sigma_min**2`` of the fit.
        counts: ``(k,)`` int, samples learned per category; ``counts.sum() == n``.
        labels: ``(n,)`` int, the category each sample was learned by (in
            ``0 .. k-1``; categories are numbered in order of creation, so
            ``labels[0] == 0``).
    """

    means: np.ndarray
    variances: np.ndarray
    counts: np.ndarray
    labels: np.ndarray

    @property
    def k(self) -> int:
        """Number of categories."""
        return int(self.means.shape[0])

    @property
    def d(self) -> int:
        """Dimension of a sample."""
        return int(self.means.shape[1])

    @property
    def stds(self) -> np.ndarray:
        """``(k, d)`` standard deviations."""
        return np.sqrt(self.variances)

    def log_likelihood(self, x: np.ndarray) -> np.ndarray:
        """``(m, k)`` ``-1/2 sum_i z^2`` of samples ``x`` ``(m, d)`` (the log of the unnormalised Gaussian)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        z2 = (x[:, None, :] - self.means[None]) ** 2 / self.variances[None]
        return -0.5 * z2.sum(axis=2)

    def log_match(self, x: np.ndarray) -> np.ndarray:
        """``(m, k)`` log of the match ``-1/(2d) sum_i z^2`` (per-dimension geometric mean)."""
        return self.log_likelihood(x) / max(self.d, 1)

    def log_choice(self, x: np.ndarray) -> np.ndarray:
        """``(m, k)`` log of the choice function (count-weighted likelihood, constant dropped)."""
        return (np.log(self.counts)[None] - 0.5 * np.log(self.variances).sum(axis=1)[None]
                + self.log_likelihood(x))

    def predict(self, x: np.ndarray, vigilance: float = 0.0) -> np.ndarray:
        """``(m,)`` the category with the largest choice among those matching at ``vigilance``; -1 if none."""
        lc = self.log_choice(x)
        lc = np.where(self.log_match(x) >= np.log(vigilance) if vigilance > 0 else True, lc, -np.inf)
        best = np.argmax(lc, axis=1)
        return np.where(np.isfinite(lc[np.arange(len(best)), best]), best, -1)


@dataclass(frozen=True)
class GaussianART:
    """Gaussian ART settings; :meth:`fit` clusters samples.

    Attributes:
        vigilance: ``rho`` in ``(0, 1]``: a sample joins a category only if
            ``exp(-1/(2d) sum z^2) >= rho`` (mean squared z-score at most
            ``-2 ln rho``). Higher gives more categories.
        gamma: initial standard deviation ``gamma > 0`` of a new category, in
            the units of the samples (the same in every dimension).
        sigma_min: floor on every learned standard deviation (units of the
            samples, ``0 <= sigma_min <= gamma``); 0 is Williamson's rule
            (a category of identical samples narrows as ``gamma / sqrt(n)``).
    """

    vigilance: float
    gamma: float
    sigma_min: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 < self.vigilance <= 1.0):
            raise MscriptError(f"Gaussian ART vigilance must be in (0, 1], got {self.vigilance}")
        if not (self.gamma > 0.0 and np.isfinite(self.gamma)):
            raise MscriptError(f"Gaussian ART gamma must be a positive number, got {self.gamma}")
        if not (0.0 <= self.sigma_min <= self.gamma):
            raise MscriptError(f"Gaussian ART sigma_min must be in [0, gamma], got {self.sigma_min}")

    def fit(self, x: np.ndarray) -> Clusters:
        """Cluster the rows of ``x`` ``(n, d)`` in order, one pass; ``n >= 1``."""
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[0] == 0:
            raise MscriptError(f"Gaussian ART needs an (n, d) array with n >= 1, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise MscriptError("Gaussian ART samples must be finite")
        n, d = x.shape
        log_rho = np.log(self.vigilance) * d  # the match's d-th root against rho
        var0 = self.gamma ** 2
        var_min = self.sigma_min ** 2
        # Preallocated category arrays; the first k rows are in use.
        mu = np.empty((n, d))
        var = np.empty((n, d))
        count = np.zeros(n)
        log_det = np.empty(n)  # 1/2 sum_i log var_ji, kept up to date
        labels = np.empty(n, dtype=np.int64)
        k = 0
        for t in range(n):
            xt = x[t]
            j = -1
            if k:
                z2 = ((xt - mu[:k]) ** 2 / var[:k]).sum(axis=1)
                log_lik = -0.5 * z2
                ok = log_lik >= log_rho
                if ok.any():
                    choice = np.where(ok, np.log(count[:k]) - log_det[:k] + log_lik, -np.inf)
                    j = int(np.argmax(choice))
            if j < 0:
                j = k
                k += 1
                mu[j] = xt
                var[j] = max(var0, var_min)
                count[j] = 1.0
            else:
                count[j] += 1.0
                r = 1.0 / count[j]
                mu[j] = (1.0 - r) * mu[j] + r * xt
                var[j] = np.maximum((1.0 - r) * var[j] + r * (xt - mu[j]) ** 2, var_min)
            log_det[j] = 0.5 * np.log(var[j]).sum()
            labels[t] = j
        return Clusters(means=_readonly(mu[:k]), variances=_readonly(var[:k]),
                        counts=_readonly(count[:k].astype(np.int64)), labels=_readonly(labels))
