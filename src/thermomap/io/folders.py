"""Pair the images and point clouds of a folder recorded outside ROS.

Two naming schemes are understood:

* **by stem**: ``pose7.png`` with ``pose7.pcd``, or with ``pose7_full.pcd`` when
  ``cloud_suffix="_full"``;
* **by time**: when every file stem is a time stamp (an integer number of nanoseconds,
  ``1700000000123456789.png``, or a decimal number of seconds, ``1700000000.123456.pcd``),
  each cloud is paired with the nearest image in time.
"""

from __future__ import annotations

import bisect
import logging
import os
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from decimal import ROUND_HALF_EVEN, Decimal
from pathlib import Path

import numpy as np
import numpy.typing as npt

from thermomap.errors import InputError

__all__ = [
    "CLOUD_SUFFIXES",
    "IMAGE_SUFFIXES",
    "FolderPair",
    "match_nearest_ns",
    "natural_key",
    "pair_folder",
    "parse_stamp_ns",
]

logger = logging.getLogger(__name__)

IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".fff")
CLOUD_SUFFIXES: tuple[str, ...] = (".pcd", ".ply")

_INT_NS = re.compile(r"\d+")
_DECIMAL_S = re.compile(r"\d+\.\d+")
_DIGIT_RUNS = re.compile(r"(\d+)")
_NS_PER_S = Decimal(1_000_000_000)
_NO_STAMP = np.iinfo(np.int64).max


@dataclass(frozen=True)
class FolderPair:
    """One image and the point cloud recorded with it.

    Attributes
    ----------
    key
        The image's file stem; unique within the folder.
    image_path, cloud_path
        The two files.
    stamp_ns
        The image's time stamp in integer nanoseconds when its stem is one, else ``None``.
    """

    key: str
    image_path: Path
    cloud_path: Path
    stamp_ns: int | None


def parse_stamp_ns(stem: str) -> int | None:
    """Read a time stamp from a file stem.

    Parameters
    ----------
    stem
        A file name without its suffix.

    Returns
    -------
    int or None
        Nanoseconds: the stem itself when it is an integer (``"1700000000123456789"``), or the stem
        times 1e9 when it is a decimal number of seconds (``"1700000000.5"``, rounded to the nearest
        nanosecond); ``None`` for anything else.

    Examples
    --------
    >>> parse_stamp_ns("1700000000.25")
    1700000000250000000
    >>> parse_stamp_ns("pose3") is None
    True
    """
    if _INT_NS.fullmatch(stem):
        return int(stem)
    if _DECIMAL_S.fullmatch(stem):
        return int((Decimal(stem) * _NS_PER_S).to_integral_value(rounding=ROUND_HALF_EVEN))
    return None


def natural_key(text: str) -> tuple[str | int, ...]:
    """Sort key that orders digit runs by value: ``pose2`` before ``pose10``.

    Even positions of the key hold (lower-cased) text, odd positions integers, so any two
    keys compare position by position without mixing types.
    """
    parts = _DIGIT_RUNS.split(text.lower())
    return tuple(int(part) if i % 2 else part for i, part in enumerate(parts))


def pair_folder(
    root: str | os.PathLike[str],
    *,
    cloud_suffix: str | None = None,
    max_dt_ns: int | None = None,
) -> list[FolderPair]:
    """Pair the images and the point clouds found anywhere under ``root``.

    Images are ``.png .tif .tiff .jpg .jpeg .fff`` files (FLIR radiometric JPEGs and FFF frames
    included), clouds ``.pcd .ply`` files (suffixes in any
    case); hidden files and folders (names starting with ``.``) are skipped. File stems must be
    unique among the images and among the clouds, wherever they sit under ``root``.

    Pairing is by time when every image and cloud stem (after removing ``cloud_suffix``) is a
    time stamp (see :func:`parse_stamp_ns`); otherwise by stem.

    * By stem: the image ``S.*`` pairs with the cloud ``S.*`` or ``S<cloud_suffix>.*``. Without
      ``cloud_suffix``, when no stem matches exactly, the suffixes that would pair clouds with
      images are looked for (``pose1`` and ``pose1_full`` give ``_full``): one is used, several
      are an error that lists them.
    * By time: pairs are formed greedily in increasing order of ``|dt|`` (the closest image and
      cloud first, ties to the earlier files), each image and each cloud used at most once, and
      no pair further apart than ``max_dt_ns``. ``max_dt_ns`` is ignored when pairing by stem.

    Parameters
    ----------
    root
        The folder to search recursively.
    cloud_suffix
        What cloud stems add to the image stem, e.g. ``"_full"`` for ``pose3.png`` and
        ``pose3_full.pcd``.
    max_dt_ns
        Largest accepted time difference between an image and its cloud, in nanoseconds;
        ``None`` for no limit.

    Returns
    -------
    list of FolderPair
        Sorted by time stamp when every pair has one, else naturally by key (``pose2`` before
        ``pose10``).

    Raises
    ------
    InputError
        ``root`` is not a folder, holds no image or cloud, two files share a stem, clouds match
        under several suffixes, or no pair is found.
    ValueError
        ``max_dt_ns`` is negative or ``cloud_suffix`` is empty.
    """
    if max_dt_ns is not None and max_dt_ns < 0:
        raise ValueError(f"max_dt_ns must be >= 0 or None, got {max_dt_ns}")
    if cloud_suffix is not None and not cloud_suffix:
        raise ValueError("cloud_suffix must be a non-empty string or None")
    folder = Path(root)
    if not folder.is_dir():
        raise InputError("not a folder" if folder.exists() else "no such folder", folder)

    images, clouds = _scan(folder)
    if not images and not clouds:
        raise InputError(
            f"the folder holds no images ({' '.join(IMAGE_SUFFIXES)}) "
            f"and no clouds ({' '.join(CLOUD_SUFFIXES)})",
            folder,
        )
    image_by_key = _unique_by_key(images, lambda stem: stem, "images", folder)

    pairs: list[FolderPair] = []
    if images and clouds:
        cloud_by_key = _unique_by_key(clouds, lambda stem: _strip(stem, cloud_suffix), "clouds", folder)
        stamps_img = _stamps_of(image_by_key)
        stamps_cloud = _stamps_of(cloud_by_key)
        if stamps_img is not None and stamps_cloud is not None:
            pairs = _pair_by_time(image_by_key, cloud_by_key, stamps_img, stamps_cloud, max_dt_ns)
        else:
            if cloud_suffix is None and not (image_by_key.keys() & cloud_by_key.keys()):
                suffix = _detect_suffix(list(image_by_key), [p.stem for p in clouds], folder)
                if suffix is not None:
                    logger.info("pairing clouds named <image stem>%s under %s", suffix, folder)
                    cloud_by_key = _unique_by_key(clouds, lambda stem: _strip(stem, suffix), "clouds", folder)
            pairs = [
                FolderPair(key, image_by_key[key], cloud_by_key[key], parse_stamp_ns(key))
                for key in image_by_key.keys() & cloud_by_key.keys()
            ]
    if not pairs:
        raise InputError(
            f"no image/cloud pairs found among {len(images)} images and {len(clouds)} clouds "
            "(files pair by equal stems, by a common cloud suffix, or by time-stamp names)",
            folder,
        )
    logger.info("%s: %d pairs from %d images and %d clouds", folder, len(pairs), len(images), len(clouds))
    if all(pair.stamp_ns is not None for pair in pairs):
        return sorted(pairs, key=lambda pair: (pair.stamp_ns, natural_key(pair.key)))
    return sorted(pairs, key=lambda pair: (natural_key(pair.key), pair.key))


def _scan(folder: Path) -> tuple[list[Path], list[Path]]:
    """Return the image and cloud files under ``folder``, naturally sorted by relative path."""
    images: list[Path] = []
    clouds: list[Path] = []
    for path in folder.rglob("*"):
        rel = path.relative_to(folder)
        if any(part.startswith(".") for part in rel.parts) or not path.is_file():
            continue
        suffix = path.suffix.lower()
        if suffix in IMAGE_SUFFIXES:
            images.append(path)
        elif suffix in CLOUD_SUFFIXES:
            clouds.append(path)

    def order(path: Path) -> tuple[tuple[str | int, ...], str]:
        rel = path.relative_to(folder).as_posix()
        return natural_key(rel), rel

    return sorted(images, key=order), sorted(clouds, key=order)


def _stamps_of(by_key: dict[str, Path]) -> dict[str, int] | None:
    """Every key's time stamp, or ``None`` if some key is not a time stamp."""
    stamps = {key: parse_stamp_ns(key) for key in by_key}
    if any(stamp is None for stamp in stamps.values()):
        return None
    return {key: stamp for key, stamp in stamps.items() if stamp is not None}


def _strip(stem: str, suffix: str | None) -> str:
    if suffix and stem.endswith(suffix) and len(stem) > len(suffix):
        return stem[: -len(suffix)]
    return stem


def _unique_by_key(
    paths: list[Path], key_of: Callable[[str], str], what: str, folder: Path
) -> dict[str, Path]:
    """Map each file's key to the file; two files with one key are an error."""
    by_key: dict[str, Path] = {}
    for path in paths:
        key = key_of(path.stem)
        if key in by_key:
            raise InputError(
                f"two {what} share the name {key!r}: {by_key[key].relative_to(folder)} and "
                f"{path.relative_to(folder)}; keep one of them",
                folder,
            )
        by_key[key] = path
    return by_key


def _detect_suffix(image_stems: list[str], cloud_stems: list[str], folder: Path) -> str | None:
    """Find what cloud stems add to image stems; ``None`` if nothing, an error if ambiguous.

    A remainder that continues the stem's last digit or letter run is not a suffix: ``pose1``
    with ``pose10_full`` is another pose, not a suffix ``0_full``.
    """
    ordered = sorted(cloud_stems)
    images_per_suffix: Counter[str] = Counter()
    for stem in image_stems:
        found: set[str] = set()
        lo = bisect.bisect_right(ordered, stem)
        hi = bisect.bisect_left(ordered, stem + "\U0010ffff")
        for cloud in ordered[lo:hi]:
            rest = cloud[len(stem) :]
            if rest and not _continues_run(stem[-1], rest[0]):
                found.add(rest)
        images_per_suffix.update(found)
    if not images_per_suffix:
        return None
    if len(images_per_suffix) == 1:
        return next(iter(images_per_suffix))
    listing = ", ".join(
        f"{suffix!r} ({count} images)"
        for suffix, count in sorted(images_per_suffix.items(), key=lambda kv: (-kv[1], kv[0]))
    )
    raise InputError(
        f"clouds match the images under several suffixes: {listing}; "
        "choose one with --cloud-suffix (cloud_suffix=...)",
        folder,
    )


def _continues_run(last: str, first: str) -> bool:
    return (last.isdigit() and first.isdigit()) or (last.isalpha() and first.isalpha())


def _pair_by_time(
    image_by_key: dict[str, Path],
    cloud_by_key: dict[str, Path],
    stamps_img: dict[str, int],
    stamps_cloud: dict[str, int],
    max_dt_ns: int | None,
) -> list[FolderPair]:
    img_keys = sorted(image_by_key, key=lambda k: (stamps_img[k], natural_key(k)))
    cloud_keys = sorted(cloud_by_key, key=lambda k: (stamps_cloud[k], natural_key(k)))
    img_ns = np.array([stamps_img[k] for k in img_keys], dtype=np.int64)
    cloud_ns = np.array([stamps_cloud[k] for k in cloud_keys], dtype=np.int64)
    matches = match_nearest_ns(img_ns, cloud_ns, max_dt_ns)
    n_unpaired = len(cloud_keys) - len(matches)
    if n_unpaired:
        logger.info("%d clouds found no image within max_dt_ns=%s", n_unpaired, max_dt_ns)
    return [
        FolderPair(img_keys[i], image_by_key[img_keys[i]], cloud_by_key[cloud_keys[j]], int(img_ns[i]))
        for i, j in matches
    ]


def match_nearest_ns(
    a_ns: npt.ArrayLike, b_ns: npt.ArrayLike, max_dt_ns: int | None = None
) -> list[tuple[int, int]]:
    """Greedy one-to-one matching of two sorted stamp arrays by increasing ``|dt|``.

    Repeatedly pairs mutual nearest neighbours (which yields the greedy matching: the closest
    remaining pair first, ties to lower indices) until no pair within ``max_dt_ns`` remains.

    Parameters
    ----------
    a_ns, b_ns
        (N,) and (M,) int64 stamps in nanoseconds, each sorted in increasing order.
    max_dt_ns
        Largest accepted ``|a - b|``; ``None`` for no limit.

    Returns
    -------
    list of (int, int)
        Index pairs ``(i, j)`` into ``a_ns`` and ``b_ns``, sorted by ``i``.
    """
    a_ns = _check_sorted_stamps(a_ns, "a_ns")
    b_ns = _check_sorted_stamps(b_ns, "b_ns")
    limit = _NO_STAMP if max_dt_ns is None else int(max_dt_ns)
    a_left = np.arange(a_ns.size)
    b_left = np.arange(b_ns.size)
    found: list[tuple[int, int]] = []
    while a_left.size and b_left.size:
        a_s, b_s = a_ns[a_left], b_ns[b_left]
        nearest_b, dt_ns = _nearest(b_s, a_s)
        nearest_a, _ = _nearest(a_s, b_s)
        mutual = (nearest_a[nearest_b] == np.arange(a_left.size)) & (dt_ns <= limit)
        if not mutual.any():
            break
        ia = np.flatnonzero(mutual)
        ib = nearest_b[ia]
        found.extend(zip(a_left[ia].tolist(), b_left[ib].tolist(), strict=True))
        a_left = np.delete(a_left, ia)
        b_left = np.delete(b_left, ib)
    return sorted(found)


def _check_sorted_stamps(stamps_ns: npt.ArrayLike, name: str) -> npt.NDArray[np.int64]:
    arr = np.asarray(stamps_ns)
    if arr.ndim != 1 or not (arr.size == 0 or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(
            f"{name} must be a 1-D integer array of nanoseconds, got shape {arr.shape} dtype {arr.dtype}"
        )
    arr = arr.astype(np.int64)
    if np.any(np.diff(arr) < 0):
        raise ValueError(f"{name} must be sorted in increasing order")
    return arr


def _nearest(
    sorted_ns: npt.NDArray[np.int64], query_ns: npt.NDArray[np.int64]
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.int64]]:
    """Index into ``sorted_ns`` of each query's nearest stamp (lowest index on ties) and ``|dt|``."""
    n = sorted_ns.size
    right = np.searchsorted(sorted_ns, query_ns, side="left")
    left = right - 1
    right_c = np.minimum(right, n - 1)
    left_c = np.searchsorted(sorted_ns, sorted_ns[np.maximum(left, 0)], side="left")
    dt_right = np.where(right < n, sorted_ns[right_c] - query_ns, _NO_STAMP)
    dt_left = np.where(left >= 0, query_ns - sorted_ns[left_c], _NO_STAMP)
    take_left = dt_left <= dt_right
    return np.where(take_left, left_c, right_c), np.minimum(dt_left, dt_right)
