"""Foot contact detection: hysteresis and debouncing against force noise."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from aigtool.config import LEG_NAMES, load_config
from aigtool.robot.contact import ContactDetector, force_norms
from aigtool.sim.simulate import prepare_run, settings_from_config, sim_seconds

CFG = load_config(None)


def detector(cfg=CFG) -> ContactDetector:
    foot = cfg.sensors.foot
    return ContactDetector(foot.contact_force_n, foot.release_force_n, foot.debounce_samples,
                           len(LEG_NAMES))


def test_one_spike_changes_nothing_two_in_a_row_do() -> None:
    det = ContactDetector(20.0, 12.0, 2, 1, release_samples=2)
    f = np.array([0, 25, 0, 25, 25, 30, 10, 30, 17, 12, 12, 30], dtype=float)
    got = det.update(np.zeros(len(f), dtype=np.int64), f)
    #            0  25  0  25 25  30  10  30  17  12  12  30
    want = [0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 0, 0]
    assert got.astype(int).tolist() == want
    # the configured detector: touch-down debounced, lift-off at the first reading <= 12 N
    got = detector().update(np.zeros(len(f), dtype=np.int64), f)
    want = [0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0]
    assert got.astype(int).tolist() == want


def test_plain_threshold_with_one_sample() -> None:
    det = ContactDetector(15.0, 15.0, 1, 1)
    f = np.array([0.0, 16.0, 14.0, 16.0, 15.0])
    assert det.update(np.zeros(5, dtype=np.int64), f).tolist() == [False, True, False, True,
                                                                    False]


def test_pieces_give_the_same_contacts_as_one_piece() -> None:
    rng = np.random.default_rng(3)
    legs = np.tile(np.arange(6), 400)
    f = np.abs(rng.normal(18.0, 8.0, legs.shape[0]))
    whole = detector().update(legs, f)
    det = detector()
    parts = [det.update(legs[a:b], f[a:b]) for a, b in ((0, 7), (7, 8), (8, 1000), (1000, 2400))]
    assert np.array_equal(np.concatenate(parts), whole)


def lift_offs(stance: np.ndarray) -> int:
    """Return the lift-offs (stance, then swing) of a (N, 6) stance series."""
    return int(np.sum(stance[:-1] & ~stance[1:]))


def test_5_n_of_force_noise_makes_no_spurious_lift_offs() -> None:
    cfg = replace(CFG, sim=replace(CFG.sim, force_noise_n=5.0))
    run = prepare_run(settings_from_config(cfg, "stairs", duration_s=40.0), cfg)
    _, stance = run.plan.feet(sim_seconds(run.t_j), run.body_j)
    true = lift_offs(stance)
    assert true > 100
    n = run.t_j.shape[0]
    legs = np.tile(np.arange(6), n)
    norms = force_norms(run.forces.reshape(-1, 3))
    seen = detector(cfg).update(legs, norms).reshape(n, 6)
    assert lift_offs(seen) == true
    # each detected lift-off lies within a few readings of the true one (the load ramps out
    # over the 40 ms before it)
    for leg in range(6):
        t_true = np.flatnonzero(stance[:-1, leg] & ~stance[1:, leg])
        t_seen = np.flatnonzero(seen[:-1, leg] & ~seen[1:, leg])
        assert np.all(np.abs(t_seen - t_true) <= 3)
    # the plain 15 N threshold of before makes hundreds
    plain = ContactDetector(15.0, 15.0, 1, 6).update(legs, norms).reshape(n, 6)
    assert lift_offs(plain) > true + 50
