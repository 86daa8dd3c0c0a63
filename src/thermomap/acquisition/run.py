"""One call of :func:`~thermomap.acquisition.pipeline.acquire`: what each of its steps reads."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from thermomap.acquisition.options import AcquireOptions
from thermomap.acquisition.sources import RecordingSource
from thermomap.camera import Intrinsics
from thermomap.targets import Target

__all__ = ["AcquireRun", "Progress"]

Progress = Callable[[int, int], None]
"""``progress(done, total)``: called once per cloud and per image examined."""


@dataclass(frozen=True)
class AcquireRun:
    """The recording, what is looked for in it, the settings, and where progress goes.

    Attributes
    ----------
    source
        The recording (its images are read by the steps that need them).
    target, intrinsics
        What is looked for, and the camera.
    options
        The settings.
    progress
        ``progress(done, total)``: every cloud first, then every image read.
    """

    source: RecordingSource
    target: Target
    intrinsics: Intrinsics
    options: AcquireOptions
    progress: Progress
