"""Acquisition: synchronised scan/image pairs, motion rejection, both sensors' features, the dataset folder."""

from __future__ import annotations

from thermomap.acquisition.candidates import (
    CloudCandidate,
    CloudSearch,
    MatchTolerance,
    scan_rings,
    search_cloud,
)
from thermomap.acquisition.pattern import Agreement, PatternView, detect_pattern, view_agreement
from thermomap.acquisition.pipeline import AcquireOptions, Acquisition, PairRecord, PosePair, acquire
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
    "scan_rings",
    "search_cloud",
    "view_agreement",
]
