"""The LiDAR ``ring`` of every plane point, carried from the scans through acquisition into the dataset."""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Collection, Iterator
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from thermomap.acquisition.candidates import permute, scan_rings, search_cloud
from thermomap.acquisition.dataset import read_dataset, write_dataset
from thermomap.acquisition.options import AcquireOptions
from thermomap.acquisition.pipeline import acquire
from thermomap.acquisition.sources import BagSource, StreamItem, load_intrinsics
from thermomap.calib.dataset_solve import calibrate_pairs
from thermomap.errors import InputError
from thermomap.io.clouds import read_cloud, write_cloud
from thermomap.targets import load_target
from thermomap.testing.acquire_runs import SimRun
from thermomap.types import PointCloud, ThermalFrame

RNG_SEED = 5  # seeds the rng fixture of tests/conftest.py


def _scans(run: SimRun, indices: Collection[int]) -> dict[int, PointCloud]:
    return dict(BagSource(run.bag).clouds_at(set(indices)))


def _source_rings(run: SimRun, points: np.ndarray, scan_index: np.ndarray) -> np.ndarray:
    """The ring of every point in its source scan, found by matching the point's coordinates exactly."""
    scans = _scans(run, np.unique(scan_index).tolist())
    out = np.full(points.shape[0], -1, dtype=np.int64)
    for s, cloud in scans.items():
        sel = scan_index == s
        distance, index = cKDTree(cloud.points).query(points[sel])
        assert distance.max() < 1e-9, f"scan {s}: a plane point is not a point of its scan"
        out[sel] = np.asarray(cloud.fields["ring"])[index]
    return out


@pytest.mark.parametrize("name", ["plate_run", "trihedron_run"])
def test_plane_clouds_keep_the_ring_of_each_point_in_its_scan(
    name: str, request: pytest.FixtureRequest
) -> None:
    run: SimRun = request.getfixturevalue(name)
    dataset = read_dataset(run.dataset)
    assert dataset.pairs
    for pair in dataset.pairs:
        assert pair.planes.rings is not None, pair.pair_id
        assert len(pair.planes.rings) == pair.planes.num_planes
        for item, points, rings in zip(
            pair.entry["planes"], pair.planes.points_lidar, pair.planes.rings, strict=True
        ):
            cloud = read_cloud(run.dataset / item["file"])
            assert cloud.fields["ring"].dtype == np.uint16
            np.testing.assert_array_equal(cloud.fields["ring"], rings)
            truth = _source_rings(run, points, np.asarray(cloud.fields["scan"]))
            np.testing.assert_array_equal(rings, truth)
            assert np.unique(rings).size >= 2  # a plate crosses several lasers: the check can fail


def test_candidates_take_the_rings_at_their_indices(plate_run: SimRun, rng: np.random.Generator) -> None:
    target = load_target(plate_run.folder / "target.yml")
    index = int(plate_run.manifest()["pairs"][0]["clouds"][0])
    cloud = _scans(plate_run, [index])[index]
    search = search_cloud(cloud, target, rng=rng, plate_points="inner")
    assert search.found
    ring = np.asarray(cloud.fields["ring"])
    for cand in search.candidates:
        assert cand.rings is not None
        for idx, r in zip(cand.indices, cand.rings, strict=True):
            assert r.dtype == np.uint16
            np.testing.assert_array_equal(r, ring[idx])
    # Reordering the planes reorders their rings with them.
    cand = search.candidates[0]
    two = dataclasses.replace(
        cand,
        planes=cand.planes * 2,
        points=(cand.points[0], cand.points[0][:5]),
        indices=(cand.indices[0], cand.indices[0][:5]),
        rings=(cand.rings[0], cand.rings[0][:5]) if cand.rings is not None else None,
    )
    swapped = permute(two, [1, 0])
    assert swapped.rings is not None and swapped.rings[0].shape == (5,)
    # Without a ring field: no rings, whatever the segmentation finds.
    bare = PointCloud(cloud.points, {k: v for k, v in cloud.fields.items() if k != "ring"}, cloud.stamp_ns)
    assert all(c.rings is None for c in search_cloud(bare, target, rng=rng).candidates)


def test_scan_rings_refuses_what_is_not_a_laser_number() -> None:
    points = np.zeros((3, 3))
    ok = scan_rings(PointCloud(points, {"ring": np.array([0.0, 3.0, 15.0])}))
    assert ok is not None and ok.dtype == np.uint16
    np.testing.assert_array_equal(ok, [0, 3, 15])
    assert scan_rings(PointCloud(points, {"ring": np.array([0, 70000, 1])})) is None
    assert scan_rings(PointCloud(points, {"ring": np.array([0.5, 1.0, 2.0])})) is None
    assert scan_rings(PointCloud(points, {})) is None


def _copy(run: SimRun, tmp_path: Path) -> Path:
    out = tmp_path / "dataset"
    shutil.copytree(run.dataset, out)
    return out


def _rewrite_plane(path: Path, fields: dict[str, np.ndarray] | None) -> None:
    cloud = read_cloud(path)
    kept = {k: v for k, v in cloud.fields.items() if k != "ring"}
    write_cloud(path, PointCloud(cloud.points, {**kept, **(fields or {})}), xyz_dtype="float64")


def test_a_dataset_without_rings_reads_as_before(plate_run: SimRun, tmp_path: Path) -> None:
    root = _copy(plate_run, tmp_path)
    with_rings = read_dataset(root)
    first = with_rings.pairs[0]
    _rewrite_plane(root / first.entry["planes"][0]["file"], None)
    again = read_dataset(root)
    assert again.pairs[0].planes.rings is None
    np.testing.assert_array_equal(again.pairs[0].planes.points_lidar[0], first.planes.points_lidar[0])
    # The other pairs keep theirs; calibration then infers every ring from the elevations.
    assert all(p.planes.rings is not None for p in again.pairs[1:])
    # A ring field that holds no laser numbers is bad input, named by its file.
    n = first.planes.points_lidar[0].shape[0]
    _rewrite_plane(root / first.entry["planes"][0]["file"], {"ring": np.full(n, 1.5, dtype=np.float32)})
    with pytest.raises(InputError, match="laser numbers"):
        read_dataset(root)


class _Stripped:
    """A bag source seen only up to ``until_ns``, its clouds without their ``ring`` field."""

    def __init__(self, bag: BagSource, until_ns: int) -> None:
        self.bag, self.until_ns = bag, until_ns
        self.snapshots = bag.snapshots

    def describe(self) -> dict[str, object]:
        return self.bag.describe()

    def given_pairs(self) -> list[tuple[int, int, str]] | None:
        return self.bag.given_pairs()

    @staticmethod
    def _strip(cloud: PointCloud) -> PointCloud:
        fields = {k: v for k, v in cloud.fields.items() if k != "ring"}
        return PointCloud(cloud.points, fields, cloud.stamp_ns, cloud.frame_id)

    def stream(self) -> Iterator[StreamItem]:
        for item in self.bag.stream():
            if item.stamp_ns > self.until_ns:
                return
            cloud = None if item.cloud is None else self._strip(item.cloud)
            yield StreamItem(item.kind, item.index, item.stamp_ns, cloud)

    def images_at(self, indices: Collection[int]) -> Iterator[tuple[int, ThermalFrame]]:
        return self.bag.images_at(indices)

    def clouds_at(self, indices: Collection[int]) -> Iterator[tuple[int, PointCloud]]:
        for i, cloud in self.bag.clouds_at(indices):
            yield i, self._strip(cloud)


def test_scans_without_a_ring_field_give_a_dataset_without_rings(plate_run: SimRun, tmp_path: Path) -> None:
    first = plate_run.manifest()["pairs"][0]
    until_ns = int(first["span_ns"][1]) + 300_000_000  # the first pose and the scans just after it
    source = _Stripped(BagSource(plate_run.bag), until_ns)
    target = load_target(plate_run.folder / "target.yml")
    intrinsics = load_intrinsics(plate_run.folder / "true_intrinsics.yml")
    acq = acquire(source, target, intrinsics, AcquireOptions())
    assert acq.poses and all(p.point_ring is None for p in acq.poses)
    root = write_dataset(acq, tmp_path, source, folder_name="bare")
    cloud = read_cloud(root / "pointclouds" / f"{acq.poses[0].pair_id}_plane0.pcd")
    assert set(cloud.fields) == {"scan"}
    assert all(p.planes.rings is None for p in read_dataset(root).pairs)


def test_ring_offsets_from_stored_rings_equal_the_elevation_inference(plate_run: SimRun) -> None:
    pairs = [p.planes for p in read_dataset(plate_run.dataset).pairs]
    assert all(p.rings is not None for p in pairs)
    stored = calibrate_pairs(pairs, ring_offsets=True)
    inferred = calibrate_pairs([dataclasses.replace(p, rings=None) for p in pairs], ring_offsets=True)
    assert stored.ring_offsets is not None and inferred.ring_offsets is not None
    a, b = stored.ring_offsets.offsets, inferred.ring_offsets.offsets
    assert a.counts.sum() == sum(p.shape[0] for pair in pairs for p in pair.points_lidar)
    np.testing.assert_array_equal(a.counts, b.counts)
    assert int(a.estimated.sum()) >= 3
    np.testing.assert_allclose(a.offsets_m, b.offsets_m, atol=1e-12)
    np.testing.assert_allclose(stored.T_cam_lidar.matrix, inferred.T_cam_lidar.matrix, atol=1e-12)
