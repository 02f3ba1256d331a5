"""Quick shift superpixel segmentation in Warp (thesis section 4.5.2).

Quick shift (Vedaldi and Soatto, 2008) estimates a Parzen density at every pixel in the
joint (row, col, colour * ratio) space, links every pixel to its nearest neighbour of
higher density within joint distance tau, and labels each resulting tree. The kernels
are in :mod:`exanav.kernels._quickshift_kernels`; this module validates, builds the lookup
tables, caches device buffers per (device, shape) and, on CUDA, replays a captured graph.
"""

from __future__ import annotations

import logging
import math
import os
import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from exanav.kernels import _quickshift_kernels as _k
from exanav.kernels.device import init, resolve_device

__all__ = [
    "QuickshiftTables",
    "build_tables",
    "quickshift",
    "quickshift_device",
    "quickshift_launch",
]

_log = logging.getLogger(__name__)

# Table entries below this are stored as 0: a product of four table values is then
# either 0 or >= 2**-120, a normal float32 (no denormals, whose handling differs
# between devices), and an entry this small contributes trunc(< 2**-30 * 2**24) = 0.
_FLUSH = 2.0**-30
_MAX_SCALE_BITS = 24  # float32 carries 24 significant bits
_MIN_SCALE_BITS = 12  # density resolution 2**-12 of a full-weight neighbour at worst
_MAX_TAU = 256.0  # [px] the link offset table holds ~pi tau^2 entries
_CACHE_SHAPES = 4  # scratch buffers kept per device
_CACHE_GRAPHS = 8  # captured graphs kept per scratch entry
_CACHE_TABLES = 16


@dataclass(frozen=True)
class QuickshiftTables:
    """Host lookup tables that define the discretised algorithm exactly.

    Attributes
    ----------
    radius : int
        Density window half-width ``ceil(3 * sigma)`` [px]; the window is square.
    spatial : ndarray of shape (radius + 1, radius + 1), float32
        ``exp(-(dr^2 + dc^2) / (2 sigma^2))`` for ``|dr|, |dc| <= radius``.
    colour : ndarray of shape (256,), float32
        ``exp(-(ratio * d)^2 / (2 sigma^2))`` for a channel difference ``d`` in 0..255.
    scale : float
        Power of two by which each neighbour's weight is scaled before rounding to an
        integer; chosen so that a full window cannot overflow int32.
    colour_sq : ndarray of shape (256,), float32
        ``(ratio * d)^2`` for ``d`` in 0..255.
    link_offsets : ndarray of shape (M, 3), int32
        Rows (dr, dc, dr^2 + dc^2) of every offset other than (0, 0) with
        ``float32(dr^2 + dc^2) <= tau_sq`` (no pixel outside can be within tau), sorted
        by dr^2 + dc^2, then raster order.
    tau_sq : float
        ``float32(tau * tau)``.
    bound : float
        The next float32 above ``tau_sq``: a link needs distance < bound (<= tau_sq).
    """

    radius: int
    spatial: np.ndarray
    colour: np.ndarray
    scale: float
    colour_sq: np.ndarray
    link_offsets: np.ndarray
    tau_sq: float
    bound: float


def _check_positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={value!r} must be a positive real number")
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name}={value!r} must be finite and > 0")
    return v


def _check_params(sigma: Any, tau: Any, ratio: Any) -> tuple[float, float, float]:
    s = _check_positive("sigma", sigma)
    t = _check_positive("tau", tau)
    r = _check_positive("ratio", ratio)
    radius = math.ceil(3.0 * s)
    bits = math.floor(math.log2((2**31 - 1) / (2 * radius + 1) ** 2))
    if bits < _MIN_SCALE_BITS:
        raise ValueError(
            f"sigma={sigma!r} is too large: its (2*ceil(3*sigma)+1)^2 density window would "
            f"leave under {_MIN_SCALE_BITS} bits of density resolution; use sigma <= 60 "
            f"(or downscale the image)"
        )
    if t > _MAX_TAU:
        raise ValueError(
            f"tau={tau!r} is too large: links are searched over a disc of radius tau; use "
            f"tau <= {_MAX_TAU:g} px (or downscale the image)"
        )
    return s, t, r


def build_tables(
    sigma: float = 2.0, tau: float = 8.0, ratio: float = 1.0 / 255.0
) -> QuickshiftTables:
    """Build the lookup tables of :func:`quickshift` for these parameters.

    Parameters
    ----------
    sigma, tau, ratio : float
        As in :func:`quickshift`; each must be finite and > 0.

    Returns
    -------
    QuickshiftTables
        The tables (host arrays), computed in float64 and rounded once to float32.
    """
    s, t, r = _check_params(sigma, tau, ratio)
    radius = math.ceil(3.0 * s)
    inv = 1.0 / (2.0 * s * s)
    d = np.arange(radius + 1, dtype=np.float64)
    spatial = np.exp(-(d[:, None] ** 2 + d[None, :] ** 2) * inv).astype(np.float32)
    c = np.arange(256, dtype=np.float64)
    colour = np.exp(-((r * c) ** 2) * inv).astype(np.float32)
    spatial[spatial < _FLUSH] = 0.0
    colour[colour < _FLUSH] = 0.0
    bits = math.floor(math.log2((2**31 - 1) / (2 * radius + 1) ** 2))
    scale = float(2 ** min(bits, _MAX_SCALE_BITS))
    colour_sq = ((r * c) ** 2).astype(np.float32)
    tau_sq = np.float32(t * t)
    reach = math.floor(t) + 1  # the float32 test below decides the edge
    dr, dc = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    dist = (dr**2 + dc**2).ravel()
    keep = (dist.astype(np.float32) <= tau_sq) & (dist > 0)  # a pixel is not its own parent
    order = np.argsort(dist[keep], kind="stable")  # stable: raster order within a ring
    link_offsets = np.stack([dr.ravel(), dc.ravel(), dist], axis=1)[keep][order]
    return QuickshiftTables(
        radius=radius,
        spatial=spatial,
        colour=colour,
        scale=scale,
        colour_sq=colour_sq,
        link_offsets=np.ascontiguousarray(link_offsets, dtype=np.int32),
        tau_sq=float(tau_sq),
        bound=float(np.nextafter(tau_sq, np.float32(np.inf))),
    )


@dataclass
class _DeviceTables:
    host: QuickshiftTables
    spatial: wp.array
    colour: wp.array
    colour_sq: wp.array
    link_offsets: wp.array


@dataclass
class _Scratch:
    height: int
    width: int
    image: wp.array  # upload buffer for the numpy wrapper
    dens: wp.array
    parent: wp.array
    root: wp.array
    is_root: wp.array
    offsets: wp.array
    labels: wp.array
    n_labels: wp.array
    n_labels_host: wp.array  # pinned on CUDA: K comes back without a per-frame allocation
    n_labels_view: np.ndarray  # numpy view of n_labels_host, made once
    # CPU: one density accumulator per extra row-band thread, made on first use
    spare: list = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    # key -> (graph or None when capture failed, tables kept alive for the graph)
    graphs: OrderedDict = field(default_factory=OrderedDict)


_cache_lock = threading.Lock()
_scratch: OrderedDict[tuple[str, int, int], _Scratch] = OrderedDict()
_tables: OrderedDict[tuple[str, float, float, float], _DeviceTables] = OrderedDict()
_pool: ThreadPoolExecutor | None = None


def _get_scratch(device: wp.context.Device, height: int, width: int) -> _Scratch:
    key = (str(device), height, width)
    with _cache_lock:
        entry = _scratch.get(key)
        if entry is not None:
            _scratch.move_to_end(key)
            return entry
        n = height * width
        n_labels_host = wp.zeros(1, dtype=wp.int32, device="cpu", pinned=device.is_cuda)
        entry = _Scratch(
            height=height,
            width=width,
            image=wp.zeros((height, width, 3), dtype=wp.uint8, device=device),
            dens=wp.zeros((height, width), dtype=wp.int32, device=device),
            parent=wp.zeros(n, dtype=wp.int32, device=device),
            root=wp.zeros(n, dtype=wp.int32, device=device),
            is_root=wp.zeros(n, dtype=wp.int32, device=device),
            offsets=wp.zeros(n, dtype=wp.int32, device=device),
            labels=wp.zeros((height, width), dtype=wp.int32, device=device),
            n_labels=wp.zeros(1, dtype=wp.int32, device=device),
            n_labels_host=n_labels_host,
            n_labels_view=n_labels_host.numpy(),
        )
        _scratch[key] = entry
        while len(_scratch) > _CACHE_SHAPES * max(1, wp.get_cuda_device_count() + 1):
            _scratch.popitem(last=False)
        return entry


def _get_tables(device: wp.context.Device, sigma: float, tau: float, ratio: float) -> _DeviceTables:
    key = (str(device), sigma, tau, ratio)
    with _cache_lock:
        entry = _tables.get(key)
        if entry is not None:
            _tables.move_to_end(key)
            return entry
    host = build_tables(sigma, tau, ratio)
    entry = _DeviceTables(
        host=host,
        spatial=wp.array(host.spatial, dtype=float, device=device),
        colour=wp.array(host.colour, dtype=float, device=device),
        colour_sq=wp.array(host.colour_sq, dtype=float, device=device),
        link_offsets=wp.array(host.link_offsets, dtype=wp.int32, device=device),
    )
    with _cache_lock:
        _tables[key] = entry
        while len(_tables) > _CACHE_TABLES:
            _tables.popitem(last=False)
    return entry


def cpu_threads() -> int:
    """Return how many threads the CPU backend splits density and link rows across.

    ``EXANAV_CPU_THREADS`` (default 1). Warp runs a CPU launch on one core and releases
    the GIL while it runs, so row bands launched from several threads use several cores;
    the labels are identical for every thread count.
    """
    text = os.environ.get("EXANAV_CPU_THREADS", "1").strip() or "1"
    try:
        n = int(text)
    except ValueError:
        raise ValueError(
            f"EXANAV_CPU_THREADS={text!r} must be a positive integer; unset it for 1"
        ) from None
    if n < 1:
        raise ValueError(f"EXANAV_CPU_THREADS={text!r} must be >= 1; unset it for 1")
    return min(n, os.cpu_count() or 1)


def _executor() -> ThreadPoolExecutor:
    global _pool
    with _cache_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 1),
                                       thread_name_prefix="quickshift")
        return _pool


def _launch_rows(kernel: Any, height: int, width: int, inputs: list, device: Any,
                 threads: int) -> None:
    """Launch a row kernel (whose input just before the outputs is ``row0``).

    ``inputs`` holds the arguments with ``row0`` marked by None; with ``threads > 1`` the
    rows are split into bands launched concurrently (CPU only).
    """
    pos = inputs.index(None)
    if threads <= 1 or height < 2 * threads:
        args = [*inputs[:pos], 0, *inputs[pos + 1:]]
        wp.launch(kernel, dim=(height, width), inputs=args, device=device)
        return
    edges = np.linspace(0, height, threads + 1).astype(int)

    def band(k: int) -> None:
        r0, r1 = int(edges[k]), int(edges[k + 1])
        args = [*inputs[:pos], r0, *inputs[pos + 1:]]
        wp.launch(kernel, dim=(r1 - r0, width), inputs=args, device=device)

    for future in [_executor().submit(band, k) for k in range(threads)]:
        future.result()


def _scatter_density(device: wp.context.Device) -> bool:
    """Whether to use the half-work scatter density: on the CPU (tests may switch it).

    On CUDA the scatter's atomics would contend; the gather kernel reads its window
    through the cache instead. Both give the same integers.
    """
    return not device.is_cuda


def _launch_density(image: wp.array, s: _Scratch, t: _DeviceTables, device: Any,
                    threads: int) -> None:
    h, w = s.height, s.width
    if not _scatter_density(device):
        _launch_rows(
            _k.density, h, w,
            [image, t.spatial, t.colour, t.host.radius, t.host.scale, None, s.dens],
            device, threads,
        )
        return
    # Row bands scatter into private accumulators (no two threads add to one array),
    # summed afterwards; integer sums, so the bits do not depend on the banding.
    bands = threads if h >= 2 * threads else 1
    while len(s.spare) < bands - 1:
        s.spare.append(wp.zeros((h, w), dtype=wp.int32, device=device))
    accs = [s.dens, *s.spare[: bands - 1]]
    edges = np.linspace(0, h, bands + 1).astype(int)

    def band(k: int) -> None:
        r0, r1 = int(edges[k]), int(edges[k + 1])
        wp.launch(_k.clear, dim=(h, w), inputs=[accs[k]], device=device)
        wp.launch(_k.density_scatter, dim=(r1 - r0, w),
                  inputs=[image, t.spatial, t.colour, t.host.radius, t.host.scale, r0,
                          accs[k]], device=device)

    if bands == 1:
        band(0)
        return
    for future in [_executor().submit(band, k) for k in range(bands)]:
        future.result()
    for part in accs[1:]:
        wp.launch(_k.accumulate, dim=(h, w), inputs=[s.dens, part], device=device)


def _launch_all(image: wp.array, s: _Scratch, t: _DeviceTables, device: Any,
                threads: int, copy_count: bool = False) -> None:
    h, w = s.height, s.width
    _launch_density(image, s, t, device, threads)
    _launch_rows(
        _k.link, h, w,
        [image, s.dens, t.colour_sq, t.link_offsets, t.host.bound, None, s.parent, s.root],
        device, threads,
    )
    wp.launch(_k.find_roots, dim=h * w, inputs=[s.parent, s.root, s.is_root], device=device)
    wp.utils.array_scan(s.is_root, s.offsets, inclusive=False)
    wp.launch(_k.relabel, dim=(h, w),
              inputs=[s.root, s.is_root, s.offsets, s.labels, s.n_labels], device=device)
    if copy_count:
        wp.copy(s.n_labels_host, s.n_labels)


def _use_graph(device: wp.context.Device) -> bool:
    """Whether to capture and replay a graph: CUDA only (tests may force it on CPU)."""
    return device.is_cuda


def _capture(image: wp.array, s: _Scratch, t: _DeviceTables, device: wp.context.Device,
             copy_count: bool) -> Any:
    """Capture the frame's work as a graph; None (and a log line) if capture fails."""
    try:
        with wp.ScopedCapture(device=device, force_module_load=False) as capture:
            _launch_all(image, s, t, device, 1, copy_count)
    except RuntimeError as exc:
        _log.info("quickshift: graph capture (copy_count=%s) failed: %s", copy_count, exc)
        return None
    return capture.graph


def _run(image: wp.array, s: _Scratch, t: _DeviceTables, device: wp.context.Device) -> bool:
    """Compute labels and K into ``s`` (caller holds ``s.lock``), via a graph on CUDA.

    Returns True if K has been copied (or is being copied, in stream order) into
    ``s.n_labels_host``, False if it is only in ``s.n_labels``.
    """
    if not _use_graph(device):
        _launch_all(image, s, t, device, cpu_threads())
        return False
    key = (image.ptr, tuple(image.strides), id(t))
    cached = s.graphs.get(key)
    if cached is not None:
        s.graphs.move_to_end(key)
        graph, _, copies = cached
        if graph is not None:
            wp.capture_launch(graph)
        else:
            _launch_all(image, s, t, device, 1)
        return copies
    # First frame for this input buffer: run eagerly (this also compiles), then capture,
    # with the copy of K to the host inside the graph if the capture allows it.
    _launch_all(image, s, t, device, 1)
    copies = True
    graph = _capture(image, s, t, device, copy_count=True)
    if graph is None:
        copies = False
        graph = _capture(image, s, t, device, copy_count=False)
    if graph is None:
        copies = False
        _log.warning("quickshift: graph capture failed on %s; launching kernels directly",
                     device)
    s.graphs[key] = (graph, t, copies)
    while len(s.graphs) > _CACHE_GRAPHS:
        s.graphs.popitem(last=False)
    return False  # this frame ran eagerly, without the copy


def _read_count(s: _Scratch, device: wp.context.Device, copied: bool) -> int:
    """Return K (waits for the frame's work on the device to finish)."""
    if not copied:
        if not device.is_cuda:
            return int(s.n_labels.numpy()[0])
        wp.copy(s.n_labels_host, s.n_labels)
    if device.is_cuda:
        wp.synchronize_stream(wp.get_stream(device))
    return int(s.n_labels_view[0])


def quickshift_device(
    image_dev: wp.array,
    sigma: float = 2.0,
    tau: float = 8.0,
    *,
    ratio: float = 1.0 / 255.0,
) -> tuple[wp.array, int]:
    """Quick shift on an RGB frame already on the device (see :func:`quickshift`).

    Parameters
    ----------
    image_dev : wp.array3d of uint8, shape (H, W, 3)
        RGB frame on any Warp device; the work runs on ``image_dev.device``.
    sigma, tau, ratio : float
        As in :func:`quickshift`.

    Returns
    -------
    labels_dev : wp.array2d of int32, shape (H, W)
        Labels 0..K-1 on the same device. This is a buffer cached per (device, shape)
        and overwritten by the next call for the same shape: copy it to keep it.
    n_labels : int
        K, the number of segments.

    Raises
    ------
    ValueError
        If ``image_dev`` is not a non-empty (H, W, 3) uint8 Warp array, or a parameter
        is not finite and > 0.
    """
    init()
    if not isinstance(image_dev, wp.array):
        raise ValueError(
            f"image_dev must be a wp.array of shape (H, W, 3), dtype uint8, not "
            f"{type(image_dev).__name__}; use quickshift() for numpy images"
        )
    if image_dev.dtype != wp.uint8 or image_dev.ndim != 3 or image_dev.shape[2] != 3:
        raise ValueError(
            f"image_dev has shape {tuple(image_dev.shape)} and dtype "
            f"{getattr(image_dev.dtype, '__name__', image_dev.dtype)}; expected (H, W, 3) "
            f"uint8 RGB"
        )
    h, w = int(image_dev.shape[0]), int(image_dev.shape[1])
    _check_image_size("image_dev", h, w)
    s, t, r = _check_params(sigma, tau, ratio)
    device = image_dev.device
    with wp.ScopedDevice(device):
        scratch = _get_scratch(device, h, w)
        tables = _get_tables(device, s, t, r)
        with scratch.lock:
            copied = _run(image_dev, scratch, tables, device)
            n_labels = _read_count(scratch, device, copied)
    return scratch.labels, n_labels


def quickshift_launch(
    image_dev: wp.array,
    sigma: float = 2.0,
    tau: float = 8.0,
    *,
    ratio: float = 1.0 / 255.0,
) -> tuple[wp.array, wp.array, object]:
    """Launch Quick shift without waiting: labels and K stay on the device.

    For a caller that captures a whole frame (segmentation, statistics, copies) in one
    CUDA graph, or chains further kernels before the single wait of the frame; on CUDA
    nothing here blocks, so :func:`wp.ScopedCapture` can record it. Parameters as in
    :func:`quickshift_device`.

    Returns
    -------
    labels_dev : wp.array2d of int32, shape (H, W)
        Labels 0..K-1, in a buffer cached per (device, shape) and overwritten by the next
        call for that shape.
    n_labels_dev : wp.array of int32, shape (1,)
        K, on the same device, cached likewise.
    keepalive : object
        The scratch buffers and tables the launches used. A CUDA graph that recorded this
        call refers to them: hold ``keepalive`` for as long as the graph may be replayed
        (the caches here may drop them otherwise).
    """
    init()
    if not isinstance(image_dev, wp.array) or image_dev.dtype != wp.uint8 or (
        image_dev.ndim != 3 or image_dev.shape[2] != 3
    ):
        raise ValueError("image_dev must be a wp.array of shape (H, W, 3), dtype uint8")
    h, w = int(image_dev.shape[0]), int(image_dev.shape[1])
    _check_image_size("image_dev", h, w)
    s, t, r = _check_params(sigma, tau, ratio)
    device = image_dev.device
    scratch = _get_scratch(device, h, w)
    tables = _get_tables(device, s, t, r)
    threads = 1 if device.is_cuda else cpu_threads()
    with scratch.lock:
        _launch_all(image_dev, scratch, tables, device, threads)
    return scratch.labels, scratch.n_labels, (scratch, tables)


def _check_image_size(name: str, h: int, w: int) -> None:
    if h == 0 or w == 0:
        raise ValueError(f"{name} is empty (shape ({h}, {w}, 3)); pass an image with pixels")
    if h * w >= 2**31:
        raise ValueError(f"{name} has {h * w} pixels; at most 2**31 - 1 are supported")


def quickshift(
    image: np.ndarray,
    sigma: float = 2.0,
    tau: float = 8.0,
    *,
    ratio: float = 1.0 / 255.0,
    device: str | None = None,
) -> np.ndarray:
    """Segment an RGB image into superpixels with Quick shift.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
        RGB image; colour is used in its 0-255 units times ``ratio``.
    sigma : float, default 2.0
        Parzen window scale [px]: the density uses a Gaussian of standard deviation sigma
        in the joint space over a square window of half-width ``ceil(3 * sigma)``.
    tau : float, default 8.0
        Largest joint distance [px] of a link to a higher-density pixel; pixels with no
        higher neighbour within tau are segment roots.
    ratio : float, default 1/255
        Weight of colour against position: joint coordinates are
        (row, col, ratio * R, ratio * G, ratio * B). 1/255 puts colour in [0, 1].
    device : str or None
        Warp device (``"cpu"``, ``"cuda:0"``, ...); None resolves as
        :func:`exanav.kernels.device.resolve_device`.

    Returns
    -------
    labels : ndarray of shape (H, W), int32
        Segment labels 0..K-1, numbered in raster order of the segments' roots (the root
        is the densest pixel of the segment).

    Raises
    ------
    ValueError
        If ``image`` is not a non-empty (H, W, 3) uint8 array, or ``sigma``, ``tau`` or
        ``ratio`` is not finite and > 0 (or ``sigma`` is absurdly large).

    Notes
    -----
    Density: ``P(x) = sum_y exp(-|f(x) - f(y)|^2 / (2 sigma^2))`` over the window, y = x
    included, with the window clipped at the image border (no padding). Each term is the
    float32 product of table values (spatial factor, then one per channel), scaled by a
    power of two (2**23 at sigma 2, less for wider windows) and rounded to an integer;
    the sum is an int32. The density has the same bits on every device; it is within
    about 1e-5 (in units of one full-weight term) of the float64 sum, the size of
    scikit-image's tie-breaking noise. A float32 sum would be as close but its bits would
    depend on the summation order and on FMA contraction.

    Links: x links to the nearest y (squared joint distance, float32, <= tau^2) that ranks
    higher, where y ranks higher than x if ``(P(y), index(y)) > (P(x), index(x))`` with
    ``index = row * W + col``: density ties are broken by pixel index, so there are no
    cycles and CPU and CUDA agree exactly. Equal distances go to the first in raster order.

    Differences from ``skimage.segmentation.quickshift(convert2lab=False)`` (whose
    ``kernel_size``, ``max_dist`` and ``ratio`` are sigma, tau and ``255 * ratio`` here):

    - Link window: scikit-image searches the same ceil(3 sigma) square as the density
      and cuts links longer than ``max_dist``; this function, like VLFeat, searches every
      pixel within tau. They coincide when ``tau <= ceil(3 sigma)``; with the defaults
      (sigma 2, tau 8) this function also finds parents 7-8 px away and so gives fewer
      segments (10-20 % fewer on the 320x240 path photographs: 188-218 against 227-244).
    - Ties: scikit-image adds seeded Gaussian noise (scale 1e-5) to the densities; here
      ties go to the larger pixel index, deterministically.
    - Precision: scikit-image computes in float64 with ``exp`` per neighbour.
    - Colour space: no Lab conversion (scikit-image converts by default) and no
      Gaussian pre-smoothing (scikit-image's ``sigma``, default 0); do either beforehand
      if wanted.

    Execution: on CUDA the work of a frame (density, link, root walk, scan, relabel,
    copy of K) is captured once per input buffer and replayed as one graph; buffers are
    cached per (device, shape), so a frame allocates nothing but its result. On the CPU
    the density is computed by a half-window scatter that yields the same integers with
    half the work, and ``EXANAV_CPU_THREADS=N`` splits the rows into N bands launched
    from N threads (Warp releases the GIL during a launch); labels do not change.

    References
    ----------
    .. [1] A. Vedaldi and S. Soatto, "Quick shift and kernel methods for mode seeking",
       ECCV 2008.
    .. [2] T. De Cristóforis, PhD thesis (2013), section 4.5.2, Algorithm 3.
    """
    if not isinstance(image, np.ndarray):
        raise ValueError(
            f"image must be a numpy array of shape (H, W, 3), dtype uint8, not "
            f"{type(image).__name__}; use quickshift_device() for Warp arrays"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        hint = "; grey images are not supported: stack to RGB first" if image.ndim == 2 else ""
        raise ValueError(f"image has shape {image.shape}; expected (H, W, 3) RGB{hint}")
    if image.dtype != np.uint8:
        raise ValueError(
            f"image has dtype {image.dtype}; expected uint8 (0-255), e.g. "
            f"np.clip(image * 255, 0, 255).astype(np.uint8) for floats in [0, 1]"
        )
    h, w = image.shape[:2]
    _check_image_size("image", h, w)
    s, t, r = _check_params(sigma, tau, ratio)
    dev = wp.get_device(resolve_device(device))
    with wp.ScopedDevice(dev):
        scratch = _get_scratch(dev, h, w)
        tables = _get_tables(dev, s, t, r)
        with scratch.lock:
            scratch.image.assign(np.ascontiguousarray(image))
            _run(scratch.image, scratch, tables, dev)
            labels = scratch.labels.numpy()  # a new host array on CUDA, a view on CPU
            if not dev.is_cuda:
                labels = labels.copy()
    return labels
