"""The landmark segment map of thesis section 5.3.2 (Table 5.1).

A :class:`Route` is a list of :class:`Segment`; a segment has its initial turn ``alpha``
[rad], its length ``s`` [m] and its landmarks. A landmark is the tuple
``(e, k, u, v, f, g)`` of Table 5.1: descriptor ``e``, detection count ``k``, image
positions ``u`` and ``v`` (col, row) [px] at its first and last detection, and distances
``f`` and ``g`` [m] from the segment start at those moments.

Landmarks of a segment are stored as columns (one array per field) so that replay can
select and interpolate them with NumPy; :meth:`Segment.landmark` gives one tuple.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Landmark", "Route", "Segment"]


@dataclass(frozen=True)
class Landmark:
    """One landmark ``(e, k, u, v, f, g)`` (thesis Table 5.1).

    Attributes
    ----------
    e : ndarray of shape (D,)
        Descriptor: uint8 packed bits (BRIEF) or float32 (SIFT).
    k : int
        Number of images the landmark was detected in.
    u, v : ndarray of shape (2,), float32
        Image position (col, row) [px] at the first and the last detection.
    f, g : float
        Distance [m] from the segment start at the first and the last detection.
    """

    e: np.ndarray
    k: int
    u: np.ndarray
    v: np.ndarray
    f: float
    g: float


def _column(values: np.ndarray | Sequence, dtype: type, shape_tail: tuple[int, ...], name: str):
    arr = np.ascontiguousarray(np.asarray(values, dtype=dtype))
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        want = "(N" + "".join(f", {n}" for n in shape_tail) + ")"
        raise ValueError(f"{name} shape={arr.shape} must be {want}")
    return arr


@dataclass
class Segment:
    """A straight segment of a taught route.

    Attributes
    ----------
    alpha : float
        Initial turn [rad], counter-clockwise positive, measured by odometry while the
        operator turned the robot before this segment.
    s : float
        Segment length [m] (odometric distance travelled while learning it).
    descriptors : ndarray of shape (N, D)
        ``e`` of every landmark: uint8 packed bits or float32.
    k : ndarray of shape (N,), int32
    u, v : ndarray of shape (N, 2), float32
        (col, row) [px].
    f, g : ndarray of shape (N,), float64
        [m], with ``0 <= f <= g``.
    """

    alpha: float
    s: float
    descriptors: np.ndarray
    k: np.ndarray
    u: np.ndarray
    v: np.ndarray
    f: np.ndarray
    g: np.ndarray

    def __post_init__(self) -> None:
        desc = np.asarray(self.descriptors)
        if desc.ndim != 2:
            raise ValueError(f"descriptors shape={desc.shape} must be (N, D)")
        if desc.dtype != np.uint8 and desc.dtype != np.float32:
            raise ValueError(
                f"descriptors dtype={desc.dtype} must be uint8 (binary) or float32 (SIFT)"
            )
        self.descriptors = np.ascontiguousarray(desc)
        n = desc.shape[0]
        self.k = _column(self.k, np.int32, (), "k")
        self.u = _column(self.u, np.float32, (2,), "u")
        self.v = _column(self.v, np.float32, (2,), "v")
        self.f = _column(self.f, np.float64, (), "f")
        self.g = _column(self.g, np.float64, (), "g")
        for name in ("k", "u", "v", "f", "g"):
            if getattr(self, name).shape[0] != n:
                raise ValueError(
                    f"{name} has {getattr(self, name).shape[0]} rows but descriptors has {n}; "
                    "every landmark needs all of (e, k, u, v, f, g)"
                )
        self.alpha = float(self.alpha)
        self.s = float(self.s)
        if not np.isfinite(self.alpha) or not np.isfinite(self.s) or self.s < 0:
            raise ValueError(f"alpha={self.alpha}, s={self.s}: both finite and s >= 0")
        if n and (np.any(self.k < 1) or np.any(self.f > self.g) or np.any(self.f < 0)):
            raise ValueError("landmarks need k >= 1 and 0 <= f <= g")

    @classmethod
    def empty(cls, alpha: float, s: float, descriptor_size: int, binary: bool = True) -> Segment:
        """Return a segment with no landmarks."""
        dtype = np.uint8 if binary else np.float32
        return cls(
            alpha,
            s,
            np.zeros((0, descriptor_size), dtype),
            np.zeros(0, np.int32),
            np.zeros((0, 2), np.float32),
            np.zeros((0, 2), np.float32),
            np.zeros(0),
            np.zeros(0),
        )

    @classmethod
    def from_landmarks(
        cls,
        alpha: float,
        s: float,
        landmarks: Sequence[Landmark],
        descriptor_size: int,
        binary: bool = True,
    ) -> Segment:
        """Build a segment from landmark tuples."""
        if not landmarks:
            return cls.empty(alpha, s, descriptor_size, binary)
        return cls(
            alpha,
            s,
            np.stack([lm.e for lm in landmarks]),
            [lm.k for lm in landmarks],
            np.stack([lm.u for lm in landmarks]),
            np.stack([lm.v for lm in landmarks]),
            [lm.f for lm in landmarks],
            [lm.g for lm in landmarks],
        )

    def __len__(self) -> int:
        return int(self.descriptors.shape[0])

    @property
    def binary(self) -> bool:
        """True if descriptors are packed bits."""
        return self.descriptors.dtype == np.uint8

    def landmark(self, i: int) -> Landmark:
        """Return landmark ``i`` as an ``(e, k, u, v, f, g)`` tuple."""
        return Landmark(
            self.descriptors[i],
            int(self.k[i]),
            self.u[i],
            self.v[i],
            float(self.f[i]),
            float(self.g[i]),
        )

    def __iter__(self) -> Iterator[Landmark]:
        for i in range(len(self)):
            yield self.landmark(i)

    def equals(self, other: Segment) -> bool:
        """Exact equality of every field (the file-format round trip)."""
        return (
            self.alpha == other.alpha
            and self.s == other.s
            and self.descriptors.dtype == other.descriptors.dtype
            and all(
                np.array_equal(getattr(self, n), getattr(other, n))
                for n in ("descriptors", "k", "u", "v", "f", "g")
            )
        )


@dataclass
class Route:
    """A taught route: segments in driving order plus what replay needs to reuse them.

    Attributes
    ----------
    segments : list of Segment
    scheme : str
        Feature scheme the descriptors come from (``exanav.pipeline.landmarks.features``).
    image_size : tuple of int
        (width, height) [px] of the teaching camera.
    name : str
        Free text, e.g. the map name.
    """

    segments: list[Segment] = field(default_factory=list)
    scheme: str = "star-brief"
    image_size: tuple[int, int] = (320, 240)
    name: str = ""

    @property
    def length_m(self) -> float:
        """Sum of segment lengths [m]."""
        return float(sum(seg.s for seg in self.segments))

    @property
    def n_landmarks(self) -> int:
        """Total landmarks over all segments."""
        return sum(len(seg) for seg in self.segments)

    def equals(self, other: Route) -> bool:
        """Exact equality (the file-format round trip)."""
        return (
            self.scheme == other.scheme
            and tuple(self.image_size) == tuple(other.image_size)
            and self.name == other.name
            and len(self.segments) == len(other.segments)
            and all(a.equals(b) for a, b in zip(self.segments, other.segments, strict=True))
        )
