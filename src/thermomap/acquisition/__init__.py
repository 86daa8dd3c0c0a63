"""Acquisition: synchronised scan/image pairs, motion rejection, both sensors' features, the dataset folder."""

from __future__ import annotations

from thermomap.acquisition.candidates import (
    CloudCandidate,
    CloudSearch,
    MatchTolerance,
    scan_rings,
    search_cloud,
)
from thermomap.acquisition.dataset import read_dataset, write_dataset
from thermomap.acquisition.options import AcquireOptions
from thermomap.acquisition.pattern import Agreement, PatternView, detect_pattern, view_agreement
from thermomap.acquisition.pipeline import acquire
from thermomap.acquisition.results import Acquisition, PairRecord, PosePair
from thermomap.acquisition.sources import BagSource, FolderSource, open_source
from thermomap.acquisition.sync import nearest_stamps

__all__ = [
    "AcquireOptions",
    "Acquisition",
    "Agreement",
    "BagSource",
    "CloudCandidate",
    "CloudSearch",
    "FolderSource",
    "MatchTolerance",
    "PairRecord",
    "PatternView",
    "PosePair",
    "acquire",
    "detect_pattern",
    "nearest_stamps",
    "open_source",
    "read_dataset",
    "scan_rings",
    "search_cloud",
    "view_agreement",
    "write_dataset",
]
