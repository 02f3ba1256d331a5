"""Median selection networks for the median blur kernels (a development tool, pure Python).

A comparator network that sorts n values is Batcher's odd-even merge sort on the next
power of two, with every comparator that touches a padding wire (holding +inf) removed.
Working backwards from the middle output wire we keep only the comparators, and of each
only the min or max half, that can influence the median: 9 values take 24 comparators
(40 min/max operations), 25 values 113 comparators (202 operations). By the 0-1 principle
a network selects the median of all inputs iff it does so on all 2**n binary inputs; the
tests check this exhaustively.

:func:`emit_median_func` writes the Warp source of the generated ``median25`` block in
``kernels/_filters_kernels.py`` (the 3x3 median uses sorted columns instead, which is
cheaper than the 9-value network); a test regenerates it and compares with the file, so edit
this module and paste its output rather than editing the block by hand.
"""

from __future__ import annotations

__all__ = ["batcher_network", "emit_median_func", "median_network"]


def batcher_network(n: int) -> list[tuple[int, int]]:
    """Return the comparators (low, high wire) of a network sorting ``n`` values ascending.

    Parameters
    ----------
    n : int
        Number of values, >= 1.

    Returns
    -------
    list of (int, int)
        Comparators in execution order; each puts the min on the first wire.
    """
    if n < 1:
        raise ValueError(f"n={n} must be >= 1")
    size = 1
    while size < n:
        size *= 2
    comps = []
    p = 1
    while p < size:
        k = p
        while k >= 1:
            for j in range(k % p, size - k, 2 * k):
                for i in range(min(k, size - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p):
                        comps.append((i + j, i + j + k))
            k //= 2
        p *= 2
    return [(a, b) for a, b in comps if b < n]


def median_network(n: int) -> list[tuple[int, int, bool, bool]]:
    """Return the comparators of :func:`batcher_network` that reach output wire ``n // 2``.

    Parameters
    ----------
    n : int
        Number of values (odd, so the median is one of them).

    Returns
    -------
    list of (a, b, keep_min, keep_max)
        ``keep_min``: wire ``a`` must receive ``min(a, b)``; ``keep_max``: wire ``b`` must
        receive ``max(a, b)``. At least one is True.
    """
    if n < 1 or n % 2 == 0:
        raise ValueError(f"n={n} must be odd and >= 1 so that the median is one of the values")
    need = {n // 2}
    kept = []
    for a, b in reversed(batcher_network(n)):
        keep_min, keep_max = a in need, b in need
        if keep_min or keep_max:
            kept.append((a, b, keep_min, keep_max))
            need |= {a, b}
    kept.reverse()
    return kept


def emit_median_func(n: int) -> str:
    """Warp source of ``@wp.func median{n}(p0, ..., p{n-1}: int) -> int``."""
    lines = ["@wp.func", f"def median{n}("]
    for start in range(0, n, 5):
        lines.append("    " + " ".join(f"p{k}: int," for k in range(start, min(start + 5, n))))
    lines += [
        ") -> int:",
        f'    """Median of {n} ints by a pruned Batcher selection network (generated)."""',
    ]
    for a, b, keep_min, keep_max in median_network(n):
        if keep_min and keep_max:
            lines.append(f"    t = wp.min(p{a}, p{b})")
            lines.append(f"    p{b} = wp.max(p{a}, p{b})")
            lines.append(f"    p{a} = t")
        elif keep_min:
            lines.append(f"    p{a} = wp.min(p{a}, p{b})")
        else:
            lines.append(f"    p{b} = wp.max(p{a}, p{b})")
    lines.append(f"    return p{n // 2}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # regenerate: python -m exanav.kernels._median_network
    import sys

    sys.stdout.write(emit_median_func(25))
