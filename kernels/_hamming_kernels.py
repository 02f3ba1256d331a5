"""Warp kernels for binary descriptor matching; wrapped by :mod:`exanav.kernels.hamming`."""

# Warp needs typed constructors (int(0)) for variables mutated inside dynamic loops:
# a bare literal is a constant to Warp and cannot be reassigned there.
# ruff: noqa: UP018, RUF046

import warp as wp

wp.set_module_options({"enable_backward": False})

# larger than any Hamming distance of a descriptor of up to 2**24 words
NO_DISTANCE = wp.constant(2147483647)


@wp.func
def hamming_rows(
    a: wp.array2d[wp.uint64], i: int, b: wp.array2d[wp.uint64], j: int, n_words: int
) -> int:
    """Hamming distance between row ``i`` of ``a`` and row ``j`` of ``b``."""
    d = int(0)
    for w in range(n_words):
        d += int(wp.bit_count(a[i, w] ^ b[j, w]))
    return d


@wp.kernel
def knn2_hamming(
    a: wp.array2d[wp.uint64],
    b: wp.array2d[wp.uint64],
    n_words: int,
    idx1: wp.array[wp.int32],
    dist1: wp.array[wp.int32],
    idx2: wp.array[wp.int32],
    dist2: wp.array[wp.int32],
):
    """Two nearest rows of ``b`` for each row ``i`` of ``a`` (one thread per row of ``a``).

    Rows of ``b`` are scanned in order and replace a neighbour only when strictly closer,
    so on ties the lower index ranks first, as in OpenCV's ``batchDistance``.
    """
    i = wp.tid()
    best1 = int(NO_DISTANCE)
    best2 = int(NO_DISTANCE)
    j1 = int(-1)
    j2 = int(-1)
    for j in range(b.shape[0]):
        d = hamming_rows(a, i, b, j, n_words)
        if d < best1:
            best2 = best1
            j2 = j1
            best1 = d
            j1 = j
        elif d < best2:
            best2 = d
            j2 = j
    idx1[i] = j1
    dist1[i] = best1
    idx2[i] = j2
    dist2[i] = best2
