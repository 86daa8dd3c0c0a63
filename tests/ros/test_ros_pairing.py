"""ApproximatePairer (no ROS): nearest-stamp pairing within the slop, waiting until it is final."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.ros import ApproximatePairer


def test_pairs_each_cloud_with_the_nearest_image() -> None:
    rng = np.random.default_rng(3)
    image_ns = np.arange(0, 2_000_000_000, 40_000_000) + rng.integers(-2_000_000, 2_000_000, 50)
    cloud_ns = np.arange(5_000_000, 1_900_000_000, 100_000_000) + rng.integers(-9_000_000, 9_000_000, 19)
    events = sorted([(int(s) + 12_000_000, "image", int(s)) for s in image_ns])
    events += [(int(s) + 25_000_000, "cloud", int(s)) for s in cloud_ns]
    pairer: ApproximatePairer[int, int] = ApproximatePairer(slop_ns=30_000_000)
    pairs = []
    for _, kind, stamp in sorted(events):
        add = pairer.add_image if kind == "image" else pairer.add_cloud
        pairs += add(stamp, stamp)
    assert [p.cloud for p in pairs] == [int(s) for s in cloud_ns]
    for p in pairs:
        assert p.image == int(image_ns[np.argmin(np.abs(image_ns - p.cloud))])
    assert pairer.dropped == 0


def test_waits_for_a_later_image_and_drops_beyond_the_slop() -> None:
    pairer: ApproximatePairer[str, str] = ApproximatePairer(slop_ns=10)
    assert pairer.add_image("a", 100) == []
    assert pairer.add_cloud("c1", 108) == []  # an image nearer than 8 may still come
    pairs = pairer.add_image("b", 110)
    assert [(p.image, p.cloud) for p in pairs] == [("b", "c1")]
    assert pairer.add_cloud("c2", 150) == []
    assert pairer.add_image("d", 170) == []  # 20 away: beyond the slop, dropped
    assert pairer.dropped == 1


def test_out_of_order_images_and_bad_arguments() -> None:
    pairer: ApproximatePairer[str, str] = ApproximatePairer(slop_ns=5, queue_size=3)
    pairer.add_image("late", 20)
    pairer.add_image("early", 10)
    assert [p.image for p in pairer.add_cloud("c", 11)] == ["early"]
    with pytest.raises(ValueError, match="slop_ns"):
        ApproximatePairer(slop_ns=0)
    with pytest.raises(ValueError, match="queue_size"):
        ApproximatePairer(slop_ns=1, queue_size=0)
