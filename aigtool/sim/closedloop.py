"""The closed-loop walk: the simulated robot steps where it is told, and the terrain answers.

:class:`ClosedLoopWalk` is the robot side of the closed loop (docs/simulator.md, "Closed
loop"). It walks the planned body path and gait timing of :func:`aigtool.sim.gait.plan_walk`,
but its feet go where the decisions send them. The caller (``aigtool.closedloop``, which owns
the pipeline) drives it event by event:

1. :meth:`ClosedLoopWalk.next_event` returns the records measured up to the next lift-off
   (the sample at which the lifting feet read no load) and the legs lifting there;
2. the caller feeds them to its pipeline, which decides;
3. :meth:`ClosedLoopWalk.scan` (optional) sets the foot down again, stops the walk and sweeps
   the head over the requested squares; the next event is the same legs lifting again after
   the scan;
4. :meth:`ClosedLoopWalk.step` carries a leg's decision out: the swing planned in the robot's
   belief runs through the true terrain (:mod:`aigtool.sim.swing`), the foot stands where it
   met the ground, and the walk goes on from there.

Records are made window by window with the batch simulator's sensor models and seeded streams
and go through the serial codec, exactly as in :func:`aigtool.sim.simulate.simulate`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from aigtool.config import LEG_NAMES, Config
from aigtool.errors import AigtoolError
from aigtool.ingest.records import FootForce, Record
from aigtool.ingest.serial import decode_bytes, encode_records
from aigtool.robot import RobotModel
from aigtool.robot.contact import ContactDetector, force_norms
from aigtool.robot.head import head_aim
from aigtool.sim.gait import GRAVITY_MPS2, BodyState, GaitParams, plan_walk, slide_caps
from aigtool.sim.legstate import Focus, LegState, LiftEvent, ScanSquare, Stance, Swing, swing_true
from aigtool.sim.sensors import (
    calibration_error,
    glare_for,
    joint_angles,
    quantize,
    range_readings,
)
from aigtool.sim.simulate import (
    JOINT_PERIOD_NS,
    RANGE_SENSORS,
    START_NS,
    SimSettings,
    canonical_stream,
    check_settings,
    merge_records,
    static_transforms,
)
from aigtool.sim.swing import Contact, SwingPlan, execute_swing
from aigtool.sim.terrain import make_terrain

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = ["RAMP_NS", "SCAN_DWELL_S", "ClosedLoopWalk", "LiftEvent", "ScanSquare"]

SCAN_DWELL_S = 1.0
"""How long the head sweeps one requested square while the robot waits."""
RAMP_NS = 40_000_000
"""A foot takes its load (and gives it back) within this time."""
FOOT_SCAN_NEAR_M, FOOT_SCAN_FAR_M = 0.45, 0.75
"""The head's sweep in the closed loop: this far ahead of the body origin (base_link x)."""
FOOT_SCAN_HALF_WIDTH_M = 0.55
"""... and this far left and right: the foot maps of both foot tracks (y = +-0.35 +- 0.175)."""
FOOT_SCAN_DEPTH_PERIOD_S = 0.37
_FOCUS_PERIODS_S = (0.37, 0.23)  # Lissajous sweep over a square (as the virtual robot's)
_SEED_STREAMS = ("forces", "imu", "laser", "ir", "survey", "calibration")


class ClosedLoopWalk:
    """One closed-loop walk of `settings` with the robot and sensors of `cfg`.

    Parameters
    ----------
    settings : SimSettings
    cfg : Config
    ranges : bool
        Record the head's laser and IR (False: a robot mapping with its feet only).

    Raises
    ------
    AigtoolError
        Invalid settings.
    """

    def __init__(self, settings: SimSettings, cfg: Config, *, ranges: bool = True) -> None:
        check_settings(settings, cfg)
        self.settings, self.cfg, self.ranges = settings, cfg, ranges
        self.terrain = make_terrain(settings.terrain)
        self.model = RobotModel.from_config(cfg.robot)
        s = cfg.sim
        params = GaitParams(gait=settings.gait, speed_mps=settings.speed_mps,
                            stride_m=s.stride_m, swing_clearance_m=s.swing_clearance_m,
                            odometry_error=settings.odometry_error_pct / 100.0,
                            body_tilt_gain=s.body_tilt_gain, rest_s=s.rest_s)
        self.plan = plan_walk(self.terrain, self.model, params, settings.duration_s)
        seeds = np.random.SeedSequence(settings.seed).spawn(len(_SEED_STREAMS))
        self.rngs = {n: np.random.default_rng(q) for n, q in zip(_SEED_STREAMS, seeds,
                                                                 strict=True)}
        self._gyro_bias = self.rngs["imu"].normal(0.0, s.gyro_bias_rps, 3)
        self._acc_bias = self.rngs["imu"].normal(0.0, s.accel_bias_mps2, 3)
        self.calibration = calibration_error(self.model, s, self.rngs["calibration"])
        self._glare = glare_for(settings.terrain, s)
        self.end_ns = START_NS + int(round(settings.duration_s * 1e9))
        plan = self.plan
        self.legs = [LegState(Stance(plan.td_xyz_m[i][0].copy(), plan.td_body_xy_m[i][0].copy(),
                                       float(plan.slide_cap_m[i][0]), -(2**62)))
                     for i in range(len(LEG_NAMES))]
        for leg in self.legs:
            leg.loads.append((leg.stance.t_down_ns, None))
        # lift-off events of the plan: plan time -> leg indices
        events: dict[float, list[int]] = {}
        for i in range(len(LEG_NAMES)):
            for t in plan.lo_time_s[i].tolist():
                events.setdefault(t, []).append(i)
        self._events = sorted(events.items())
        self._next_event = 0
        self._pauses: list[tuple[int, int, float]] = []  # (start_ns, end_ns, frozen tau)
        self._focus: list[Focus] = []
        self._done_ns = START_NS - 1  # records are made up to and including this time
        self._retry: tuple[int, tuple[int, ...]] | None = None
        self.serial = bytearray()
        self.log_records: list[Record] = []
        self.body_t: list[I64] = []
        self.body_xyz: list[F64] = []
        self.body_rpy: list[F64] = []
        self.touchdowns: list[tuple[int, int, F64]] = [
            (START_NS, i, plan.td_xyz_m[i][0].copy()) for i in range(len(LEG_NAMES))]
        self.scan_time_ns = 0
        self.out_of_workspace = 0  # footholds the caller found out of the leg's reach
        self._first = True
        foot = cfg.sensors.foot
        self._detector = ContactDetector(foot.contact_force_n, foot.release_force_n,
                                         foot.debounce_samples, len(LEG_NAMES))

    # ------------------------------------------------------------ time

    def tau(self, t_ns: I64) -> tuple[F64, NDArray[np.bool_]]:
        """Return the plan time (s) at robot times `t_ns` and whether the robot waits there."""
        t = np.asarray(t_ns, dtype=np.int64)
        shift = np.zeros(t.shape, dtype=np.int64)
        paused = np.zeros(t.shape, dtype=np.bool_)
        frozen = np.zeros(t.shape)
        for start, end, tau0 in self._pauses:
            inside = (t > start) & (t <= end)
            paused |= inside
            frozen = np.where(inside, tau0, frozen)
            shift += np.where(t > end, end - start, 0)
        tau = (t - START_NS - shift).astype(np.float64) * 1e-9
        return np.where(paused, frozen, tau), paused

    def _robot_ns(self, tau_s: float) -> int:
        """Return the robot time of plan time `tau_s` (after every pause so far)."""
        shift = sum(end - start for start, end, _ in self._pauses)
        return START_NS + int(math.ceil(tau_s * 1e9 - 1e-3)) + shift

    def _tick_at_or_after(self, t_ns: int) -> int:
        k = -(-(t_ns - START_NS) // JOINT_PERIOD_NS)
        return START_NS + max(k, 0) * JOINT_PERIOD_NS

    def body(self, t_ns: I64) -> BodyState:
        """Return the true body state at robot times `t_ns` (still while the robot waits)."""
        tau, paused = self.tau(t_ns)
        b = self.plan.body_state(tau)
        if paused.any():
            still = ~paused[:, None]
            b = BodyState(b.position_m, b.rpy_rad, b.velocity_mps * still,
                          b.acceleration_mps2 * still, b.angular_velocity_rps * still,
                          b.imu_acceleration_mps2 * still, b.rotation)
        return b

    # ------------------------------------------------------------ events

    def next_event(self) -> LiftEvent | None:
        """Return the records up to the next lift-off and its legs; None once the walk is over.

        After the last lift-off it makes the records to the end of the run, returned by
        :meth:`finish`.
        """
        if self._retry is not None:
            t_evt, legs_i = self._retry
            self._retry = None
            retry = True
        else:
            if self._next_event >= len(self._events):
                return None
            tau_lo, legs_l = self._events[self._next_event]
            self._next_event += 1
            legs_i = tuple(legs_l)
            t_evt = self._tick_at_or_after(self._robot_ns(tau_lo))
            retry = False
            for i in legs_i:
                self._end_swing(i)
        if t_evt >= self.run_end_ns:
            return None
        # The load is gone at the lift-off sample, where the pipeline's contact detector
        # (aigtool.robot.contact) sees it; force noise above the release threshold delays
        # that, and the legs wait on the ground until the detector, fed the very readings the
        # log holds, has seen every one of them lift.
        t_up = t_evt - (self._detector.release_samples - 1) * JOINT_PERIOD_NS
        for i in legs_i:
            self._unload(i, max(t_up, self._done_ns + 1))
        recs = self._make_until(t_evt)
        while (self._detector.stance[list(legs_i)].any()
               and t_evt + JOINT_PERIOD_NS < self.run_end_ns):
            t_evt += JOINT_PERIOD_NS
            recs += self._make_until(t_evt)
        for i in legs_i:
            self.legs[i].stance.t_up_ns = t_evt
        return LiftEvent(t_evt, tuple(LEG_NAMES[i] for i in legs_i), recs, retry)

    def finish(self) -> list[Record]:
        """Return the records from the last event to the end of the run."""
        for i in range(len(LEG_NAMES)):
            self._end_swing(i)
        return self._make_until(self.end_ns)

    def can_scan(self, square: ScanSquare, pose_bel: np.ndarray) -> bool:
        """Return whether the head can aim at the centre of `square` from pose `pose_bel`."""
        pose = np.asarray(pose_bel, dtype=np.float64)
        c = np.array([square.center_xy_m[0], square.center_xy_m[1], square.ground_z_m])
        target_b = (c - pose[:3, 3]) @ pose[:3, :3]
        return bool(head_aim(target_b[None, :], self.model.head)[2][0])

    def scan(self, t_ns: int, legs: tuple[str, ...], squares: list[ScanSquare],
             pose_bel: np.ndarray) -> int:
        """Set `legs` down again, wait while the head sweeps `squares`; return the wait (ns).

        The next :meth:`next_event` is these legs lifting again at the end of the wait.
        `pose_bel` is the robot's pose estimate (odom <- base_link) it aims the head with.
        """
        n = max(len(squares), 1)
        dwell = int(round(SCAN_DWELL_S * 1e9 / JOINT_PERIOD_NS)) * JOINT_PERIOD_NS
        wait = 2 * RAMP_NS + n * dwell
        tau0 = float(self.tau(np.array([t_ns]))[0][0])
        self._pauses.append((t_ns, t_ns + wait, tau0))
        for k, sq in enumerate(squares):
            start = t_ns + RAMP_NS + k * dwell
            self._focus.append(Focus(start, start + dwell, sq, np.asarray(pose_bel).copy()))
        idx = tuple(LEG_NAMES.index(leg) for leg in legs)
        for i in idx:
            st = self.legs[i].stance
            st.t_up_ns = None
            self.legs[i].loads.append((t_ns + JOINT_PERIOD_NS, None))
        self._retry = (t_ns + wait, idx)
        self.scan_time_ns += wait
        return wait

    # ------------------------------------------------------------ stepping

    def lift_position(self, leg: str, t_ns: int) -> F64:
        """Return the true sole of `leg` at robot time `t_ns` (it stands)."""
        return self._stance_feet(self.legs[LEG_NAMES.index(leg)].stance, np.array([t_ns]))[0]

    def step(self, leg: str, t_ns: int, plan: SwingPlan, believed_lift_m: F64,
             tolerance_m: float) -> tuple[Contact, int]:
        """Carry out `plan` of `leg` lifting at `t_ns`; return the contact and touch-down time.

        The true swing is the planned one shifted by the true minus the believed lift position
        and by the slip that grows while it swings.
        """
        i = LEG_NAMES.index(leg)
        st = self.legs[i]
        k = st.steps
        p = self.plan
        tau_lo = float(self.tau(np.array([t_ns]))[0][0])
        tau_td = float(p.td_time_s[i][k + 1])
        true_lift = self.lift_position(leg, t_ns)
        offset = true_lift - np.asarray(believed_lift_m, dtype=np.float64)
        u = np.linspace(0.0, 1.0, 33)
        bxy = p.body_state(tau_lo + u * max(tau_td - tau_lo, 0.0)).position_m[:, :2]
        drift = -p.slip_gain * (bxy - bxy[0])
        contact = execute_swing(self.terrain, plan, offset, drift, tolerance_m=tolerance_m)
        td_ns = max(self._robot_ns(tau_td), t_ns + JOINT_PERIOD_NS)
        body_td = bxy[-1]
        next_lo = (float(p.lo_time_s[i][k + 1]) if k + 1 < p.lo_time_s[i].shape[0]
                   else p.profile.walk_end_s)
        body_next = p.body_state(np.array([next_lo])).position_m[0, :2]
        cap = float(slide_caps(self.terrain, contact.foot_m[None, :],
                                (p.slip_gain * (body_next - body_td))[None, :])[0])
        after = Stance(contact.foot_m.copy(), body_td.copy(), cap, td_ns)
        st.swing = Swing(plan, offset, u, drift, tau_lo, tau_td, contact, after)
        st.loads.append((td_ns, None))
        st.steps += 1
        self.touchdowns.append((td_ns, i, contact.foot_m.copy()))
        return contact, td_ns

    def reachable(self, leg: str, foot_m: F64, margin_m: float = 0.02) -> bool:
        """Return whether `leg` can stand on `foot_m` (true world) from touch-down to lift-off.

        The leg's inverse kinematics at the planned touch-down and next lift-off body poses,
        for the point and for it `margin_m` lower and higher (a foot may meet the ground off
        its plan), and slid back by the slip of the stance.
        """
        i = LEG_NAMES.index(leg)
        k = self.legs[i].steps
        p = self.plan
        tau_td = float(p.td_time_s[i][k + 1])
        tau_lo = (float(p.lo_time_s[i][k + 1]) if k + 1 < p.lo_time_s[i].shape[0]
                  else p.profile.walk_end_s)
        body = p.body_state(np.array([tau_td, tau_lo]))
        slide = p.slip_gain * (body.position_m[1, :2] - body.position_m[0, :2])
        pts = np.repeat(np.asarray(foot_m, dtype=np.float64)[None, :], 6, axis=0)
        pts[:, 2] += np.array([0.0, -margin_m, margin_m] * 2)
        pts[3:, :2] -= slide
        feet = np.zeros((6, len(LEG_NAMES), 3))
        for j in range(6):
            b = j // 3
            rel = pts[j] - body.position_m[b]
            feet[j] = (body.rotation[b].T @ rel)[None, :]
        _, ok = self.model.feet_ik(feet)
        return bool(ok[:, i].all())

    def _end_swing(self, i: int) -> None:
        st = self.legs[i]
        if st.swing is not None:
            st.stance = st.swing.after
            st.swing = None

    def _unload(self, i: int, t_ns: int) -> None:
        loads = self.legs[i].loads
        start, _ = loads[-1]
        loads[-1] = (start, t_ns)
        self.legs[i].stance.t_up_ns = t_ns

    # ------------------------------------------------------------ records

    @property
    def run_end_ns(self) -> int:
        """Return the end of the log: the planned duration plus every wait for a scan."""
        return self.end_ns + sum(end - start for start, end, _ in self._pauses)

    def _stream_ticks(self, lo_ns: int, hi_ns: int, period_ns: int, offset_ns: int) -> I64:
        """Return a sensor's sample times in (lo_ns, hi_ns], before the end of the run."""
        base = START_NS + offset_ns
        k0 = max((lo_ns - base) // period_ns + 1, 0)
        k1 = (min(hi_ns, self.run_end_ns - 1) - base) // period_ns
        return base + np.arange(k0, k1 + 1, dtype=np.int64) * period_ns

    def _stance_feet(self, st: Stance, t_ns: I64, body_xy: F64 | None = None) -> F64:
        if body_xy is None:
            body_xy = self.body(t_ns).position_m[:, :2]
        slide = self.plan.slip_gain * (body_xy - st.body_xy_m[None, :])
        length = np.hypot(slide[:, 0], slide[:, 1])
        slide *= np.where(length > st.cap_m, st.cap_m / np.maximum(length, 1e-300), 1.0)[:, None]
        foot = np.repeat(st.foot_m[None, :], t_ns.shape[0], axis=0)
        foot[:, :2] -= slide
        moved = np.any(slide != 0.0, axis=1)
        if moved.any():
            foot[moved, 2] = self.terrain.height(foot[moved, 0], foot[moved, 1])
        return foot

    def _feet(self, t_ns: I64, tau: F64, body: BodyState) -> F64:
        """Return the true soles (N, 6, 3) at robot times `t_ns`."""
        out = np.empty((t_ns.shape[0], len(LEG_NAMES), 3))
        bxy = body.position_m[:, :2]
        for i, st in enumerate(self.legs):
            out[:, i] = self._stance_feet(st.stance, t_ns, bxy)
            sw = st.swing
            if sw is None:
                continue
            after = t_ns >= sw.after.t_down_ns
            if after.any():
                out[after, i] = self._stance_feet(sw.after, t_ns[after], bxy[after])
            during = ~after & (tau > sw.tau_lo)
            if during.any():
                u = np.clip((tau[during] - sw.tau_lo) / max(sw.tau_td - sw.tau_lo, 1e-9),
                            0.0, 1.0)
                pts = swing_true(sw, u)
                pts[u >= sw.contact.u] = sw.contact.foot_m
                out[during, i] = pts
        return out

    def _weights(self, t_ns: I64) -> F64:
        """Return each foot's share (N, 6) of the body's load, ramped at touch-down/lift-off."""
        n = t_ns.shape[0]
        ramp = np.zeros((n, len(LEG_NAMES)))
        stance = np.zeros((n, len(LEG_NAMES)), dtype=np.bool_)
        t = t_ns.astype(np.float64)
        for i, st in enumerate(self.legs):
            for down, up in st.loads:
                upf = math.inf if up is None else float(up)
                inside = (t >= down) & (t < upf)
                if not inside.any():
                    continue
                r = np.clip((t - down) / RAMP_NS, 0.0, 1.0) * np.clip((upf - t) / RAMP_NS, 0, 1)
                ramp[:, i] = np.where(inside, np.maximum(ramp[:, i], r), ramp[:, i])
                stance[:, i] |= inside
        return ramp / np.maximum(stance.sum(axis=1), 1)[:, None]

    def _head(self, t_ns: I64) -> tuple[F64, F64]:
        """Return the head's pan and tilt at robot times: its scan line, or a requested square."""
        pan, tilt = self._foot_scan(t_ns)
        for f in self._focus:
            sel = (t_ns >= f.start_ns) & (t_ns < f.end_ns)
            if not sel.any():
                continue
            tt = (t_ns[sel] - f.start_ns).astype(np.float64) * 1e-9
            half = 0.5 * f.square.size_m
            target = np.empty((tt.shape[0], 3))
            target[:, 0] = f.square.center_xy_m[0] + half * np.sin(2 * math.pi * tt
                                                                    / _FOCUS_PERIODS_S[0])
            target[:, 1] = f.square.center_xy_m[1] + half * np.sin(2 * math.pi * tt
                                                                    / _FOCUS_PERIODS_S[1])
            target[:, 2] = f.square.ground_z_m
            rot, pos = f.pose_bel[:3, :3], f.pose_bel[:3, 3]
            target_b = (target - pos[None, :]) @ rot
            p, q, ok = head_aim(target_b, self.model.head)
            idx = np.flatnonzero(sel)[ok]
            pan[idx], tilt[idx] = p[ok], q[ok]
        return pan, tilt

    def _foot_scan(self, t_ns: I64) -> tuple[F64, F64]:
        """Return the head's pan and tilt sweeping the ground where the feet will step.

        The laser spot sweeps across both foot tracks and their foot maps (y within
        +-``FOOT_SCAN_HALF_WIDTH_M``) with the period of ``sim.scan_period_s``, and runs back
        and forth between ``FOOT_SCAN_NEAR_M`` and ``FOOT_SCAN_FAR_M`` ahead of the body
        with a period incommensurate with it: the ground the front feet will step on next
        is covered cell by cell before they lift (the middle and rear feet step on ground
        the front of the robot has passed), aimed at the nominal ground.
        """
        tau = (t_ns - START_NS).astype(np.float64) * 1e-9
        target = np.empty((t_ns.shape[0], 3))
        mid, half = 0.5 * (FOOT_SCAN_NEAR_M + FOOT_SCAN_FAR_M), 0.5 * (FOOT_SCAN_FAR_M
                                                                       - FOOT_SCAN_NEAR_M)
        target[:, 0] = mid + half * np.sin(2 * math.pi * tau / FOOT_SCAN_DEPTH_PERIOD_S)
        target[:, 1] = FOOT_SCAN_HALF_WIDTH_M * np.sin(2 * math.pi * tau
                                                       / self.cfg.sim.scan_period_s)
        target[:, 2] = -self.model.body_height_m
        pan, tilt, ok = head_aim(target, self.model.head)
        if not np.all(ok):
            raise AigtoolError("simulate: the closed loop's foot scan is outside the head's "
                               "reach (robot.head limits)")
        return pan, tilt

    def _make_until(self, t_end_ns: int) -> list[Record]:
        """Return the records of (the last window's end, `t_end_ns`], as the log holds them."""
        lo = self._done_ns
        if t_end_ns <= lo:
            return []
        self._done_ns = t_end_ns
        cfg, sim, res = self.cfg, self.cfg.sim, self.cfg.sim.encoder_resolution_rad
        t_j = self._stream_ticks(lo, t_end_ns, JOINT_PERIOD_NS, 0)
        tau_j, _ = self.tau(t_j)
        body = self.body(t_j)
        feet = self._feet(t_j, tau_j, body)
        legs_q = joint_angles(self.plan, tau_j, body, feet, self.calibration)
        pan, tilt = self._head(t_j)
        q20 = quantize(np.concatenate([legs_q.reshape(-1, 18), pan[:, None], tilt[:, None]],
                                      axis=1), res)
        total_world = self.model.mass_kg * (body.acceleration_mps2
                                            + np.array([0.0, 0.0, GRAVITY_MPS2]))
        total_body = np.einsum("nji,nj->ni", body.rotation, total_world)
        forces = self._weights(t_j)[:, :, None] * total_body[:, None, :]
        forces = forces + self.rngs["forces"].normal(0.0, sim.force_noise_n, forces.shape)
        n = t_j.shape[0]
        # the IMU's readings are stamped sim.imu_latency_s after they were measured
        lat_imu = int(round(sim.imu_latency_s * 1e9))
        body_imu = self.body(t_j - lat_imu) if lat_imu else body
        specific = body_imu.imu_acceleration_mps2 + np.array([0.0, 0.0, GRAVITY_MPS2])
        acc = np.einsum("nji,nj->ni", body_imu.rotation, specific)
        gyro = (body_imu.angular_velocity_rps + self._gyro_bias
                + self.rngs["imu"].normal(0.0, sim.gyro_noise_rps, (n, 3)))
        acc = acc + self._acc_bias + self.rngs["imu"].normal(0.0, sim.accel_noise_mps2, (n, 3))
        ranges: list[tuple[I64, str, F64, F64, F64, float]] = []
        if self.ranges:
            for name, period, offset, sensor, fov in RANGE_SENSORS:
                t_r = self._stream_ticks(lo, t_end_ns, period, offset)
                # measured sim.range_latency_s before the stamp, the head where it was then;
                # the reading carries the head angles of its stamp
                t_m = t_r - int(round(sim.range_latency_s * 1e9))
                pan_m, tilt_m = self._head(t_m)
                readings = range_readings(self.plan, self.body(t_m), pan_m, tilt_m, name,
                                          getattr(cfg.sensors, sensor),
                                          self.settings.outlier_fraction, self.rngs[name],
                                          self._glare)
                pan_r, tilt_r = self._head(t_r)
                ranges.append((t_r, name, quantize(pan_r, res), quantize(tilt_r, res),
                               readings.range_m, fov))
        canonical = canonical_stream(t_j, q20, forces, gyro, acc, ranges, cfg)
        data = encode_records(canonical)
        decoded, dstats = decode_bytes(data, f"simulated {self.settings.terrain}")
        if (dstats.bytes_skipped or dstats.crc_failures or dstats.length_errors
                or len(decoded) != len(canonical)):
            raise AigtoolError(f"simulate: the serial round trip lost data ({dstats})")
        recs = list(decoded)
        feet = [r for r in recs if type(r) is FootForce]
        if feet:
            self._detector.update(np.array([LEG_NAMES.index(r.leg) for r in feet]),
                                  force_norms(np.array([r.force_n for r in feet])))
        if self._first:
            recs = merge_records(static_transforms(self.model, cfg), recs)
            self._first = False
        self.serial += data
        self.log_records.extend(recs)
        self.body_t.append(t_j)
        self.body_xyz.append(body.position_m)
        self.body_rpy.append(body.rpy_rad)
        return recs
