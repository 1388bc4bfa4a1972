"""The record-by-record paths of aigtool/fastpath.py equal the vectorised stages, bit for bit."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from aigtool.chunk.columns import FootColumns
from aigtool.fastpath import detect_contacts
from aigtool.robot.contact import ContactDetector


def _columns(rng: np.random.Generator, n: int, start: int) -> FootColumns:
    cols = FootColumns()
    for k in range(n):
        cols.seq.append(start + k)
        cols.leg.append(int(rng.integers(0, 6)))
        # forces around both thresholds, some exactly on them, a few NaN
        f = rng.choice([0.0, 5.0, 12.0, 15.0, 20.0, 25.0, 40.0]) + rng.normal(0, 3, 3) \
            * rng.choice([0.0, 1.0])
        if rng.random() < 0.02:
            f = np.array([np.nan, 0.0, 0.0])
        cols.force.append(np.asarray(f, dtype=np.float64).reshape(3) if np.ndim(f) else
                          np.array([0.0, 0.0, float(f)]))
        cols.t.append(1_000 * (start + k))
    return cols


@pytest.mark.parametrize("debounce,release", [(1, 1), (2, 1), (3, 2), (1, 3)])
def test_detect_contacts_equals_the_vectorised_detector(debounce: int, release: int) -> None:
    rng = np.random.default_rng(debounce * 10 + release)
    for trial in range(40):
        fast = ContactDetector(20.0, 12.0, debounce, 6, release)
        ref = ContactDetector(20.0, 12.0, debounce, 6, release)
        seq = 0
        for _ in range(30):  # segments of a few readings, state carried between them
            cols = _columns(rng, int(rng.integers(0, 9)), seq)
            seq += len(cols.seq)
            a = detect_contacts(cols, fast)
            b = cols.detect(ref)
            for x, y in ((a.seq, b.seq), (a.leg, b.leg), (a.stance, b.stance), (a.t_ns, b.t_ns)):
                assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), trial
            assert np.array_equal(fast.stance, ref.stance)
            assert np.array_equal(fast.run_on, ref.run_on)
            assert np.array_equal(fast.run_off, ref.run_off)


def test_after_last_liftoff_finds_the_last_liftoff_and_leaves_the_detector() -> None:
    from aigtool.config import LEG_NAMES
    from aigtool.fastpath import after_last_liftoff
    from aigtool.ingest.records import FootForce, Imu

    rng = np.random.default_rng(7)
    for trial in range(200):
        det = ContactDetector(20.0, 12.0, 2, 6)
        ref = ContactDetector(20.0, 12.0, 2, 6)
        for _ in range(5):
            recs: list[FootForce | Imu] = []
            for k in range(int(rng.integers(0, 12))):
                if rng.random() < 0.2:
                    recs.append(Imu(k, "imu_link", None, np.zeros(3), np.zeros(3)))
                else:
                    leg = LEG_NAMES[int(rng.integers(0, 6))] if rng.random() < 0.95 else "XX"
                    recs.append(FootForce(k, leg, np.array([0.0, 0.0, rng.choice([5.0, 30.0])])))
            before = (det.stance.copy(), det.run_on.copy(), det.run_off.copy())
            end = after_last_liftoff(recs, det)
            assert all(np.array_equal(a, b) for a, b in
                       zip(before, (det.stance, det.run_on, det.run_off), strict=True))
            # the reference: stance after each reading from the vectorised detector
            cols = FootColumns()
            pos = [i for i, r in enumerate(recs)
                   if isinstance(r, FootForce) and r.leg in LEG_NAMES]
            for i in pos:
                cols.seq.append(i)
                cols.leg.append(LEG_NAMES.index(recs[i].leg))
                cols.force.append(recs[i].force_n)
                cols.t.append(i)
            prev = ref.stance.copy()
            got = cols.detect(ref)
            expected = 0
            for i, leg, st in zip(pos, cols.leg, got.stance.tolist(), strict=True):
                if prev[leg] and not st:
                    expected = i + 1
                prev[leg] = st
            assert end == expected, trial
            detect_contacts(cols, det)  # carry the state on, as the pipeline does


def _arrays_equal(a: object, b: object) -> bool:
    if isinstance(a, tuple):
        return all(_arrays_equal(x, y) for x, y in zip(a, b, strict=True))  # type: ignore[arg-type]
    x, y = np.asarray(a), np.asarray(b)
    return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


def _random_samples(rng: np.random.Generator, kinds: Any, cfg: Any, p_stance: float
                    ) -> tuple[Any, Any, Any, Any]:
    """Return random contacts, joint samples, poses and a pose state for record `kinds`.

    `kinds` gives each record's kind (0 contact, 1 joint sample, 2 pose sample); each foot of
    the state is in stance with probability `p_stance`.
    """
    from aigtool.robot.posestate import ContactSamples, LegSamples, PoseState, SegmentPoses

    seq_c = np.flatnonzero(kinds == 0).astype(np.int64)
    contacts = ContactSamples(seq_c, rng.integers(0, 6, len(seq_c)).astype(np.int64),
                              rng.random(len(seq_c)) < 0.5, seq_c * 10)
    seq_j = np.flatnonzero(kinds == 1).astype(np.int64)
    legs = LegSamples(seq_j, seq_j * 10, rng.normal(0, 1, (len(seq_j), 6, 3)))
    seq_p = np.flatnonzero(kinds == 2).astype(np.int64)
    carried = None if rng.random() < 0.3 else rng.normal(0, 1, (4, 4))
    poses = SegmentPoses(seq_p, seq_p * 10, rng.normal(0, 1, (len(seq_p), 4, 4)),
                         rng.random(len(seq_p)), carried, float(rng.random()))
    state = PoseState("legs", cfg.pose, 0.5)
    state.stance[:] = rng.random(6) < p_stance
    state.feet_b = None if rng.random() < 0.3 else rng.normal(0, 1, (6, 3))
    return contacts, legs, poses, state


def test_pose_state_lookups_of_a_few_samples_equal_the_numpy_ones(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """stance_before, previous_stance, feet_before, latest and carry_legs on their list paths."""
    import copy

    from aigtool.config import Config
    from aigtool.robot import posestate

    rng = np.random.default_rng(3)
    cfg = Config()
    for trial in range(300):
        n_rec = int(rng.integers(0, 14))
        kinds = rng.integers(0, 3, n_rec)  # 0 contact, 1 joint sample, 2 pose sample
        contacts, legs, poses, state = _random_samples(rng, kinds, cfg, 0.5)
        seqs = np.sort(rng.choice(np.arange(n_rec + 1),
                                  int(rng.integers(0, 5)))).astype(np.int64)
        fast = _lookups(copy.deepcopy(state), contacts, legs, poses, seqs)
        with monkeypatch.context() as mp:
            mp.setattr(posestate, "FEW", -1)  # every lookup on its numpy path
            ref = _lookups(copy.deepcopy(state), contacts, legs, poses, seqs)
        for k, (a, b) in enumerate(zip(fast, ref, strict=True)):
            assert _arrays_equal(a, b), (trial, k)


def _lookups(state: Any, contacts: Any, legs: Any, poses: Any, seqs: Any) -> list[Any]:
    out = [state.stance_before(contacts, seqs), state.previous_stance(contacts),
           state.feet_before(legs, seqs), poses.latest(seqs)]
    state.carry_legs(legs, contacts)
    return [*out, state.stance.copy()]


def _serial_walk(duration_s: float, step: int) -> Callable[[], Any]:
    """Return a function that feeds a simulated parcours walk's serial records, `step` at a time,
    to a new legs-pose pipeline and returns it."""
    from aigtool.config import Config
    from aigtool.ingest.serial import decode_bytes
    from aigtool.pipeline import Pipeline
    from aigtool.rules import load_rules
    from aigtool.sim.simulate import settings_from_config, simulate

    cfg = Config()
    rules = load_rules(None)
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=duration_s), cfg)
    records, _ = decode_bytes(sim.serial_bytes)

    def walk() -> Pipeline:
        pipe = Pipeline(cfg, rules, pose_source="legs")
        for start in range(0, len(records), step):
            pipe.feed(records[start:start + step])
        return pipe

    return walk


def test_stance_plane_left_out_once_the_attitude_never_reads_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A walk whose rest calibrated the accelerometer: the same poses and map without it."""
    from aigtool.robot.attitude import ImuAttitude

    walk = _serial_walk(6.0, 5)
    fast = walk()
    assert not fast.pose_state._attitude.plane_needed  # the case this test is about
    with monkeypatch.context() as mp:
        mp.setattr(ImuAttitude, "plane_needed", property(lambda self: True))
        ref = walk()
    for a, b in zip(fast.trajectory, ref.trajectory, strict=True):
        assert a.tobytes() == b.tobytes()
    assert fast.base_map is not None and ref.base_map is not None
    assert fast.base_map.cells.tobytes() == ref.base_map.cells.tobytes()


def test_imu_rows_left_out_once_the_attitude_reads_none_of_them(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Over the rest and the plane: the same poses and map as with every row looked up."""
    from aigtool.robot import posestate

    walk = _serial_walk(6.0, 4)
    looked_up: list[int] = []
    rows = posestate.PoseState._imu_rows

    def counted(self: Any, *args: Any) -> Any:
        looked_up.append(1)
        return rows(self, *args)

    with monkeypatch.context() as mp:
        mp.setattr(posestate.PoseState, "_imu_rows", counted)
        fast = walk()
        n_fast = len(looked_up)
        mp.setattr(posestate, "_no_pair", lambda rp: False)
        ref = walk()
    assert n_fast < len(looked_up) // 2  # the rows were left out in most feeds
    for a, b in zip(fast.trajectory, ref.trajectory, strict=True):
        assert a.tobytes() == b.tobytes()
    assert fast.base_map is not None and ref.base_map is not None
    assert fast.base_map.cells.tobytes() == ref.base_map.cells.tobytes()


def test_motion_status_of_a_few_poses_equals_the_numpy_one(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from aigtool.config import Config
    from aigtool.robot import posestate
    from aigtool.robot.posestate import PoseSamples, PoseState

    rng = np.random.default_rng(11)
    cfg = Config()
    for trial in range(15):
        fast, ref = PoseState("legs", cfg.pose, 0.5), PoseState("legs", cfg.pose, 0.5)
        t = int(rng.integers(0, 10**9))
        for _ in range(120):
            n = int(rng.integers(0, 4))
            steps = rng.choice([0, 1, 20_000_000, 20_000_001, 300_000_000, 1_500_000_000], n)
            if rng.random() < 0.02:
                steps[:1] = -5_000_000  # a time going back
            ts = (t + np.cumsum(steps)).astype(np.int64)
            t = int(ts[-1]) if n else t
            poses = np.tile(np.eye(4), (n, 1, 1))
            poses[:, :2, 3] = rng.normal(0, 1, (n, 2))
            samples = PoseSamples(np.arange(n, dtype=np.int64), ts, poses)
            a = fast.advance(samples)
            with monkeypatch.context() as mp:
                mp.setattr(posestate, "FEW", -1)
                b = ref.advance(samples)
            assert _arrays_equal(a.motion, b.motion), trial
            assert _arrays_equal(fast._hist_t, ref._hist_t), trial
            assert _arrays_equal(fast._hist_xy, ref._hist_xy), trial
        assert _arrays_equal(fast.trajectory, ref.trajectory)


def test_motion_status_of_few_equals_the_clip() -> None:
    from aigtool.robot.observe import motion_status, motion_status_of_few

    rng = np.random.default_rng(5)
    special = [0.0, -0.0, np.nan, np.inf, -np.inf, -1.0, 0.25, 0.5, 0.5000001, 2.0, 1e-300]
    for trial in range(200):
        speed = [float(v) for v in rng.choice(special + list(rng.exponential(0.4, 8)),
                                               int(rng.integers(0, 6)))]
        top = float(rng.choice([0.5, 0.3, 1e-9, 7.0]))
        assert _arrays_equal(motion_status_of_few(speed, top),
                             motion_status(np.array(speed, dtype=np.float64), top)), trial
    with pytest.raises(ValueError):
        motion_status_of_few([0.1], 0.0)


def test_batch_table_equals_the_sorted_table() -> None:
    from aigtool.chunk.batches import Batches
    from aigtool.fastpath import batch_table

    rng = np.random.default_rng(5)
    for trial in range(300):
        b = Batches()
        seq = 0
        for _ in range(int(rng.integers(0, 5))):
            n = int(rng.integers(0, 5))
            seqs = np.sort(rng.integers(seq, seq + 8, n)).astype(np.int64)
            if rng.random() < 0.3:  # a part out of order
                seqs = seqs[::-1].copy()
            seq += 4
            motion = rng.random(n)
            if rng.random() < 0.5:
                b.add_feet(seqs, seqs * 10, rng.normal(0, 1, (n, 3)), np.full(n, 0.02), motion)
            else:
                per = rng.integers(1, 4, n).astype(np.int64)
                k = int(per.sum())
                b.add_rays(seqs, np.full(n, 1), seqs * 10, motion, rng.normal(0, 1, (k, 3)),
                           rng.normal(0, 1, (k, 3)), per)
        got, ref = batch_table(b), b.table()
        assert got.keys() == ref.keys()
        for key in ref:
            assert _arrays_equal(got[key], ref[key]), (trial, key)
            assert got[key].flags.c_contiguous


def test_foot_batches_equal_the_measurements_foot_contacts() -> None:
    import aigtool.fastpath as fastpath
    from aigtool.config import Config
    from aigtool.robot import RobotModel

    rng = np.random.default_rng(13)
    cfg = Config()
    model = RobotModel.from_config(cfg.robot)
    general = fastpath._foot_batches
    taken = []  # the trials that take the general path

    def counted(*args: Any) -> Any:
        taken.append(1)
        return general(*args)

    fastpath._foot_batches = counted  # type: ignore[assignment]
    try:
        _compare_foot_batches(rng, cfg, model)
    finally:
        fastpath._foot_batches = general  # type: ignore[assignment]
    assert 30 < len(taken) < 200  # both paths taken, often


def _compare_foot_batches(rng: np.random.Generator, cfg: Any, model: Any) -> None:
    import copy

    from aigtool.chunk import Measurements, SensorCounts
    from aigtool.chunk.batches import Batches
    from aigtool.fastpath import foot_batches
    from aigtool.robot.tf import TfTree

    for trial in range(300):
        n_rec = int(rng.integers(1, 14))
        kinds = rng.integers(0, 3, n_rec)
        if trial % 2 and n_rec > 3:  # a joint sample and a pose first: the lists' path
            kinds[:2] = (1, 2)
        elif trial % 4 == 2:  # readings only: the carried soles and pose (or none)
            kinds[:] = 0
        contacts, legs, poses, state = _random_samples(rng, kinds, cfg, 0.7)
        out = []
        for fast in (True, False):
            counts = {n: SensorCounts() for n in ("foot", "laser", "ir", "scanner")}
            measure = Measurements(cfg, model, TfTree(), counts, set())
            batches = Batches()
            s = copy.deepcopy(state)
            lifts = (foot_batches(measure, contacts, legs, s, poses, batches) if fast else
                     measure.foot_contacts(contacts, legs, s, poses, batches))
            out.append((lifts, counts["foot"], batches.table()))
        (la, ca, ta), (lb, cb, tb) = out
        assert ca == cb, trial
        assert len(la) == len(lb), trial
        for (sa, a), (sb, b) in zip(la, lb, strict=True):
            assert sa == sb and a.t_ns == b.t_ns and a.leg == b.leg
            assert _arrays_equal(a.foot_world_m, b.foot_world_m)
            assert _arrays_equal(a.body_pose, b.body_pose)
        for key in tb:
            assert _arrays_equal(ta[key], tb[key]), (trial, key)


def test_a_walk_fed_frame_by_frame_gives_the_same_poses_with_and_without_the_list_paths(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Every list path of the pose state (posestate.FEW) against numpy, on a simulated walk."""
    from aigtool.robot import posestate

    walk = _serial_walk(4.0, 3)
    fast = walk()
    with monkeypatch.context() as mp:
        mp.setattr(posestate, "FEW", -1)
        ref = walk()
    for a, b in zip(fast.trajectory, ref.trajectory, strict=True):
        assert a.tobytes() == b.tobytes()
    assert [(x.t_ns, x.leg, x.foot_world_m.tobytes(), x.body_pose.tobytes())
            for x in fast.liftoffs] == [(x.t_ns, x.leg, x.foot_world_m.tobytes(),
                                         x.body_pose.tobytes()) for x in ref.liftoffs]
    assert fast.liftoffs
    assert fast.base_map is not None and ref.base_map is not None
    assert fast.base_map.cells.tobytes() == ref.base_map.cells.tobytes()
