"""Pairwise floored Mahalanobis distances (eq. 4.3 with the floor of eq. 4.4), three ways.

:func:`pairwise_numpy` is the NumPy reference (one LAPACK ``eigh`` per pair, about 1-2.5
us each: 300 segments x 2 models and the ROI merging rounds cost ~2 ms on one CPU core,
against the 1.5 ms budget of a whole frame on a GPU). :func:`pairwise_closed_form` is
the same distance without any eigenvector, vectorised over all pairs (what the follower
uses on every device: the tables are small and already on the host).
:class:`WarpPairwise` runs the reference arithmetic as one Warp launch (``wp.eig3``), for
tables too large for the host.

Both take ``(mean_a (Na, 3), cov_a (Na, 3, 3), mean_b (Nb, 3), cov_b (Nb, 3, 3), floor,
min_saturation_for_hue)`` and return ``(Na, Nb)`` float64.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from kernels.device import init, resolve_device
from pipeline.path_following import _mahalanobis_kernels as _k
from pipeline.path_following.model import check_floor, hsv_difference, pairwise_mahalanobis_sq

__all__ = ["WarpPairwise", "pairwise_closed_form", "pairwise_host", "pairwise_numpy"]


def _check(mean: np.ndarray, cov: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    m = np.ascontiguousarray(mean, dtype=np.float64)
    c = np.ascontiguousarray(cov, dtype=np.float64)
    if m.ndim != 2 or m.shape[1] != 3 or c.shape != (m.shape[0], 3, 3):
        raise ValueError(
            f"mean_{name} {m.shape} and cov_{name} {c.shape} must be (N, 3) and (N, 3, 3)"
        )
    return m, c


#: The NumPy reference back end (an alias of :func:`.model.pairwise_mahalanobis_sq`).
pairwise_numpy = pairwise_mahalanobis_sq


_TINY = 1e-300


def _clamp_dd1(a: np.ndarray, b: np.ndarray, a1: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """First divided difference ``f[a, b]`` of ``f(x) = 1 - 1/max(x, 1)``, ``a >= b``.

    ``a1, b1 = max(a, 1), max(b, 1)``. ``f(a) - f(b) = (a1 - b1) / (a1 b1)`` and
    ``(a1 - b1) / (a - b)`` is 1 above the clamp, so no difference of close numbers is
    divided by a small one where it matters.
    """
    ratio = np.where(b > 1.0, 1.0, (a1 - b1) / np.maximum(a - b, _TINY))
    return ratio / (a1 * b1)


def pairwise_closed_form(
    mean_a: np.ndarray,
    cov_a: np.ndarray,
    mean_b: np.ndarray,
    cov_b: np.ndarray,
    floor: tuple[float, float, float],
    min_saturation_for_hue: float = 0.0,
) -> np.ndarray:
    """Return the ``(Na, Nb)`` floored squared Mahalanobis distances, without ``eigh``.

    The same distance as :func:`pairwise_numpy`. In floor units (``A = R^-1 S R^-1``,
    ``y = R^-1 d``, ``R = diag(sqrt(T))``) the reference sums
    ``(v_i . y)^2 / max(lambda_i, 1)`` over the eigenpairs of ``A``; that is
    ``|y|^2 - y^T f(A) y`` with ``f(x) = 1 - 1/max(x, 1)``. The eigenvalues come in closed
    form (the trigonometric solution of the characteristic cubic) and ``f(A)`` from them by
    Newton's divided differences::

        f(A) = f[l1] I + f[l1, l2] (A - l1 I) + f[l1, l2, l3] (A - l1 I)(A - l2 I)

    (``l1 >= l2 >= l3``), each divided difference in a form without cancellation on
    either side of the clamp (``1/(ab)`` and ``-1/(abc)`` above it, 0 below), so repeated
    eigenvalues (zero covariances of one-pixel segments) need no special case. Agrees with
    the reference to ~1e-12 relative.

    Parameters and the result are those of :func:`pairwise_numpy`.
    """
    ma, ca = _check(mean_a, cov_a, "a")
    mb, cb = _check(mean_b, cov_b, "b")
    t = check_floor(floor)
    na, nb = ma.shape[0], mb.shape[0]
    if na == 0 or nb == 0:
        return np.zeros((na, nb), dtype=np.float64)
    r = np.sqrt(t)
    # Differences in floor units, hue on the circle and scaled for grey.
    y = hsv_difference(ma[:, None], mb[None], min_saturation_for_hue) / r
    y0, y1, y2 = y[..., 0], y[..., 1], y[..., 2]
    # The six entries of the symmetrised A = (cov_a + cov_b) in floor units.
    scale = 1.0 / (r[:, None] * r[None, :])
    sa = 0.5 * (ca + np.swapaxes(ca, 1, 2)) * scale
    sb = 0.5 * (cb + np.swapaxes(cb, 1, 2)) * scale
    a00 = sa[:, None, 0, 0] + sb[None, :, 0, 0]
    a11 = sa[:, None, 1, 1] + sb[None, :, 1, 1]
    a22 = sa[:, None, 2, 2] + sb[None, :, 2, 2]
    a01 = sa[:, None, 0, 1] + sb[None, :, 0, 1]
    a02 = sa[:, None, 0, 2] + sb[None, :, 0, 2]
    a12 = sa[:, None, 1, 2] + sb[None, :, 1, 2]
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = (b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6.0
    p = np.sqrt(p2)
    det_b = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
             + a02 * (a01 * a12 - b11 * a02))  # fmt: skip
    half = det_b / np.maximum(2.0 * p2 * p, _TINY)
    phi = np.arccos(np.clip(half, -1.0, 1.0)) / 3.0
    l1 = q + 2.0 * p * np.cos(phi)
    l3 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    l2 = np.clip(3.0 * q - l1 - l3, l3, l1)  # rounding can put it a hair outside
    u0 = a00 * y0 + a01 * y1 + a02 * y2
    u1 = a01 * y0 + a11 * y1 + a12 * y2
    u2 = a02 * y0 + a12 * y1 + a22 * y2
    yy = y0 * y0 + y1 * y1 + y2 * y2
    yay = y0 * u0 + y1 * u1 + y2 * u2
    uu = u0 * u0 + u1 * u1 + u2 * u2
    m1, m2, m3 = np.maximum(l1, 1.0), np.maximum(l2, 1.0), np.maximum(l3, 1.0)
    f1 = 1.0 - 1.0 / m1
    f12 = _clamp_dd1(l1, l2, m1, m2)
    f23 = _clamp_dd1(l2, l3, m2, m3)
    f123 = np.where(l3 > 1.0, -1.0 / (m1 * m2 * m3), (f12 - f23) / np.maximum(l1 - l3, _TINY))
    quad = f1 * yy + f12 * (yay - l1 * yy) + f123 * (uu - (l1 + l2) * yay + l1 * l2 * yy)
    return np.maximum(yy - quad, 0.0)


#: Below this many pairs :func:`pairwise_host` uses the reference: its fixed cost is lower.
HOST_CLOSED_FORM_MIN_PAIRS = 48


def pairwise_host(
    mean_a: np.ndarray,
    cov_a: np.ndarray,
    mean_b: np.ndarray,
    cov_b: np.ndarray,
    floor: tuple[float, float, float],
    min_saturation_for_hue: float = 0.0,
) -> np.ndarray:
    """Return distances by the reference for a handful of pairs, else in closed form.

    The two agree to ~1e-12 relative (tests), so the switch changes no decision but
    float ties. Parameters and the result are those of :func:`pairwise_numpy`.
    """
    if np.shape(mean_a)[0] * np.shape(mean_b)[0] < HOST_CLOSED_FORM_MIN_PAIRS:
        return pairwise_numpy(mean_a, cov_a, mean_b, cov_b, floor, min_saturation_for_hue)
    return pairwise_closed_form(mean_a, cov_a, mean_b, cov_b, floor, min_saturation_for_hue)


class WarpPairwise:
    """Pairwise distances on a Warp device (see the module notes).

    Parameters
    ----------
    device : str, optional
        Warp device (default: :func:`kernels.device.resolve_device`).
    min_pairs : int
        Fewer pairs than this are computed with the NumPy reference instead: for the
        handful of ROI segments being merged, array transfers and a launch cost more
        than the arithmetic. The two agree to ~1e-12 relative.
    """

    def __init__(self, device: str | None = None, *, min_pairs: int = 256) -> None:
        init()
        self.device = resolve_device(device)
        if min_pairs < 0:
            raise ValueError(f"min_pairs={min_pairs} must be >= 0")
        self.min_pairs = int(min_pairs)
        self._cpu = self.device == "cpu"

    def __call__(
        self,
        mean_a: np.ndarray,
        cov_a: np.ndarray,
        mean_b: np.ndarray,
        cov_b: np.ndarray,
        floor: tuple[float, float, float],
        min_saturation_for_hue: float = 0.0,
    ) -> np.ndarray:
        """Return the ``(Na, Nb)`` floored squared Mahalanobis distances."""
        ma, ca = _check(mean_a, cov_a, "a")
        mb, cb = _check(mean_b, cov_b, "b")
        t = check_floor(floor)  # a kernel cannot raise: check here
        na, nb = ma.shape[0], mb.shape[0]
        if na == 0 or nb == 0:
            return np.zeros((na, nb), dtype=np.float64)
        if na * nb < self.min_pairs:
            return pairwise_mahalanobis_sq(ma, ca, mb, cb, floor, min_saturation_for_hue)
        a = np.ascontiguousarray(np.concatenate([ma, ca.reshape(na, 9)], axis=1))
        b = np.ascontiguousarray(np.concatenate([mb, cb.reshape(nb, 9)], axis=1))
        dev = self.device
        if self._cpu:  # share host memory: no copies, no allocations in Warp
            result = np.empty((na, nb), dtype=np.float64)
            a_dev = wp.array(a, dtype=wp.float64, device=dev, copy=False)
            b_dev = wp.array(b, dtype=wp.float64, device=dev, copy=False)
            out = wp.array(result, dtype=wp.float64, device=dev, copy=False)
        else:
            a_dev = wp.array(a, dtype=wp.float64, device=dev)
            b_dev = wp.array(b, dtype=wp.float64, device=dev)
            out = wp.empty((na, nb), dtype=wp.float64, device=dev)
        wp.launch(
            _k.pairwise_mahalanobis,
            dim=(na, nb),
            inputs=[
                a_dev,
                b_dev,
                wp.vec3d(*(float(f) for f in t)),
                wp.float64(min_saturation_for_hue),
            ],
            outputs=[out],
            device=dev,
        )
        return result if self._cpu else out.numpy()
