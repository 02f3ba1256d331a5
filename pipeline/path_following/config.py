"""The chapter 4 path follower's parameters: one small frozen config per stage.

:class:`PathFollowerConfig` composes the configs of the follower's stages, in the order a
frame runs through them: :class:`HorizonConfig`, :class:`BlurConfig`,
:class:`SegmentConfig`, :class:`PathModelConfig` (the segment table's ROI weights, the
ROI model merging and the coverage ``c``), :class:`ClassifyConfig` (with an optional
:class:`ShadowConfig`), :class:`RegionConfig` and :class:`ControlConfig`. Each validates
itself; an optional feature is ``None`` when off. :data:`THESIS` and :data:`ROBUST` are
plain values of these configs.

Defaults follow the thesis (De Cristóforis 2013, sections 4.4 to 4.9) where it gives a
value (10 horizon stripes, median blur, graph threshold t = 140, Quick shift sigma = 2 and
tau = 8, 320x240 frames); the values it leaves open (ROI size, coverage ``c``, the minimum
covariance floors of equation 4.4, the motion constants alpha and beta) were chosen on
the synthetic scenes of ``tests/scenes.py`` and are marked "chosen here".

Overrides by name (:func:`method_config`, :meth:`PathFollowerConfig.override`, the
follow experiment's ``follower={...}``) take either a dotted ``"stage.field"`` key
(``"segment.algorithm"``, ``"classify.shadow.tolerance"``) or one of the flat names of
:data:`FLAT_KEYS` (``segmenter``, ``opening_ksize``...), which map onto stage fields.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

__all__ = [
    "ADAPTIVE",
    "FLAT_KEYS",
    "METHODS",
    "ONLINE_COMBINE",
    "ONLINE_FEATURES",
    "PRESETS",
    "ROBUST",
    "SEGMENTERS",
    "STAGE_CONFIGS",
    "THESIS",
    "BlurConfig",
    "ClassifyConfig",
    "ControlConfig",
    "HorizonConfig",
    "OnlineConfig",
    "PathFollowerConfig",
    "PathModelConfig",
    "RegionConfig",
    "SegmentConfig",
    "ShadowConfig",
    "method_config",
]

#: Segmentation back ends understood by :attr:`SegmentConfig.algorithm`.
SEGMENTERS = ("auto", "graph", "quickshift")

Floors = tuple[float, float, float]


def _floors(h_deg: float, s: float, v: float) -> Floors:
    """Return per-channel variance floors from standard deviations (H [deg], S, V)."""
    return (h_deg**2, s**2, v**2)


def _require(ok: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``ok``."""
    if not ok:
        raise ValueError(message)


def _positive(stage: str, config: object, *names: str) -> None:
    """Check that every named field of ``config`` is > 0."""
    for name in names:
        value = getattr(config, name)
        _require(value > 0, f"{stage}.{name}={value} must be > 0")


def _unit_interval(stage: str, config: object, *names: str) -> None:
    """Check that every named field of ``config`` lies in [0, 1)."""
    for name in names:
        value = getattr(config, name)
        _require(0.0 <= value < 1.0, f"{stage}.{name}={value} must be in [0, 1)")


def _check_floors(stage: str, name: str, value: Floors) -> None:
    """Check three positive HSV variance floors."""
    ok = len(tuple(value)) == 3 and all(f > 0 for f in value)
    _require(ok, f"{stage}.{name}={tuple(value)} must be 3 HSV variances > 0 (H deg^2, S, V)")


@dataclass(frozen=True)
class HorizonConfig:
    """Horizon detection (4.4) and where the crop below it starts.

    Attributes
    ----------
    stripes : int
        Horizontal stripes of the horizon histogram (thesis: 10).
    min_frac, max_frac : float
        A detected horizon row outside ``[min_frac, max_frac] * H`` is replaced by the
        prior (the thesis: 0 and 1, no limits).
    prior_frac : float or None
        Prior horizon row as a fraction of H, used for implausible or missing horizons;
        None (the thesis) keeps the detected row (0 when none was found).
    min_crop_rows : int
        The crop below the horizon keeps at least this many rows [px] (chosen here: a
        horizon found in the bottom rows would leave nothing to segment).
    """

    stripes: int = 10
    min_frac: float = 0.0
    max_frac: float = 1.0
    prior_frac: float | None = None
    min_crop_rows: int = 24

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        _require(self.stripes >= 2, f"horizon.stripes={self.stripes} must be >= 2")
        _require(self.min_crop_rows >= 8,
                 f"horizon.min_crop_rows={self.min_crop_rows} must be >= 8")  # fmt: skip
        _require(0.0 <= self.min_frac <= self.max_frac <= 1.0,
                 f"horizon.min_frac={self.min_frac}, horizon.max_frac={self.max_frac} must "
                 "satisfy 0 <= min <= max <= 1")  # fmt: skip
        _require(self.prior_frac is None or 0.0 <= self.prior_frac < 1.0,
                 f"horizon.prior_frac={self.prior_frac} must be in [0, 1), or None to keep "
                 "the detected row")  # fmt: skip


@dataclass(frozen=True)
class BlurConfig:
    """Median blur of the crop (4.3, 4.5).

    Attributes
    ----------
    ksize : int
        Aperture, 3 or 5 (the thesis does not give the size; 5 chosen here).
    backend : str
        ``"kernels"`` (Warp, any device), ``"opencv"`` (host, CPU device only) or
        ``"auto"``: OpenCV on the CPU with the graph segmenter, the kernels otherwise (on
        one CPU core the Warp median 5 of a 320x160 crop is an order of magnitude slower
        than OpenCV's; the results are identical, see the tests).
    """

    ksize: int = 5
    backend: str = "auto"

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        _require(self.ksize in (3, 5), f"blur.ksize={self.ksize} must be 3 or 5")
        _require(self.backend in ("auto", "kernels", "opencv"),
                 f"blur.backend={self.backend!r} is not known; use auto, kernels or opencv")


@dataclass(frozen=True)
class SegmentConfig:
    """Segmentation of the blurred crop (4.5).

    Attributes
    ----------
    algorithm : str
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
    """

    algorithm: str = "auto"
    graph_k: float = 140.0
    graph_sigma: float = 0.0
    graph_min_size: int = 50
    quickshift_sigma: float = 2.0
    quickshift_tau: float = 8.0
    quickshift_ratio: float = 0.25

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        _require(self.algorithm in SEGMENTERS,
                 f"segment.algorithm={self.algorithm!r} is not known; use one of "
                 f"{', '.join(SEGMENTERS)}")  # fmt: skip
        _positive("segment", self, "graph_k", "quickshift_sigma", "quickshift_tau",
                  "quickshift_ratio")  # fmt: skip
        _require(self.graph_sigma >= 0,
                 f"segment.graph_sigma={self.graph_sigma} must be >= 0 (0 = no smoothing)")
        _require(self.graph_min_size >= 1,
                 f"segment.graph_min_size={self.graph_min_size} must be >= 1")  # fmt: skip


@dataclass(frozen=True)
class PathModelConfig:
    """The ROI, its segment table and the path model merged from it (4.6).

    Attributes
    ----------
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
    mahalanobis_threshold : float
        Right-hand side of equation 4.3 (thesis: 1), for the merging and for the
        classification of every segment against the kept models.
    min_saturation_for_hue : float
        Segments whose mean saturation is below this have an undefined hue; the hue
        difference to such a segment is scaled by the smaller saturation of the pair
        (chosen here; hue of grey pixels is noise in any HSV conversion). Used wherever
        equation 4.3 is.
    """

    roi_width_frac: float = 0.3
    roi_height_frac: float = 0.2
    roi_weighting: str = "uniform"
    coverage: float = 0.1
    merge_floor: Floors = field(default=_floors(8.0, 0.04, 0.04))
    mahalanobis_threshold: float = 1.0
    min_saturation_for_hue: float = 0.15

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        for name in ("roi_width_frac", "roi_height_frac"):
            value = getattr(self, name)
            _require(0.0 < value <= 1.0, f"path_model.{name}={value} must be in (0, 1]")
        _require(self.roi_weighting in ("uniform", "centre"),
                 f"path_model.roi_weighting={self.roi_weighting!r} is not known; use "
                 "'uniform' or 'centre'")  # fmt: skip
        _unit_interval("path_model", self, "coverage")
        _check_floors("path_model", "merge_floor", self.merge_floor)
        _positive("path_model", self, "mahalanobis_threshold")
        _require(0.0 <= self.min_saturation_for_hue <= 1.0,
                 f"path_model.min_saturation_for_hue={self.min_saturation_for_hue} must be "
                 "in [0, 1]")  # fmt: skip


@dataclass(frozen=True)
class ShadowConfig:
    """Shadow-tolerant matching by chromaticity ``rgb / (r + g + b)`` (:mod:`kernels.classify`).

    A segment whose mean chromaticity lies within ``tolerance`` (Euclidean) of a kept
    model's also joins the path class, at a brightness factor (mean ``R + G + B``) between
    ``min_ratio`` and ``max_ratio`` of the model's, either way.

    Attributes
    ----------
    tolerance : float
        Largest chromaticity distance of a match, in (0, 1).
    min_ratio : float
        Smallest brightness factor of a match (>= 1): segments at about the model's
        brightness are left to equation 4.3. Also the veto's smallest step.
    max_ratio : float
        Largest brightness factor of a match (>= ``min_ratio``).
    min_sum : float
        Segments or models darker than this mean ``R + G + B`` (0..765) never match by
        chromaticity (their chromaticity is quantisation noise).
    min_blue_shift : float or None
        The darker of the pair must be bluer (blue chromaticity higher) by at least this
        much: a shadow is lit by the sky alone (None: no direction test).
    veto_shift : float or None
        A segment at least ``min_ratio`` darker or brighter than a kept model, whose
        darker side is *less* blue by at least this much, does not match that model by
        equation 4.3 either: a shadow turns bluer, so this is another, darker material
        (a brown verge beside a grey trail). None: no veto.
    """

    tolerance: float
    min_ratio: float = 1.0
    max_ratio: float = 8.0
    min_sum: float = 30.0
    min_blue_shift: float | None = None
    veto_shift: float | None = None

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        _require(0.0 < self.tolerance < 1.0,
                 f"classify.shadow.tolerance={self.tolerance} must be a chromaticity distance "
                 "in (0, 1) (classify.shadow=None: no shadow matching)")  # fmt: skip
        _require(1.0 <= self.min_ratio <= self.max_ratio,
                 f"classify.shadow.min_ratio={self.min_ratio}, classify.shadow.max_ratio="
                 f"{self.max_ratio} must satisfy 1 <= min <= max (brightness factors)")  # fmt: skip
        _require(0.0 <= self.min_sum <= 765.0,
                 f"classify.shadow.min_sum={self.min_sum} must be in [0, 765] "
                 "(mean R + G + B)")  # fmt: skip
        shift = self.min_blue_shift
        _require(shift is None or -1.0 < shift < 1.0,
                 f"classify.shadow.min_blue_shift={shift} must be a chromaticity difference "
                 "in (-1, 1), or None for no direction test")  # fmt: skip
        veto = self.veto_shift
        _require(veto is None or 0.0 <= veto < 1.0,
                 f"classify.shadow.veto_shift={veto} must be a chromaticity difference in "
                 "[0, 1), or None for no veto")  # fmt: skip


#: Feature sets of :attr:`OnlineConfig.features` (indices into
#: :data:`exanav.kernels.segment_features.FEATURE_NAMES`).
ONLINE_FEATURES = {
    "all": tuple(range(10)),
    # colour and texture only: chroma pair, intensity, saturation, texture
    "appearance": (0, 1, 2, 3, 4),
}
#: How :attr:`OnlineConfig.combine` joins the classifier's mask with equation 4.3's.
ONLINE_COMBINE = ("replace", "and")


@dataclass(frozen=True)
class OnlineConfig:
    """A classifier over richer per-segment features, trained on every frame (4.6 extended).

    Positives: the segments of the kept ROI models. Negatives: other segments whose
    centroid lies in the crop's upper ``negative_rows`` and whose bounding box touches
    the left or right border. A ridge-regularised logistic regression, trained on them,
    decides every segment (:mod:`exanav.kernels.segment_features`). With no negatives in a frame
    (a path as wide as the crop) equation 4.3 decides instead.

    The defaults are the values chosen by leave-one-source-out cross-validation on
    ``paths-dev`` (``bench/path_online_cv.py``, ``bench/results/paths-online.md``).

    Attributes
    ----------
    ridge : float
        Ridge penalty on the standardised weights (each class weighs 1).
    iterations : int
        Newton steps of the training.
    negative_rows : float
        Negatives have their centroid above this fraction of the crop's height.
    threshold : float
        A segment with a path probability above it is path.
    features : str
        ``"all"`` (colour, texture, position and shape) or ``"appearance"`` (colour and
        texture only): :data:`ONLINE_FEATURES`.
    pixel_weights : bool
        Weigh the segments of a class by their pixels (False: equally).
    exclude_matched : bool
        Segments that equation 4.3 (with the shadow match) calls path are never
        negatives: a floor as wide as the crop reaches its side borders.
    combine : str
        ``"replace"``: the classifier's decisions are the mask; ``"and"``: path where the
        classifier and equation 4.3 (with its shadow match and blanket test) both say so.
    """

    ridge: float = 0.1
    iterations: int = 8
    negative_rows: float = 1.0
    threshold: float = 0.5
    features: str = "appearance"
    pixel_weights: bool = False
    exclude_matched: bool = True
    combine: str = "replace"

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        _require(self.ridge > 0, f"classify.online.ridge={self.ridge} must be > 0")
        _require(isinstance(self.iterations, int) and 1 <= self.iterations <= 50,
                 f"classify.online.iterations={self.iterations!r} must be an int in 1..50")
        _require(0.0 < self.negative_rows <= 1.0,
                 f"classify.online.negative_rows={self.negative_rows} must be a fraction of "
                 "the crop's rows in (0, 1]")  # fmt: skip
        _require(0.0 < self.threshold < 1.0,
                 f"classify.online.threshold={self.threshold} must be a probability in (0, 1)")
        _require(self.features in ONLINE_FEATURES,
                 f"classify.online.features={self.features!r} is not known; use one of "
                 f"{', '.join(ONLINE_FEATURES)}")  # fmt: skip
        _require(self.combine in ONLINE_COMBINE,
                 f"classify.online.combine={self.combine!r} is not known; use one of "
                 f"{', '.join(ONLINE_COMBINE)}")  # fmt: skip

    @property
    def use(self) -> tuple[bool, ...]:
        """Per-feature flags of :attr:`features` (10, in FEATURE_NAMES order)."""
        chosen = ONLINE_FEATURES[self.features]
        return tuple(i in chosen for i in range(10))


@dataclass(frozen=True)
class ClassifyConfig:
    """Every segment against the kept path models (4.6.2, equation 4.3).

    Attributes
    ----------
    floor : tuple of 3 float
        The classification's floors of equation 4.4, separate from the merging's (4.6.2:
        they account for the appearance drift of the whole visible path).
    floor_gain : float or None
        Each floor is raised to at least this many times the ROI's own variance in that
        channel (:func:`.model.roi_spread`). None (the thesis): fixed floors.
    shadow : ShadowConfig or None
        Shadow-tolerant matching; None (the thesis): off, and so are its veto and the
        blankets' same-surface exception.
    blanket_rows : float or None
        A kept model whose matches cover >= 95 % of the crop's width on more than this
        fraction of its rows is a blanket (a path seen from on it narrows towards the
        horizon, a verge model that also matches the trees does not) and is dropped,
        unless every kept model is one, or (with the shadow match and its veto on) it
        can be the same surface as a model that is no blanket (a paved square in sun and
        shade). None (the thesis): off.
    online : OnlineConfig or None
        A classifier trained on every frame decides the segments instead of (or with)
        equation 4.3; None (the thesis): off.
    """

    floor: Floors = field(default=_floors(12.0, 0.06, 0.08))
    floor_gain: float | None = None
    shadow: ShadowConfig | None = None
    blanket_rows: float | None = None
    online: OnlineConfig | None = None

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        _check_floors("classify", "floor", self.floor)
        _require(self.floor_gain is None or self.floor_gain > 0,
                 f"classify.floor_gain={self.floor_gain} must be > 0, or None for fixed "
                 "floors")  # fmt: skip
        _require(self.shadow is None or isinstance(self.shadow, ShadowConfig),
                 f"classify.shadow={self.shadow!r} must be a ShadowConfig, or None")  # fmt: skip
        rows = self.blanket_rows
        _require(rows is None or 0.0 <= rows < 1.0,
                 f"classify.blanket_rows={rows} must be a fraction of the rows in [0, 1), or "
                 "None to keep every model")  # fmt: skip
        _require(self.online is None or isinstance(self.online, OnlineConfig),
                 f"classify.online={self.online!r} must be an OnlineConfig, or None")  # fmt: skip


@dataclass(frozen=True)
class RegionConfig:
    """The path region among the classified patches (4.7).

    Attributes
    ----------
    opening_ksize : int
        Size [px] of the square structuring element of the morphological opening
        (chosen here). 0 disables the opening.
    select : str
        How the path patch is chosen: ``"perimeter"`` (largest contour perimeter, thesis
        4.7) or ``"roi_overlap"`` (largest overlap with the ROI).
    widen : float or None
        Perspective prior: going up from the bottom, cut the region at the first row
        wider than ``widen`` times the narrowest row below it
        (:func:`.contour.cut_where_widening`). None: the thesis (no cut).
    """

    opening_ksize: int = 7
    select: str = "perimeter"
    widen: float | None = None

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        _require(self.opening_ksize >= 0,
                 f"region.opening_ksize={self.opening_ksize} must be >= 0 (0 = off)")  # fmt: skip
        _require(self.select in ("perimeter", "roi_overlap"),
                 f"region.select={self.select!r} is not known; use 'perimeter' or "
                 "'roi_overlap'")  # fmt: skip
        _require(self.widen is None or self.widen > 1.0,
                 f"region.widen={self.widen} must be > 1 (or None: no perspective cut)")


@dataclass(frozen=True)
class ControlConfig:
    """Middle points, the control law (4.8) and the frame's status.

    Attributes
    ----------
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

    alpha: float = 1.0e-4
    beta: float = 2.5e-3
    max_v: float = 0.5
    max_w: float = 1.5
    min_midpoints_frac: float = 0.2
    min_model_coverage: float = 0.5
    min_path_value: float = 0.06

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        _positive("control", self, "alpha", "beta", "max_v", "max_w")
        _unit_interval("control", self, "min_midpoints_frac", "min_model_coverage",
                       "min_path_value")  # fmt: skip


#: Stage field of :class:`PathFollowerConfig` -> its config class, in frame order.
STAGE_CONFIGS: dict[str, type] = {
    "horizon": HorizonConfig,
    "blur": BlurConfig,
    "segment": SegmentConfig,
    "path_model": PathModelConfig,
    "classify": ClassifyConfig,
    "region": RegionConfig,
    "control": ControlConfig,
}


@dataclass(frozen=True)
class PathFollowerConfig:
    """Parameters of the segmentation-based path follower (thesis chapter 4), by stage.

    Attributes
    ----------
    horizon : HorizonConfig
    blur : BlurConfig
    segment : SegmentConfig
    path_model : PathModelConfig
    classify : ClassifyConfig
    region : RegionConfig
    control : ControlConfig
        The stages' configs (their classes document every field).
    temporal_alpha : float
        Temporal consistency for video, across stages: weight of the current frame in the
        exponential smoothing of the horizon row and of the classified mask across the
        frames of one :class:`PathFollower` (a pixel is path when its smoothed value is
        >= 1/2, so with a weight < 1/2 a path seen in one frame only, or lost in one
        frame only, does not change the mask); the previous frame's kept path models
        also classify. 0 (the thesis): every frame on its own;
        :meth:`PathFollower.reset` forgets the state.

    Examples
    --------
    >>> THESIS.override(segmenter="graph").segment.algorithm
    'graph'
    >>> THESIS.replace(region=RegionConfig(opening_ksize=5)).region.opening_ksize
    5
    """

    horizon: HorizonConfig = field(default_factory=HorizonConfig)
    blur: BlurConfig = field(default_factory=BlurConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    path_model: PathModelConfig = field(default_factory=PathModelConfig)
    classify: ClassifyConfig = field(default_factory=ClassifyConfig)
    region: RegionConfig = field(default_factory=RegionConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    temporal_alpha: float = 0.0

    def __post_init__(self) -> None:
        """Validate the composition; each stage config validated itself."""
        for name, cls in STAGE_CONFIGS.items():
            value = getattr(self, name)
            _require(isinstance(value, cls),
                     f"{name}={value!r} must be a {cls.__name__}")  # fmt: skip
        _require(0.0 <= self.temporal_alpha <= 1.0,
                 f"temporal_alpha={self.temporal_alpha} must be in [0, 1] (0 = no smoothing)")

    def replace(self, **changes: object) -> PathFollowerConfig:
        """Return a copy with whole stage configs (or ``temporal_alpha``) replaced."""
        return dataclasses.replace(self, **changes)

    def override(self, **overrides: object) -> PathFollowerConfig:
        """Return a copy with fields set by name: ``"stage.field"`` keys or :data:`FLAT_KEYS`.

        Raises
        ------
        ValueError
            For an unknown key, a shadow field while shadow matching is off, or a value a
            stage rejects.
        """
        stages: dict[str, dict[str, object]] = {}
        shadow: dict[str, tuple[object, str]] = {}
        online: dict[str, object] = {}
        top: dict[str, object] = {}
        for key, value in overrides.items():
            path = _path_of(key)
            if len(path) == 1:
                top[path[0]] = value
            elif len(path) == 3 and path[1] == "shadow":
                shadow[path[2]] = (value, key)
            elif len(path) == 3:
                online[path[2]] = value
            else:
                stages.setdefault(path[0], {})[path[1]] = value
        if shadow:  # all of a stage's changes at once: no half-changed stage is validated
            classify = stages.setdefault("classify", {})
            classify["shadow"] = _shadow_with(classify.get("shadow", self.classify.shadow), shadow)
        if online:  # a field of a classifier that is off switches it on, with the defaults
            classify = stages.setdefault("classify", {})
            current = classify.get("online", self.classify.online)
            classify["online"] = dataclasses.replace(current or OnlineConfig(), **online)
        for name, changes in stages.items():
            top[name] = dataclasses.replace(getattr(self, name), **changes)
        return dataclasses.replace(self, **top)


#: Flat override names (the CLI's, the experiments' ``follower={...}``) -> stage field.
FLAT_KEYS: dict[str, str] = {
    "horizon_stripes": "horizon.stripes",
    "horizon_min_frac": "horizon.min_frac",
    "horizon_max_frac": "horizon.max_frac",
    "horizon_prior_frac": "horizon.prior_frac",
    "min_crop_rows": "horizon.min_crop_rows",
    "blur_ksize": "blur.ksize",
    "blur": "blur.backend",
    "segmenter": "segment.algorithm",
    **{name: f"segment.{name}" for name in (
        "graph_k", "graph_sigma", "graph_min_size",
        "quickshift_sigma", "quickshift_tau", "quickshift_ratio")},
    **{name: f"path_model.{name}" for name in (
        "roi_width_frac", "roi_height_frac", "roi_weighting", "coverage", "merge_floor",
        "mahalanobis_threshold", "min_saturation_for_hue")},
    "classify_floor": "classify.floor",
    "classify_floor_gain": "classify.floor_gain",
    "blanket_rows": "classify.blanket_rows",
    "online": "classify.online",
    **{f"online_{name}": f"classify.online.{name}" for name in (
        "ridge", "iterations", "negative_rows", "threshold", "features", "pixel_weights",
        "exclude_matched", "combine")},
    **{f"shadow_{name}": f"classify.shadow.{name}" for name in (
        "tolerance", "min_ratio", "max_ratio", "min_sum", "min_blue_shift", "veto_shift")},
    "opening_ksize": "region.opening_ksize",
    "region": "region.select",
    "widen": "region.widen",
    "temporal_alpha": "temporal_alpha",
    **{name: f"control.{name}" for name in (
        "alpha", "beta", "max_v", "max_w",
        "min_midpoints_frac", "min_model_coverage", "min_path_value")},
}  # fmt: skip

#: Every attribute path an override may set.
_PATHS = frozenset(
    {("temporal_alpha",)}
    | {(name, f.name) for name, cls in STAGE_CONFIGS.items() for f in dataclasses.fields(cls)}
    | {("classify", "shadow", f.name) for f in dataclasses.fields(ShadowConfig)}
    | {("classify", "online", f.name) for f in dataclasses.fields(OnlineConfig)}
)


def _path_of(key: str) -> tuple[str, ...]:
    """Return the attribute path of an override key, or raise naming the key and the fix."""
    path = tuple(FLAT_KEYS.get(key, key).split("."))
    if path not in _PATHS:
        raise ValueError(
            f"{key!r} is not a path-follower setting; use 'stage.field' (stages: "
            f"{', '.join(STAGE_CONFIGS)}; e.g. 'segment.algorithm') or a flat name of "
            f"exanav.pipeline.path_following.config.FLAT_KEYS (e.g. segmenter, opening_ksize)"
        )
    return path


def _shadow_with(current: object, changes: Mapping[str, tuple[object, str]]) -> object:
    """Return the shadow config with ``changes``: ``tolerance=None`` switches matching off.

    ``changes`` maps a :class:`ShadowConfig` field to ``(value, the key that set it)``.
    """
    values = {name: value for name, (value, _) in changes.items()}
    if "tolerance" in values and values["tolerance"] is None:
        current = None
        del values["tolerance"]
    if current is None and "tolerance" not in values:
        on = [f"{key}={value!r}" for value, key in changes.values() if value is not None]
        if on:
            raise ValueError(
                f"{on[0]} needs shadow matching, which is off (classify.shadow=None); set "
                "shadow_tolerance (classify.shadow.tolerance) too"
            )
        return None  # an option of a feature that is off stays off
    if current is None:
        return ShadowConfig(**values)
    return dataclasses.replace(current, **values)


#: The ``thesis`` preset: chapter 4 as written.
THESIS = PathFollowerConfig()

#: The ``robust`` preset: every change was kept because it raised the mean IoU on
#: ``shared/data/paths-dev`` without lowering the synthetic scenes' scores
#: (``bench/results/paths-history.md`` has the measurements).
ROBUST = PathFollowerConfig(
    # A horizon below the prior row is implausible for a forward camera near the ground
    # and crops away the far path (a corridor's floor reflections and rendered gravel
    # out-edge the tree line): the crop never starts below the prior.
    horizon=HorizonConfig(max_frac=0.35, prior_frac=0.35),
    # ROI pixels near the ROI's centre count more towards the coverage c, and a narrower
    # ROI mixes less verge into the path model on narrow trails.
    path_model=PathModelConfig(roi_weighting="centre", roi_width_frac=0.2),
    classify=ClassifyConfig(
        # Floors for the drift of the whole visible path (4.6.2 says they "may need to
        # be adjusted"): standard deviations 30 deg, 0.14, 0.17, and at least twice the
        # ROI's own variance per channel (glossy corridor floors).
        floor=(900.0, 0.02, 0.03),
        floor_gain=2.0,
        # A segment with a kept model's chromaticity (within 0.07), 1.5 to 8 times darker
        # or brighter, whose darker side is bluer (lit by the sky only) by >= 0.01, is
        # path too: a sunlit path ahead of a shadowed ROI, or the reverse. A darker match
        # whose darker side is less blue by >= 0.02 is another material, not shade (a
        # verge and brush beside a trail): twice the shadow test's margin.
        shadow=ShadowConfig(tolerance=0.07, min_ratio=1.5, max_ratio=8.0,
                            min_blue_shift=0.01, veto_shift=0.02),
        # A kept model covering the full width on more than half of the crop rows, of
        # another material than a kept model that does not, is the verge.
        blanket_rows=0.5,
    ),
    region=RegionConfig(
        # With shadows rejoined, a thin band of shadow-matched segments along the crop's
        # top can out-perimeter the path: choose the patch that overlaps the ROI most.
        select="roi_overlap",
        # A path narrows towards the horizon: above a row 3x wider than the narrowest
        # below it the region is a tree band or verge joined over a neck.
        widen=3.0,
    ),
)

#: The ``adaptive`` preset: :data:`ROBUST` with the online per-segment classifier
#: (:class:`OnlineConfig`, its cross-validated defaults) deciding the segments. Not the
#: default: its cross-validated mean IoU on ``paths-dev`` is below the robust preset's
#: (``bench/results/paths-online.md``).
ADAPTIVE = ROBUST.replace(classify=dataclasses.replace(ROBUST.classify, online=OnlineConfig()))

#: Named configurations for ``exanav eval-paths --method`` and ``exanav follow --method``.
PRESETS = {"thesis": THESIS, "robust": ROBUST, "adaptive": ADAPTIVE}
METHODS = tuple(PRESETS)


def method_config(method: str, **overrides: object) -> PathFollowerConfig:
    """Return a preset with ``overrides`` applied (validated again).

    Parameters
    ----------
    method : str
        ``"thesis"`` (chapter 4 as written), ``"robust"`` (:data:`ROBUST`) or
        ``"adaptive"`` (:data:`ADAPTIVE`).
    **overrides
        Settings on top, by name (:meth:`PathFollowerConfig.override`): a flat name of
        :data:`FLAT_KEYS` (``segmenter="graph"``) or, through a mapping,
        ``"stage.field"`` (``**{"segment.algorithm": "graph"}``).

    Raises
    ------
    ValueError
        For an unknown method or key, or a value a stage rejects.
    """
    preset = PRESETS.get(method)
    if preset is None:
        raise ValueError(f"method={method!r} is not known; use one of {', '.join(METHODS)}")
    return preset.override(**overrides) if overrides else preset
