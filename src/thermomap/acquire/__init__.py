"""Acquisition: synchronised scan/image pairs, motion rejection, both sensors' features, the dataset folder."""

from __future__ import annotations

from thermomap.acquire.candidates import CloudCandidate, CloudSearch, MatchTolerance, scan_rings, search_cloud
from thermomap.acquire.pattern import Agreement, PatternView, detect_pattern, view_agreement
from thermomap.acquire.pipeline import AcquireOptions, Acquisition, PairRecord, PosePair, acquire
from thermomap.acquire.sources import BagSource, FolderSource, open_source
from thermomap.acquire.sync import nearest_stamps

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
