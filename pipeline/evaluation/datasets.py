"""Seasonal image datasets for the heading study: two layouts, one view of them.

A dataset is a set of *places*; each place was imaged once per *season* (month). Every
image carries a horizontal offset ``O`` [px] set by people who superimposed the images:
a landmark at column ``x_b`` in image ``b`` appears at about ``x_b + (O_a - O_b)`` in image
``a`` of the same place. Every ordered pair of images of one place is one comparison.

Layouts
-------
``5x12`` (the thesis' Stromovka set, :file:`stromovka-5x12`)
    ``images/MMLL.png`` (or ``.ppm``): month MM at location LL, and
    ``ground_truth/angles.txt``: one row per location, one integer per month.
``grief`` (the later GRIEF datasets)
    ``season_XX/NNNNNNNNN.{bmp,jpg,png}``: place NNNNNNNNN in season XX, and
    ``season_XX/displacements.txt``: one ``dx dy`` line per place; ``dx`` is the offset.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "Dataset",
    "ImageReadError",
    "ImageRef",
    "Pair",
    "load_dataset",
    "read_image",
]

_log = logging.getLogger(__name__)

_IMAGE_EXTENSIONS_5X12 = (".png", ".ppm")
_IMAGE_EXTENSIONS_GRIEF = (".bmp", ".jpg", ".png")
_SEASON_RE = re.compile(r"^season_(\d+)$")


class ImageReadError(ValueError):
    """An image file exists but cannot be decoded; the message names the file."""


@dataclass(frozen=True)
class ImageRef:
    """One image of a dataset.

    Attributes
    ----------
    place : int
        Place (location) index, from 0.
    season : int
        Season (month) index, from 0.
    path : pathlib.Path
        The image file.
    offset_px : float
        The ground-truth horizontal offset ``O`` of this image [px].
    """

    place: int
    season: int
    path: Path
    offset_px: float

    @property
    def name(self) -> str:
        """A short label such as ``"0103.png"`` or ``"season_02/000000004.bmp"``."""
        return f"{self.path.parent.name}/{self.path.name}"


@dataclass(frozen=True)
class Pair:
    """An ordered comparison of two images of the same place.

    Attributes
    ----------
    place : int
        Place index.
    a, b : int
        Season indices of the two images; the shift is measured as ``x_a - x_b``.
    truth_px : float
        Ground-truth shift ``O_a - O_b`` [px]: a landmark at ``x_b`` in ``b`` is at
        about ``x_b + truth_px`` in ``a``.
    """

    place: int
    a: int
    b: int
    truth_px: float


@dataclass(frozen=True)
class Dataset:
    """A seasonal dataset: ``images[place][season]``.

    Attributes
    ----------
    root : pathlib.Path
        The dataset directory.
    layout : str
        ``"5x12"`` or ``"grief"``.
    images : tuple of tuple of ImageRef
        ``images[p][s]`` is place ``p`` in season ``s``.
    """

    root: Path
    layout: str
    images: tuple[tuple[ImageRef, ...], ...]

    @property
    def n_places(self) -> int:
        """Number of places."""
        return len(self.images)

    @property
    def n_seasons(self) -> int:
        """Number of seasons (images per place)."""
        return len(self.images[0]) if self.images else 0

    @property
    def name(self) -> str:
        """The dataset directory's name."""
        return self.root.name

    def pairs(self, place: int | None = None) -> list[Pair]:
        """Return every ordered pair ``(a, b)``, ``a != b``, of one place or of all.

        Parameters
        ----------
        place : int or None
            A place index, or None for all places (place-major order).

        Returns
        -------
        list of Pair
            ``n_seasons * (n_seasons - 1)`` pairs per place (660 for the 5 x 12 set).
        """
        places = range(self.n_places) if place is None else [place]
        out: list[Pair] = []
        for p in places:
            row = self.images[p]
            for a in range(len(row)):
                for b in range(len(row)):
                    if a != b:
                        out.append(Pair(p, a, b, row[a].offset_px - row[b].offset_px))
        return out


def read_image(ref: ImageRef | str | os.PathLike[str], *, grey: bool = False) -> np.ndarray:
    """Read one dataset image.

    Parameters
    ----------
    ref : ImageRef or path
        The image.
    grey : bool
        Return a (H, W) uint8 grey image instead of (H, W, 3) uint8 RGB.

    Returns
    -------
    ndarray of shape (H, W, 3) or (H, W), uint8

    Raises
    ------
    FileNotFoundError
        If the file is missing (the message names it).
    ImageReadError
        If the file exists but cannot be decoded (the message names it).
    """
    path = Path(ref.path if isinstance(ref, ImageRef) else ref)
    if not path.is_file():
        raise FileNotFoundError(f"image {path} is missing; restore it or remove it from the set")
    flag = cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR
    image = cv2.imread(str(path), flag)
    if image is None or image.size == 0:
        raise ImageReadError(
            f"image {path} cannot be read (corrupt or not an image); replace the file"
        )
    if not grey:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


def load_dataset(root: str | os.PathLike[str], layout: str | None = None) -> Dataset:
    """Open a dataset directory in either layout and check that every image exists.

    Parameters
    ----------
    root : path
        The dataset directory.
    layout : {"5x12", "grief"} or None
        None detects it: ``ground_truth/angles.txt`` means 5x12, ``season_XX``
        directories mean grief.

    Returns
    -------
    Dataset

    Raises
    ------
    FileNotFoundError
        If the directory, the ground truth or any image is missing (named).
    ValueError
        If the ground truth is malformed (file and line named) or the layout unknown.
    """
    path = Path(root)
    if not path.is_dir():
        raise FileNotFoundError(f"dataset directory {path} does not exist")
    if layout is None:
        if (path / "ground_truth" / "angles.txt").is_file():
            layout = "5x12"
        elif any(_SEASON_RE.match(p.name) and p.is_dir() for p in path.iterdir()):
            layout = "grief"
        else:
            raise FileNotFoundError(
                f"{path} is neither a 5x12 dataset (ground_truth/angles.txt) nor a GRIEF "
                f"dataset (season_XX/ directories); pass the dataset's root directory"
            )
    if layout == "5x12":
        dataset = _load_5x12(path)
    elif layout == "grief":
        dataset = _load_grief(path)
    else:
        raise ValueError(f"layout={layout!r} is unknown; use '5x12', 'grief' or None to detect")
    _log.info(
        "dataset %s (%s): %d places x %d seasons",
        path,
        layout,
        dataset.n_places,
        dataset.n_seasons,
    )
    return dataset


def _read_table(path: Path, columns: int | None) -> list[list[float]]:
    """Read whitespace-separated numbers, one row per non-empty line."""
    if not path.is_file():
        raise FileNotFoundError(f"ground truth {path} is missing")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: byte {exc.start} is not UTF-8 text; it needs rows of "
                         "numbers") from None
    rows: list[list[float]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise ValueError(
                f"{path}:{lineno}: {line.strip()[:60]!r} is not a row of numbers"
            ) from None
        if not all(np.isfinite(values)):
            # offsets become pixel shifts and histogram bins: nan or inf would poison them
            raise ValueError(f"{path}:{lineno}: {line.strip()[:60]!r} has a non-finite number")
        if columns is not None and len(values) < columns:
            raise ValueError(f"{path}:{lineno}: has {len(values)} values, needs at least {columns}")
        rows.append(values)
    if not rows:
        raise ValueError(f"{path} is empty; it needs one row of offsets per place")
    return rows


def _find_image(folder: Path, stem: str, extensions: tuple[str, ...]) -> Path:
    for ext in extensions:
        for candidate in (folder / f"{stem}{ext}", folder / f"{stem}{ext.upper()}"):
            if candidate.is_file():
                return candidate
    names = ", ".join(f"{stem}{e}" for e in extensions)
    raise FileNotFoundError(f"image {folder / stem}.* is missing in {folder} (looked for {names})")


def _load_5x12(root: Path) -> Dataset:
    angles = _read_table(root / "ground_truth" / "angles.txt", None)
    n_seasons = len(angles[0])
    for p, row in enumerate(angles):
        if len(row) != n_seasons:
            raise ValueError(
                f"{root / 'ground_truth' / 'angles.txt'}: row {p + 1} has {len(row)} offsets, "
                f"row 1 has {n_seasons}; every location needs one offset per month"
            )
    folder = root / "images"
    places = []
    for p, row in enumerate(angles):
        refs = []
        for s, offset in enumerate(row):
            image = _find_image(folder, f"{s + 1:02d}{p + 1:02d}", _IMAGE_EXTENSIONS_5X12)
            refs.append(ImageRef(p, s, image, float(offset)))
        places.append(tuple(refs))
    return Dataset(root, "5x12", tuple(places))


def _load_grief(root: Path) -> Dataset:
    seasons = sorted(
        (int(m.group(1)), p)
        for p in root.iterdir()
        if p.is_dir() and (m := _SEASON_RE.match(p.name))
    )
    if len(seasons) < 2:
        raise FileNotFoundError(
            f"{root} has {len(seasons)} season_XX directories; at least two are needed"
        )
    per_season: list[list[float]] = []
    for _, folder in seasons:
        rows = _read_table(folder / "displacements.txt", 1)
        per_season.append([r[0] for r in rows])
    n_places = len(per_season[0])
    for (_, folder), offsets in zip(seasons, per_season, strict=True):
        if len(offsets) != n_places:
            raise ValueError(
                f"{folder / 'displacements.txt'} has {len(offsets)} places, "
                f"{seasons[0][1] / 'displacements.txt'} has {n_places}; "
                f"every season needs one 'dx dy' line per place"
            )
    places = []
    for p in range(n_places):
        refs = []
        for s, (_, folder) in enumerate(seasons):
            image = _find_image(folder, f"{p:09d}", _IMAGE_EXTENSIONS_GRIEF)
            refs.append(ImageRef(p, s, image, float(per_season[s][p])))
        places.append(tuple(refs))
    return Dataset(root, "grief", tuple(places))
