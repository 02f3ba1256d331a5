"""Warp kernels of the per-segment features and the online classifier.

Wrapped by :mod:`exanav.kernels.segment_features`.

Every per-pixel sum is an integer atomic (counts, colour sums, gradient sums, row and
column sums) or an integer min/max (bounding boxes), so the sums are exact and the same
in every order and on every device. Everything in floating point runs either one thread
per segment (the features, the decisions) or in one thread that walks the training set
in a fixed order (the training), so no floating-point result depends on thread order.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

# columns of the int32 sums table
S_COUNT = wp.constant(0)
S_R = wp.constant(1)
S_GRAD = wp.constant(4)
S_ROW = wp.constant(5)
S_COL = wp.constant(6)
S_RMIN = wp.constant(7)
S_RMAX = wp.constant(8)
S_CMIN = wp.constant(9)
S_CMAX = wp.constant(10)
N_SUMS = 11

# features (columns 0..N_FEATURES-1 of the table), then bookkeeping columns
N_FEATURES = 10
F_ROW = wp.constant(5)
COL_COUNT = wp.constant(10)
COL_BORDER = wp.constant(11)
COL_TOP = wp.constant(12)
N_COLUMNS = 13
# model layout: bias, N_FEATURES weights, N_FEATURES means, N_FEATURES scales
N_MODEL = 1 + 3 * N_FEATURES
NF = wp.constant(N_FEATURES)
NP = wp.constant(N_FEATURES + 1)

BIG = wp.constant(2147483647)


@wp.struct
class OnlineParams:
    """Per-frame parameters of the training and the decisions (staged from the host).

    ``use`` holds one flag per feature (1: the feature takes part, 0: it is ignored).
    """

    ridge: wp.float64
    iterations: wp.int32
    negative_rows: wp.float64
    pixel_weights: wp.int32
    threshold: wp.float64
    use: wp.types.vector(length=10, dtype=wp.int32)


@wp.func
def intensity(rgb: wp.array3d[wp.uint8], i: int, j: int) -> int:
    """R + G + B of pixel (i, j), 0..765."""
    return int(rgb[i, j, 0]) + int(rgb[i, j, 1]) + int(rgb[i, j, 2])


@wp.func
def gradient_l1(rgb: wp.array3d[wp.uint8], i: int, j: int) -> int:
    """|dI/dcol| + |dI/drow| of the intensity by central differences, clamped at the borders."""
    h = rgb.shape[0]
    w = rgb.shape[1]
    gx = intensity(rgb, i, wp.min(j + 1, w - 1)) - intensity(rgb, i, wp.max(j - 1, 0))
    gy = intensity(rgb, wp.min(i + 1, h - 1), j) - intensity(rgb, wp.max(i - 1, 0), j)
    return wp.abs(gx) + wp.abs(gy)


@wp.kernel
def reset_sums(sums: wp.array2d[wp.int32]):
    """Zero the sums of label ``k`` and open its bounding box (min = BIG, max = -1)."""
    k = wp.tid()
    for c in range(S_RMIN):
        sums[k, c] = 0
    sums[k, S_RMIN] = BIG
    sums[k, S_RMAX] = -1
    sums[k, S_CMIN] = BIG
    sums[k, S_CMAX] = -1


@wp.kernel
def feature_sums(
    rgb: wp.array3d[wp.uint8],
    labels: wp.array2d[wp.int32],
    n_labels: wp.array[wp.int32],
    chunk: int,
    sums: wp.array2d[wp.int32],
):
    """Per label: pixels, R, G, B sums, gradient sum, row and column sums, bounding box.

    Thread ``(i, t)`` walks columns ``t * chunk`` up to the next chunk of row ``i`` and
    flushes a run of one label with integer atomics when the label changes, so a segment
    costs a few atomics per row. Labels outside ``[0, K)`` are skipped.
    """
    i, t = wp.tid()
    w = labels.shape[1]
    k = n_labels[0]
    start = t * chunk
    stop = wp.min(start + chunk, w)
    current = labels[i, start]
    first = start
    n = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    r = int(0)  # noqa: UP018, RUF046
    g = int(0)  # noqa: UP018, RUF046
    b = int(0)  # noqa: UP018, RUF046
    grad = int(0)  # noqa: UP018, RUF046
    cols = int(0)  # noqa: UP018, RUF046
    for j in range(start, stop + 1):
        lab = int(-1)  # noqa: UP018, RUF046 - Warp: an int variable, not a literal
        if j < stop:
            lab = labels[i, j]
        if lab != current:
            if current >= 0 and current < k:
                wp.atomic_add(sums, current, S_COUNT, n)
                wp.atomic_add(sums, current, S_R, r)
                wp.atomic_add(sums, current, S_R + 1, g)
                wp.atomic_add(sums, current, S_R + 2, b)
                wp.atomic_add(sums, current, S_GRAD, grad)
                wp.atomic_add(sums, current, S_ROW, n * i)
                wp.atomic_add(sums, current, S_COL, cols)
                wp.atomic_min(sums, current, S_RMIN, i)
                wp.atomic_max(sums, current, S_RMAX, i)
                wp.atomic_min(sums, current, S_CMIN, first)
                wp.atomic_max(sums, current, S_CMAX, j - 1)
            current = lab
            first = j
            n = 0
            r = 0
            g = 0
            b = 0
            grad = 0
            cols = 0
        if j < stop:
            n += 1
            r += int(rgb[i, j, 0])
            g += int(rgb[i, j, 1])
            b += int(rgb[i, j, 2])
            grad += gradient_l1(rgb, i, j)
            cols += j


@wp.kernel
def finalize_features(
    sums: wp.array2d[wp.int32],
    n_labels: wp.array[wp.int32],
    roi_col: wp.float64,
    rows: int,
    width: int,
    table: wp.array2d[wp.float64],
):
    """Turn label ``k``'s sums into its features (see :mod:`exanav.kernels.segment_features`).

    An unused label (no pixels) gets a row of zeros.
    """
    k = wp.tid()
    if k >= n_labels[0]:
        return
    zero = wp.float64(0.0)
    for c in range(N_COLUMNS):
        table[k, c] = zero
    n = sums[k, S_COUNT]
    if n == 0:
        return
    nf = wp.float64(n)
    r = wp.float64(sums[k, S_R])
    g = wp.float64(sums[k, S_R + 1])
    b = wp.float64(sums[k, S_R + 2])
    total = r + g + b
    one = wp.float64(1.0)
    cr = one / wp.float64(3.0)
    cg = cr
    if total > zero:
        cr = r / total
        cg = g / total
    mean_i = total / nf  # 0..765
    hi = wp.max(r, wp.max(g, b))
    lo = wp.min(r, wp.min(g, b))
    sat = zero
    if hi > zero:
        sat = (hi - lo) / hi
    rmin = sums[k, S_RMIN]
    rmax = sums[k, S_RMAX]
    cmin = sums[k, S_CMIN]
    cmax = sums[k, S_CMAX]
    bw = wp.float64(cmax - cmin + 1)
    bh = wp.float64(rmax - rmin + 1)
    half = wp.float64(0.5) * wp.float64(width)
    table[k, 0] = cr
    table[k, 1] = cg
    table[k, 2] = mean_i / wp.float64(765.0)
    table[k, 3] = sat
    # intensity-normalised texture: a shadow scales both the gradient and the intensity
    table[k, 4] = (wp.float64(sums[k, S_GRAD]) / nf) / (mean_i + wp.float64(24.0))
    table[k, 5] = (wp.float64(sums[k, S_ROW]) / nf) / wp.float64(wp.max(rows - 1, 1))
    table[k, 6] = wp.abs(wp.float64(sums[k, S_COL]) / nf - roi_col) / half
    table[k, 7] = nf / (wp.float64(rows) * wp.float64(width))
    table[k, 8] = wp.log(bw / bh)
    table[k, 9] = nf / (bw * bh)
    table[k, COL_COUNT] = nf
    border = zero
    if cmin == 0 or cmax == width - 1:
        border = one
    table[k, COL_BORDER] = border
    top = zero
    if rmin == 0:
        top = one
    table[k, COL_TOP] = top


@wp.kernel
def label_negatives(
    table: wp.array2d[wp.float64],
    n_labels: wp.array[wp.int32],
    params: wp.array[OnlineParams],
    exclude: wp.array[wp.uint8],
    target: wp.array[wp.int32],
):
    """Set ``target[k]`` = 0 for a negative (a side-border segment of the upper crop).

    A negative is not a positive, not excluded, lies in the crop's upper part and its
    bounding box touches the left or right border. The upper part is a centroid row
    above ``negative_rows`` of the crop's height: far from the ROI, and where a path seen
    from on it has narrowed away from the borders.
    ``exclude[k]`` != 0 keeps segment ``k`` out (the follower excludes what equation 4.3
    already calls path: a floor as wide as the crop). Labels without pixels stay out.
    """
    k = wp.tid()
    if k >= n_labels[0]:
        return
    if target[k] == 1 or table[k, COL_COUNT] <= wp.float64(0.0) or exclude[k] != wp.uint8(0):
        return
    if table[k, COL_BORDER] > wp.float64(0.0) and table[k, F_ROW] < params[0].negative_rows:
        target[k] = 0


@wp.func
def sigmoid(x: wp.float64) -> wp.float64:
    """Logistic function, evaluated on the side where exp cannot overflow."""
    one = wp.float64(1.0)
    if x >= wp.float64(0.0):
        return one / (one + wp.exp(-x))
    e = wp.exp(x)
    return e / (one + e)


@wp.func
def standardised(
    table: wp.array2d[wp.float64], k: int, f: int, model: wp.array[wp.float64], use: int
) -> wp.float64:
    """Feature ``f`` of segment ``k`` in the training set's units (0 when unused)."""
    if use == 0:
        return wp.float64(0.0)
    return (table[k, f] - model[1 + NF + f]) / model[1 + 2 * NF + f]


@wp.func
def score(
    table: wp.array2d[wp.float64], k: int, model: wp.array[wp.float64], p: OnlineParams
) -> wp.float64:
    """Linear score (log-odds of path) of segment ``k``."""
    s = model[0]
    for f in range(NF):
        s += model[1 + f] * standardised(table, k, f, model, p.use[f])
    return s


@wp.func
def sample_mass(table: wp.array2d[wp.float64], k: int, p: OnlineParams) -> wp.float64:
    """Weight of segment ``k`` within its class before normalisation: 1, or its pixels."""
    if p.pixel_weights != 0:
        return table[k, COL_COUNT]
    return wp.float64(1.0)


@wp.func
def newton_step(hess: wp.array2d[wp.float64], grad: wp.array[wp.float64],
                model: wp.array[wp.float64]):  # fmt: skip
    """Solve ``H d = g`` by Cholesky (in place, in the lower triangle) and step ``-d``."""
    tiny = wp.float64(1.0e-9)
    for a in range(NP):
        for c in range(a + 1):
            s = hess[a, c]
            for m in range(c):
                s -= hess[a, m] * hess[c, m]
            if a == c:
                hess[a, a] = wp.sqrt(wp.max(s, tiny))
            else:
                hess[a, c] = s / hess[c, c]
    # solve L y = g, then L^T d = y
    for a in range(NP):
        s = grad[a]
        for m in range(a):
            s -= hess[a, m] * grad[m]
        grad[a] = s / hess[a, a]
    for step in range(NP):
        a = NP - 1 - step
        s = grad[a]
        for m in range(a + 1, NP):
            s -= hess[m, a] * grad[m]
        grad[a] = s / hess[a, a]
    for a in range(NP):
        model[a] = model[a] - grad[a]


@wp.func
def trained(masses: wp.array[wp.float64]) -> bool:
    """Return whether the training set has both classes (else the model stays untrained)."""
    return masses[0] > wp.float64(0.0) and masses[1] > wp.float64(0.0)


@wp.kernel
def train_masses(
    table: wp.array2d[wp.float64],
    target: wp.array[wp.int32],
    n_labels: wp.array[wp.int32],
    params: wp.array[OnlineParams],
    masses: wp.array[wp.float64],
    counts: wp.array[wp.int32],
):
    """Thread j (of 4): the positives, the negatives, the positives' and the negatives' mass.

    ``target[k]`` is 1 (path), 0 (not path) or -1 (not in the training set); each sum runs
    over the segments in order. ``counts`` gets (positives, negatives).
    """
    j = wp.tid()
    p = params[0]
    s = wp.float64(0.0)
    for k in range(n_labels[0]):
        t = target[k]
        if t == 1 - j % 2 and t >= 0:
            if j < 2:
                s += wp.float64(1.0)
            else:
                s += sample_mass(table, k, p)
    masses[j] = s
    if j < 2:
        counts[j] = int(s)


@wp.kernel
def train_standardise(
    table: wp.array2d[wp.float64],
    target: wp.array[wp.int32],
    n_labels: wp.array[wp.int32],
    params: wp.array[OnlineParams],
    masses: wp.array[wp.float64],
    model: wp.array[wp.float64],
):
    """Thread f (of NF): clear feature f's weight; its class-balanced mean and deviation.

    Each class weighs 1 in total (its segments equally, or by their pixels). Without
    both classes the mean is 0 and the scale 1. Thread 0 also clears the bias.
    """
    f = wp.tid()
    zero = wp.float64(0.0)
    if f == 0:
        model[0] = zero
    model[1 + f] = zero
    model[1 + NF + f] = zero
    model[1 + 2 * NF + f] = wp.float64(1.0)
    if not trained(masses):
        return
    p = params[0]
    w_pos = wp.float64(1.0) / masses[2]
    w_neg = wp.float64(1.0) / masses[3]
    total = wp.float64(2.0)
    k_all = n_labels[0]
    s = zero
    for k in range(k_all):
        if target[k] == 1:
            s += w_pos * sample_mass(table, k, p) * table[k, f]
        elif target[k] == 0:
            s += w_neg * sample_mass(table, k, p) * table[k, f]
    mean = s / total
    v = zero
    for k in range(k_all):
        d = table[k, f] - mean
        if target[k] == 1:
            v += w_pos * sample_mass(table, k, p) * d * d
        elif target[k] == 0:
            v += w_neg * sample_mass(table, k, p) * d * d
    model[1 + NF + f] = mean
    model[1 + 2 * NF + f] = wp.sqrt(v / total) + wp.float64(1.0e-3)


@wp.kernel
def train_terms(
    table: wp.array2d[wp.float64],
    target: wp.array[wp.int32],
    n_labels: wp.array[wp.int32],
    params: wp.array[OnlineParams],
    masses: wp.array[wp.float64],
    model: wp.array[wp.float64],
    terms: wp.array2d[wp.float64],
):
    """Thread k: segment k's terms of the Newton system at ``model`` (training set only).

    ``terms[k]`` = (r, h, z_0 .. z_NF): the weighted residual ``w (q - y)``, the weighted
    curvature ``w max(q (1 - q), 1e-9)`` and the standardised features with ``z_0 = 1``.
    """
    k = wp.tid()
    if k >= n_labels[0] or not trained(masses):
        return
    t = target[k]
    if t < 0:
        return
    p = params[0]
    one = wp.float64(1.0)
    wk = wp.float64(1.0) / masses[3] * sample_mass(table, k, p)
    y = wp.float64(0.0)
    if t == 1:
        wk = wp.float64(1.0) / masses[2] * sample_mass(table, k, p)
        y = one
    q = sigmoid(score(table, k, model, p))
    terms[k, 0] = wk * (q - y)
    terms[k, 1] = wk * wp.max(q * (one - q), wp.float64(1.0e-9))
    terms[k, 2] = one
    for a in range(1, NP):
        terms[k, 2 + a] = standardised(table, k, a - 1, model, p.use[a - 1])


@wp.kernel
def train_sums(
    target: wp.array[wp.int32],
    n_labels: wp.array[wp.int32],
    masses: wp.array[wp.float64],
    terms: wp.array2d[wp.float64],
    hess: wp.array2d[wp.float64],
    grad: wp.array[wp.float64],
):
    """Thread e: ``grad[e]`` (e < NP), else one lower-triangle entry of the Hessian.

    Each entry sums the segments' terms in their order, so the result is the same on
    every device and at any number of threads.
    """
    e = wp.tid()
    if not trained(masses):
        return
    s = wp.float64(0.0)
    if e < NP:
        for k in range(n_labels[0]):
            if target[k] >= 0:
                s += terms[k, 0] * terms[k, 2 + e]
        grad[e] = s
        return
    i = e - NP  # entries in row order: (0, 0), (1, 0), (1, 1), (2, 0), ...
    a = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    while (a + 1) * (a + 2) // 2 <= i:
        a += 1
    c = i - a * (a + 1) // 2
    for k in range(n_labels[0]):
        if target[k] >= 0:
            s += terms[k, 1] * terms[k, 2 + a] * terms[k, 2 + c]
    hess[a, c] = s


@wp.kernel
def train_step(
    params: wp.array[OnlineParams],
    masses: wp.array[wp.float64],
    model: wp.array[wp.float64],
    hess: wp.array2d[wp.float64],
    grad: wp.array[wp.float64],
):
    """One thread: the ridge (not on the bias), then the Newton step on ``model``."""
    if not trained(masses):
        return
    p = params[0]
    hess[0, 0] += wp.float64(1.0e-9)
    for a in range(1, NP):
        grad[a] += p.ridge * model[a]
        hess[a, a] += p.ridge
    newton_step(hess, grad, model)


@wp.kernel
def decide_online(
    table: wp.array2d[wp.float64],
    target: wp.array[wp.int32],
    n_labels: wp.array[wp.int32],
    params: wp.array[OnlineParams],
    model: wp.array[wp.float64],
    counts: wp.array[wp.int32],
    prob: wp.array[wp.float64],
    out: wp.array[wp.uint8],
):
    """``out[k]`` = 1 for a path segment: a positive, or a probability above the threshold.

    Without a trained model (no positives or no negatives) only the positives are path.
    """
    k = wp.tid()
    if k >= n_labels[0]:
        return
    p = params[0]
    q = wp.float64(0.0)
    if counts[0] > 0 and counts[1] > 0 and table[k, COL_COUNT] > wp.float64(0.0):
        q = sigmoid(score(table, k, model, p))
    prob[k] = q
    hit = wp.uint8(0)
    if target[k] == 1 or q > p.threshold:
        hit = wp.uint8(1)
    out[k] = hit
