"""The data-acquisition node's buffer: synchronised raw pairs, saved into the dataset folder layout.

As in the seed, pairs are first taken into a buffer ("press 1": :meth:`PairRecorder.take`) and
written together ("press 2": :meth:`PairRecorder.save`) into a new time-stamped folder::

    <out>/<YYYY-MM-DD_HH-MM-SS>/
      pointclouds/<index>_<stamp_ns>.pcd     binary PCD, every field of the input cloud
      raw_images/<index>_<stamp_ns>.png      16-bit PNG (mono16) or float TIFF (32FC1), lossless
      pattern_points/                        empty: filled by pattern detection (``thermomap acquire``)
      dataset.yml                            manifest: stamps, files, per-pair status ``recorded``

The folder appears atomically (a temporary folder renamed at the end). No ROS import.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from thermomap.io.atomic import atomic_dir
from thermomap.io.clouds import write_cloud
from thermomap.io.images import write_image
from thermomap.types import PointCloud, ThermalFrame

__all__ = ["PairRecorder"]

logger = logging.getLogger(__name__)


@dataclass
class PairRecorder:
    """Buffer of raw (frame, cloud) pairs and their writer.

    Parameters
    ----------
    out_dir
        Folder receiving one time-stamped dataset folder per :meth:`save`.
    min_pairs
        Pairs needed before :meth:`save` writes anything (the seed's minimum number of pairs).
    """

    out_dir: Path
    min_pairs: int = 1
    _pairs: list[tuple[ThermalFrame, PointCloud]] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        self.out_dir = Path(self.out_dir)
        if int(self.min_pairs) < 1:
            raise ValueError(f"min_pairs must be at least 1, got {self.min_pairs!r}")

    def __len__(self) -> int:
        return len(self._pairs)

    def take(self, frame: ThermalFrame, cloud: PointCloud) -> int:
        """Add a pair to the buffer ("press 1"); return the number of pairs buffered."""
        self._pairs.append((frame, cloud))
        logger.info(
            "pair %d taken (image %d ns, cloud %d ns)", len(self._pairs), frame.stamp_ns, cloud.stamp_ns
        )
        return len(self._pairs)

    def save(self, now: float | None = None) -> Path:
        """Write the buffered pairs into a new dataset folder and empty the buffer ("press 2").

        Parameters
        ----------
        now
            Seconds since the epoch naming the folder (local time); the current time by default.

        Returns
        -------
        Path
            The new ``<out>/<YYYY-MM-DD_HH-MM-SS>`` folder.

        Raises
        ------
        ValueError
            Fewer than ``min_pairs`` pairs are buffered.
        FileExistsError
            A folder of that name exists already (two saves within one second).
        """
        if len(self._pairs) < self.min_pairs:
            raise ValueError(f"{len(self._pairs)} pairs buffered, at least {self.min_pairs} needed")
        name = time.strftime("%Y-%m-%d_%H-%M-%S", time.localtime(time.time() if now is None else now))
        target = self.out_dir / name
        self.out_dir.mkdir(parents=True, exist_ok=True)
        entries = []
        with atomic_dir(target) as tmp:
            for sub in ("pointclouds", "raw_images", "pattern_points"):
                (tmp / sub).mkdir()
            for index, (frame, cloud) in enumerate(self._pairs):
                suffix = ".tiff" if frame.encoding == "32FC1" else ".png"
                image_name = f"raw_images/{index:04d}_{frame.stamp_ns}{suffix}"
                cloud_name = f"pointclouds/{index:04d}_{cloud.stamp_ns}.pcd"
                write_image(tmp / image_name, frame)
                write_cloud(tmp / cloud_name, cloud)
                entries.append(
                    {
                        "index": index,
                        "image": image_name,
                        "cloud": cloud_name,
                        "image_stamp_ns": int(frame.stamp_ns),
                        "cloud_stamp_ns": int(cloud.stamp_ns),
                        "image_encoding": frame.encoding,
                        "kelvin_per_count": float(frame.kelvin_per_count),
                        "status": "recorded",
                    }
                )
            manifest = {
                "created": name,
                "source": "thermomap.ros data_acquisition",
                "image_frame_id": self._pairs[0][0].frame_id,
                "cloud_frame_id": self._pairs[0][1].frame_id,
                "pairs": entries,
            }
            (tmp / "dataset.yml").write_text(yaml.safe_dump(manifest, sort_keys=False), encoding="utf-8")
        logger.info("saved %d pairs to %s", len(self._pairs), target)
        self._pairs.clear()
        return target
