"""Export (MCAP), trajectories and bag import (issue 20), on one simulated runtime.

The module's runtime teaches a 4 m line by scripted teleop and repeats it once; exports and
trajectories are read back with the real `mcap` reader and checked against the store. Bags
are written with `rosbags` from simulator renders (`tests.server.services.bags`), imported,
and the imported routes repeated on the simulator.
"""

from __future__ import annotations

import io
import json
import math
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import given
from hypothesis import strategies as st

from core.camera import CameraModel
from server.assembly import build_runtime
from server.config import ServerSettings, Settings
from server.eval.scripted import teach_route
from server.formats import read_camera_model
from server.hardware import hardware_from_sim
from server.services.errors import InvalidRequest
from server.services.exchange.mcap_export import export_route, export_run
from server.services.exchange.trajectory import CSV_COLUMNS, run_trajectory
from server.services.metrics import path_errors, route_distances_m, taught_path
from server.services.references import load_route
from server.services.runtime import Runtime
from server.sim.conditions import TEACHING_CONDITION, condition
from server.sim.hardware import SIM_CAMERA_FILE, SimHardware
from tests.conftest import TEST_CLIENT_HOST
from tests.server.services import bags
from tests.server.services.mcap_read import read_mcap

TIME_SCALE = 50.0


@dataclass
class Env:
    runtime: Runtime
    sim: SimHardware
    client: TestClient
    route_id: int
    run_id: int
    db: Path
    tmp: Path
    camera: CameraModel
    raw_drive: bags.Drive
    pano_drive: bags.Drive


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Env]:
    from server.app import create_app

    tmp = tmp_path_factory.mktemp("exchange")
    db = tmp / "routes_db"
    settings = Settings(
        hardware="sim", routes_db=db, server=ServerSettings(allowed_hosts=[TEST_CLIENT_HOST])
    )
    sim = SimHardware(condition=TEACHING_CONDITION, time_scale=TIME_SCALE)
    runtime = build_runtime(settings, hardware=hardware_from_sim(sim))
    runtime.start()
    try:
        runtime.sim_reset(0.0, 0.0, 0.0, TEACHING_CONDITION)
        summary, _ = teach_route(runtime, "line", [[0.0, 0.0], [4.0, 0.0]])
        runtime.select_references(summary.route_id, 0.35, 5.0)
        runtime.sim_to_route_start(summary.route_id)
        run_id = runtime.start_run(summary.route_id, "zk").run_id
        assert runtime.wait_run(run_id, timeout_s=120.0).state == "completed"
        camera = read_camera_model(SIM_CAMERA_FILE)
        cond = condition(TEACHING_CONDITION)
        raw = bags.render_drive(sim.world, camera, cond)
        pano = bags.render_drive(sim.world, camera, cond, panoramas=True)
        app = create_app(settings, runtime=runtime, live_view=False)
        with TestClient(app) as client:
            yield Env(runtime, sim, client, summary.route_id, run_id, db, tmp, camera, raw, pano)
    finally:
        runtime.close()


def _yaw(q: Any) -> float:
    return 2.0 * math.atan2(q.z, q.w)


# ------------------------------------------------------------------------------ export


def test_exported_run_reads_back_with_its_channels_counts_and_values(env: Env) -> None:
    store = env.runtime.store
    buf = io.BytesIO()
    counts = export_run(store, env.run_id, buf)
    summary, messages, meta = read_mcap(buf.getvalue())
    samples = store.run_samples(env.run_id)
    rec = store.run(env.run_id)
    n = len(samples)
    assert n > 20
    schemas = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert schemas == {
        "/retrace/panorama": "foxglove.CompressedImage",
        "/retrace/reference_a": "foxglove.CompressedImage",
        "/retrace/reference_b": "foxglove.CompressedImage",
        "/tf": "foxglove.FrameTransform",
        "/retrace/odometry": "foxglove.PoseInFrame",
        "/retrace/estimate": "foxglove.PoseInFrame",
        "/retrace/taught_path": "foxglove.PosesInFrame",
        "/retrace/trail": "foxglove.PosesInFrame",
        "/retrace/command": "retrace.Command",
        "/retrace/diagnostics": "retrace.Diagnostics",
        "/retrace/icc": "retrace.Icc",
        "/retrace/belief": "retrace.Belief",
        "/retrace/stop": "retrace.Stop",
        "/retrace/log": "foxglove.Log",
        "/sim/truth": "foxglove.PoseInFrame",
    }
    stats = summary.statistics.channel_message_counts
    by_topic = {ch.topic: stats[ch.id] for ch in summary.channels.values()}
    assert by_topic == counts
    for topic in ("/retrace/panorama", "/retrace/odometry", "/retrace/icc", "/sim/truth"):
        assert by_topic[topic] == n
    assert by_topic["/tf"] == n + 1  # odom->base_link per step + world->odom once
    assert by_topic["/retrace/stop"] == 1 and by_topic["/retrace/taught_path"] == 1
    assert meta["replay_identical"] == "true" and meta["frame"] == "world"

    def of(topic: str) -> list[tuple[int, Any]]:
        return [(t, m) for top, t, m in messages if top == topic]

    # timestamps are the run's: its start (Unix) plus runtime-clock time since
    clock0 = float(rec.info["started_clock_s"])
    odo = of("/retrace/odometry")
    for k in (0, n // 2, n - 1):
        s = samples[k]
        t_ns, msg = odo[k]
        assert abs(t_ns - (rec.started_unix_s + (s.t_s - clock0)) * 1e9) < 1e3  # ns
        assert msg.timestamp.ToNanoseconds() == t_ns and msg.frame_id == "odom"
        assert msg.pose.position.x == pytest.approx(s.x_m, abs=1e-12)
        assert msg.pose.position.y == pytest.approx(s.y_m, abs=1e-12)
        assert _yaw(msg.pose.orientation) == pytest.approx(s.theta_rad, abs=1e-9)
        truth = of("/sim/truth")[k][1]
        assert s.truth is not None and truth.pose.position.x == pytest.approx(s.truth.x_m)
        cmd = of("/retrace/command")[k][1]
        assert cmd["sent_v_mps"] == pytest.approx(s.sent_v_mps)
        diag = of("/retrace/diagnostics")[k][1]
        assert diag["distance_m"] == s.distance_m and diag["best_score"] == pytest.approx(
            s.diagnostics["best_score"]
        )
    pano = of("/retrace/panorama")[n // 2][1]
    assert pano.format == "png"
    decoded = np.frombuffer(pano.data, dtype=np.uint8)
    import cv2

    image = cv2.imdecode(decoded, cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(image, samples[n // 2].panorama)  # lossless
    tf = [m for _, m in of("/tf") if m.child_frame_id == "base_link"]
    assert tf[-1].translation.x == pytest.approx(samples[-1].x_m)
    icc = of("/retrace/icc")[n // 2][1]
    assert len(icc["curves"]) == len(icc["ref_indices"]) >= 1
    assert len(icc["curves"][0]["scores"]) == len(icc["lags_deg"])
    # the recomputed curves' peaks are the recorded ones
    assert icc["peak_scores"] == pytest.approx(samples[n // 2].diagnostics["peak_scores"])
    belief = of("/retrace/belief")[n // 2][1]
    assert sum(belief["probability"]) == pytest.approx(1.0, abs=1e-6)
    stop = of("/retrace/stop")[0][1]
    assert stop["state"] == rec.state == "completed"


def test_exported_route_reads_back(env: Env) -> None:
    store = env.runtime.store
    buf = io.BytesIO()
    export_route(store, env.route_id, buf)
    summary, messages, meta = read_mcap(buf.getvalue())
    frames = store.teach_frames(env.route_id)
    ref_set = store.latest_reference_set(env.route_id)
    assert ref_set is not None
    stats = summary.statistics.channel_message_counts
    by_topic = {ch.topic: stats[ch.id] for ch in summary.channels.values()}
    assert by_topic["/retrace/route/panorama"] == len(frames) == by_topic["/tf"]
    assert by_topic["/retrace/route/reference"] == ref_set.count
    assert meta["kind"] == "route" and meta["name"] == "line"
    path = next(m for top, _, m in messages if top == "/retrace/route/path")
    assert len(path.poses) == len(frames)
    assert path.poses[-1].position.x == pytest.approx(frames.poses[-1, 0])
    info = [m for top, _, m in messages if top == "/retrace/route/reference_info"]
    assert [i["frame_seq"] for i in info] == [e.frame_seq for e in ref_set.entries]


# ------------------------------------------------------------------------------ trajectory


def test_trajectory_is_the_store_and_the_one_lateral_computation(env: Env) -> None:
    store = env.runtime.store
    traj = run_trajectory(store, env.run_id)
    samples = store.run_samples(env.run_id, images=False)
    assert len(traj) == len(samples) and traj.frame == "world"
    assert np.array_equal(traj.distance_m, [s.distance_m for s in samples])
    assert traj.odometry[-1, 0] == samples[-1].x_m
    # the per-step lateral error is the metric the run reported
    metrics = store.run(env.run_id).metrics
    assert round(float(np.max(np.abs(traj.lateral_m))) * 100, 2) == pytest.approx(
        metrics["lateral_all_cm"]["max"]
    )
    # on a straight taught line along +x the lateral error is the true y (left positive)
    assert traj.lateral_m[-1] == pytest.approx(traj.truth[-1, 1], abs=0.01)
    # the estimate lies on the taught path at the estimated distance
    assert traj.estimate[-1, 0] == pytest.approx(traj.distance_m[-1], abs=0.1)
    assert traj.stops()[0]["state"] == "completed"
    csv_text = traj.to_csv()
    lines = csv_text.strip().split("\n")
    assert lines[0].split(",") == list(CSV_COLUMNS) and len(lines) == len(samples) + 1


def test_trajectory_and_export_endpoints(env: Env) -> None:
    c = env.client
    body = c.get(f"/api/runs/{env.run_id}/trajectory").json()
    assert body["frame"] == "world" and body["state"] == "completed"
    assert len(body["samples"]) == store_len(env) and body["stops"][0]["code"] == "completed"
    s = body["samples"][3]
    assert {"t_s", "distance_m", "estimate", "odometry", "command", "peak", "truth"} <= set(s)
    assert s["lateral_cm"] is not None and len(body["taught_xy"]) > 10
    csv = c.get(f"/api/runs/{env.run_id}/trajectory.csv")
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    assert csv.text.count("\n") == store_len(env) + 1
    mcap = c.get(f"/api/runs/{env.run_id}/export.mcap")
    assert mcap.status_code == 200 and mcap.headers["content-type"] == "application/x-mcap"
    assert "attachment" in mcap.headers["content-disposition"]
    assert read_mcap(mcap.content)[0].statistics.message_count > 100
    route = c.get(f"/api/routes/{env.route_id}/export.mcap")
    assert route.status_code == 200 and route.content[:5] == b"\x89MCAP"
    for path in (
        "/api/runs/999/trajectory",
        "/api/runs/999/export.mcap",
        "/api/routes/999/export.mcap",
        "/api/runs/999/trajectory.csv",
    ):
        r = c.get(path)
        assert r.status_code == 404 and "999" in r.json()["detail"]


def store_len(env: Env) -> int:
    return len(env.runtime.store.run_samples(env.run_id, images=False))


# ------------------------------------------------------------------------------ import


def repeat_imported(env: Env, route_id: int, drive: bags.Drive) -> dict[str, float]:
    """Select references, repeat the imported route from the drive's start, measure the
    run's true path against the drive's true path (the one lateral-error computation)."""
    rt = env.runtime
    rt.select_references(route_id, 0.35, 5.0)
    rt.sim_reset(0.0, 0.0, 0.0, TEACHING_CONDITION)
    env.sim.clock.sleep(0.3)
    run_id = rt.start_run(route_id, "zk").run_id
    info = rt.wait_run(run_id, timeout_s=120.0)
    assert info.state == "completed", info.stop_reason
    store = rt.store
    frames = store.teach_frames(route_id, images=False)
    d0 = float(load_route(store, store.latest_reference_set(route_id).id).profile_distance_m[0])  # type: ignore[union-attr]
    # imported frames are the drive's images in order: their truth is the rendered poses
    truth = np.array([drive.world_at(float(t - bags.T0_NS * 1e-9)) for t in frames.stamps_s])
    taught = taught_path(truth, route_distances_m(frames.wheels, d0))
    assert taught is not None
    samples = store.run_samples(run_id, images=False)
    run_truth = np.array([(s.truth.x_m, s.truth.y_m) for s in samples if s.truth is not None])
    errors = path_errors(
        taught,
        run_truth,
        [s.distance_m for s in samples],
        completed=True,
        spacing_m=0.5,
        settle_m=0.5,
    )
    lat = np.abs(errors.profile.lateral_m) * 100
    wp = errors.waypoints.lateral_stats_cm()
    return {
        "avg_cm": float(np.mean(lat)),
        "max_cm": float(np.max(lat)),
        "wp_avg_cm": wp.avg,
        "wp_max_cm": wp.max,
        "end_cm": errors.end_error_m * 100,
    }


def test_a_ros2_bag_of_raw_frames_imports_and_repeats(env: Env) -> None:
    bag = bags.write_ros2(env.tmp / "drive_ros2", env.raw_drive, storage="sqlite3")
    result = env.runtime.exchange.import_recording(
        bag, image_topic="/camera/image", odom_topic="/odom", name="ros2 drive"
    )
    assert result.format == "rosbag2" and result.frames == len(env.raw_drive.images)
    frames = env.runtime.store.teach_frames(result.route_id)
    # known answer: the first image (t = 0.05 s) lies 2.5 cm along the line, in odometry
    x, y, th = bags.to_odom(*env.raw_drive.world_at(0.05))
    assert frames.poses[0] == pytest.approx([x, y, th], abs=1e-6)  # stamps: float s
    assert frames.wheels[-1] == pytest.approx([4.0, 4.0], abs=1e-6)  # straight: no turn
    assert frames.panoramas is not None and frames.panoramas.shape[1:] == (70, 360)
    acc = repeat_imported(env, result.route_id, env.raw_drive)
    print(f"ROS 2 (sqlite3, CompressedImage raw) repeat: {acc}")
    assert acc["avg_cm"] <= 3.0 and acc["max_cm"] <= 10.0


def test_a_ros1_bag_of_panoramas_imports_over_http_and_repeats(env: Env) -> None:
    bag = bags.write_ros1(env.tmp / "drive.bag", env.pano_drive, rgb=True)
    r = env.client.post(
        "/api/routes/import",
        params={
            "image_topic": "/camera/image",
            "odom_topic": "/odom",
            "unwarped": "true",
            "name": "ros1 drive",
            "filename": "drive.bag",
        },
        content=bag.read_bytes(),
        headers={"Content-Type": "application/octet-stream"},
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["format"] == "rosbag1" and body["frames"] == len(env.pano_drive.images)
    assert env.client.get(f"/api/routes/{body['route_id']}").json()["complete"] is True
    acc = repeat_imported(env, body["route_id"], env.pano_drive)
    print(f"ROS 1 (Image rgb8 panoramas) repeat: {acc}")
    assert acc["avg_cm"] <= 3.0 and acc["max_cm"] <= 10.0


def test_ros2_mcap_storage_and_a_plain_mcap_file_import_from_the_cli(
    env: Env, capsys: pytest.CaptureFixture[str]
) -> None:
    from server.cli import main

    bag = bags.write_ros2(env.tmp / "drive_mcap", env.pano_drive, storage="mcap", compressed=False)
    plain = env.tmp / "plain.mcap"
    shutil.copy(next(bag.glob("*.mcap")), plain)  # an MCAP file without metadata.yaml
    for source, fmt in ((bag, "rosbag2"), (plain, "mcap")):
        code = main(
            [
                "import",
                str(source),
                "--image-topic",
                "/camera/image",
                "--odom-topic",
                "/odom",
                "--unwarped",
                "--db",
                str(env.db),
                "--json",
            ]
        )
        assert code == 0
        out = json.loads(capsys.readouterr().out)
        assert out["format"] == fmt and out["frames"] == len(env.pano_drive.images)
        assert out["length_m"] == pytest.approx(4.0, abs=1e-6)


def test_bad_recordings_are_refused_with_the_topics_there_and_leave_no_route(
    env: Env, capsys: pytest.CaptureFixture[str]
) -> None:
    from server.cli import main

    store = env.runtime.store
    before = len(store.routes())
    bag = env.tmp / "drive.bag"
    if not bag.exists():
        bags.write_ros1(bag, env.pano_drive)
    code = main(
        [
            "import",
            str(bag),
            "--image-topic",
            "/cam",
            "--odom-topic",
            "/odom",
            "--unwarped",
            "--db",
            str(env.db),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "no image topic '/cam'" in err and "/camera/image" in err
    with pytest.raises(InvalidRequest, match="carries sensor_msgs/msg/Image, not nav_msgs"):
        env.runtime.exchange.import_recording(
            bag, image_topic="/camera/image", odom_topic="/camera/image", name="x"
        )
    weird = bags.Drive(**{**env.pano_drive.__dict__, "images": env.pano_drive.images})
    odd = env.tmp / "bayer.bag"
    odd.unlink(missing_ok=True)
    bags.write_ros1(odd, weird, rgb=False, encoding="bayer_rggb8")
    with pytest.raises(InvalidRequest, match="encoding 'bayer_rggb8' is not supported"):
        env.runtime.exchange.import_recording(
            odd, image_topic="/camera/image", odom_topic="/odom", name="x", unwarped=True
        )
    r = env.client.post(
        "/api/routes/import",
        params={"image_topic": "/a", "odom_topic": "/b"},
        content=b"not a bag at all",
    )
    assert r.status_code == 422 and "not a ROS 1 bag" in r.json()["detail"]
    assert len(store.routes()) == before  # nothing half-imported


def test_import_needs_the_console_origin_and_has_its_own_size_limit(env: Env) -> None:
    from server.api.limits import IMPORT_MAX_BYTES

    params = {"image_topic": "/a", "odom_topic": "/b"}
    foreign = env.client.post(
        "/api/routes/import", params=params, content=b"x", headers={"Origin": "http://evil.example"}
    )
    assert foreign.status_code == 403
    big = env.client.post(
        "/api/routes/import",
        params=params,
        content=b"x",
        headers={"Content-Length": str(IMPORT_MAX_BYTES + 1)},
    )
    assert big.status_code == 413
    # 100 KiB is over the 64 KiB of other bodies but fine for an upload (then refused as
    # not a recording, with a sentence)
    r = env.client.post("/api/routes/import", params=params, content=b"\0" * 100_000)
    assert r.status_code == 422 and "unrecognised file header" in r.json()["detail"]


def test_export_cli_writes_a_file_and_refuses_unknown_ids(
    env: Env, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from server.cli import main

    out = tmp_path / "run.mcap"
    assert main(["export", "run", str(env.run_id), "-o", str(out), "--db", str(env.db)]) == 0
    assert out.read_bytes()[:5] == b"\x89MCAP"
    assert (
        main(["export", "route", "999", "-o", str(tmp_path / "r.mcap"), "--db", str(env.db)]) == 2
    )
    assert "no route 999" in capsys.readouterr().err
    assert not (tmp_path / "r.mcap").exists() and not (tmp_path / "r.mcap.partial").exists()


def test_other_methods_on_the_import_path_are_405_not_a_route_id(env: Env) -> None:
    for method in ("GET", "PATCH", "DELETE"):
        r = env.client.request(method, "/api/routes/import")
        assert r.status_code == 405 and r.headers["allow"] == "POST"


@given(st.integers(min_value=0, max_value=5000), st.integers(min_value=2, max_value=300))
def test_the_trail_is_thinned_evenly_and_keeps_its_newest_pose(n: int, limit: int) -> None:
    from server.services.exchange.mcap_export import _thinned

    poses = list(range(n))
    thinned = _thinned(poses, limit)
    assert len(thinned) == min(n, limit)
    assert thinned == sorted(set(thinned))  # in order, no pose twice
    if n:
        assert thinned[0] == 0 and thinned[-1] == n - 1
