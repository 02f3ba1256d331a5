"""Binary descriptor matching on the device: two nearest neighbours by Hamming distance.

Descriptors (BRIEF, ORB, BRISK) are packed bits, ``(N, D)`` uint8. They are zero-padded to
a multiple of 8 bytes and viewed as 64-bit words, so one distance is ``D / 8`` XORs and
population counts. One thread handles one query row and scans the whole train set, which
keeps large maps on the GPU; the CPU backend runs the same source.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from exanav.kernels.device import init, resolve_device

__all__ = ["HammingIndex", "Knn2", "knn2_hamming", "pack_words"]


@dataclass(frozen=True)
class Knn2:
    """The two nearest train rows of each query row.

    Attributes
    ----------
    idx1, idx2 : ndarray of shape (N,), int32
        Index of the nearest and second nearest train row; -1 when the train set has
        fewer than 1 (resp. 2) rows.
    dist1, dist2 : ndarray of shape (N,), int32
        Their Hamming distances in bits; ``2**31 - 1`` where the index is -1.
    """

    idx1: np.ndarray
    dist1: np.ndarray
    idx2: np.ndarray
    dist2: np.ndarray


def pack_words(descriptors: np.ndarray, name: str = "descriptors") -> np.ndarray:
    """Return ``(N, D)`` uint8 descriptors as ``(N, ceil(D / 8))`` uint64 words.

    Zero padding does not change Hamming distances between equally padded rows.

    Raises
    ------
    ValueError
        If ``descriptors`` is not a 2-D uint8 array.
    """
    desc = np.asarray(descriptors)
    if desc.ndim != 2 or desc.dtype != np.uint8:
        raise ValueError(
            f"{name} must be a 2-D uint8 array of packed bits (N, D); got shape "
            f"{desc.shape} dtype {desc.dtype} (float descriptors such as SIFT use L2 matching)"
        )
    n, d = desc.shape
    words = -(-d // 8)
    padded = np.zeros((n, words * 8), dtype=np.uint8)
    padded[:, :d] = desc
    return padded.view(np.uint64).reshape(n, max(words, 0))


class HammingIndex:
    """Train descriptors uploaded once to a device, queried many times.

    Use it for a large map that stays on the GPU while frames come and go.

    Parameters
    ----------
    train : ndarray of shape (M, D), uint8
        Packed binary descriptors.
    device : str, optional
        Warp device; None resolves as in :func:`exanav.kernels.device.resolve_device`.
    """

    def __init__(self, train: np.ndarray, *, device: str | None = None) -> None:
        words = pack_words(train, "train")
        init()
        self.device = resolve_device(device)
        self.descriptor_bytes = int(np.asarray(train).shape[1])
        self.size = int(words.shape[0])
        self.n_words = int(words.shape[1])
        self._train = wp.array(words, dtype=wp.uint64, device=self.device) if self.size else None

    def knn2(self, query: np.ndarray) -> Knn2:
        """Two nearest train rows of every ``query`` row (see :func:`knn2_hamming`)."""
        qa = pack_words(query, "query")
        if np.asarray(query).shape[1] != self.descriptor_bytes:
            raise ValueError(
                f"query has {np.asarray(query).shape[1]}-byte descriptors but train has "
                f"{self.descriptor_bytes}; extract both with the same feature scheme"
            )
        n = qa.shape[0]
        if n == 0 or self._train is None:
            idx = np.full(n, -1, np.int32)
            dist = np.full(n, np.iinfo(np.int32).max, np.int32)
            return Knn2(idx, dist, idx.copy(), dist.copy())
        from exanav.kernels import _hamming_kernels as k

        with wp.ScopedDevice(self.device):
            a = wp.array(qa, dtype=wp.uint64)
            idx1 = wp.empty(n, dtype=wp.int32)
            dist1 = wp.empty(n, dtype=wp.int32)
            idx2 = wp.empty(n, dtype=wp.int32)
            dist2 = wp.empty(n, dtype=wp.int32)
            wp.launch(
                k.knn2_hamming,
                dim=n,
                inputs=[a, self._train, self.n_words],
                outputs=[idx1, dist1, idx2, dist2],
            )
            return Knn2(idx1.numpy(), dist1.numpy(), idx2.numpy(), dist2.numpy())


def knn2_hamming(query: np.ndarray, train: np.ndarray, *, device: str | None = None) -> Knn2:
    """Find the two nearest ``train`` descriptors of every ``query`` descriptor.

    Parameters
    ----------
    query : ndarray of shape (N, D), uint8
        Packed binary descriptors.
    train : ndarray of shape (M, D), uint8
        Packed binary descriptors with the same D.
    device : str, optional
        Warp device (``"cpu"``, ``"cuda:0"``); None resolves as in
        :func:`exanav.kernels.device.resolve_device`.

    Returns
    -------
    Knn2

    Raises
    ------
    ValueError
        If the arrays are not 2-D uint8 or their descriptor lengths differ.

    Notes
    -----
    Ties are broken towards the lower train index, matching OpenCV's
    ``BFMatcher(NORM_HAMMING).knnMatch(query, train, k=2)``.
    """
    return HammingIndex(train, device=device).knn2(query)
