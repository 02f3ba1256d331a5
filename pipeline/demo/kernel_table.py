"""The perception kernels on one photograph: pictures and per-stage timings.

Runs horizon detection, median blur, HSV conversion, Quick shift and segment statistics
(thesis 4.3 to 4.6) on a 320x240 photograph (the bundled gravel path, or
``exanav demo --image``), then the whole path follower of chapter 4 on the same frame, as
the thesis wrote it and with exanav's robust changes (path contour, middle points and the
(v, w) command). :func:`time_kernels` returns the annotated overlay and the median time
of each stage; :func:`kernel_table` writes them as Markdown (a section of the demo's
report).
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from exanav.pipeline.annotate import draw_label, label_scale, text_size

__all__ = ["kernel_table", "time_kernels"]


def _time_ms(fn, repeat: int) -> tuple[float, object]:
    """Run ``fn`` once to compile/warm up, then ``repeat`` times; return median ms."""
    import warp as wp

    result = fn()
    wp.synchronize_device()
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        wp.synchronize_device()
        samples.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(samples)), result


def time_kernels(
    image: np.ndarray, device: str | None = None, repeat: int = 20
) -> tuple[np.ndarray, list[tuple[str, float]], dict[str, object]]:
    """Time the kernels and the path follower on ``image``; return (overlay RGB, timings, facts).

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
        RGB input.
    device : str or None
        Warp device (see :func:`exanav.kernels.device.resolve_device`).
    repeat : int
        Timed repetitions per stage (after one warm-up run).
    """
    import warp as wp

    from exanav import kernels
    from exanav.kernels import quickshift
    from exanav.kernels.color import rgb_to_hsv
    from exanav.kernels.filters import median_blur
    from exanav.kernels.horizon import detect_horizon
    from exanav.kernels.stats import segment_stats
    from exanav.pipeline.path_following import PathFollower
    from exanav.pipeline.path_following.config import method_config

    if repeat < 1:
        raise ValueError(f"--repeat={repeat} must be >= 1")
    dev = kernels.resolve_device(device)
    timings: list[tuple[str, float]] = []
    with wp.ScopedDevice(dev):
        ms, horizon = _time_ms(lambda: detect_horizon(image, device=dev), repeat)
        timings.append(("horizon", ms))
        crop = np.ascontiguousarray(image[horizon.row :])
        ms, blurred = _time_ms(lambda: median_blur(crop, 5, device=dev), repeat)
        timings.append(("blur", ms))
        ms, hsv = _time_ms(lambda: rgb_to_hsv(blurred, device=dev), repeat)
        timings.append(("rgb2hsv", ms))
        ms, labels = _time_ms(lambda: quickshift(blurred, device=dev), repeat)
        timings.append(("quickshift", ms))
        h, w = crop.shape[:2]
        roi = (int(h * 0.75), int(w * 0.35), h, int(w * 0.65))
        ms, stats = _time_ms(lambda: segment_stats(blurred, labels, roi=roi, device=dev), repeat)
        timings.append(("segment_stats", ms))
        followed = {}
        for method in ("thesis", "robust"):
            follower = PathFollower(method_config(method), device=dev)
            follower.step(image)  # compile and warm up outside the timings
            runs = []
            for _ in range(repeat):
                follower.reset()  # one photo, not a video: no temporal memory
                runs.append(follower.step(image))
            stage_ms = {
                k: float(np.median([r.timings_ms[k] for r in runs])) for k in runs[0].timings_ms
            }
            followed[method] = (runs[-1], stage_ms)
    n_segments = int(labels.max()) + 1
    overlay = _draw(image, horizon.row, labels, stats, roi)
    bottom = np.concatenate(
        [_follower_panel(image, followed[m][0], m) for m in ("thesis", "robust")], axis=1
    )
    overlay = np.concatenate([overlay, bottom], axis=0)
    facts = {
        "device": dev,
        "image": f"{image.shape[1]}x{image.shape[0]}",
        "horizon_row": int(horizon.row),
        "segments": n_segments,
        "hsv_mean_hue_deg": float(np.mean(hsv[..., 0])),
        "follower_segmenter": follower.segmenter,
        "followers": {
            m: {
                "status": r.status,
                "v": float(r.command.v),
                "w": float(r.command.w),
                "stages_ms": ms,
            }
            for m, (r, ms) in followed.items()
        },
    }
    return overlay, timings, facts


def _draw(
    image: np.ndarray, row: int, labels: np.ndarray, stats: object, roi: tuple[int, int, int, int]
) -> np.ndarray:
    """Side by side: the photo with horizon and ROI, and the segments in their mean colour."""
    left = image.copy()
    cv2.line(left, (0, row), (left.shape[1] - 1, row), (255, 255, 0), 2)
    right = image.copy()
    means = np.clip(np.asarray(stats.rgb_mean), 0, 255).astype(np.uint8)
    right[row:] = means[labels]
    edges = np.zeros(labels.shape, bool)
    edges[:, 1:] |= labels[:, 1:] != labels[:, :-1]
    edges[1:, :] |= labels[1:, :] != labels[:-1, :]
    right[row:][edges] = (255, 255, 255)
    r0, c0, r1, c1 = roi
    cv2.rectangle(right, (c0, row + r0), (c1 - 1, row + r1 - 1), (0, 255, 0), 2)
    cv2.line(right, (0, row), (right.shape[1] - 1, row), (255, 255, 0), 2)
    canvas = np.concatenate([left, right], axis=1)
    scale = label_scale(image.shape[1])
    _, th, base = text_size("horizon", scale)
    draw_label(canvas, "horizon", 4, max(row - th - base - 6, 2), scale=scale,
               colour=(255, 255, 0))
    draw_label(canvas, f"quick shift: {int(labels.max()) + 1} segments, ROI green",
               image.shape[1] + 4, 4, scale=scale)
    return canvas


def _follower_panel(image: np.ndarray, result: object, method: str) -> np.ndarray:
    """Draw the follower's figure-4.5 overlay with its method and command as a caption."""
    panel = np.ascontiguousarray(result.overlay(image))
    if panel.shape != image.shape:
        panel = cv2.resize(panel, (image.shape[1], image.shape[0]))
    # the overlay itself writes the status and the command; the panel names the method
    text = f"--method {method}"
    scale = label_scale(image.shape[1])
    draw_label(panel, text, panel.shape[1] - text_size(text, scale)[0] - 8, 4, scale=scale)
    return panel


def kernel_table(timings: list[tuple[str, float]], facts: dict[str, object]) -> str:
    """Return the Markdown timing tables of :func:`time_kernels`'s ``timings`` and ``facts``."""
    lines = [
        f"exanav demo on {facts['device']}, image {facts['image']}: horizon row "
        f"{facts['horizon_row']}, {facts['segments']} segments",
        "",
        "| stage | median ms |",
        "|---|---:|",
    ]
    lines += [f"| {name} | {ms:.3f} |" for name, ms in timings]
    lines.append(f"| total | {sum(ms for _, ms in timings):.3f} |")
    followers = facts["followers"]
    lines.append("")
    for method, f in followers.items():
        lines.append(
            f"path follower --method {method} ({facts['follower_segmenter']} segmenter): "
            f"status {f['status']}, v = {f['v']:+.3f} m/s, w = {f['w']:+.3f} rad/s"
        )
    methods = list(followers)
    lines += [
        "",
        "| stage (figure 4.9) | " + " | ".join(f"{m} ms" for m in methods) + " |",
        "|---|" + "---:|" * len(methods),
    ]
    for stage in followers[methods[0]]["stages_ms"]:
        cells = " | ".join(f"{followers[m]['stages_ms'][stage]:.3f}" for m in methods)
        lines.append(f"| {stage} | {cells} |")
    totals = " | ".join(f"{sum(followers[m]['stages_ms'].values()):.3f}" for m in methods)
    lines.append(f"| frame | {totals} |")
    return "\n".join(lines)
