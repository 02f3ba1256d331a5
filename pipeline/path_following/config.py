"""Every threshold of the chapter 4 path follower in one documented dataclass.

Defaults follow the thesis (De Cristóforis 2013, sections 4.4 to 4.9) where it gives a
value (10 horizon stripes, median blur, graph threshold t = 140, Quick shift sigma = 2 and
tau = 8, 320x240 frames); the values it leaves open (ROI size, coverage ``c``, the minimum
covariance floors of equation 4.4, the motion constants alpha and beta) were chosen on
the synthetic scenes of ``tests/scenes.py`` and are marked "chosen here".
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

__all__ = [
    "METHODS",
    "PRESETS",
    "ROBUST",
    "SEGMENTERS",
    "THESIS",
    "PathFollowerConfig",
    "method_config",
]

#: Segmentation back ends understood by :class:`PathFollowerConfig.segmenter`.
SEGMENTERS = ("auto", "graph", "quickshift")


def _floors(h_deg: float, s: float, v: float) -> tuple[float, float, float]:
    """Return per-channel variance floors from standard deviations (H [deg], S, V)."""
    return (h_deg**2, s**2, v**2)


@dataclass(frozen=True)
class PathFollowerConfig:
    """Parameters of the segmentation-based path follower (thesis chapter 4).

    Attributes
    ----------
    horizon_stripes : int
        Horizontal stripes of the horizon histogram (4.4; thesis: 10).
    horizon_min_frac, horizon_max_frac : float
        A detected horizon row outside ``[min, max] * H`` is replaced by the prior
        (the thesis: 0 and 1, no limits).
    horizon_prior_frac : float or None
        Prior horizon row as a fraction of H, used for implausible or missing horizons;
        None (the thesis) keeps the detected row (0 when none was found).
    min_crop_rows : int
        The crop below the horizon keeps at least this many rows [px] (chosen here: a
        horizon found in the bottom rows would leave nothing to segment).
    blur_ksize : int
        Median blur aperture, 3 or 5 (4.3, 4.5; the thesis does not give the size,
        5 chosen here).
    blur : str
        Median blur back end: ``"kernels"`` (Warp, any device), ``"opencv"`` (host,
        CPU device only) or ``"auto"``: OpenCV on the CPU with the graph segmenter, the
        kernels otherwise (on one CPU core the Warp median 5 of a 320x160 crop took
        ~12 ms against OpenCV's ~1 ms; the results are identical, see the tests).
    segmenter : str
        ``"graph"`` (Felzenszwalb graph-based, OpenCV ximgproc, 4.5.1), ``"quickshift"``
        (Warp, 4.5.2-4.5.3) or ``"auto"``: Quick shift on CUDA, graph on the CPU, as the
        thesis ran them.
    graph_k : float
        Graph segmentation threshold t (4.9.3: t = 140).
    graph_sigma : float
        Gaussian pre-smoothing inside the graph segmenter. 0 (chosen here): the crop
        is already median-blurred, as in 4.3.
    graph_min_size : int
        Smallest graph segment [px] (chosen here).
    quickshift_sigma, quickshift_tau : float
        Quick shift kernel width and maximum link distance [px] (4.9.3: 2 and 8).
    quickshift_ratio : float
        Weight of colour (RGB channel differences in 0..255) against position [px] in
        the Quick shift feature space (chosen here: 0.25 gives 230-350 segments at
        320x240 on the test scenes, near the thesis's ~190; the kernel's default 1/255
        makes colour almost irrelevant and merges black and white tiles).
    roi_width_frac, roi_height_frac : float
        Size of the ROI rectangle at the bottom centre of the crop, as fractions of the
        frame width and of the crop height (4.6.2; chosen here).
    roi_weighting : str
        How ROI pixels count towards the coverage ``c``: ``"uniform"`` (the thesis) or
        ``"centre"`` (a triangle across the ROI's width, 1 - |x| / (w / 2) scaled to a
        mean of 1: verge at the ROI's sides counts less).
    coverage : float
        The threshold ``c`` of 4.6.2: a merged ROI model is kept only if its pixels cover
        more than this fraction of the ROI (chosen here).
    merge_floor : tuple of 3 float
        Minimum eigenvalues ``T`` of equation 4.4 applied to ``Sigma_1 + Sigma_2`` when
        merging ROI segments, in HSV variance units (H [deg^2], S, V [unit^2]). The thesis
        makes them permissive and environment-independent.
    classify_floor : tuple of 3 float
        The separate floors used when classifying every segment against the kept models
        (4.6.2: they account for the appearance drift of the whole visible path).
    classify_floor_gain : float or None
        Each classification floor is raised to at least this many times the ROI's own
        variance in that channel (:func:`.model.roi_spread`). None (the thesis): fixed
        floors.
    mahalanobis_threshold : float
        Right-hand side of equation 4.3 (thesis: 1).
    min_saturation_for_hue : float
        Segments whose mean saturation is below this have an undefined hue; the hue
        difference to such a segment is scaled by the smaller saturation of the pair
        (chosen here; hue of grey pixels is noise in any HSV conversion).
    opening_ksize : int
        Size [px] of the square structuring element of the morphological opening (4.7;
        chosen here). 0 disables the opening.
    region : str
        How the path patch is chosen among the classified patches: ``"perimeter"``
        (largest contour perimeter, thesis 4.7) or ``"roi_overlap"`` (largest overlap with
        the ROI).
    widen : float or None
        Perspective prior on the path region: going up from the bottom, cut the
        region at the first row wider than ``widen`` times the narrowest row below it
        (:func:`.contour.cut_where_widening`). None: the thesis (no cut).
    shadow_tolerance : float or None
        Shadow-tolerant matching (:mod:`kernels.classify`): a segment whose mean
        chromaticity ``rgb / (r + g + b)`` lies within this Euclidean distance of a kept
        model's also joins the path class, at any brightness within ``shadow_max_ratio``
        of the model's. None (the thesis): off, and so are the veto and the
        same-surface exception below.
    shadow_max_ratio : float
        Largest brightness factor (mean ``R + G + B``) between such a segment and the
        model, either way (>= 1).
    shadow_min_ratio : float
        Smallest brightness factor of such a match (>= 1): segments at about the model's
        brightness are left to equation 4.3.
    shadow_min_sum : float
        Segments or models darker than this mean ``R + G + B`` (0..765) never match by
        chromaticity (their chromaticity is quantisation noise).
    shadow_min_blue_shift : float or None
        When set, the darker of the pair must be bluer (blue chromaticity higher) by at
        least this much: a shadow is lit by the sky alone (None: no direction test).
    shadow_veto_shift : float or None
        A segment at least ``shadow_min_ratio`` darker or brighter than a kept
        model, whose darker side is *less* blue (blue chromaticity lower by at least this
        much), does not match that model by equation 4.3 either: a shadow turns bluer, so
        this is another, darker material (a brown verge beside a grey trail). Needs
        ``shadow_tolerance``. None (the thesis): no veto.
    blanket_rows : float or None
        A kept model whose matches cover >= 95 % of the crop's width on more than this
        fraction of its rows is a blanket (a path seen from on it narrows towards the
        horizon, a verge model that also matches the trees does not) and is dropped,
        unless every kept model is one, or (with the shadow match and its veto on) it
        can be the same surface as a model that is no blanket (a paved square in sun and
        shade). None (the thesis): off.
    temporal_alpha : float
        Temporal consistency for video: weight of the current frame in the
        exponential smoothing of the horizon row and of the classified mask across the
        frames of one :class:`PathFollower` (a pixel is path when its smoothed value is
        >= 1/2, so with a weight < 1/2 a path seen in one frame only, or lost in one
        frame only, does not change the mask); the previous frame's kept path models
        also classify. 0 (the thesis): every frame on its own;
        :meth:`PathFollower.reset` forgets the state.
    alpha : float
        Motion constant of 4.8: ``w = -alpha * sum(x_i - width / 2)`` [rad/s per px] (the
        minus sign maps the thesis's image convention onto REP-103; see ``control.py``).
    beta : float
        Motion constant of 4.8: ``v = beta * n - |w|`` [m/s per middle point].
    max_v : float
        Linear speed clip [m/s] and full scale of the top speed bar (ExaBot: about
        0.53 m/s at 160 rpm no-load).
    max_w : float
        Angular speed clip [rad/s] and full scale of the bottom speed bar.
    min_midpoints_frac : float
        Fewer middle points than this fraction of the crop rows gives ``low_confidence``.
    min_model_coverage : float
        Kept models covering less than this fraction of the ROI in total give
        ``low_confidence`` (chosen here).
    min_path_value : float
        If every kept model has mean V below this, the frame is too dark to see a path
        and the status is ``no_path`` with ``v = w = 0`` (chosen here).
    """

    horizon_stripes: int = 10
    horizon_min_frac: float = 0.0
    horizon_max_frac: float = 1.0
    horizon_prior_frac: float | None = None
    min_crop_rows: int = 24
    blur_ksize: int = 5
    blur: str = "auto"
    segmenter: str = "auto"
    graph_k: float = 140.0
    graph_sigma: float = 0.0
    graph_min_size: int = 50
    quickshift_sigma: float = 2.0
    quickshift_tau: float = 8.0
    quickshift_ratio: float = 0.25
    roi_width_frac: float = 0.3
    roi_height_frac: float = 0.2
    roi_weighting: str = "uniform"
    coverage: float = 0.1
    merge_floor: tuple[float, float, float] = field(default=_floors(8.0, 0.04, 0.04))
    classify_floor: tuple[float, float, float] = field(default=_floors(12.0, 0.06, 0.08))
    classify_floor_gain: float | None = None
    mahalanobis_threshold: float = 1.0
    min_saturation_for_hue: float = 0.15
    opening_ksize: int = 7
    region: str = "perimeter"
    widen: float | None = None
    shadow_tolerance: float | None = None
    shadow_max_ratio: float = 8.0
    shadow_min_sum: float = 30.0
    shadow_min_ratio: float = 1.0
    shadow_min_blue_shift: float | None = None
    shadow_veto_shift: float | None = None
    blanket_rows: float | None = None
    temporal_alpha: float = 0.0
    alpha: float = 1.0e-4
    beta: float = 2.5e-3
    max_v: float = 0.5
    max_w: float = 1.5
    min_midpoints_frac: float = 0.2
    min_model_coverage: float = 0.5
    min_path_value: float = 0.06

    def __post_init__(self) -> None:
        """Validate every field; errors name the field, its value and the fix."""
        if self.horizon_stripes < 2:
            raise ValueError(f"horizon_stripes={self.horizon_stripes} must be >= 2")
        if self.min_crop_rows < 8:
            raise ValueError(f"min_crop_rows={self.min_crop_rows} must be >= 8")
        if self.blur_ksize not in (3, 5):
            raise ValueError(f"blur_ksize={self.blur_ksize} must be 3 or 5")
        if self.blur not in ("auto", "kernels", "opencv"):
            raise ValueError(f"blur={self.blur!r} is not known; use auto, kernels or opencv")
        if self.segmenter not in SEGMENTERS:
            raise ValueError(
                f"segmenter={self.segmenter!r} is not known; use one of {', '.join(SEGMENTERS)}"
            )
        for name in ("graph_k", "quickshift_sigma", "quickshift_tau", "quickshift_ratio"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)} must be > 0")
        if self.graph_sigma < 0:
            raise ValueError(f"graph_sigma={self.graph_sigma} must be >= 0 (0 = no smoothing)")
        if self.graph_min_size < 1:
            raise ValueError(f"graph_min_size={self.graph_min_size} must be >= 1")
        for name in ("roi_width_frac", "roi_height_frac"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"{name}={value} must be in (0, 1]")
        for name in ("coverage", "min_model_coverage", "min_midpoints_frac", "min_path_value"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"{name}={value} must be in [0, 1)")
        for name in ("merge_floor", "classify_floor"):
            value = tuple(getattr(self, name))
            if len(value) != 3 or any(not f > 0 for f in value):
                raise ValueError(f"{name}={value} must be 3 HSV variances > 0 (H deg^2, S, V)")
        if self.classify_floor_gain is not None and not self.classify_floor_gain > 0:
            raise ValueError(
                f"classify_floor_gain={self.classify_floor_gain} must be > 0, or None for "
                "fixed floors"
            )
        if not self.mahalanobis_threshold > 0:
            raise ValueError(f"mahalanobis_threshold={self.mahalanobis_threshold} must be > 0")
        if not 0.0 <= self.min_saturation_for_hue <= 1.0:
            raise ValueError(
                f"min_saturation_for_hue={self.min_saturation_for_hue} must be in [0, 1]"
            )
        if self.roi_weighting not in ("uniform", "centre"):
            raise ValueError(
                f"roi_weighting={self.roi_weighting!r} is not known; use 'uniform' or 'centre'"
            )
        if self.region not in ("perimeter", "roi_overlap"):
            raise ValueError(
                f"region={self.region!r} is not known; use 'perimeter' or 'roi_overlap'"
            )
        if not 0.0 <= self.horizon_min_frac <= self.horizon_max_frac <= 1.0:
            raise ValueError(
                f"horizon_min_frac={self.horizon_min_frac}, horizon_max_frac="
                f"{self.horizon_max_frac} must satisfy 0 <= min <= max <= 1"
            )
        if self.horizon_prior_frac is not None and not 0.0 <= self.horizon_prior_frac < 1.0:
            raise ValueError(
                f"horizon_prior_frac={self.horizon_prior_frac} must be in [0, 1), or None to "
                "keep the detected row"
            )
        if self.opening_ksize < 0:
            raise ValueError(f"opening_ksize={self.opening_ksize} must be >= 0 (0 = off)")
        if self.widen is not None and not self.widen > 1.0:
            raise ValueError(f"widen={self.widen} must be > 1 (or None: no perspective cut)")
        if self.shadow_tolerance is not None and not 0.0 < self.shadow_tolerance < 1.0:
            raise ValueError(
                f"shadow_tolerance={self.shadow_tolerance} must be a chromaticity distance "
                "in (0, 1), or None for no shadow matching"
            )
        if not 1.0 <= self.shadow_min_ratio <= self.shadow_max_ratio:
            raise ValueError(
                f"shadow_min_ratio={self.shadow_min_ratio}, shadow_max_ratio="
                f"{self.shadow_max_ratio} must satisfy 1 <= min <= max (brightness factors)"
            )
        if self.shadow_min_blue_shift is not None and not -1.0 < self.shadow_min_blue_shift < 1.0:
            raise ValueError(
                f"shadow_min_blue_shift={self.shadow_min_blue_shift} must be a chromaticity "
                "difference in (-1, 1), or None for no direction test"
            )
        if self.shadow_veto_shift is not None and not 0.0 <= self.shadow_veto_shift < 1.0:
            raise ValueError(
                f"shadow_veto_shift={self.shadow_veto_shift} must be a chromaticity "
                "difference in [0, 1), or None for no veto"
            )
        if self.shadow_veto_shift is not None and self.shadow_tolerance is None:
            raise ValueError(
                f"shadow_veto_shift={self.shadow_veto_shift} needs shadow_tolerance (the "
                "veto is part of the shadow test); set both, or shadow_veto_shift=None"
            )
        if self.blanket_rows is not None and not 0.0 <= self.blanket_rows < 1.0:
            raise ValueError(
                f"blanket_rows={self.blanket_rows} must be a fraction of the rows in [0, 1), "
                "or None to keep every model"
            )
        if not 0.0 <= self.shadow_min_sum <= 765.0:
            raise ValueError(
                f"shadow_min_sum={self.shadow_min_sum} must be in [0, 765] (mean R + G + B)"
            )
        if not 0.0 <= self.temporal_alpha <= 1.0:
            raise ValueError(
                f"temporal_alpha={self.temporal_alpha} must be in [0, 1] (0 = no smoothing)"
            )
        for name in ("alpha", "beta", "max_v", "max_w"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)} must be > 0")

    def replace(self, **changes: object) -> PathFollowerConfig:
        """Return a copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


#: The ``thesis`` preset: chapter 4 as written.
THESIS = PathFollowerConfig()

#: The ``robust`` preset: every change was kept because it raised the mean IoU on
#: ``shared/data/paths-dev`` without lowering the synthetic scenes' scores
#: (``bench/results/paths-history.md`` has the measurements).
ROBUST = PathFollowerConfig(
    # A horizon below the prior row is implausible for a forward camera near the ground
    # and crops away the far path (a corridor's floor reflections and rendered gravel
    # out-edge the tree line): the crop never starts below the prior.
    horizon_max_frac=0.35,
    horizon_prior_frac=0.35,
    # ROI pixels near the ROI's centre count more towards the coverage c, and a narrower
    # ROI mixes less verge into the path model on narrow trails.
    roi_weighting="centre",
    roi_width_frac=0.2,
    # Classification floors for the drift of the whole visible path (4.6.2 says they
    # "may need to be adjusted"): standard deviations 30 deg, 0.14, 0.17, and at least
    # twice the ROI's own variance per channel (glossy corridor floors).
    classify_floor=(900.0, 0.02, 0.03),
    classify_floor_gain=2.0,
    # A segment with a kept model's chromaticity (within 0.07), 1.5 to 8 times darker or
    # brighter, whose darker side is bluer (lit by the sky only) by >= 0.01, is path too:
    # a sunlit path ahead of a shadowed ROI, or the reverse.
    shadow_tolerance=0.07,
    shadow_min_ratio=1.5,
    shadow_max_ratio=8.0,
    shadow_min_blue_shift=0.01,
    # With shadows rejoined, a thin band of shadow-matched segments along the crop's top
    # can out-perimeter the path: choose the patch that overlaps the ROI most.
    region="roi_overlap",
    # A darker match whose darker side is less blue by >= 0.02 is another material, not
    # shade (a verge and brush beside a trail): twice the shadow test's margin.
    shadow_veto_shift=0.02,
    # A kept model covering the full width on more than half of the crop rows, of
    # another material than a kept model that does not, is the verge.
    blanket_rows=0.5,
    # A path narrows towards the horizon: above a row 3x wider than the narrowest below
    # it the region is a tree band or verge joined over a neck.
    widen=3.0,
)

#: Named configurations for ``exanav eval-paths --method`` and ``exanav follow --method``.
PRESETS = {"thesis": THESIS, "robust": ROBUST}
METHODS = tuple(PRESETS)


def method_config(method: str, **overrides: object) -> PathFollowerConfig:
    """Return a preset with ``overrides`` applied (validated again).

    Parameters
    ----------
    method : str
        ``"thesis"`` (chapter 4 as written) or ``"robust"`` (:data:`ROBUST`).
    **overrides
        :class:`PathFollowerConfig` fields to set on top (e.g. ``segmenter``).
    """
    preset = PRESETS.get(method)
    if preset is None:
        raise ValueError(f"method={method!r} is not known; use one of {', '.join(METHODS)}")
    return preset.replace(**overrides) if overrides else preset
