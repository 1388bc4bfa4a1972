"""The walk: speed profile, body trajectory over the terrain, and a hexapod gait with slip.

Everything is a pure function of (terrain, robot model, gait parameters, duration) and is
evaluated for whole arrays of times at once.

* Speed profile: the body stands still for `rest_s`, speeds up along a cosine ramp, walks at the
  set speed, slows down and stands again, all along the terrain's path (true arc length s).
* Body trajectory: position and yaw follow the (smoothed) path; height, roll and pitch follow
  the terrain under the nominal footholds (a plane fitted to their heights, smoothed along the
  path; the body takes `body_tilt_gain` of the inclination). Tables over s hold the values and
  their first and second derivatives, so velocity, acceleration and angular velocity are exact
  for the tables, not finite differences in time.
* Gait: tripod (duty factor 1/2) or wave (5/6, back to front, right side first). The gait phase
  advances with the *commanded* distance s / (1 - e): leg odometry over-estimates travel by the
  odometric error e. A foot touches down half a stance stroke ahead of its nominal position, on
  the terrain surface (z = terrain height), and while in stance slides backwards by
  e / (1 - e) of the body's displacement since touch-down: the encoders show the full stroke,
  the body moves (1 - e) of it. A foot that would slide off an edge or into an obstacle (the
  ground under it leaving its height by more than 1 mm) is caught there and slides no further
  in that stance. A swinging foot rises over the highest terrain between lift-off
  and touch-down plus a clearance, moves across, and comes down nearly vertically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aigtool.config import LEG_NAMES
from aigtool.errors import AigtoolError
from aigtool.robot import RobotModel
from aigtool.robot.transforms import rpy_to_matrix
from aigtool.sim.speed import SpeedProfile
from aigtool.sim.terrain import Terrain

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = ["GAITS", "BodyPath", "BodyState", "GaitParams", "SpeedProfile", "WalkPlan",
           "gaussian_smooth", "plan_walk", "smoothstep5"]

GRAVITY_MPS2 = 9.80665

# Swing order and phase offsets: tripod legs alternate in two groups; the wave gait lifts one
# leg at a time, back to front, the right side first (a metachronal wave).
GAITS: dict[str, tuple[float, dict[str, float]]] = {
    "tripod": (0.5, {"LF": 0.0, "RM": 0.0, "LR": 0.0, "RF": 0.5, "LM": 0.5, "RR": 0.5}),
    "wave": (1.0 / 6.0, {"RR": 0 / 6, "RM": 1 / 6, "RF": 2 / 6, "LR": 3 / 6, "LM": 4 / 6,
                         "LF": 5 / 6}),
}
"""gait name -> (swing share of a cycle, phase offset of each leg's first lift-off)."""

_DS_M = 0.005             # path table spacing
_PATH_SMOOTH_M = 0.10     # Gaussian smoothing of the path (sigma), for a continuous heading
_TERRAIN_SMOOTH_M = 0.15  # Gaussian smoothing of the body height and tilt along the path
_RAMP_S = 2.0             # speed-up / slow-down time
_LOAD_RAMP_S = 0.04       # a foot takes (and gives back) its load within this time
_SWING_SAMPLES = 33       # terrain samples along a swing to find its highest point
_PHASE_TOL = 1e-9         # phases this close to a lift-off or touch-down count as on it
_SLIDE_SAMPLES = 41       # terrain samples along a stance foot's slide
_CATCH_M = 0.001          # a sliding foot is caught where the ground leaves its height by this


def gaussian_smooth(values: F64, sigma_samples: float) -> F64:
    """Return `values` (K,) convolved with a Gaussian of `sigma_samples`, edges held constant.

    Like scipy.ndimage.gaussian_filter1d(mode="nearest"), without its import cost.
    """
    radius = int(4.0 * sigma_samples + 0.5)
    if radius == 0 or values.shape[0] == 0:
        return values.copy()
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    kernel = np.exp(-0.5 * (x / sigma_samples) ** 2)
    kernel /= kernel.sum()
    padded = np.concatenate([np.full(radius, values[0]), values, np.full(radius, values[-1])])
    return np.convolve(padded, kernel, mode="valid")


def smoothstep5(x: F64) -> F64:
    """Return the quintic smooth step 10x^3 - 15x^4 + 6x^5 of x clipped to [0, 1]."""
    u = np.clip(x, 0.0, 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


@dataclass(frozen=True)
class GaitParams:
    """What the gait needs from the simulator settings."""

    gait: str
    speed_mps: float
    stride_m: float
    swing_clearance_m: float
    odometry_error: float  # fraction e in [0, 0.5)
    body_tilt_gain: float
    rest_s: float


@dataclass(frozen=True)
class BodyState:
    """The body's true state at N times (world frame odom, base_link axes)."""

    position_m: F64            # (N, 3)
    rpy_rad: F64               # (N, 3)
    velocity_mps: F64          # (N, 3) world
    acceleration_mps2: F64     # (N, 3) world, of base_link's origin
    angular_velocity_rps: F64  # (N, 3) in base_link
    imu_acceleration_mps2: F64  # (N, 3) world, of the IMU's mount point
    rotation: F64              # (N, 3, 3) base_link -> odom


def _rates_to_body(rpy: F64, rpy_dot: F64) -> F64:
    """Return body angular velocity (N, 3) from Z-Y-X Euler angles and their rates."""
    r, p = rpy[:, 0], rpy[:, 1]
    rd, pd, yd = rpy_dot[:, 0], rpy_dot[:, 1], rpy_dot[:, 2]
    return np.stack([rd - np.sin(p) * yd,
                     np.cos(r) * pd + np.sin(r) * np.cos(p) * yd,
                     -np.sin(r) * pd + np.cos(r) * np.cos(p) * yd], -1)


@dataclass(frozen=True)
class BodyPath:
    """Tables over the arc length s of the body's pose and its derivatives with respect to s."""

    s_m: F64          # (K,)
    position: F64     # (K, 3)
    d_position: F64   # (K, 3)
    dd_position: F64  # (K, 3)
    rpy: F64          # (K, 3)
    d_rpy: F64        # (K, 3)
    imu: F64          # (K, 3) world position of the IMU
    d_imu: F64
    dd_imu: F64

    def _interp(self, table: F64, s: F64) -> F64:
        return np.stack([np.interp(s, self.s_m, table[:, k]) for k in range(table.shape[1])],
                        -1)

    def state(self, s: F64, sd: F64, sdd: F64) -> BodyState:
        """Return the body state at arc lengths `s` with speeds `sd` and accelerations `sdd`."""
        pos = self._interp(self.position, s)
        dp = self._interp(self.d_position, s)
        ddp = self._interp(self.dd_position, s)
        rpy = self._interp(self.rpy, s)
        drpy = self._interp(self.d_rpy, s)
        d_imu = self._interp(self.d_imu, s)
        dd_imu = self._interp(self.dd_imu, s)
        sd2 = (sd * sd)[:, None]
        return BodyState(
            position_m=pos, rpy_rad=rpy, velocity_mps=dp * sd[:, None],
            acceleration_mps2=ddp * sd2 + dp * sdd[:, None],
            angular_velocity_rps=_rates_to_body(rpy, drpy * sd[:, None]),
            imu_acceleration_mps2=dd_imu * sd2 + d_imu * sdd[:, None],
            rotation=rpy_to_matrix(rpy))


def _resample_path(points: F64, length_m: float, pad_m: float) -> tuple[F64, F64]:
    """Return (s, xy) of the polyline every _DS_M over [-pad_m, length_m + pad_m].

    Beyond its ends the path goes straight on along its first and last segments, so that
    smoothing keeps the ends where they are and the speed along them true.
    """
    seg = np.hypot(*np.diff(points, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    n_pad = int(math.ceil(pad_m / _DS_M))
    s = np.arange(-n_pad, int(math.ceil(length_m / _DS_M)) + 1 + n_pad, dtype=np.float64) * _DS_M
    s_c = np.clip(s, 0.0, cum[-1])
    xy = np.stack([np.interp(s_c, cum, points[:, 0]), np.interp(s_c, cum, points[:, 1])], -1)
    first = (points[1] - points[0]) / seg[0]
    last = (points[-1] - points[-2]) / seg[-1]
    before = s < 0.0
    after = s > cum[-1]
    xy[before] = points[0] + s[before, None] * first
    xy[after] = points[-1] + (s[after, None] - cum[-1]) * last
    return s, xy


def build_body_path(terrain: Terrain, model: RobotModel, params: GaitParams,
                    length_m: float) -> BodyPath:
    """Return the body's pose tables along the first `length_m` of the terrain's path."""
    pad = 5.0 * _PATH_SMOOTH_M
    s, xy = _resample_path(terrain.extended_path(length_m + 1.0), length_m + 0.5, pad)
    sig = _PATH_SMOOTH_M / _DS_M
    xy = np.stack([gaussian_smooth(xy[:, k], sig) for k in range(2)], -1)
    keep = (s >= -1e-9) & (s <= length_m + 0.5 + 1e-9)
    s, xy = s[keep], xy[keep]
    dxy = np.gradient(xy, _DS_M, axis=0)
    yaw = np.unwrap(np.arctan2(dxy[:, 1], dxy[:, 0]))
    # Terrain under the nominal footholds, in the yaw-only frame of the body: a least-squares
    # plane z = a + b x + c y; a is the mean height since the nominal stance is symmetric.
    feet = model.nominal_feet_m[:, :2]
    cy, sy = np.cos(yaw), np.sin(yaw)
    wx = xy[:, 0:1] + cy[:, None] * feet[None, :, 0] - sy[:, None] * feet[None, :, 1]
    wy = xy[:, 1:2] + sy[:, None] * feet[None, :, 0] + cy[:, None] * feet[None, :, 1]
    h = terrain.height(wx, wy)
    design = np.column_stack([np.ones(len(feet)), feet])
    fit = np.asarray(np.linalg.lstsq(design, h.T, rcond=None)[0].T, dtype=np.float64)  # a, b, c
    sig_t = _TERRAIN_SMOOTH_M / _DS_M
    coef = np.stack([gaussian_smooth(fit[:, k], sig_t) for k in range(3)], -1)
    z = coef[:, 0] + model.body_height_m
    gain = params.body_tilt_gain
    pitch = -np.arctan(gain * coef[:, 1])
    roll = np.arctan(gain * coef[:, 2])
    position = np.column_stack([xy, z])
    rpy = np.column_stack([roll, pitch, yaw])
    d_pos = np.gradient(position, _DS_M, axis=0)
    dd_pos = np.gradient(d_pos, _DS_M, axis=0)
    d_rpy = np.gradient(rpy, _DS_M, axis=0)
    imu = position + np.einsum("kij,j->ki", rpy_to_matrix(rpy), np.asarray(model.imu_mount_m))
    d_imu = np.gradient(imu, _DS_M, axis=0)
    dd_imu = np.gradient(d_imu, _DS_M, axis=0)
    return BodyPath(s, position, d_pos, dd_pos, rpy, d_rpy, imu, d_imu, dd_imu)


@dataclass(frozen=True)
class WalkPlan:
    """The whole planned walk: speed profile, body path, footholds and swing heights.

    Leg arrays are indexed in LEG_NAMES order. Foothold k of a leg (k = 0 is where it stands at
    the start) is taken at `td_time_s[leg][k]`; swing k (from foothold k to k + 1) starts at
    `lo_time_s[leg][k]`.
    """

    params: GaitParams
    profile: SpeedProfile
    body: BodyPath
    model: RobotModel
    terrain: Terrain
    swing_share: float
    offsets: tuple[float, ...]       # per leg, phase of the first lift-off
    phase_end: float                 # gait phase at the end of the walk
    td_xyz_m: tuple[F64, ...]        # per leg (n_k + 1, 3) footholds in odom
    td_body_xy_m: tuple[F64, ...]    # per leg (n_k + 1, 2) body xy at each touch-down
    td_time_s: tuple[F64, ...]       # per leg (n_k + 1,); -inf for the initial foothold
    lo_time_s: tuple[F64, ...]       # per leg (n_k,)
    lo_xyz_m: tuple[F64, ...]        # per leg (n_k, 3) where each swing starts
    swing_top_m: tuple[F64, ...]     # per leg (n_k,) apex height of each swing
    slide_cap_m: tuple[F64, ...]     # per leg (n_k + 1,) how far each foothold may slide

    @property
    def slip_gain(self) -> float:
        """Return e / (1 - e): foot slide per metre of body travel in stance."""
        e = self.params.odometry_error
        return e / (1.0 - e)

    def body_state(self, tau_s: F64) -> BodyState:
        """Return the true body state at times since the start (s)."""
        s, sd, sdd = self.profile.evaluate(tau_s)
        return self.body.state(s, sd, sdd)

    def phase(self, tau_s: F64) -> F64:
        """Return the gait phase (cycles of commanded travel) at times (s)."""
        s, _, _ = self.profile.evaluate(tau_s)
        phi = s / ((1.0 - self.params.odometry_error) * self.params.stride_m)
        # At rest after the walk the phase is exactly the planned end (all feet down), not a
        # rounding error short of it.
        return np.where(s >= self.profile.distance_m, self.phase_end,
                        np.minimum(phi, self.phase_end))

    def feet(self, tau_s: F64, body: BodyState | None = None) -> tuple[F64, NDArray[np.bool_]]:
        """Return the true sole positions (N, 6, 3) in odom and the stance mask (N, 6)."""
        tau = np.asarray(tau_s, dtype=np.float64)
        if body is None:
            body = self.body_state(tau)
        phi = self.phase(tau)
        n = tau.shape[0]
        out = np.empty((n, len(LEG_NAMES), 3))
        stance = np.empty((n, len(LEG_NAMES)), dtype=bool)
        sigma = self.swing_share
        for i in range(len(LEG_NAMES)):
            rel = phi - self.offsets[i]
            k = np.floor(rel)
            frac = rel - k
            n_swings = self.lo_time_s[i].shape[0]
            swinging = ((rel > 0) & (frac > _PHASE_TOL) & (frac < sigma - _PHASE_TOL)
                        & (k < n_swings))
            # Stance segment j: the number of swings completed.
            j = np.where(rel >= sigma - _PHASE_TOL, np.floor(rel - sigma + _PHASE_TOL) + 1,
                         0).astype(np.int64)
            j = np.minimum(j, n_swings)
            td = self.td_xyz_m[i][j]
            slide = self.slip_gain * (body.position_m[:, :2] - self.td_body_xy_m[i][j])
            # A foot caught at an edge slides no further than its cap.
            length = np.hypot(slide[:, 0], slide[:, 1])
            cap = self.slide_cap_m[i][j]
            slide *= np.where(length > cap, cap / np.maximum(length, 1e-300), 1.0)[:, None]
            foot = td.copy()
            foot[:, :2] -= slide
            # The sliding sole stays on the surface (which the cap keeps within 1 mm of the
            # foothold's height).
            foot[:, 2] = np.where(np.any(slide != 0.0, axis=1),
                                  self.terrain.height(foot[:, 0], foot[:, 1]), foot[:, 2])
            if np.any(swinging):
                ks = k[swinging].astype(np.int64)
                u = frac[swinging] / sigma
                p0 = self.lo_xyz_m[i][ks]
                p1 = self.td_xyz_m[i][ks + 1]
                top = self.swing_top_m[i][ks]
                m = smoothstep5((u - 0.2) / 0.6)[:, None]
                xy = p0[:, :2] + (p1[:, :2] - p0[:, :2]) * m
                rise = p0[:, 2] + (top - p0[:, 2]) * smoothstep5(u / 0.3)
                fall = top + (p1[:, 2] - top) * smoothstep5((u - 0.7) / 0.3)
                zz = np.where(u < 0.3, rise, np.where(u > 0.7, fall, top))
                foot[swinging] = np.column_stack([xy, zz])
            out[:, i] = foot
            stance[:, i] = ~swinging
        return out, stance

    def load_weights(self, tau_s: F64, stance: NDArray[np.bool_]) -> F64:
        """Return each foot's share (N, 6) of the body's weight, ramped at touch-down/lift-off.

        A stance foot carries 1 / (number of stance feet); its share rises from 0 within
        _LOAD_RAMP_S after touch-down and falls to 0 within _LOAD_RAMP_S before lift-off.
        """
        tau = np.asarray(tau_s, dtype=np.float64)
        n_st = np.maximum(stance.sum(axis=1), 1)
        w = np.zeros(stance.shape)
        for i in range(len(LEG_NAMES)):
            td = self.td_time_s[i]
            lo = np.concatenate([self.lo_time_s[i], [math.inf]])
            # Index of the last touch-down at or before each time.
            j = np.searchsorted(td, tau, side="right") - 1
            j = np.clip(j, 0, td.shape[0] - 1)
            since = tau - td[j]
            until = lo[j] - tau
            ramp = np.clip(since / _LOAD_RAMP_S, 0, 1) * np.clip(until / _LOAD_RAMP_S, 0, 1)
            w[:, i] = np.where(stance[:, i], ramp / n_st, 0.0)
        return w


def slide_caps(terrain: Terrain, feet_xyz: F64, slide: F64) -> F64:
    """Return how far (m) each foothold (K, 3) can slide along `slide` (K, 2) on its level.

    The foot slides while the ground under it stays within _CATCH_M of the foothold's height;
    the first sample along the slide where it does not (an edge, a riser, a stump) stops it.
    """
    length = np.hypot(slide[:, 0], slide[:, 1])
    frac = np.linspace(0.0, 1.0, _SLIDE_SAMPLES)
    pts = feet_xyz[:, None, :2] - slide[:, None, :] * frac[None, :, None]
    h = terrain.height(pts[..., 0], pts[..., 1])
    bad = np.abs(h - feet_xyz[:, 2:3]) > _CATCH_M
    first_bad = np.where(bad.any(axis=1), np.argmax(bad, axis=1), _SLIDE_SAMPLES)
    # Stop at the last good sample before the first bad one.
    allowed = np.where(first_bad >= _SLIDE_SAMPLES, 1.0,
                       frac[np.maximum(first_bad - 1, 0)])
    return allowed * length


def _check_gait(params: GaitParams, model: RobotModel) -> None:
    """Raise AigtoolError for a gait the robot cannot walk."""
    if params.gait not in GAITS:
        raise AigtoolError(f"simulate: unknown gait {params.gait!r}; expected one of "
                           f"{', '.join(GAITS)}")
    if not 0.0 < params.speed_mps <= model.max_speed_mps:
        raise AigtoolError(f"simulate: speed {params.speed_mps} m/s is outside (0, "
                           f"{model.max_speed_mps}] (robot.max_speed_mps)")
    e = params.odometry_error
    if not 0.0 <= e < 0.5:
        raise AigtoolError(f"simulate: odometric error {e * 100:g} % is outside [0, 50)")


def _speed_profile(terrain: Terrain, params: GaitParams, sigma: float,
                   duration_s: float) -> tuple[SpeedProfile, float, int]:
    """Return the speed profile, the walked distance and its number of swing quanta."""
    e = params.odometry_error
    v = params.speed_mps
    walk_s = max(duration_s - 2 * params.rest_s, 0.0)
    ramp = min(_RAMP_S, walk_s / 2)
    seg = np.hypot(*np.diff(terrain.path_xy_m, axis=0).T)
    path_len = math.inf if terrain.open_ended else float(seg.sum())
    dist = min(v * (walk_s - ramp), path_len)
    # Whole swings only: the commanded distance is a multiple of the swing share of a stride.
    quantum = sigma * params.stride_m * (1.0 - e)
    n_quanta = math.floor(dist / quantum + 1e-9) if dist > 0 else 0
    dist = n_quanta * quantum
    if dist <= 0.0 or ramp <= 0.0:
        return SpeedProfile(v, params.rest_s, 0.0, 0.0), 0.0, 0
    if dist / v < ramp:
        # Too short to reach full speed: ramp up and down at once with a lower peak.
        return SpeedProfile(dist / ramp, params.rest_s, ramp, 0.0), dist, n_quanta
    return SpeedProfile(v, params.rest_s, ramp, dist / v - ramp), dist, n_quanta


def plan_walk(terrain: Terrain, model: RobotModel, params: GaitParams,
              duration_s: float) -> WalkPlan:
    """Return the planned walk over `terrain` for a log of `duration_s` seconds.

    The walked distance is the smaller of what the speed profile covers in the duration and the
    terrain's path length, rounded down so that the gait ends with every foot on the ground.

    Raises
    ------
    AigtoolError
        Unknown gait, or parameters the robot cannot walk (speed above its maximum).
    """
    _check_gait(params, model)
    e = params.odometry_error
    sigma, offsets_by_leg = GAITS[params.gait]
    offsets = tuple(offsets_by_leg[leg] for leg in LEG_NAMES)
    profile, dist, n_quanta = _speed_profile(terrain, params, sigma, duration_s)
    body = build_body_path(terrain, model, params, dist)
    phase_end = n_quanta * sigma
    stroke = (1.0 - sigma) * params.stride_m  # commanded body travel during one stance
    nominal = model.nominal_feet_m[:, :2]
    slip = e / (1.0 - e)

    td_xyz, td_body, td_time, lo_time, lo_xyz, tops, caps = [], [], [], [], [], [], []
    start = body.state(np.zeros(1), np.zeros(1), np.zeros(1))
    for i in range(len(LEG_NAMES)):
        o = offsets[i]
        n_sw = max(int(math.floor(phase_end - o - sigma + _PHASE_TOL)) + 1, 0)
        phi_lo = o + np.arange(n_sw, dtype=np.float64)
        phi_td = phi_lo + sigma
        to_s = (1.0 - e) * params.stride_m
        t_lo = profile.time_at(phi_lo * to_s)
        t_td = profile.time_at(phi_td * to_s)
        # Initial foothold: where the periodic pattern has this foot at phase 0.
        f0 = (1.0 - sigma - o) / (1.0 - sigma)
        off0 = stroke * (0.5 - f0)
        times = np.concatenate([[0.0], t_td])
        sd = np.zeros_like(times)
        s_all, _, _ = profile.evaluate(times)
        st = body.state(s_all, sd, sd)
        local = np.repeat(nominal[i][None, :], times.shape[0], axis=0)
        local[0, 0] += off0
        local[1:, 0] += stroke / 2
        yaw = st.rpy_rad[:, 2]
        wx = st.position_m[:, 0] + np.cos(yaw) * local[:, 0] - np.sin(yaw) * local[:, 1]
        wy = st.position_m[:, 1] + np.sin(yaw) * local[:, 0] + np.cos(yaw) * local[:, 1]
        feet_xyz = np.column_stack([wx, wy, terrain.height(wx, wy)])
        body_xy = st.position_m[:, :2].copy()
        body_xy[0] = start.position_m[0, :2]
        # Lift-off points: the foothold slid back by the slip since its touch-down (the last
        # foothold slides until the walk ends), unless an edge or an obstacle catches it.
        t_end = np.concatenate([t_lo, [profile.walk_end_s]])
        s_end, _, _ = profile.evaluate(t_end)
        end_body = body.state(s_end, np.zeros_like(s_end),
                              np.zeros_like(s_end)).position_m[:, :2]
        total = slip * (end_body - body_xy)
        cap = slide_caps(terrain, feet_xyz, total)
        length = np.hypot(total[:, 0], total[:, 1])
        total *= np.where(length > cap, cap / np.maximum(length, 1e-300), 1.0)[:, None]
        lo_pts = feet_xyz[:n_sw].copy()
        lo_pts[:, :2] -= total[:n_sw]
        lo_pts[:, 2] = terrain.height(lo_pts[:, 0], lo_pts[:, 1])
        # Apex of each swing: over the highest terrain on the straight line between its ends.
        u = np.linspace(0.0, 1.0, _SWING_SAMPLES)
        line = lo_pts[:, None, :2] + (feet_xyz[1:, None, :2] - lo_pts[:, None, :2]) * u[:, None]
        highest = terrain.height(line[..., 0], line[..., 1]).max(axis=1) if n_sw else \
            np.zeros(0)
        td_xyz.append(feet_xyz)
        td_body.append(body_xy)
        td_time.append(np.concatenate([[-math.inf], t_td]))
        lo_time.append(t_lo)
        lo_xyz.append(lo_pts)
        tops.append(highest + params.swing_clearance_m)
        caps.append(cap)
    return WalkPlan(params=params, profile=profile, body=body, model=model, terrain=terrain,
                    swing_share=sigma, offsets=offsets, phase_end=phase_end,
                    td_xyz_m=tuple(td_xyz), td_body_xy_m=tuple(td_body),
                    td_time_s=tuple(td_time), lo_time_s=tuple(lo_time),
                    lo_xyz_m=tuple(lo_xyz), swing_top_m=tuple(tops),
                    slide_cap_m=tuple(caps))
