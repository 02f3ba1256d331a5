"""Simulated worlds: declarative JSON files turned into a renderable scene.

A world file (``robot/sim/worlds/NAME.json``) declares a flat ground with a base
material, *surfaces* painted on it (paths: polylines with a width; areas: polygons such
as plazas and halls), *objects* standing on it (trees, walls, buildings, hedges, doors,
posters, poles, rows of trees), an optional ceiling, the documented start pose and the
taught routes. :func:`load_world` parses and validates a file into a :class:`WorldSpec`;
:func:`build_world` bakes it, under an :class:`Appearance`, into a :class:`World`: the
ground texture map (colour with soft, irregular surface edges, hard shadows and snow
baked in), the traversable mask, the texture atlas and the static rectangles.

File format (all lengths in metres, angles in degrees)::

    {"name": "campus", "description": "...", "seed": 7,
     "extent": [x_min, y_min, x_max, y_max], "resolution_m": 0.025,
     "ground": "grass", "fog_m": 70, "ceiling": null | {"height_m": 2.8, "texel_m": 0.0047},
     "surfaces": [{"kind": "path", "points": [[x, y], ...], "width_m": 2.0,
                   "material": "gravel", "edge_m": 0.12, "rough_m": 0.15,
                   "traversable": true},
                  {"kind": "area", "points": [...polygon...], "material": "tiles",
                   "layer": 1}],
     "objects": [{"type": "tree", "at": [x, y], "height_m": 6, "crown_m": 4},
                 {"type": "row", "of": {"type": "tree", ...}, "from": [x, y],
                  "to": [x, y], "count": 6, "jitter_m": 0.5},
                 {"type": "wall", "from": [x, y], "to": [x, y], "height_m": 3,
                  "texture": "brick", "tile_m": [2, 2], "z0_m": 0, "offset_m": 0},
                 {"type": "building", "footprint": [[x, y], ...], "height_m": 9},
                 {"type": "hedge" | "door" | "poster", "from": ..., "to": ..., ...},
                 {"type": "pole", "at": [x, y], "height_m": 4},
                 {"type": "bush", "at": [x, y], "height_m": 1.2}],
     "start": [x, y, theta_deg],
     "routes": {"main": {"waypoints": [[x, y], ...], "description": "...",
                         "primitives": [...]}},
     "walkways": [[[x, y], ...], ...]}

A route may also say how the hybrid method of thesis chapter 7 travels it, as
``primitives`` in order: ``{"kind": "edge", "name": "east path", "path": "loop path",
"from": "plaza", "to": "plaza", "end": [x, y]}`` (path following along the surface
``path`` until the robot passes ``end``; ``from``/``to`` name the open areas it joins) and
``{"kind": "node", "name": "plaza", "waypoints": [[x, y], ...]}`` (the open area, taught as
turn-move segments through the waypoints). The scripted operator of ``exanav teach
--hybrid --auto`` reads them.

Surfaces are painted in ascending ``layer`` (default 0), in file order within a layer:
a plaza of layer 1 covers the ends of the paths of layer 0 that run into it, so a path
stops at the plaza's edge instead of running on across it with a rounded end.

``offset_m`` moves a wall-mounted object (door, poster) along the left normal of its
``from -> to`` direction, so it sits in front of the wall it hangs on.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from exanav.kernels.render import RECT_FIELDS, GroundMaps, SceneArrays
from exanav.robot.sim.textures import GROUND_MATERIALS, Atlas, build_atlas, periodic_noise
from exanav.robot.types import Pose2D

__all__ = [
    "SEASONS",
    "Appearance",
    "Route",
    "RoutePrimitive",
    "Surface",
    "World",
    "WorldSpec",
    "available_worlds",
    "build_world",
    "kelvin_to_gain",
    "load_world",
]

_log = logging.getLogger(__name__)
WORLD_DIR = Path(__file__).with_name("worlds")

# season -> (foliage colour, foliage density, grass colour, snow cover)
SEASONS: dict[str, tuple[tuple[float, float, float], float, tuple[float, float, float], float]] = {
    "summer": ((70, 105, 45), 1.0, (78, 112, 52), 0.0),
    "spring": ((95, 140, 55), 0.85, (86, 128, 56), 0.0),
    "autumn": ((160, 100, 38), 0.7, (112, 108, 60), 0.0),
    "winter": ((92, 82, 70), 0.22, (104, 104, 78), 0.75),
}
"""Season presets: foliage colour (RGB), foliage density, grass colour and snow cover."""


def kelvin_to_gain(kelvin: float) -> tuple[float, float, float]:
    """Per-channel gain that shifts a 6500 K white balance to ``kelvin``.

    Uses Tanner Helland's fit of the blackbody colour (1000 K to 40000 K), normalised
    so that 6500 K gives (1, 1, 1); lower temperatures are warmer (more red).
    """
    if not 1000.0 <= kelvin <= 40000.0:
        raise ValueError(f"color_temperature_k={kelvin} must be in [1000, 40000] K")

    def rgb(k: float) -> np.ndarray:
        t = k / 100.0
        r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
        g = (99.4708025861 * math.log(t) - 161.1195681661 if t <= 66
             else 288.1221695283 * (t - 60) ** -0.0755148492)
        if t >= 66:
            b = 255.0
        elif t <= 19:
            b = 0.0
        else:
            b = 138.5177312231 * math.log(t - 10) - 305.0447927307
        return np.clip(np.array([r, g, b]), 1.0, 255.0)

    gain = rgb(kelvin) / rgb(6500.0)
    return (float(gain[0]), float(gain[1]), float(gain[2]))


@dataclass(frozen=True)
class Appearance:
    """How the world looks on a given day (all variation seeded).

    Attributes
    ----------
    gain : float
        Overall exposure gain (1 = nominal).
    gamma : float
        Output gamma exponent (> 1 darkens mid-tones).
    color_temperature_k : float
        Illuminant colour temperature [K]; 6500 is neutral.
    season : str
        ``"summer"``, ``"spring"``, ``"autumn"`` or ``"winter"`` (:data:`SEASONS`).
    snow : float or None
        Snow cover in [0, 1]; None takes the season's.
    foliage_density : float or None
        Crown leaf density in (0, 1]; None takes the season's.
    shadows : bool
        Bake hard shadows of objects onto the ground.
    sun_azimuth_deg, sun_elevation_deg : float
        Sun direction (azimuth CCW from +x) [deg].
    shadow_strength : float
        Fraction of light removed in shadow, in [0, 1].
    clouds : float
        Sky cloud cover in [0, 1].
    pedestrians : int
        Number of people walking the world's walkways (moving occluders).
    """

    gain: float = 1.0
    gamma: float = 1.0
    color_temperature_k: float = 6500.0
    season: str = "summer"
    snow: float | None = None
    foliage_density: float | None = None
    shadows: bool = True
    sun_azimuth_deg: float = 150.0
    sun_elevation_deg: float = 42.0
    shadow_strength: float = 0.45
    clouds: float = 0.45
    pedestrians: int = 0

    def __post_init__(self) -> None:
        if self.season not in SEASONS:
            raise ValueError(f"season={self.season!r} must be one of {', '.join(SEASONS)}")
        if not self.gain > 0:
            raise ValueError(f"gain={self.gain} must be > 0")
        if not self.gamma > 0:
            raise ValueError(f"gamma={self.gamma} must be > 0")
        kelvin_to_gain(self.color_temperature_k)
        for name in ("snow", "foliage_density"):
            v = getattr(self, name)
            if v is not None and not 0.0 <= v <= 1.0:
                raise ValueError(f"{name}={v} must be in [0, 1] or None")
        if not 1.0 <= self.sun_elevation_deg <= 90.0:
            raise ValueError(f"sun_elevation_deg={self.sun_elevation_deg} must be in [1, 90]")
        if not 0.0 <= self.shadow_strength <= 1.0:
            raise ValueError(f"shadow_strength={self.shadow_strength} must be in [0, 1]")
        if not 0.0 <= self.clouds <= 1.0:
            raise ValueError(f"clouds={self.clouds} must be in [0, 1]")
        if self.pedestrians < 0:
            raise ValueError(f"pedestrians={self.pedestrians} must be >= 0")

    @property
    def channel_gain(self) -> tuple[float, float, float]:
        """Exposure gain times the colour-temperature gain, per RGB channel."""
        k = kelvin_to_gain(self.color_temperature_k)
        return (self.gain * k[0], self.gain * k[1], self.gain * k[2])

    def bake_key(self) -> tuple:
        """Return the fields that change the baked ground map and atlas (cache key)."""
        return (self.season, self.snow, self.foliage_density, self.shadows,
                self.sun_azimuth_deg, self.sun_elevation_deg, self.shadow_strength, self.clouds)


@dataclass(frozen=True)
class RoutePrimitive:
    """One primitive of a hybrid route (thesis 7.2): a path edge or an open-area node.

    Attributes
    ----------
    kind : {"edge", "node"}
    name : str
        The edge's or the node's name in the topological map.
    path : str
        Edges: the name of the path surface followed ("" for nodes).
    source, target : str
        Edges: the nodes the path leaves and reaches ("" for nodes).
    end : ndarray of shape (2,) or None
        Edges: the path following ends when the robot passes this point [m].
    waypoints : ndarray of shape (N, 2) or None
        Nodes: the turn-move waypoints across the open area [m], N >= 2.
    """

    kind: str
    name: str
    path: str = ""
    source: str = ""
    target: str = ""
    end: np.ndarray | None = None
    waypoints: np.ndarray | None = None


@dataclass(frozen=True)
class Route:
    """A taught route: a polyline of waypoints driven as turn-move segments.

    Attributes
    ----------
    name : str
    waypoints : ndarray of shape (N, 2), float64
        Waypoints [m]; the first is where the route starts.
    description : str
    primitives : tuple of RoutePrimitive
        How the hybrid method travels the route (empty: landmark teach-and-replay only).
    """

    name: str
    waypoints: np.ndarray
    description: str = ""
    primitives: tuple[RoutePrimitive, ...] = ()

    @property
    def length_m(self) -> float:
        """Length of the polyline [m]."""
        return float(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1).sum())

    @property
    def start_pose(self) -> Pose2D:
        """Where the route starts: its first waypoint, facing the second."""
        (x0, y0), (x1, y1) = self.waypoints[0], self.waypoints[1]
        return Pose2D(float(x0), float(y0), math.atan2(float(y1 - y0), float(x1 - x0)))

    def segments(self, start_theta: float) -> list[tuple[float, float]]:
        """Turn-move segments from the first waypoint with heading ``start_theta`` [rad].

        Returns
        -------
        list of (turn_rad, move_m)
            Turn on the spot by ``turn_rad`` (CCW > 0, in (-pi, pi]), then drive
            ``move_m`` straight, for each leg.
        """
        out: list[tuple[float, float]] = []
        heading = start_theta
        for a, b in zip(self.waypoints[:-1], self.waypoints[1:], strict=True):
            dx, dy = b - a
            bearing = math.atan2(dy, dx)
            turn = math.atan2(math.sin(bearing - heading), math.cos(bearing - heading))
            out.append((turn, float(math.hypot(dx, dy))))
            heading = bearing
        return out

    def lateral_error(self, x: float, y: float) -> float:
        """Signed distance from (x, y) to the route's centre line [m] (> 0: left of it)."""
        p = np.array([x, y], np.float64)
        a = self.waypoints[:-1]
        d = self.waypoints[1:] - a
        ll = np.maximum((d * d).sum(axis=1), 1e-12)
        s = np.clip(((p - a) * d).sum(axis=1) / ll, 0.0, 1.0)
        q = a + s[:, None] * d
        dist = np.linalg.norm(p - q, axis=1)
        k = int(np.argmin(dist))
        cross = d[k, 0] * (p[1] - a[k, 1]) - d[k, 1] * (p[0] - a[k, 0])
        return float(math.copysign(dist[k], cross)) if dist[k] > 0 else 0.0

    def end_pose(self, start_theta: float) -> Pose2D:
        """Pose at the last waypoint, heading along the last leg."""
        segs = self.segments(start_theta)
        heading = start_theta + sum(t for t, _ in segs)
        x, y = self.waypoints[-1]
        return Pose2D(float(x), float(y), math.atan2(math.sin(heading), math.cos(heading)))


@dataclass(frozen=True)
class Surface:
    """A path (polyline with width) or an area (polygon) painted on the ground."""

    kind: str
    points: np.ndarray
    material: str
    width_m: float = 0.0
    edge_m: float = 0.12
    rough_m: float = 0.12
    traversable: bool = True
    name: str = ""
    layer: int = 0


@dataclass(frozen=True)
class WorldSpec:
    """A parsed, validated world file (see the module notes for the format)."""

    name: str
    description: str
    seed: int
    extent: tuple[float, float, float, float]
    resolution_m: float
    ground: str
    surfaces: tuple[Surface, ...]
    objects: tuple[dict[str, Any], ...]
    start: Pose2D
    routes: dict[str, Route]
    walkways: tuple[np.ndarray, ...] = ()
    fog_m: float = 80.0
    ceiling: dict[str, float] | None = None
    source: str = ""


def available_worlds() -> list[str]:
    """Names of the worlds bundled with the package."""
    return sorted(p.stem for p in WORLD_DIR.glob("*.json"))


MAX_GROUND_TEXELS = 1 << 25
"""Most ground-map texels a world may have (extent over resolution): baking takes about
50 bytes per texel, and the bundled worlds have at most 7 million."""


def _xy_list(value: Any, where: str, min_len: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros((0, 0))
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < min_len:
        raise ValueError(
            f"{where} must be a list of at least {min_len} [x, y] points; got {value!r:.80}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where} has a NaN or infinite coordinate; every one must be finite")
    return arr


def _no_constants(token: str) -> None:
    raise ValueError(f"{token} is not a number JSON allows")


def _primitive(p: Any, where: str) -> RoutePrimitive:
    if not isinstance(p, dict) or p.get("kind") not in ("edge", "node"):
        raise ValueError(f"{where} must be an object with kind 'edge' or 'node'; got {p!r}")
    name = p.get("name")
    if not isinstance(name, str) or not name:
        raise ValueError(f"{where}: name={name!r} must be a non-empty string")
    if p["kind"] == "node":
        return RoutePrimitive("node", name, waypoints=_xy_list(p.get("waypoints"),
                                                               f"{where}.waypoints", 2))
    for key in ("path", "from", "to"):
        if not isinstance(p.get(key), str) or not p[key]:
            raise ValueError(f"{where}: {key}={p.get(key)!r} must name a path or a node")
    end = _xy_list([p.get("end")], f"{where}.end", 1)[0]
    return RoutePrimitive("edge", name, p["path"], p["from"], p["to"], end=end)


def load_world(world: str | Path) -> WorldSpec:
    """Load a world by bundled name (``"campus"``) or JSON file path.

    Raises
    ------
    ValueError
        If the name is unknown or the file is malformed (the message names the field).
    FileNotFoundError
        If a path is given and does not exist.
    """
    path = Path(world)
    if path.suffix != ".json":
        path = WORLD_DIR / f"{world}.json"
        if not path.is_file():
            raise ValueError(
                f"world {world!r} is not bundled; choose one of {', '.join(available_worlds())} "
                "or pass a path to a .json world file"
            )
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"), parse_constant=_no_constants)
    except UnicodeDecodeError as exc:
        raise ValueError(f"world {path}: not UTF-8 text (byte {exc.start})") from None
    except (json.JSONDecodeError, ValueError, RecursionError) as exc:
        raise ValueError(f"world {path}: not valid JSON ({exc})") from None
    return parse_world(data, source=str(path))


def parse_world(data: dict[str, Any], source: str = "<dict>") -> WorldSpec:
    """Validate a world dictionary (the JSON document) into a :class:`WorldSpec`.

    Raises
    ------
    ValueError
        Naming the world, the field and the problem, for any malformed document.
    """
    where = f"world {source}"
    if not isinstance(data, dict):
        raise ValueError(f"{where}: must be a JSON object, got {type(data).__name__}")
    try:
        return _parse_world(data, source, where)
    except (TypeError, KeyError, AttributeError, IndexError, OverflowError) as exc:
        # a field of the wrong JSON type deep inside: name the world and what broke
        raise ValueError(
            f"{where}: malformed ({type(exc).__name__}: {exc}); compare with a bundled world "
            "in robot/sim/worlds/"
        ) from None


def _finite(value: Any, where: str) -> float:
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{where}={value!r} must be a finite number")
    return number


def _parse_world(data: dict[str, Any], source: str, where: str) -> WorldSpec:
    for key in ("name", "extent", "start", "routes"):
        if key not in data:
            raise ValueError(f"{where}: missing required field {key!r}")
    ext = tuple(_finite(v, f"{where}: extent value") for v in data["extent"])
    if len(ext) != 4 or not (ext[2] > ext[0] and ext[3] > ext[1]):
        raise ValueError(f"{where}: extent={data['extent']!r} must be [x_min, y_min, x_max, y_max]")
    res = float(data.get("resolution_m", 0.02))
    if not 0.005 <= res <= 0.2:
        raise ValueError(f"{where}: resolution_m={res} must be in [0.005, 0.2] m")
    texels = math.ceil((ext[2] - ext[0]) / res) * math.ceil((ext[3] - ext[1]) / res)
    if texels > MAX_GROUND_TEXELS:
        raise ValueError(
            f"{where}: extent {ext} at resolution_m={res} needs {texels} ground texels, more "
            f"than {MAX_GROUND_TEXELS}; use a smaller extent or a coarser resolution_m"
        )
    ground = data.get("ground", "grass")
    if ground not in GROUND_MATERIALS:
        raise ValueError(f"{where}: ground={ground!r} must be one of {', '.join(GROUND_MATERIALS)}")
    surfaces = []
    for k, s in enumerate(data.get("surfaces", [])):
        sw = f"{where}: surfaces[{k}]"
        kind = s.get("kind")
        if kind not in ("path", "area"):
            raise ValueError(f"{sw}: kind={kind!r} must be 'path' or 'area'")
        mat = s.get("material", "gravel")
        if mat not in GROUND_MATERIALS:
            raise ValueError(f"{sw}: material={mat!r} must be one of {', '.join(GROUND_MATERIALS)}")
        pts = _xy_list(s.get("points"), f"{sw}.points", 2 if kind == "path" else 3)
        width = float(s.get("width_m", 0.0))
        if kind == "path" and not width > 0:
            raise ValueError(f"{sw}: width_m={width} must be > 0 for a path")
        layer = s.get("layer", 0)
        if isinstance(layer, bool) or not isinstance(layer, int) or not 0 <= layer <= 9:
            raise ValueError(f"{sw}: layer={layer!r} must be an integer in [0, 9] "
                             "(higher layers are painted over lower ones)")
        surfaces.append(Surface(kind, pts, mat, _finite(width, f"{sw}: width_m"),
                                _finite(s.get("edge_m", 0.12), f"{sw}: edge_m"),
                                _finite(s.get("rough_m", 0.12), f"{sw}: rough_m"),
                                bool(s.get("traversable", True)), str(s.get("name", "")),
                                layer))
    start = data["start"]
    if not isinstance(start, list) or len(start) != 3:
        raise ValueError(f"{where}: start={start!r} must be [x, y, theta_deg]")
    start_pose = Pose2D(*(_finite(v, f"{where}: start value") for v in start[:2]),
                        math.radians(_finite(start[2], f"{where}: start theta_deg")))
    routes = {}
    for name, r in data["routes"].items():
        rw = f"{where}: routes.{name}"
        prims = tuple(_primitive(p, f"{rw}.primitives[{k}]")
                      for k, p in enumerate(r.get("primitives", [])))
        paths = {sf.name for sf in surfaces if sf.kind == "path"}
        for k, prim in enumerate(prims):
            if prim.kind == "edge" and prim.path not in paths:
                raise ValueError(f"{rw}.primitives[{k}]: path={prim.path!r} is not a path "
                                 f"surface of the world; use one of {sorted(paths)}")
        routes[name] = Route(name, _xy_list(r.get("waypoints"), rw, 2),
                             str(r.get("description", "")), prims)
    if not routes:
        raise ValueError(f"{where}: routes is empty; a world names at least one taught route")
    walkways = tuple(_xy_list(w, f"{where}: walkways[{k}]", 2)
                     for k, w in enumerate(data.get("walkways", [])))
    objects = tuple(_expand_objects(data.get("objects", []), where))
    ceiling = data.get("ceiling")
    if ceiling is not None and not 0 < _finite(ceiling.get("height_m", 0),
                                               f"{where}: ceiling.height_m") < 1000:
        raise ValueError(f"{where}: ceiling.height_m must be in (0, 1000) m (or ceiling null)")
    fog_m = _finite(data.get("fog_m", 80.0), f"{where}: fog_m")
    if fog_m < 0:
        raise ValueError(f"{where}: fog_m={fog_m} must be >= 0 (0 disables fog)")
    return WorldSpec(
        name=str(data["name"]), description=str(data.get("description", "")),
        seed=int(data.get("seed", 0)), extent=ext, resolution_m=res, ground=ground,
        surfaces=tuple(surfaces), objects=objects, start=start_pose, routes=routes,
        walkways=walkways, fog_m=fog_m, ceiling=ceiling, source=source,
    )


_MAX_ROW_COUNT = 10000  # objects in one row: the bundled worlds have at most a few dozen
_OBJECT_TYPES = ("tree", "bush", "wall", "building", "hedge", "door", "poster", "pole", "row")


def _expand_objects(objects: list[dict[str, Any]], where: str) -> list[dict[str, Any]]:
    """Validate objects and expand ``row`` entries into individual objects."""
    out: list[dict[str, Any]] = []
    for k, obj in enumerate(objects):
        t = obj.get("type")
        ow = f"{where}: objects[{k}]"
        if t not in _OBJECT_TYPES:
            raise ValueError(f"{ow}: type={t!r} must be one of {', '.join(_OBJECT_TYPES)}")
        if t == "row":
            a, b = _xy_list([obj.get("from"), obj.get("to")], f"{ow}.from/to", 2)
            count = int(obj.get("count", 2))
            if not 1 <= count <= _MAX_ROW_COUNT:
                raise ValueError(f"{ow}: count={count} must be in 1..{_MAX_ROW_COUNT}")
            rng = np.random.default_rng(np.random.SeedSequence([k, 0x50]))
            jit = float(obj.get("jitter_m", 0.0))
            if not 0.0 <= jit <= 100.0:
                raise ValueError(f"{ow}: jitter_m={jit} must be in [0, 100] m")
            for m in range(count):
                s = 0.5 if count == 1 else m / (count - 1)
                p = a + s * (b - a) + rng.uniform(-jit, jit, 2)
                item = dict(obj["of"])
                item["at"] = [float(p[0]), float(p[1])]
                item.setdefault("variant", m)
                if "height_m" in item:
                    item["height_m"] = float(item["height_m"]) * float(rng.uniform(0.85, 1.15))
                out.append(_check_object(item, f"{ow}.of"))
            continue
        out.append(_check_object(obj, ow))
    return out


def _check_object(obj: dict[str, Any], ow: str) -> dict[str, Any]:
    """Check one object that is not a row: its type and where it stands."""
    t = obj.get("type")
    if t not in _OBJECT_TYPES or t == "row":
        raise ValueError(f"{ow}: type={t!r} must be one of {', '.join(_OBJECT_TYPES[:-1])}")
    if t in ("tree", "bush", "pole"):
        _xy_list([obj.get("at")], f"{ow}.at", 1)
    elif t == "building":
        _xy_list(obj.get("footprint"), f"{ow}.footprint", 3)
    else:
        _xy_list([obj.get("from"), obj.get("to")], f"{ow}.from/to", 2)
    for key, value in obj.items():
        numbers = value if isinstance(value, list) else [value]
        if key.endswith("_m") and not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in numbers
        ):
            raise ValueError(f"{ow}: {key}={value!r:.60} must be finite numbers [m]")
    return dict(obj)


# ---------------------------------------------------------------- baked world
@dataclass
class World:
    """A world baked for rendering under one appearance.

    Attributes
    ----------
    spec : WorldSpec
    appearance : Appearance
    scene : exanav.kernels.render.SceneArrays
        Ground maps, atlas and material table for :class:`exanav.kernels.render.Renderer`.
    atlas : Atlas
    rects : ndarray of shape (N, 16), float32
        The static rectangles (objects).
    material_names : list of str
        Row order of the material table.
    """

    spec: WorldSpec
    appearance: Appearance
    scene: SceneArrays
    atlas: Atlas
    rects: np.ndarray
    material_names: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        """World name."""
        return self.spec.name

    @property
    def start(self) -> Pose2D:
        """The documented start pose."""
        return self.spec.start

    @property
    def routes(self) -> dict[str, Route]:
        """Taught routes by name."""
        return self.spec.routes

    def traversable_at(self, x: float, y: float) -> float:
        """Traversable weight in [0, 1] of the ground at (x, y) (0 outside the map)."""
        g = self.scene.ground
        if not (math.isfinite(x) and math.isfinite(y)):
            return 0.0
        c = math.floor((x - g.origin_xy[0]) / g.res_m)
        r = math.floor((y - g.origin_xy[1]) / g.res_m)
        h, w = g.traversable.shape
        if not (0 <= r < h and 0 <= c < w):
            return 0.0
        return float(g.traversable[r, c]) / 255.0

    def on_path(self, x: float, y: float) -> bool:
        """Return True if (x, y) is on a path or plaza (traversable weight >= 0.5)."""
        return self.traversable_at(x, y) >= 0.5

    def top_view(self, max_size: int = 900) -> tuple[np.ndarray, float]:
        """Return a north-up RGB image of the ground map and the metres per pixel it uses."""
        g = self.scene.ground
        h, w = g.color.shape[:2]
        scale = min(1.0, max_size / max(h, w))
        img = cv2.resize(g.color, (max(1, int(w * scale)), max(1, int(h * scale))),
                         interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(img[::-1]), g.res_m / scale


def build_world(world: str | Path | WorldSpec, appearance: Appearance | None = None) -> World:
    """Bake a world for rendering (cached: the same world and appearance bake once).

    Parameters
    ----------
    world : str, Path or WorldSpec
        Bundled name, JSON path or parsed spec.
    appearance : Appearance, optional
        Defaults to :class:`Appearance` ().

    Returns
    -------
    World
    """
    spec = world if isinstance(world, WorldSpec) else load_world(world)
    app = appearance or Appearance()
    # a world read from a file is cached by its path; a spec built in memory by identity
    from_file = bool(spec.source) and not spec.source.startswith("<")
    return _build_cached(spec.source if from_file else id(spec), app.bake_key(), spec, app,
                         check_identity=not from_file)


_BAKED: dict[tuple, World] = {}


def _build_cached(source: Any, key: tuple, spec: WorldSpec, app: Appearance, *,
                  check_identity: bool) -> World:
    """Bake or return a cached bake; the cache keeps the 4 most recent worlds."""
    ck = (source, key)
    baked = _BAKED.get(ck)
    if baked is None or (check_identity and baked.spec is not spec):
        baked = _bake(spec, app)
        _BAKED[ck] = baked
        while len(_BAKED) > 4:
            _BAKED.pop(next(iter(_BAKED)))
    if baked.appearance != app:  # same bake, other non-baked fields (gain, pedestrians...)
        baked = World(baked.spec, app, baked.scene, baked.atlas, baked.rects,
                      baked.material_names)
    return baked


def _bake(spec: WorldSpec, app: Appearance) -> World:
    foliage_color, density, grass_color, snow = SEASONS[app.season]
    if app.snow is not None:
        snow = app.snow
    if app.foliage_density is not None:
        density = app.foliage_density
    atlas = build_atlas(spec.seed, foliage_color=foliage_color, foliage_density=density,
                        clouds=app.clouds)
    mat_names = list(GROUND_MATERIALS)
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, 0x6E0]))
    sun = _sun_vector(app)
    rects = _object_rects(spec, atlas, sun, indoor=spec.ceiling is not None)
    color, trav, mat = _bake_ground(spec, mat_names, grass_color, rng)
    if app.shadows and spec.ceiling is None:
        shadow = _bake_shadows(spec, atlas, rects, sun, color.shape[:2])
        color *= (1.0 - app.shadow_strength * shadow)[:, :, None]
        color[:, :, 2] *= 1.0 + 0.12 * shadow  # skylight makes shadows bluish
    if snow > 0:
        _bake_snow(color, trav, mat, mat_names, snow, rng)
    materials = np.zeros((len(mat_names), 9), np.float32)
    for k, name in enumerate(mat_names):
        m = GROUND_MATERIALS[name]
        materials[k, :4] = atlas.region(m.detail)
        materials[k, 4] = m.texel_m
        materials[k, 5] = m.contrast
        materials[k, 6:9] = np.maximum(
            atlas.texture(m.detail)[:, :, :3].reshape(-1, 3).mean(axis=0), 1.0)
    g = spec.extent
    maps = GroundMaps(np.clip(color, 0, 255).round().astype(np.uint8), trav, mat,
                      (g[0], g[1]), spec.resolution_m)
    sky_tex = atlas.texture("sky")
    haze = tuple(float(v) for v in sky_tex[-4:, :, :3].reshape(-1, 3).mean(axis=0))
    if spec.ceiling is not None:
        scene = SceneArrays(maps, atlas.image, materials, atlas.region("sky"), haze=(150, 148, 140),
                            fog_m=spec.fog_m, ceiling_z=float(spec.ceiling["height_m"]),
                            ceiling_region=atlas.region("ceiling"),
                            ceiling_texel_m=float(spec.ceiling.get("texel_m", 0.0047)))
    else:
        scene = SceneArrays(maps, atlas.image, materials, atlas.region("sky"), haze=haze,
                            fog_m=spec.fog_m)
    _log.info("baked world %s: ground %s, %d rectangles", spec.name, color.shape, len(rects))
    return World(spec, app, scene, atlas, rects, mat_names)


def _sun_vector(app: Appearance) -> np.ndarray:
    az, el = math.radians(app.sun_azimuth_deg), math.radians(app.sun_elevation_deg)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def _noise_field(shape: tuple[int, int], cell: int, beta: float, rng: np.random.Generator):
    """Smooth noise in [0, 1] over ``shape``, generated at 1/``cell`` resolution."""
    small = (max(8, shape[0] // cell), max(8, shape[1] // cell))
    n = periodic_noise(small, beta, rng)
    return cv2.resize(n, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def _bake_ground(spec: WorldSpec, mat_names: list[str], grass_color, rng):
    x0, y0, x1, y1 = spec.extent
    res = spec.resolution_m
    w = math.ceil((x1 - x0) / res)
    h = math.ceil((y1 - y0) / res)
    base = GROUND_MATERIALS[spec.ground]
    base_color = np.asarray(grass_color if spec.ground == "grass" else base.color, np.float32)
    patch = _noise_field((h, w), max(1, int(2.0 / res)), 1.5, rng)
    fine = _noise_field((h, w), max(1, int(0.25 / res)), 1.0, rng)
    var = (patch - 0.5) * 2 * base.variation + (fine - 0.5) * base.variation
    color = base_color[None, None, :] * (1.0 + var[:, :, None])
    hue = _noise_field((h, w), max(1, int(3.0 / res)), 2.0, rng) - 0.5
    if spec.ground == "grass":  # yellow-green drift of a lawn
        color[:, :, 0] *= 1.0 + 0.25 * hue
    trav = np.zeros((h, w), np.float32)
    mat = np.full((h, w), mat_names.index(spec.ground), np.uint8)
    dirt = np.asarray(GROUND_MATERIALS["dirt"].color, np.float32)
    # Every surface's noise is drawn in file order, whatever its layer, so that a layer
    # changes only where surfaces overlap, not the noise of every surface after it.
    paints = [_surface_paint(s, spec, (h, w), rng) for s in spec.surfaces]
    order = sorted(range(len(paints)), key=lambda k: spec.surfaces[k].layer)
    for k in order:
        if paints[k] is None:
            continue
        s, (sl, wgt, mcol) = spec.surfaces[k], paints[k]
        wear = (4.0 * wgt * (1.0 - wgt))[:, :, None] * 0.35
        blended = color[sl] * (1 - wgt[:, :, None]) + mcol * wgt[:, :, None]
        color[sl] = blended * (1 - wear) + dirt[None, None, :] * wear
        if s.traversable:
            trav[sl] = np.maximum(trav[sl], wgt)
        else:
            trav[sl] = trav[sl] * (1.0 - wgt)
        mat[sl] = np.where(wgt >= 0.5, mat_names.index(s.material), mat[sl])
    grain_amp = np.array([GROUND_MATERIALS[n].grain for n in mat_names], np.float32)[mat]
    grain = cv2.GaussianBlur(rng.standard_normal((h, w), dtype=np.float32), (0, 0), 0.8)
    grain *= 1.0 / max(float(grain.std()), 1e-6)
    color *= (1.0 + np.clip(grain_amp * grain, -0.6, 0.6))[:, :, None]
    return color, np.round(trav * 255).astype(np.uint8), mat


def _surface_paint(s: Surface, spec: WorldSpec, size: tuple[int, int], rng):
    """Return one surface's ``(slice, weight, colour)`` on the ground map, or None.

    The weight is the surface's soft coverage (1 inside, easing to 0 over its frayed,
    wobbling edge); the colour is its material with local variation.
    """
    h, w = size
    x0, y0 = spec.extent[0], spec.extent[1]
    res = spec.resolution_m
    m = GROUND_MATERIALS[s.material]
    margin = s.width_m / 2 + 2 * s.edge_m + 2 * s.rough_m + 0.3
    pts = (s.points - np.array([x0, y0])) / res
    c0 = int(max(0, math.floor(pts[:, 0].min() - margin / res)))
    c1 = int(min(w, math.ceil(pts[:, 0].max() + margin / res)))
    r0 = int(max(0, math.floor(pts[:, 1].min() - margin / res)))
    r1 = int(min(h, math.ceil(pts[:, 1].max() + margin / res)))
    if c1 <= c0 or r1 <= r0:
        return None
    crop = np.zeros((r1 - r0, c1 - c0), np.uint8)
    local = np.round((pts - [c0, r0]) * 16).astype(np.int32)  # 4 fractional bits
    if s.kind == "path":
        thick = max(1, round(s.width_m / res))
        cv2.polylines(crop, [local], False, 1, thick, cv2.LINE_8, 4)
    else:
        cv2.fillPoly(crop, [local], 1, cv2.LINE_8, 4)
    inside = cv2.distanceTransform(crop, cv2.DIST_L2, 5)
    outside = cv2.distanceTransform(1 - crop, cv2.DIST_L2, 5)
    sd = (outside - inside) * res  # [m] > 0 outside the surface
    shape = crop.shape
    wobble = (_noise_field(shape, max(1, int(1.2 / res)), 1.8, rng) - 0.5) * 2.0 * s.rough_m
    fray = (_noise_field(shape, max(1, int(0.08 / res)), 0.8, rng) - 0.5) * 0.6 * s.rough_m
    sd = sd - wobble - fray
    edge = max(s.edge_m, res)
    wgt = np.clip(0.5 - sd / (2 * edge), 0.0, 1.0)
    wgt = wgt * wgt * (3 - 2 * wgt)
    local_var = (_noise_field(shape, max(1, int(1.5 / res)), 1.5, rng) - 0.5) * 2 * m.variation
    mcol = np.asarray(m.color, np.float32)[None, None, :] * (1.0 + local_var[:, :, None])
    return (slice(r0, r1), slice(c0, c1)), wgt, mcol


def _bake_snow(color, trav, mat, mat_names, snow: float, rng) -> None:
    h, w = trav.shape
    n = _noise_field((h, w), 40, 1.6, rng)
    thr = np.quantile(n[:: max(1, h // 256), :: max(1, w // 256)], 1.0 - snow)
    cover = np.clip((n - thr) / 0.08, 0.0, 1.0)
    cover *= 1.0 - 0.75 * trav.astype(np.float32) / 255.0  # paths are walked clear
    sc = np.asarray(GROUND_MATERIALS["snow"].color, np.float32)
    color *= 1.0 - cover[:, :, None]
    color += sc[None, None, :] * cover[:, :, None]
    mat[cover >= 0.6] = mat_names.index("snow")


# --------------------------------------------------------------------- objects
def _rect(p0, u, width, height, region, rep_u, rep_v, tint) -> np.ndarray:
    r = np.zeros(RECT_FIELDS, np.float32)
    r[0:3] = p0
    r[3:5] = u
    r[5], r[6] = width, height
    r[7:11] = region
    r[11], r[12] = rep_u, rep_v
    r[13:16] = tint
    return r


def _shade(u: np.ndarray, sun: np.ndarray, indoor: bool, base=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Lambert shading of a vertical double-sided face with horizontal direction ``u``."""
    n = np.array([-u[1], u[0], 0.0])
    if indoor:
        k = 0.88 + 0.12 * abs(n[0])
    else:
        k = 0.62 + 0.5 * abs(float(n @ sun))
    return np.asarray(base, np.float32) * k


def _object_rects(spec: WorldSpec, atlas: Atlas, sun: np.ndarray, indoor: bool) -> np.ndarray:
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, 0x0B1]))
    crowns = sorted(n for n in atlas.regions if n.startswith("crown"))
    facades = sorted(n for n in atlas.regions if n.startswith("facade"))
    posters = sorted(n for n in atlas.regions if n.startswith("poster"))
    out: list[np.ndarray] = []

    def crossed(at, width, z0, height, region, rep_u, rep_v, tint, angle):
        for a in (angle, angle + math.pi / 2):
            u = np.array([math.cos(a), math.sin(a)])
            p0 = np.array([at[0] - u[0] * width / 2, at[1] - u[1] * width / 2, z0])
            out.append(_rect(p0, u, width, height, region, rep_u, rep_v,
                             _shade(u, sun, indoor, tint)))

    def flat(a, b, z0, height, region, rep_u, rep_v, tint, offset=0.0):
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        d = b - a
        width = float(np.linalg.norm(d))
        if width <= 1e-6:
            return
        u = d / width
        nrm = np.array([-u[1], u[0]])
        p0 = np.array([*(a + offset * nrm), z0])
        out.append(_rect(p0, u, width, height, region, rep_u, rep_v,
                         _shade(u, sun, indoor, tint)))

    for obj in spec.objects:
        t = obj["type"]
        variant = int(obj.get("variant", rng.integers(0, 1000)))
        tint = obj.get("tint", (1.0, 1.0, 1.0))
        if t == "bush":
            at = obj["at"]
            height = float(obj.get("height_m", 1.2))
            crossed(at, float(obj.get("width_m", 1.4 * height)), 0.0, height,
                    atlas.region(crowns[variant % len(crowns)]), 1.0, 1.0, tint,
                    float(rng.uniform(0, math.pi)))
        elif t == "tree":
            at = obj["at"]
            height = float(obj.get("height_m", 6.0))
            crown = float(obj.get("crown_m", 0.55 * height))
            trunk = float(obj.get("trunk_m", 0.05 * height))
            base = float(obj.get("crown_base_m", max(1.2, height - 1.1 * crown)))
            angle = float(rng.uniform(0, math.pi))
            crossed(at, trunk, 0.0, base + 0.4 * (height - base), atlas.region("bark"), 1.0,
                    max(1.0, (base + 0.4 * (height - base)) / 3.0), (1, 1, 1), angle)
            crossed(at, crown, base, height - base, atlas.region(crowns[variant % len(crowns)]),
                    1.0, 1.0, tint, angle + 0.3)
        elif t == "pole":
            at = obj["at"]
            height = float(obj.get("height_m", 4.0))
            crossed(at, float(obj.get("width_m", 0.12)), 0.0, height,
                    atlas.region("d_asphalt"), 1.0, 4.0,
                    obj.get("tint", (0.55, 0.55, 0.6)), float(rng.uniform(0, math.pi)))
        elif t == "building":
            fp = np.asarray(obj["footprint"], float)
            height = float(obj.get("height_m", 9.0))
            tex = obj.get("texture") or facades[variant % len(facades)]
            bay = float(obj.get("bay_m", 3.0))
            floor = float(obj.get("floor_m", 3.0))
            region = atlas.region(tex)
            for a, b in zip(fp, np.roll(fp, -1, axis=0), strict=True):
                width = float(np.linalg.norm(b - a))
                flat(a, b, 0.0, height, region, max(1.0, round(width / (3 * bay))),
                     height / (3 * floor), tint)
        else:  # wall, hedge, door, poster: a rectangle from -> to
            defaults = {
                "wall": ("brick", 3.0, (2.0, 2.0)),
                "hedge": ("hedge", 1.2, (2.5, 1.2)),
                "door": ("door", 2.1, (None, None)),
                "poster": (posters[variant % len(posters)], 0.7, (None, None)),
            }[t]
            tex = obj.get("texture", defaults[0])
            height = float(obj.get("height_m", defaults[1]))
            tile = obj.get("tile_m", defaults[2])
            a = np.asarray(obj["from"], float)
            b = np.asarray(obj["to"], float)
            width = float(np.linalg.norm(b - a))
            rep_u = 1.0 if tile[0] is None else max(1e-3, width / float(tile[0]))
            rep_v = 1.0 if tile[1] is None else max(1e-3, height / float(tile[1]))
            z0 = float(obj.get("z0_m", 0.0 if t != "poster" else 1.1))
            flat(a, b, z0, height, atlas.region(tex), rep_u, rep_v, tint,
                 float(obj.get("offset_m", 0.0)))
    if not out:
        return np.zeros((0, RECT_FIELDS), np.float32)
    return np.stack(out).astype(np.float32)


def _bake_shadows(spec: WorldSpec, atlas: Atlas, rects: np.ndarray, sun: np.ndarray,
                  shape: tuple[int, int]) -> np.ndarray:
    """Shadow coverage in [0, 1] on the ground map from every rectangle's alpha."""
    x0, y0 = spec.extent[0], spec.extent[1]
    res = spec.resolution_m
    h, w = shape
    shadow = np.zeros((h, w), np.float32)
    lxy = sun[:2] / sun[2]
    for r in rects:
        p0 = r[0:3].astype(np.float64)
        u = np.array([r[3], r[4]], np.float64)
        width, height = float(r[5]), float(r[6])
        c0, r0, aw, ah = (int(v) for v in r[7:11])
        rep_u, rep_v = float(r[11]), float(r[12])
        # ground point (map px) of rect point (s, hh): affine in (s, hh)
        g00 = (p0[:2] - p0[2] * lxy - [x0, y0]) / res
        ds = u * width / res
        dh = -height * lxy / res
        quad = np.array([g00, g00 + ds, g00 + ds + dh, g00 + dh])
        if abs(ds[0] * dh[1] - ds[1] * dh[0]) < 1.0:  # edge-on to the sun
            continue
        bc0 = int(max(0, math.floor(quad[:, 0].min())))
        bc1 = int(min(w, math.ceil(quad[:, 0].max()) + 1))
        br0 = int(max(0, math.floor(quad[:, 1].min())))
        br1 = int(min(h, math.ceil(quad[:, 1].max()) + 1))
        if bc1 <= bc0 or br1 <= br0:
            continue
        # texture (tu, tv) -> s = tu / (rep_u aw), hh = 1 - tv / (rep_v ah)
        m_st = np.array([[1.0 / (rep_u * aw), 0.0, 0.0], [0.0, -1.0 / (rep_v * ah), 1.0]])
        m_g = np.array([[ds[0], dh[0], g00[0] - bc0], [ds[1], dh[1], g00[1] - br0]])
        affine = m_g[:, :2] @ m_st[:, :2]
        offset = m_g[:, :2] @ m_st[:, 2] + m_g[:, 2]
        fwd = np.hstack([affine, offset[:, None]])
        alpha = atlas.image[r0:r0 + ah, c0:c0 + aw, 3].astype(np.float32) / 255.0
        mask = np.zeros((br1 - br0, bc1 - bc0), np.float32)
        # dst -> src needs the texture's own wrap for repeats; build the full pattern
        rows = max(1, math.ceil(rep_v))
        cols = max(1, math.ceil(rep_u))
        if rows * cols > 1:
            alpha = np.tile(alpha, (rows, cols))
        warped = cv2.warpAffine(alpha, fwd, (bc1 - bc0, br1 - br0), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        # clip the tiled pattern to the rectangle's own extent (fractional repeats)
        outline = np.zeros_like(mask)
        cv2.fillConvexPoly(outline, np.round((quad - [bc0, br0]) * 16).astype(np.int32), 1.0,
                           cv2.LINE_8, 4)
        mask = warped * outline
        sl = (slice(br0, br1), slice(bc0, bc1))
        shadow[sl] = np.maximum(shadow[sl], mask)
    return cv2.GaussianBlur(shadow, (3, 3), 0)
