"""Runs of whole stages over recordings: reading inputs, calling the algorithms, writing outputs.

Unlike the algorithm packages, pipelines may use :mod:`thermomap.io`; the CLI calls one pipeline
function per subcommand.
"""

from thermomap.pipeline.mapping import MapRunOptions, MapRunResult, map_recording

__all__ = ["MapRunOptions", "MapRunResult", "map_recording"]
