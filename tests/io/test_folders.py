from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from thermomap.errors import InputError
from thermomap.io.folders import FolderPair, match_nearest_ns, natural_key, pair_folder, parse_stamp_ns

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("THERMOMAP_DATA", ROOT.parent / "shared" / "data"))
ACFR = DATA / "acfr-vlp16"
needs_acfr = pytest.mark.skipif(
    not ACFR.is_dir(), reason=f"real data not found at {ACFR} (set THERMOMAP_DATA)"
)


RNG_SEED = 11  # seeds the rng fixture of tests/conftest.py


def touch(root: Path, *names: str) -> None:
    for name in names:
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()


def brute_force_greedy(a_ns: list[int], b_ns: list[int], max_dt_ns: int | None) -> list[tuple[int, int]]:
    """Reference: every (a, b) pair ordered by (|dt|, i, j), taken when both ends are free."""
    candidates = sorted((abs(a - b), i, j) for i, a in enumerate(a_ns) for j, b in enumerate(b_ns))
    used_a: set[int] = set()
    used_b: set[int] = set()
    pairs = []
    for dt, i, j in candidates:
        if (max_dt_ns is None or dt <= max_dt_ns) and i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((i, j))
    return sorted(pairs)


# --------------------------------------------------------------------------- helpers


def test_parse_stamp_ns() -> None:
    assert parse_stamp_ns("1700000000123456789") == 1_700_000_000_123_456_789
    assert parse_stamp_ns("000042") == 42
    assert parse_stamp_ns("1700000000.123456789") == 1_700_000_000_123_456_789
    assert parse_stamp_ns("1700000000.1") == 1_700_000_000_100_000_000
    assert parse_stamp_ns("0.0000000015") == 2  # rounded half to even
    for stem in ("pose3", "1700000000_full", "-5", "1.2.3", "", "1e9", ".5"):
        assert parse_stamp_ns(stem) is None, stem


def test_natural_key_orders_digit_runs_by_value() -> None:
    names = ["pose10", "pose2", "Pose1", "pose1_full", "pose1", "a", "pose02b"]
    assert sorted(names, key=lambda s: (natural_key(s), s)) == [
        "a",
        "Pose1",
        "pose1",
        "pose1_full",
        "pose2",
        "pose02b",
        "pose10",
    ]


@pytest.mark.parametrize("max_dt_ns", [None, 0, 3, 10, 40])
def test_match_nearest_equals_brute_force_greedy(rng: np.random.Generator, max_dt_ns: int | None) -> None:
    for _ in range(30):
        a_ns = np.sort(rng.integers(0, 100, rng.integers(0, 12)))
        b_ns = np.sort(rng.integers(0, 100, rng.integers(0, 12)))
        got = match_nearest_ns(a_ns, b_ns, max_dt_ns)
        assert got == brute_force_greedy(a_ns.tolist(), b_ns.tolist(), max_dt_ns)


def test_match_nearest_rejects_unsorted_or_float_stamps() -> None:
    with pytest.raises(ValueError, match="sorted"):
        match_nearest_ns(np.array([3, 1]), np.array([1]))
    with pytest.raises(ValueError, match=r"1-D integer array of nanoseconds, got shape \(2,\) dtype float64"):
        match_nearest_ns(np.array([1.0, 2.0]), np.array([1]))


# --------------------------------------------------------------------------- pairing by stem


def test_pairs_by_stem_across_subfolders_in_natural_order(tmp_path: Path) -> None:
    touch(
        tmp_path,
        "images/scan10.png",
        "images/scan2.tiff",
        "images/scan1.png",
        "images/orphan.png",
        "clouds/scan1.pcd",
        "clouds/scan2.ply",
        "clouds/scan10.pcd",
        "clouds/lonely.pcd",
        "notes.txt",
        ".hidden/scan3.png",
        "clouds/.scan3.tmp.pcd",
    )
    pairs = pair_folder(tmp_path)
    assert [p.key for p in pairs] == ["scan1", "scan2", "scan10"]
    assert pairs[1] == FolderPair(
        "scan2", tmp_path / "images/scan2.tiff", tmp_path / "clouds/scan2.ply", None
    )
    assert all(p.image_path.stem == p.cloud_path.stem == p.key for p in pairs)


def test_single_cloud_suffix_is_found_without_asking(tmp_path: Path) -> None:
    touch(tmp_path, "a/pose1.png", "a/pose2.png", "a/pose10.png", "b/pose1_full.pcd", "b/pose10_full.pcd")
    pairs = pair_folder(tmp_path)
    assert [(p.key, p.cloud_path.name) for p in pairs] == [
        ("pose1", "pose1_full.pcd"),
        ("pose10", "pose10_full.pcd"),
    ]


def test_explicit_suffix_and_exact_stems_both_pair(tmp_path: Path) -> None:
    touch(tmp_path, "p1.png", "p2.png", "p3.png", "p1_seg.pcd", "p2.pcd", "p3_raw.pcd")
    pairs = pair_folder(tmp_path, cloud_suffix="_seg")
    assert [(p.key, p.cloud_path.name) for p in pairs] == [("p1", "p1_seg.pcd"), ("p2", "p2.pcd")]


@needs_acfr
def test_acfr_folder_pairs_with_cloud_suffix() -> None:
    pairs = pair_folder(ACFR, cloud_suffix="_full")
    assert [p.key for p in pairs] == [f"pose{i}" for i in range(1, 21)]
    for pair in pairs:
        assert pair.image_path == ACFR / "images" / f"{pair.key}.png"
        assert pair.cloud_path == ACFR / "pcd" / f"{pair.key}_full.pcd"
        assert pair.stamp_ns is None
    targets = pair_folder(ACFR, cloud_suffix="_target")
    assert [p.cloud_path.name for p in targets] == [f"pose{i}_target.pcd" for i in range(1, 21)]


@needs_acfr
def test_acfr_folder_without_suffix_is_ambiguous() -> None:
    with pytest.raises(InputError) as info:
        pair_folder(ACFR)
    message = str(info.value)
    assert info.value.path == str(ACFR) and "\n" not in message
    assert "'_full' (20 images)" in message and "'_target' (20 images)" in message
    assert "--cloud-suffix" in message
    assert "0_full" not in message  # pose1 + "0_full" is pose10, not a suffix


def test_duplicate_stems_are_refused(tmp_path: Path) -> None:
    touch(tmp_path, "a/x.png", "b/x.tif", "x.pcd")
    with pytest.raises(InputError, match=r"two images share the name 'x': a/x.png and b/x.tif"):
        pair_folder(tmp_path)
    touch(tmp_path / "c", "y.png", "y.pcd", "y_full.pcd")
    with pytest.raises(InputError, match="two clouds share the name 'y'"):
        pair_folder(tmp_path / "c", cloud_suffix="_full")


# --------------------------------------------------------------------------- pairing by time


def test_pairs_by_nearest_time_within_max_dt(tmp_path: Path) -> None:
    ms = 1_000_000
    t0 = 1_700_000_000_000_000_000
    images = [t0, t0 + 100 * ms, t0 + 200 * ms, t0 + 300 * ms, t0 + 400 * ms]
    clouds = [t0 + 2 * ms, t0 + 104 * ms, t0 + 110 * ms, t0 + 330 * ms, t0 + 900 * ms]
    touch(tmp_path, *(f"cam/{t}.png" for t in images), *(f"lidar/{t}.pcd" for t in clouds))
    pairs = pair_folder(tmp_path, max_dt_ns=50 * ms)
    got = [(int(p.image_path.stem), int(p.cloud_path.stem)) for p in pairs]
    # the 110 ms cloud loses image 100 to the closer 104 ms cloud and is then 90 ms from image 200
    assert got == [(images[0], clouds[0]), (images[1], clouds[1]), (images[3], clouds[3])]
    assert [p.stamp_ns for p in pairs] == [images[0], images[1], images[3]]
    unlimited = pair_folder(tmp_path)
    got = [(int(p.image_path.stem), int(p.cloud_path.stem)) for p in unlimited]
    assert got == list(zip(images, clouds, strict=True))


def test_decimal_second_stems_pair_with_nanosecond_stems(tmp_path: Path) -> None:
    touch(
        tmp_path,
        "1700000000.100000000.png",
        "1700000000.2.png",
        "1700000000100000123.pcd",
        "1700000000.25.ply",
    )
    pairs = pair_folder(tmp_path, max_dt_ns=100_000_000)
    assert [(p.key, p.cloud_path.name) for p in pairs] == [
        ("1700000000.100000000", "1700000000100000123.pcd"),
        ("1700000000.2", "1700000000.25.ply"),
    ]
    assert [p.stamp_ns for p in pairs] == [1_700_000_000_100_000_000, 1_700_000_000_200_000_000]


def test_time_stamps_with_cloud_suffix(tmp_path: Path) -> None:
    touch(tmp_path, "1000.png", "2000.png", "1003_full.pcd", "1998_full.pcd")
    pairs = pair_folder(tmp_path, cloud_suffix="_full", max_dt_ns=10)
    assert [(p.stamp_ns, p.cloud_path.name) for p in pairs] == [
        (1000, "1003_full.pcd"),
        (2000, "1998_full.pcd"),
    ]


def test_random_time_pairing_uses_each_file_once(tmp_path: Path, rng: np.random.Generator) -> None:
    image_ns = np.unique(rng.integers(0, 10**9, 40))
    cloud_ns = np.unique(rng.integers(0, 10**9, 30))
    touch(tmp_path, *(f"{t}.png" for t in image_ns), *(f"{t}.pcd" for t in cloud_ns))
    max_dt_ns = 20_000_000
    pairs = pair_folder(tmp_path, max_dt_ns=max_dt_ns)
    got = sorted((int(p.image_path.stem), int(p.cloud_path.stem)) for p in pairs)
    want = sorted(
        (int(image_ns[i]), int(cloud_ns[j]))
        for i, j in brute_force_greedy(image_ns.tolist(), cloud_ns.tolist(), max_dt_ns)
    )
    assert got == want and len(got) > 5
    assert [p.stamp_ns for p in pairs] == sorted(p.stamp_ns for p in pairs if p.stamp_ns is not None)


# --------------------------------------------------------------------------- errors


def test_folder_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such folder"):
        pair_folder(tmp_path / "missing")
    touch(tmp_path, "file.png")
    with pytest.raises(InputError, match="not a folder"):
        pair_folder(tmp_path / "file.png")
    (tmp_path / "empty").mkdir()
    touch(tmp_path / "empty", "readme.txt")
    with pytest.raises(InputError, match="holds no images") as info:
        pair_folder(tmp_path / "empty")
    assert info.value.path == str(tmp_path / "empty")
    with pytest.raises(ValueError, match="max_dt_ns"):
        pair_folder(tmp_path, max_dt_ns=-1)
    with pytest.raises(ValueError, match="cloud_suffix"):
        pair_folder(tmp_path, cloud_suffix="")


@pytest.mark.parametrize(
    ("names", "counts"),
    [
        (("a.png", "b.png", "c.png", "d.pcd", "e.pcd"), "3 images and 2 clouds"),
        (("a.png",), "1 images and 0 clouds"),
        (("x.pcd", "y.ply"), "0 images and 2 clouds"),
        (("left.png", "leftover.pcd", "scan1.png", "scan12.pcd"), "2 images and 2 clouds"),
        (("1000.png", "9000.pcd"), "1 images and 1 clouds"),
    ],
)
def test_no_pairs_found_says_what_was_seen(tmp_path: Path, names: tuple[str, ...], counts: str) -> None:
    touch(tmp_path, *names)
    with pytest.raises(InputError, match=f"no image/cloud pairs found among {counts}") as info:
        pair_folder(tmp_path, max_dt_ns=100)
    assert info.value.path == str(tmp_path) and "\n" not in str(info.value)
