from __future__ import annotations

import numpy as np
import pytest

from groundgazer.cli import main
from groundgazer.metrics import compute_errors, error_table
from groundgazer.poses import Pose, PoseStatus, read_poses_csv, write_poses_csv


def pose(
    frame: int,
    x: float | None,
    y: float | None,
    theta: float | None,
    square=None,
    status=PoseStatus.MEASURED,
) -> Pose:
    return Pose(
        frame, frame * 0.12, x, y, theta, status if x is not None else PoseStatus.LOST, True, square
    )


def test_table_matches_hand_computed_statistics():
    truth = [pose(k, 1.0, 2.0, 179.0, (6, 12)) for k in range(4)]
    # errors x: +1, -1, +3, missing (mm); theta wraps across 180.
    estimate = [
        pose(0, 1.001, 2.0, -179.0, (6, 12)),
        pose(1, 0.999, 2.0, 179.0, (6, 12)),
        pose(2, 1.003, 2.0, 178.0, (6, 12)),
        pose(3, None, None, None),
    ]
    table = error_table(truth, estimate)
    assert table.x_mm.bias == pytest.approx(1.0)
    assert table.x_mm.mae == pytest.approx(5.0 / 3.0)
    assert table.x_mm.max == pytest.approx(3.0)
    assert table.x_mm.p95 == pytest.approx(np.percentile([1, 1, 3], 95))
    assert table.theta_deg.bias == pytest.approx((2.0 + 0.0 - 1.0) / 3.0)  # -179 - 179 wraps to +2
    assert table.coverage == pytest.approx(0.75)
    assert table.wrong_squares == 0
    assert table.n_frames == 4


def test_wrong_square_is_an_identity_error_not_a_border_crossing():
    truth = [pose(0, 1.0001, 0.5, 0.0, (6, 3)), pose(1, 1.0, 0.5, 0.0, (5, 3))]
    estimate = [
        pose(0, 0.9999, 0.5, 0.0, (5, 3)),  # 0.2 mm error just across the border: a position error
        pose(1, 1.0 + 1 / 6, 0.5, 0.0, (6, 3)),  # a whole square off: an identity error
    ]
    errors = compute_errors(truth, estimate)
    assert errors.wrong_square.tolist() == [False, True]


def test_format_shows_paper_table_beside_ours():
    truth = [pose(k, 0.5, 0.5, 10.0) for k in range(10)]
    estimate = [pose(k, 0.5 + 0.0002 * k, 0.5, 10.0 + 0.01 * k) for k in range(10)]
    text = error_table(truth, estimate).format(compare_paper=True)
    assert "0.92" in text and "6.44" in text  # the paper's x MAE and max
    assert "coverage 100.0%" in text


def test_worst_frames_are_sorted_by_position_error():
    truth = [pose(k, 0.0, 0.0, 0.0) for k in range(5)]
    estimate = [pose(k, 0.001 * k, 0.0, 0.0) for k in range(5)]
    worst = compute_errors(truth, estimate).worst(2)
    assert [row["frame"] for row in worst] == [4, 3]


def test_score_command_prints_table_and_writes_plots(tmp_path, capsys):
    truth = [pose(k, 0.1 * k, 0.2, 45.0, (0, 1)) for k in range(20)]
    estimate = [pose(k, 0.1 * k + 0.0003, 0.2 - 0.0001, 45.02, (0, 1)) for k in range(20)]
    write_poses_csv(tmp_path / "truth.csv", truth)
    write_poses_csv(tmp_path / "est.csv", estimate)
    assert read_poses_csv(tmp_path / "est.csv")[3].square == (0, 1)
    code = main(
        [
            "score",
            "--truth",
            str(tmp_path / "truth.csv"),
            "--estimate",
            str(tmp_path / "est.csv"),
            "--plot",
            str(tmp_path / "fig.png"),
        ]
    )
    out = capsys.readouterr().out
    assert code == 0
    assert "0.30" in out  # x MAE 0.3 mm
    assert (tmp_path / "fig.png").stat().st_size > 1000
    assert (tmp_path / "fig-cdf.png").stat().st_size > 1000


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        ("frame,t,x\n0,0,1\n", "missing column"),
        ("frame,t,x_m,y_m,theta_deg,status\nzero,0,1,1,1,measured\n", "frame: not an integer"),
        ("frame,t,x_m,y_m,theta_deg,status\n0,0,abc,1,1,measured\n", "x_m: not a number"),
        ("frame,t,x_m,y_m,theta_deg,status\n0,0,1,1,1,sideways\n", "status: unknown value"),
    ],
)
def test_score_command_rejects_malformed_files_in_one_line(tmp_path, capsys, content, reason):
    (tmp_path / "bad.csv").write_text(content)
    write_poses_csv(tmp_path / "ok.csv", [pose(0, 0.0, 0.0, 0.0)])
    code = main(
        ["score", "--truth", str(tmp_path / "ok.csv"), "--estimate", str(tmp_path / "bad.csv")]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert reason in err and len(err.strip().splitlines()) == 1


def test_score_command_missing_file(tmp_path, capsys):
    code = main(
        ["score", "--truth", str(tmp_path / "nope.csv"), "--estimate", str(tmp_path / "nope.csv")]
    )
    assert code == 2
    assert "file not found" in capsys.readouterr().err


def test_sigma_coverage_counts_errors_within_two_sigma_and_honest_predictions() -> None:
    truth = [Pose(k, 0.1 * k, 1.0, 1.0, 0.0, PoseStatus.MEASURED) for k in range(10)]
    # errors of 0.1 mm with sigma 0.1 mm (1 sigma), except frame 7: 0.5 mm (5 sigma)
    estimate = [
        Pose(k, 0.1 * k, 1.0 + (0.0005 if k == 7 else 0.0001), 1.0, 0.01, PoseStatus.TRACKED,
             True, None, 0.1, 0.1, 0.02)
        for k in range(8)
    ] + [
        # two predictions: one says 2 mm and misses by 1 mm, one says 0.5 mm and misses by 1 mm
        Pose(8, 0.8, 1.001, 1.0, 0.0, PoseStatus.PREDICTED, True, None, 2.0, 2.0, 0.5),
        Pose(9, 0.9, 1.001, 1.0, 0.0, PoseStatus.PREDICTED, True, None, 0.5, 0.5, 0.5),
    ]  # fmt: skip
    table = error_table(truth, estimate)
    sigma = table.sigma
    assert sigma is not None and sigma.poses == 10 and sigma.predicted == 2
    assert sigma.within_2sigma[0] == pytest.approx(0.9)  # frame 7: 5 sigma out
    assert sigma.within_2sigma[1] == 1.0 and sigma.within_2sigma[2] == 1.0
    assert sigma.predicted_covered[0] == pytest.approx(0.5)
    assert "|e| <= 2 sigma for x 90.0%" in table.format()
    assert table.to_json()["sigma"]["predicted"] == 2
    # an estimate without sigmas has no such line
    plain = [Pose(k, 0.1 * k, 1.0, 1.0, 0.0, PoseStatus.TRACKED) for k in range(10)]
    assert error_table(truth, plain).sigma is None
