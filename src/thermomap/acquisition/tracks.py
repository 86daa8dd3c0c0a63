"""Still, says the LiDAR: the candidates of consecutive scans that agree, linked into tracks.

A track is one surface seen unmoved: each of its candidates agrees (:class:`~thermomap.acquisition.candidates.MatchTolerance`)
both with the previous scan's and with the track's first, so a slow drift does not chain through. A scan
counts only inside a track: the scans before and after it show the same surface at the same place.
"""

from __future__ import annotations

from thermomap.acquisition.candidates import CloudCandidate, MatchTolerance, match_candidates, permute
from thermomap.acquisition.scans import Scan, Stage, Track

__all__ = ["link_tracks", "reject_track_ends", "track_middle"]


def link_tracks(scans: list[Scan], tolerance: MatchTolerance, period_ns: int) -> list[Track]:
    """Link the candidates of consecutive scans that agree with each other and with their track's start.

    Parameters
    ----------
    scans
        Every scan, in time order.
    tolerance
        How far a still target's candidates may differ between scans.
    period_ns
        The scan period, nanoseconds: scans more than 1.6 periods apart are not consecutive.

    Returns
    -------
    list of Track
        Every track, one-scan tracks included, in the order they were started.
    """
    tracks: list[Track] = []
    open_tracks: list[Track] = []
    previous_stamp: int | None = None
    for position, scan in enumerate(scans):
        gap_ok = previous_stamp is not None and scan.stamp_ns - previous_stamp <= 1.6 * period_ns
        previous_stamp = scan.stamp_ns
        links: list[tuple[float, int, int, CloudCandidate]] = []
        if gap_ok:
            for track_id, track in enumerate(open_tracks):
                last, first = track.candidates[-1], track.candidates[0]
                for candidate_id, candidate in enumerate(scan.search.candidates):
                    step = match_candidates(last, candidate)
                    if step is None or not step.within(tolerance):
                        continue
                    aligned = permute(candidate, step.permutation)
                    start = match_candidates(first, aligned)
                    if start is None or not start.within(tolerance):
                        continue
                    links.append((step.cost(tolerance), track_id, candidate_id, aligned))
        links.sort(key=lambda link: link[0])
        used_tracks: set[int] = set()
        used_candidates: set[int] = set()
        next_open: list[Track] = []
        for _, track_id, candidate_id, aligned in links:
            if track_id in used_tracks or candidate_id in used_candidates:
                continue
            used_tracks.add(track_id)
            used_candidates.add(candidate_id)
            open_tracks[track_id].positions.append(position)
            open_tracks[track_id].candidates.append(aligned)
            next_open.append(open_tracks[track_id])
        for candidate_id, candidate in enumerate(scan.search.candidates):
            if candidate_id not in used_candidates:
                track = Track([position], [candidate])
                tracks.append(track)
                next_open.append(track)
        open_tracks = next_open
    return tracks


def reject_track_ends(tracks: list[Track], scans: list[Scan]) -> None:
    """Reject the scans at the ends of every track (a one-scan track's only scan): no scan on both sides of
    them shows the surface at the same place."""
    for track in tracks:
        inner = {track.positions[k] for k in track.interior}
        for position in track.positions:
            if position in inner:
                continue
            if position in (0, len(scans) - 1):
                reason = "target moved: no scan before or after it to compare with (LiDAR)"
            else:
                reason = "target moved: not at the same place in the scans before and after (LiDAR)"
            scans[position].reject(Stage.STILL_LIDAR, reason)


def track_middle(track: Track, scans: list[Scan]) -> int | None:
    """Index into the track of the interior scan nearest its middle that has an image."""
    interior = [k for k in track.interior if scans[track.positions[k]].image_index is not None]
    if not interior:
        return None
    centre = (interior[0] + interior[-1]) / 2
    return min(interior, key=lambda k: abs(k - centre))
