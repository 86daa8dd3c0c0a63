"""thermomap.verification and its report on a simulated dataset (simulate_calibration + acquire + write_dataset).

The dataset is built once (module fixture, cached under pytest's session temp folder) and copied per test
before it is corrupted or reviewed.
"""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import shutil
import subprocess
import tempfile
import threading
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from thermomap.acquisition.dataset import MANIFEST, read_dataset
from thermomap.camera import Intrinsics, camera_from_intrinsics
from thermomap.geometry import Plane
from thermomap.io.clouds import read_cloud, write_cloud
from thermomap.report.review_server import HOST, TOKEN_HEADER, ReviewServer, serve_review
from thermomap.report.verify_html import REPORT_NAME, cloud_view, stretch_to_u8, write_verify_html
from thermomap.testing.acquire_runs import plate_dataset
from thermomap.types import PointCloud
from thermomap.verification import (
    VerifyThresholds,
    check_decision,
    check_pairs,
    load_for_verify,
    record_decision,
    verify_dataset,
)
from thermomap.verification.checks import lidar_rings, reprojection_rms_px, robust_z

CHROMIUM = Path("/usr/bin/chromium")


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return plate_dataset(tmp_path_factory.getbasetemp())


@pytest.fixture
def copy(dataset_dir: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(dataset_dir, tmp_path / "ds"))


def _manifest(root: Path) -> dict[str, Any]:
    data = yaml.safe_load((root / MANIFEST).read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


def _write_manifest(root: Path, manifest: dict[str, Any]) -> None:
    (root / MANIFEST).write_text(yaml.safe_dump(manifest, sort_keys=False), encoding="utf-8")


def _shift_pair(root: Path, index: int, offset_m: float) -> str:
    """Move pair ``index``'s plane points ``offset_m`` along their plane normal; return its id."""
    entry = _manifest(root)["pairs"][index]
    path = root / entry["planes"][0]["file"]
    cloud = read_cloud(path)
    normal = Plane.from_points(cloud.points).normal
    write_cloud(path, PointCloud(cloud.points + offset_m * normal, cloud.fields), xyz_dtype="float64")
    return str(entry["id"])


# -- pure helpers ---------------------------------------------------------------------------------------


def test_robust_z_flags_the_far_value_only() -> None:
    z = robust_z([1.0, 1.1, 0.9, 1.05, 0.95, 5.0])
    assert z[-1] > 10
    assert np.all(np.abs(z[:-1]) < 1.5)
    assert np.isnan(robust_z([np.nan, 1.0])[0])
    with pytest.raises(ValueError, match=r"\(N,\)"):
        robust_z(np.zeros((2, 2)))


def test_lidar_rings_from_elevation() -> None:
    gen = np.random.default_rng(4)
    ring = gen.integers(0, 16, 200)
    elevation = np.radians(-15.0 + 2.0 * ring + gen.uniform(-0.3, 0.3, 200))
    azimuth = gen.uniform(-np.pi, np.pi, 200)
    r = gen.uniform(1.0, 20.0, 200)
    P = np.column_stack(
        [
            r * np.cos(elevation) * np.cos(azimuth),
            r * np.cos(elevation) * np.sin(azimuth),
            r * np.sin(elevation),
        ]
    )
    np.testing.assert_array_equal(lidar_rings(P), ring)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        lidar_rings(np.zeros((4, 2)))


def test_reprojection_rms_is_zero_for_exact_points_and_the_shift_otherwise() -> None:
    intr = Intrinsics(
        "pinhole", np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]), np.zeros(5), 640, 480
    )
    obj = np.array([[x, y, 0.0] for x in (0.0, 0.1, 0.2) for y in (0.0, 0.1)])
    T = np.eye(4)
    T[:3, 3] = [-0.1, -0.05, 2.0]
    uv, ok = camera_from_intrinsics(intr).project(obj + T[:3, 3])
    assert ok.all()
    assert reprojection_rms_px(intr, T, obj, uv) == pytest.approx(0.0, abs=1e-9)
    assert reprojection_rms_px(intr, T, obj, uv + np.array([3.0, 4.0])) == pytest.approx(5.0)
    with pytest.raises(ValueError, match=r"\(6, 2\)"):
        reprojection_rms_px(intr, T, obj, uv[:3])


def test_check_decision_validates() -> None:
    assert check_decision({"pair_id": "p", "decision": "reject", "note": "blurred"}) == (
        "p",
        "reject",
        "blurred",
    )
    assert check_decision({"pair_id": "p", "decision": "accept"}) == ("p", "accept", "")
    for bad in (
        [],
        {"decision": "accept"},
        {"pair_id": "p", "decision": "maybe"},
        {"pair_id": "p", "decision": "accept", "note": 3},
    ):
        with pytest.raises(ValueError):
            check_decision(bad)


def test_cloud_view_subsamples_and_labels() -> None:
    gen = np.random.default_rng(1)
    planes = [gen.normal(size=(4000, 3)), gen.normal(size=(2000, 3)) + 5.0]
    view = cloud_view(planes, max_points=3000)
    assert 2900 <= len(view["points"]) <= 3000
    labels = np.array(view["plane"])
    assert set(labels.tolist()) == {0, 1}
    assert abs((labels == 0).sum() / (labels == 1).sum() - 2.0) < 0.05
    np.testing.assert_allclose(np.mean(view["points"], axis=0), 0.0, atol=2e-3)


def test_stretch_to_u8_is_robust_to_hot_pixels() -> None:
    img = np.full((50, 50), 30000, np.uint16)
    img[:, 25:] = 30100
    img[0, 0] = 65535
    out = stretch_to_u8(img)
    assert out.dtype == np.uint8
    assert out[10, 10] == 0 and out[10, 40] == 255


# -- on the simulated dataset ---------------------------------------------------------------------------


def test_clean_dataset_has_no_flags(dataset_dir: Path) -> None:
    ds, patterns = load_for_verify(dataset_dir)
    result = verify_dataset(ds, patterns)
    assert result.T_cam_lidar is not None
    assert result.flagged == []
    for check, pat in zip(result.checks, patterns, strict=True):
        assert pat is not None
        assert check.reprojection_rms_px == pytest.approx(pat["reprojection_rms_px"], rel=1e-3, abs=1e-6)
        assert 3 <= min(check.rings) <= 16
        assert 0.002 < max(check.plane_rms_m) < 0.03
        assert np.isnan(check.heldout_rms_m) or check.heldout_rms_m < 0.02
    assert sum(np.isfinite(c.heldout_rms_m) for c in result.checks) >= len(result.checks) - 1
    strict = VerifyThresholds(min_rings=max(max(c.rings) for c in result.checks) + 1, max_plane_rms_m=0.001)
    tight = check_pairs(ds.pairs, ds.intrinsics, patterns, strict, with_leave_one_out=False)
    assert all({"few_rings", "plane_rms"} <= set(c.flags) for c in tight.checks)


def test_each_shifted_pair_is_the_one_outlier(dataset_dir: Path, tmp_path: Path) -> None:
    n = len(_manifest(dataset_dir)["pairs"])
    for index in range(n):
        copy = Path(shutil.copytree(dataset_dir, tmp_path / f"ds{index}"))
        bad = _shift_pair(copy, index, 0.10)
        ds, patterns = load_for_verify(copy)
        result = verify_dataset(ds, patterns)
        by_id = {c.pair_id: c for c in result.checks}
        assert [c.pair_id for c in result.checks if "outlier" in c.flags] == [bad]
        # its own plane fit is unaffected by a rigid shift; its residual under the others' solution is the shift
        assert "plane_rms" not in by_id[bad].flags
        if np.isfinite(by_id[bad].heldout_rms_m):
            assert 0.09 < by_id[bad].heldout_rms_m < 0.11


def test_rejected_pair_is_left_out_of_the_provisional_calibration(copy: Path) -> None:
    bad = _shift_pair(copy, 1, 0.10)
    record_decision(copy, bad, "reject", "shifted")
    ds, patterns = load_for_verify(copy)
    result = verify_dataset(ds, patterns)
    by_id = {c.pair_id: c for c in result.checks}
    assert by_id[bad].status == "rejected"
    assert np.isnan(by_id[bad].calib_rms_m)
    assert all(np.isfinite(c.calib_rms_m) and c.calib_rms_m < 0.02 for c in result.checks if c.pair_id != bad)


def test_duplicate_pair_is_flagged(copy: Path) -> None:
    manifest = _manifest(copy)
    dup = dict(manifest["pairs"][0], id="pose_dup")
    manifest["pairs"].append(dup)
    _write_manifest(copy, manifest)
    ds, patterns = load_for_verify(copy)
    result = verify_dataset(ds, patterns)
    by_id = {c.pair_id: c for c in result.checks}
    assert by_id["pose_dup"].duplicate_of == manifest["pairs"][0]["id"]
    assert "duplicate" in by_id["pose_dup"].flags
    assert sum("duplicate" in c.flags for c in result.checks) == 1


def test_html_report_is_self_contained_and_names_every_pair(copy: Path) -> None:
    bad = _shift_pair(copy, 0, 0.10)
    ds, patterns = load_for_verify(copy)
    result = verify_dataset(ds, patterns)
    path = write_verify_html(ds, patterns, result)
    assert path == copy / REPORT_NAME
    text = path.read_text(encoding="utf-8")
    for pair in ds.pairs:
        assert f'id="pair-{pair.pair_id}"' in text
    assert text.count("data:image/png;base64,") == len(ds.pairs)
    assert "http://" not in text and "https://" not in text  # nothing fetched from outside
    assert f'class="pair flagged" id="pair-{bad}"' in text
    payload = text.split('<script type="application/json" id="verify-data">')[1].split("</script>")[0]
    data = json.loads(payload)
    assert data["serve"] is False
    assert [p["pair_id"] for p in data["pairs"]] == [p.pair_id for p in ds.pairs]
    assert all(0 < len(p["cloud"]["points"]) <= 3000 for p in data["pairs"])


def _post(
    server: ReviewServer, payload: Any, headers: dict[str, str] | None = None, body: bytes | None = None
) -> tuple[int, dict[str, Any]]:
    data = json.dumps(payload).encode("utf-8") if body is None else body
    sent = {"Content-Type": "application/json", TOKEN_HEADER: server.token, **(headers or {})}
    sent = {k: v for k, v in sent.items() if v}
    req = urllib.request.Request(server.base_url + "decision", data, sent, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=10) as resp:
            return resp.status, json.loads(resp.read())
    except urllib.error.HTTPError as err:
        with err:
            return err.code, json.loads(err.read())


def _start(root: Path) -> tuple[ReviewServer, threading.Thread]:
    ds, patterns = load_for_verify(root)
    server = ReviewServer(ds, patterns, verify_dataset(ds, patterns, with_leave_one_out=False))
    thread = threading.Thread(target=serve_review, args=(server,), kwargs={"max_seconds": 60}, daemon=True)
    thread.start()
    return server, thread


def test_server_records_a_rejection_atomically(copy: Path) -> None:
    before = _manifest(copy)
    server, thread = _start(copy)
    try:
        assert server.server_address[0] == HOST
        with urllib.request.urlopen(server.url, timeout=10) as resp:
            page = resp.read().decode("utf-8")
        assert '"serve":true' in page
        pid = before["pairs"][1]["id"]
        code, answer = _post(server, {"pair_id": pid, "decision": "reject", "note": "blurred frame"})
        assert code == 200 and answer["status"] == "rejected"
        assert _post(server, {"pair_id": "nope", "decision": "reject"})[0] == 404
        assert _post(server, {"pair_id": pid, "decision": "maybe"})[0] == 400
    finally:
        server.shutdown()
        thread.join(10)
    after = _manifest(copy)
    entry = after["pairs"][1]
    assert entry["status"] == "rejected"
    assert entry["review"]["decision"] == "reject" and entry["review"]["note"] == "blurred frame"
    # every other key as it was
    changed = {k: v for k, v in entry.items() if k not in ("status", "review")}
    assert changed == before["pairs"][1]
    assert {k: v for k, v in after.items() if k != "pairs"} == {
        k: v for k, v in before.items() if k != "pairs"
    }
    assert after["pairs"][0] == before["pairs"][0]
    assert (copy / MANIFEST).read_text(encoding="utf-8").startswith("# thermomap dataset")
    assert [p.name for p in copy.iterdir() if p.name.startswith(".")] == []  # no temporary file left
    assert read_dataset(copy).pairs[1].entry["status"] == "rejected"
    # accepting again makes it valid
    record_decision(copy, pid, "accept", "")
    assert _manifest(copy)["pairs"][1]["status"] == "valid"


def test_server_refuses_deeply_nested_json_with_400(copy: Path) -> None:
    server, thread = _start(copy)
    try:
        body = b"[" * 8000 + b"]" * 8000  # within the size limit, far beyond the depth limit
        code, answer = _post(server, None, body=body)
        assert code == 400 and "nested too deeply" in answer["error"]
        assert thread.is_alive()
    finally:
        server.shutdown()
        thread.join(10)


def _get(url: str, headers: dict[str, str] | None = None) -> int:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=10) as resp:
            return int(resp.status)
    except urllib.error.HTTPError as err:
        with err:
            return int(err.code)


def test_server_refuses_cross_site_posts_a_wrong_host_and_requests_without_the_token(
    copy: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from thermomap.report import review_server

    before = (copy / MANIFEST).read_bytes()
    server, thread = _start(copy)
    renders: list[int] = []  # the page is built once, when the server starts: no load renders it again
    monkeypatch.setattr(review_server, "render_verify_html", lambda *a, **k: renders.append(1) or "")
    pid = _manifest(copy)["pairs"][0]["id"]
    reject = {"pair_id": pid, "decision": "reject"}
    try:
        # a form or fetch from another site: foreign Origin, text/plain, no token
        cross_site = {"Origin": "http://evil.example", "Content-Type": "text/plain", TOKEN_HEADER: ""}
        assert _post(server, reject, cross_site)[0] == 403
        assert _post(server, reject, {"Origin": "http://evil.example"})[0] == 403  # even with the token
        assert _post(server, reject, {TOKEN_HEADER: ""})[0] == 403
        assert _post(server, reject, {TOKEN_HEADER: "not-the-token"})[0] == 403
        assert (
            _post(server, reject, {"Host": f"evil.example:{server.server_address[1]}"})[0] == 403
        )  # rebinding
        assert _post(server, reject, {"Content-Type": "text/plain"})[0] == 415
        assert _get(server.base_url) == 403  # the page without the token
        assert _get(server.url, {"Host": "rebound.example"}) == 403
        pages = []
        for _ in range(3):
            with urllib.request.urlopen(server.url, timeout=10) as resp:
                pages.append(resp.read())
        assert pages[0] == pages[1] == pages[2] and server.token.encode() in pages[0] and renders == []
        assert _get(server.url.replace("/?", "/status?")) == 200
        assert server.decisions == 0
    finally:
        server.shutdown()
        thread.join(10)
    assert (copy / MANIFEST).read_bytes() == before


def _serve_in_child(ds: Any, patterns: Any, result: Any, queue: Any) -> None:
    """A review server in another process (forked: the dataset is verified already; the page is not the point)."""
    from thermomap.report import review_server

    review_server.render_verify_html = lambda *args, **kwargs: "<html></html>"  # type: ignore[assignment]
    server = ReviewServer(ds, patterns, result)
    queue.put((server.base_url, server.token))
    serve_review(server, max_seconds=60)


def test_two_servers_on_one_dataset_keep_every_decision(copy: Path) -> None:
    """Two processes serving one dataset, decisions sent to both at once: every one lands in dataset.yml."""
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    ds, patterns = load_for_verify(copy)
    verified = (ds, patterns, verify_dataset(ds, patterns, with_leave_one_out=False))
    procs = [ctx.Process(target=_serve_in_child, args=(*verified, queue), daemon=True) for _ in range(2)]
    for proc in procs:
        proc.start()
    try:
        servers = [queue.get(timeout=60) for _ in procs]
        ids = [p["id"] for p in _manifest(copy)["pairs"]]  # one decision a pair, the servers taking turns

        def send(k: int) -> int:
            base, token = servers[k % 2]
            body = json.dumps({"pair_id": ids[k], "decision": "reject", "note": f"n{k}"}).encode()
            headers = {"Content-Type": "application/json", TOKEN_HEADER: token}
            req = urllib.request.Request(base + "decision", body, headers, method="POST")
            with urllib.request.urlopen(req, timeout=30) as resp:
                return int(resp.status)

        with concurrent.futures.ThreadPoolExecutor(8) as pool:
            codes = list(pool.map(send, range(len(ids))))
    finally:
        for proc in procs:
            proc.terminate()
            proc.join(10)
        queue.close()
    assert codes == [200] * len(ids)
    entries = _manifest(copy)["pairs"]
    assert [e["status"] for e in entries] == ["rejected"] * len(ids)
    assert [e["review"]["note"] for e in entries] == [f"n{k}" for k in range(len(ids))]


@pytest.mark.browser
@pytest.mark.skipif(
    not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium (.ci/install-chromium.sh)"
)
def test_headless_chromium_rejects_a_pair(copy: Path) -> None:
    pid = _manifest(copy)["pairs"][2]["id"]
    server, thread = _start(copy)
    try:
        with tempfile.TemporaryDirectory() as profile:
            proc = subprocess.run(
                [
                    str(CHROMIUM),
                    "--headless",
                    "--no-sandbox",
                    "--disable-gpu",
                    "--disable-background-networking",
                    "--disable-component-update",
                    "--disable-sync",
                    "--no-first-run",
                    f"--user-data-dir={profile}",
                    "--virtual-time-budget=10000",
                    "--dump-dom",
                    f"{server.url}#autoreject={pid}",
                ],
                capture_output=True,
                text=True,
                timeout=60,
                check=False,
            )
    finally:
        server.shutdown()
        thread.join(10)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f'data-last="{pid}:recorded: rejected"' in proc.stdout
    entry = _manifest(copy)["pairs"][2]
    assert entry["status"] == "rejected" and entry["review"]["decision"] == "reject"
    assert server.decisions == 1
