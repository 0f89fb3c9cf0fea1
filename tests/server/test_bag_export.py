"""The ROS 2 bag export (``GET /api/runs/{id}/poses.mcap``, ``groundgazer export --format mcap``),
read back with the libraries ROS tools use: ``rosbags`` (what evo reads bags with) on the
rosbag2 folder, and the ``mcap`` reader with its ROS 2 decoder (Foxglove's MCAP reading:
messages decoded from the schemas in the file) on the served file.  Every pose is checked.
The CLI's CSV and TUM are the HTTP exports byte for byte."""

from __future__ import annotations

import io
import math

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from sqlmodel import Session

from groundgazer.cli import main
from groundgazer.poses import CSV_COLUMNS, Pose, PoseReason, PoseStatus
from groundgazer.rosbag import (
    COVARIANCE_TOPIC,
    FRAME_ID,
    LEVEL_ERROR,
    LEVEL_OK,
    LEVEL_WARN,
    POSE_TOPIC,
    STATUS_TOPIC,
    TYPESTORE,
)
from server import crud
from server.models import RunStatus

T0 = 1765000000.25  # a wall-clock start: seconds since the epoch


def drive() -> list[Pose]:
    """Every kind of row: unanchored, measured with sigmas, tracked with a reason, predicted
    without sigmas, lost and unreadable frames (no pose), headings across +-180."""
    poses = []
    for k in range(90):
        t = T0 + k / 30
        x, y, theta = 1.0 + 0.01 * k, 2.0 - 0.004 * k, 170.0 + 0.5 * k
        theta = theta - 360 if theta > 180 else theta
        if k % 17 == 5:
            poses.append(
                Pose(
                    k,
                    t,
                    None,
                    None,
                    None,
                    PoseStatus.LOST,
                    k > 10,
                    None,
                    reason=PoseReason.NO_LASER,
                )
            )
        elif k == 40:
            poses.append(Pose(k, t, None, None, None, PoseStatus.UNREADABLE, True))
        elif k % 9 == 4:
            poses.append(Pose(k, t, x, y, theta, PoseStatus.PREDICTED, True, (6, 12)))
        elif k % 7 == 3:
            poses.append(
                Pose(
                    k,
                    t,
                    x,
                    y,
                    theta,
                    PoseStatus.TRACKED,
                    True,
                    (6, 12),
                    0.4,
                    0.5,
                    0.06,
                    PoseReason.AMBIGUOUS,
                )
            )
        else:
            poses.append(
                Pose(k, t, x, y, theta, PoseStatus.MEASURED, k > 10, (6, 12), 0.2, 0.25, 0.03)
            )
    return poses  # fmt: skip


@pytest.fixture
def stored(client):
    poses = drive()
    with Session(client.app.state.engine) as session:
        run_id = crud.create_run(session, source="test", status=RunStatus.FINISHED).id
        crud.insert_poses(session, run_id=run_id, poses=poses)
    return run_id, poses


def stamp_ns(t: float) -> int:
    return round(t * 1e9)


def check_pose_message(message, pose: Pose) -> None:
    """``message``: a PoseStamped or PoseWithCovarianceStamped (header + pose)."""
    assert message.header.frame_id == FRAME_ID
    assert message.header.stamp.sec * 10**9 + message.header.stamp.nanosec == stamp_ns(pose.t)
    ros_pose = message.pose.pose if hasattr(message.pose, "covariance") else message.pose
    position = ros_pose.position
    assert (position.x, position.y, position.z) == (pose.x_m, pose.y_m, 0.0)
    orientation = ros_pose.orientation
    assert orientation.x == orientation.y == 0.0
    assert math.isclose(
        math.degrees(2 * math.atan2(orientation.z, orientation.w)), pose.theta_deg, abs_tol=1e-9
    )


def expected_level(pose: Pose) -> int:
    if not pose.has_pose:
        return LEVEL_ERROR
    if pose.status == PoseStatus.MEASURED and pose.anchored and not pose.reason:
        return LEVEL_OK
    return LEVEL_WARN


def check_bag_messages(
    by_topic: dict[str, list[tuple[int, object]]], poses: list[Pose], csv_text: str
):
    """Every pose on the pose topic, the sigmas on the covariance topic, every frame's CSV row
    on the status topic; log time = header stamp = t."""
    with_pose = [p for p in poses if p.has_pose]
    assert len(by_topic[POSE_TOPIC]) == len(with_pose)
    for (log_time, message), pose in zip(by_topic[POSE_TOPIC], with_pose, strict=True):
        assert log_time == stamp_ns(pose.t)
        check_pose_message(message, pose)
    with_sigmas = [p for p in with_pose if p.sigma_x_mm is not None]
    assert len(by_topic[COVARIANCE_TOPIC]) == len(with_sigmas) < len(with_pose)
    for (_, message), pose in zip(by_topic[COVARIANCE_TOPIC], with_sigmas, strict=True):
        check_pose_message(message, pose)
        covariance = list(message.pose.covariance)
        assert math.isclose(covariance[0], (pose.sigma_x_mm / 1000) ** 2)
        assert math.isclose(covariance[7], (pose.sigma_y_mm / 1000) ** 2)
        assert math.isclose(covariance[35], math.radians(pose.sigma_theta_deg) ** 2)
        assert sum(1 for value in covariance if value) == 3
    csv_rows = [line.split(",") for line in csv_text.splitlines()[1:]]
    assert len(by_topic[STATUS_TOPIC]) == len(poses) == len(csv_rows)
    for (log_time, message), pose, row in zip(by_topic[STATUS_TOPIC], poses, csv_rows, strict=True):
        assert log_time == stamp_ns(pose.t)
        (status,) = message.status
        assert status.level == expected_level(pose)
        assert status.message.startswith(str(pose.status))
        assert [(v.key, v.value) for v in status.values] == list(zip(CSV_COLUMNS, row, strict=True))


def test_the_served_mcap_decodes_from_its_own_schemas_with_every_pose(client, stored):
    run_id, poses = stored
    response = client.get(f"/api/runs/{run_id}/poses.mcap")
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "application/x-mcap"
    assert f'filename="run-{run_id}-poses.mcap"' in response.headers["content-disposition"]
    csv_text = client.get(f"/api/runs/{run_id}/poses.csv").text

    reader = make_reader(io.BytesIO(response.content), decoder_factories=[DecoderFactory()])
    summary = reader.get_summary()
    assert summary is not None
    schemas = {
        channel.topic: summary.schemas[channel.schema_id].name
        for channel in summary.channels.values()
    }
    assert schemas == {
        POSE_TOPIC: "geometry_msgs/msg/PoseStamped",
        COVARIANCE_TOPIC: "geometry_msgs/msg/PoseWithCovarianceStamped",
        STATUS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
    }
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    by_topic: dict[str, list] = {POSE_TOPIC: [], COVARIANCE_TOPIC: [], STATUS_TOPIC: []}
    for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
        by_topic[channel.topic].append((message.log_time, decoded))
    check_bag_messages(by_topic, poses, csv_text)
    window = client.get(f"/api/runs/{run_id}/poses.mcap", params={"start": T0 + 1, "end": T0 + 2})
    window_reader = make_reader(io.BytesIO(window.content))
    assert sum(1 for _ in window_reader.iter_messages(topics=[STATUS_TOPIC])) == 31


def test_the_cli_writes_the_rosbag2_that_rosbags_reads(client, stored, tmp_path):
    run_id, poses = stored
    data_dir = client.app.state.settings.data_dir
    bag = tmp_path / "drive"
    assert (
        main(
            ["export", str(run_id), "--format", "mcap", "-o", str(bag), "--data-dir", str(data_dir)]
        )
        == 0
    )
    assert sorted(p.name for p in bag.iterdir()) == ["drive.mcap", "metadata.yaml"]
    by_topic: dict[str, list] = {POSE_TOPIC: [], COVARIANCE_TOPIC: [], STATUS_TOPIC: []}
    with Reader(bag) as reader:
        assert reader.message_count == sum(1 for _ in reader.messages())
        assert {c.topic: c.msgtype for c in reader.connections} == {
            POSE_TOPIC: "geometry_msgs/msg/PoseStamped",
            COVARIANCE_TOPIC: "geometry_msgs/msg/PoseWithCovarianceStamped",
            STATUS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
        }
        for connection, log_time, raw in reader.messages():
            by_topic[connection.topic].append(
                (log_time, TYPESTORE.deserialize_cdr(raw, connection.msgtype))
            )
    check_bag_messages(by_topic, poses, client.get(f"/api/runs/{run_id}/poses.csv").text)
    single = tmp_path / f"run-{run_id}-poses.mcap"  # the name is in the file's rosbag2 metadata
    assert (
        main(
            [
                "export",
                str(run_id),
                "--format",
                "mcap",
                "-o",
                str(single),
                "--data-dir",
                str(data_dir),
            ]
        )
        == 0
    )
    assert single.read_bytes() == client.get(f"/api/runs/{run_id}/poses.mcap").content


@pytest.mark.parametrize("fmt", ["csv", "tum"])
def test_the_cli_text_exports_are_the_http_exports(client, stored, tmp_path, fmt, capsys):
    run_id, _ = stored
    data_dir = str(client.app.state.settings.data_dir)
    served = client.get(f"/api/runs/{run_id}/poses.{fmt}").content
    out = tmp_path / f"poses.{fmt}"
    assert (
        main(["export", str(run_id), "--format", fmt, "-o", str(out), "--data-dir", data_dir]) == 0
    )
    assert out.read_bytes() == served
    assert main(["export", str(run_id), "--format", fmt, "--data-dir", data_dir]) == 0
    assert capsys.readouterr().out.encode() == served


def test_the_cli_refuses_with_one_line_reasons(client, stored, tmp_path, capsys, database):
    run_id, _ = stored
    data_dir = str(client.app.state.settings.data_dir)
    assert main(["export", "999", "--data-dir", data_dir]) == 2
    assert (
        capsys.readouterr().err.strip() == "groundgazer export: error: no run 999 in the database"
    )
    (tmp_path / "taken").mkdir()
    assert (
        main(
            [
                "export",
                str(run_id),
                "--format",
                "mcap",
                "-o",
                str(tmp_path / "taken"),
                "--data-dir",
                data_dir,
            ]
        )
        == 2
    )
    assert "exists already" in capsys.readouterr().err
    if database == "sqlite":
        assert main(["export", "1", "--data-dir", str(tmp_path / "nowhere")]) == 2
        assert "no database at" in capsys.readouterr().err
        assert not (tmp_path / "nowhere").exists()


def test_a_time_before_the_epoch_is_a_400_with_the_reason(client):
    with Session(client.app.state.engine) as session:
        run_id = crud.create_run(session, source="test").id
        crud.insert_poses(
            session, run_id=run_id, poses=[Pose(0, -0.5, 1.0, 2.0, 3.0, PoseStatus.MEASURED)]
        )
    response = client.get(f"/api/runs/{run_id}/poses.mcap")
    assert response.status_code == 400 and "cannot be a ROS time" in response.json()["detail"]
    assert client.get("/api/runs/999/poses.mcap").status_code == 404
