"""Ground truth in plain formats (TUM, CSV, the simulator's), rigid fits and transforms."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from aigtool.errors import MetricsError
from aigtool.report.decisions import NO_LEGS, NO_LIFTOFF, no_decisions_reason
from aigtool.report.exports import path_csv
from aigtool.report.metrics.truth import (
    Rigid,
    Trajectory,
    align_first,
    align_fit,
    fit_yaw,
    parse_transform,
    read_build_path,
    read_trajectory,
    umeyama,
)


def _walk(n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Return times (ns) and positions (n, 3) of a curving walk with a little height change."""
    t = 1_000_000_000 + np.arange(n, dtype=np.int64) * 50_000_000
    s = np.linspace(0.0, 1.0, n)
    xyz = np.column_stack([3.0 * s, 0.8 * np.sin(2.0 * s), 0.18 + 0.02 * s])
    return t, xyz


def test_tum_file_is_read_with_its_heading(tmp_path: Path) -> None:
    path = tmp_path / "gt.tum"
    yaw = 0.3
    path.write_text("# timestamp tx ty tz qx qy qz qw\n"
                    f"1.5 1 2 3 0 0 {math.sin(yaw / 2)} {math.cos(yaw / 2)}\n"
                    "1.25 0 0 0 0 0 0 1\n")
    traj = read_trajectory(path)
    assert traj.kind == "tum"
    assert traj.t_ns.tolist() == [1_250_000_000, 1_500_000_000]  # sorted, exact ns
    np.testing.assert_allclose(traj.xyz_m[1], [1.0, 2.0, 3.0])
    assert traj.yaw_rad is not None
    np.testing.assert_allclose(traj.yaw_rad, [0.0, yaw], atol=1e-12)


@pytest.mark.parametrize("header,row,yaw", [
    ("t_ns,x,y,z", "2000000000,1,2,3", None),
    ("t,x,y,z,yaw,extra", "2.0,1,2,3,0.5,whatever", 0.5),
    ("x,y,z,t,qw,qx,qy,qz", f"1,2,3,2.0,{math.cos(0.2)},0,0,{math.sin(0.2)}", 0.4),
])
def test_plain_csv_columns_by_name(tmp_path: Path, header: str, row: str,
                                   yaw: float | None) -> None:
    path = tmp_path / "gt.csv"
    path.write_text(f"{header}\n{row}\n")
    traj = read_trajectory(path)
    assert traj.kind == "csv" and traj.t_ns.tolist() == [2_000_000_000]
    np.testing.assert_allclose(traj.xyz_m, [[1.0, 2.0, 3.0]])
    if yaw is None:
        assert traj.yaw_rad is None
    else:
        assert traj.yaw_rad is not None
        np.testing.assert_allclose(traj.yaw_rad, [yaw], atol=1e-12)


def test_the_simulators_truth_gives_its_body_rows(tmp_path: Path) -> None:
    path = tmp_path / "truth.csv"
    path.write_text("kind,t_ns,leg,x,y,z,roll,pitch,yaw\n"
                    "body,1000,,0.5,0,0.18,0,0,0.1\n"
                    "touchdown,1000,LF,0.8,0.35,0,,,\n"
                    "body,2000,,0.6,0,0.18,0,0,0.2\n")
    traj = read_trajectory(path)
    assert traj.kind == "simulator" and traj.t_ns.tolist() == [1000, 2000]
    assert traj.yaw_rad is not None and traj.yaw_rad.tolist() == [0.1, 0.2]


@pytest.mark.parametrize("text,message", [
    ("t_ns,x,y\n1,2,3\n", r"no column z \(a truth trajectory needs t_ns or t, x, y, z\); "
                          r"found t_ns, x, y"),
    ("x,y,z\n1,2,3\n", r"no column t_ns or t"),
    ("t,x,y,z,qx,qy\n1,1,2,3,0,0\n", r"no column qz, qw"),
    ("t,x,y,z\n1,1,2,3\n2,1,oops,3\n", r"line 3, column y: expected a number, found 'oops'"),
    ("t_ns,x,y,z\n1.5,1,2,3\n", r"line 2, column t_ns: expected an integer"),
    ("1.0 0 0 0 0 0 1\n", r"line 1: expected 8 values \(TUM format"),
    ("# only a comment\n", r"empty truth file"),
    ("kind,t_ns,x,y,z,yaw\ntouchdown,1,0,0,0,0\n", r"no row of kind 'body'"),
])
def test_bad_truth_files_are_one_line_naming_the_place(tmp_path: Path, text: str,
                                                       message: str) -> None:
    path = tmp_path / "gt.csv"
    path.write_text(text)
    with pytest.raises(MetricsError, match=message) as info:
        read_trajectory(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


def test_a_missing_truth_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(MetricsError, match="no such truth file"):
        read_trajectory(tmp_path / "absent.csv")


def test_umeyama_recovers_a_known_rigid_transform_in_3d() -> None:
    rng = np.random.default_rng(3)
    src = rng.normal(size=(50, 3))
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    angle = 0.7
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
    t = np.array([1.0, -2.0, 0.5])
    fit = umeyama(src, src @ rot.T + t)
    np.testing.assert_allclose(fit.rotation, rot, atol=1e-12)
    np.testing.assert_allclose(fit.translation_m, t, atol=1e-12)
    # a reflection is never returned: the fit of mirrored points is a rotation
    assert np.linalg.det(umeyama(src, src * [1.0, 1.0, -1.0]).rotation) == pytest.approx(1.0)


def test_fit_by_the_whole_path_recovers_a_known_offset() -> None:
    t, build = _walk()
    known = Rigid.from_yaw(math.radians(-35.0), (2.0, -1.5, 0.3))
    # the truth lies in another frame: build = known(truth)
    truth_xyz = (build - known.translation_m) @ known.rotation  # the inverse transform
    truth = Trajectory(t, truth_xyz, None, Path("gt.tum"), "tum")
    fit, resid, n = align_fit(truth, t, build)
    assert n == len(t) and resid < 1e-9
    assert math.degrees(fit.yaw_rad) == pytest.approx(-35.0, abs=1e-9)
    np.testing.assert_allclose(fit.translation_m, [2.0, -1.5, 0.3], atol=1e-9)
    # with noise, the fit stays close and reports the residual
    rng = np.random.default_rng(0)
    noisy = Trajectory(t, truth_xyz + rng.normal(scale=0.01, size=truth_xyz.shape), None,
                       Path("gt.tum"), "tum")
    fit, resid, _ = align_fit(noisy, t, build)
    assert math.degrees(fit.yaw_rad) == pytest.approx(-35.0, abs=0.5)
    assert 0.005 < resid < 0.03


def test_fit_takes_the_truth_at_its_own_times_inside_the_build_path() -> None:
    t, build = _walk()
    shifted = t[::3] + 17_000_000  # other times, between the build's samples
    s = (shifted - t[0]) / (t[-1] - t[0])
    inside = shifted <= t[-1]
    truth_xyz = np.column_stack([np.interp(s, np.linspace(0, 1, len(t)), build[:, k])
                                 for k in range(3)]) + [0.5, 0.0, 0.0]
    truth = Trajectory(shifted, truth_xyz, None, Path("gt.csv"), "csv")
    fit, resid, n = align_fit(truth, t, build)
    assert n == int(inside.sum())
    np.testing.assert_allclose(fit.translation_m, [-0.5, 0.0, 0.0], atol=1e-9)
    assert resid < 1e-9


def test_fit_refuses_a_path_that_never_moved_and_times_that_do_not_overlap() -> None:
    t, build = _walk()
    still = np.repeat(build[:1], len(t), axis=0)
    truth = Trajectory(t, build, None, Path("gt.csv"), "csv")
    with pytest.raises(MetricsError, match="heading is undetermined"):
        align_fit(truth, t, still)
    late = Trajectory(t + 10**12, build, None, Path("gt.csv"), "csv")
    with pytest.raises(MetricsError, match="do not overlap the build's path"):
        align_fit(late, t, build)
    with pytest.raises(MetricsError, match="needs the build's path"):
        align_fit(truth, None, None)


def test_first_pose_alignment_puts_the_truth_start_on_the_build_start() -> None:
    t, build = _walk()
    truth_xyz = build + [4.0, 1.0, 0.0]
    yaw = np.full(len(t), 0.25)
    truth = Trajectory(t, truth_xyz, yaw, Path("gt.csv"), "csv")
    rigid = align_first(truth, t, build)
    np.testing.assert_allclose(rigid.apply(truth_xyz[:1])[0], build[0], atol=1e-12)
    assert rigid.yaw_rad == pytest.approx(-0.25)
    # no path: the start goes to the origin
    assert np.allclose(align_first(truth, None, None).apply(truth_xyz[:1]), 0.0)


def test_fit_yaw_leaves_roll_and_pitch_alone_on_a_straight_path() -> None:
    line = np.column_stack([np.linspace(0, 2, 20), np.zeros(20), np.zeros(20)])
    fit = fit_yaw(line, line + [0.0, 0.0, 0.1])
    np.testing.assert_allclose(fit.rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(fit.translation_m, [0.0, 0.0, 0.1], atol=1e-12)


def test_survey_transform_as_offset_and_as_matrix_file(tmp_path: Path) -> None:
    r = parse_transform("1,2,3,90")
    np.testing.assert_allclose(r.apply(np.array([[1.0, 0.0, 0.0]])), [[1.0, 3.0, 3.0]],
                               atol=1e-12)
    m = tmp_path / "T.txt"
    m.write_text("# survey -> map\n0 -1 0 1\n1 0 0 2\n0 0 1 3\n0 0 0 1\n")
    np.testing.assert_allclose(parse_transform(str(m)).apply(np.array([[1.0, 0.0, 0.0]])),
                               [[1.0, 3.0, 3.0]], atol=1e-12)
    m.write_text("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(MetricsError, match="not a rigid transform"):
        parse_transform(str(m))
    m.write_text("1 0 0\n")
    with pytest.raises(MetricsError, match="16 finite numbers, found 3"):
        parse_transform(str(m))
    with pytest.raises(MetricsError, match="neither X,Y,Z,YAW_DEG"):
        parse_transform("1,2,3")


def test_path_csv_reads_back_as_the_builds_path(tmp_path: Path) -> None:
    t, xyz = _walk(5)
    (tmp_path / "path.csv").write_text(path_csv(t, xyz))
    got = read_build_path(tmp_path / "path.csv")
    assert got is not None
    assert got[0].tolist() == t.tolist()
    np.testing.assert_allclose(got[1], xyz, atol=5e-7)
    assert read_build_path(tmp_path / "absent.csv") is None
    assert path_csv(np.zeros(0), np.zeros((0, 3))) == "t_ns,x,y,z\n"


def test_path_csv_is_the_text_of_one_format_per_value() -> None:
    # path_csv formats the whole table at once: the same text as a format() of each value,
    # awkward values included
    t = np.array([0, 1, -5, 2**62, 17], dtype=np.int64)
    xyz = np.array([[-0.0, np.nan, np.inf], [1e300, -1e-9, 5e-7], [-5e-7, 4.9999995e-7, 0.1],
                    [-np.inf, 123456.7890125, -2.5e-6], [1.0, 2.0, 3.0]])
    rows = zip(t.tolist(), xyz.tolist(), strict=True)
    expected = "t_ns,x,y,z\n" + "".join(f"{ti},{x:.6f},{y:.6f},{z:.6f}\n" for ti, (x, y, z) in rows)
    assert path_csv(t, xyz) == expected
    with pytest.raises(ValueError, match="5 times but 4 positions"):
        path_csv(t, xyz[:4])


def test_why_a_build_has_no_decisions() -> None:
    base = {"footholds": {"decisions": 0}, "liftoffs": 0}
    assert no_decisions_reason({**base, "sensors": {"foot": {"readings": 0}}}) == NO_LEGS
    assert no_decisions_reason({**base, "sensors": {}}) == NO_LEGS
    assert no_decisions_reason({**base, "sensors": {"foot": {"readings": 9}}}) == NO_LIFTOFF
    assert no_decisions_reason({"footholds": {"decisions": 3}}) is None
    assert no_decisions_reason(None) is None
