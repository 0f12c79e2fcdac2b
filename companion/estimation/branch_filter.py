"""One Kalman branch of the fault-tolerant perception (SPEC §7: KF1 of B1, KF2 of B2).

This module owns :class:`BranchFilter`: an error-state (multiplicative) extended Kalman filter
built on ``filterpy.kalman.ExtendedKalmanFilter``, fed by one sensor set — an IMU for the
prediction (SB1/SB3) and a GNSS receiver, a compass and a downward lidar for the corrections
(SB2/SB4). Each sensor is used at its own rate: :meth:`BranchFilter.predict_imu` integrates
every IMU sample over its own dt (from the timestamps), the ``update_*`` methods correct the
state when a sample arrives.

State (12, SI): ``x = [p(3), v(3), δθ(3), b_g(3)]`` — position NED about the given origin (m),
velocity NED (m/s), the attitude error δθ (rad, a small rotation in NED axes:
``R_true = (I + [δθ]×)·R̂``) and the gyro bias (rad/s, body FRD). The attitude itself is the
nominal unit quaternion ``q`` (w, x, y, z; body FRD → NED) kept beside the filter: after every
correction δθ is folded into ``q`` and reset to 0, so between corrections δθ's mean is 0 and
``P[6:9, 6:9]`` is the attitude uncertainty.

One filter rather than the suggested split (position KF + attitude EKF): the velocity is
driven by the accelerometer rotated by the estimated attitude, so a tilt error is a horizontal
acceleration error; one filter keeps that correlation (F_vθ) and lets GNSS velocity correct
tilt as well, and it halves the per-sample filterpy overhead of two filters.

Models:

* prediction (each IMU sample, dt from timestamps): ``ω = gyro − b_g``, ``q ← q ⊗ exp(ω·dt)``;
  ``a = R̂·f + g·e_z`` (specific force to NED plus gravity), ``p ← p + v·dt + ½a·dt²``,
  ``v ← v + a·dt``; ``F_pv = I·dt``, ``F_vθ = −[a_f]×·dt`` with ``a_f = R̂·f``,
  ``F_θb = −R̂·dt``; Q from the densities of ``configs/perception/filters.toml``;
* accelerometer tilt (the mean specific force of every ``accel_tilt_every`` IMU samples, when
  its norm is within ``accel_tilt_gate_m_s2`` of g): ``f ≈ R̂ᵀ·(0, 0, −g) + R̂ᵀ[(0, 0, −g)]×·δθ``;
* compass heading: the body field rotated to NED by R̂ must point at the declination;
  the yaw error is δθ_z (a rotation about NED z changes only the yaw);
* GNSS: NED position (``pymap3d.geodetic2ned`` about the origin) and the horizontal NED
  velocity when finite (the down component of a GPS_RAW_INT's velocity is the link's 0.0, not
  a measurement: fused, it held the vertical velocity toward 0 in every climb), both taken at the fix's measurement time ``t_m = stamp − gps_receiver_lag_s`` and
  moved forward to the filter's time by the IMU-propagated motion since ``t_m``
  (:meth:`BranchFilter.motion_since`: the sums of the prediction's position and velocity
  increments, not of the corrections in between). A fix's velocity fused as the velocity of
  now lags the filter by the fix's age (on ArduPilot SITL at ``--speedup 2``: 0.17 s of
  GPS_RAW_INT delivery plus the 0.1 s receiver lag), and the weakly weighted GNSS position
  lets that velocity lag stay a position lag: a real-ArduPilot U-path log replayed through
  this filter trailed SIMSTATE's truth by 0.18 s (0.19 m at 1 m/s) so, 0.08 s with the
  velocity moved forward, ≈ 0 with the receiver lag as well (README "Recovery through
  ArduPilot");
* lidar: ``−z = range·cos(tilt)``, ``cos(tilt) = R̂[2][2]``, only for a reading inside the
  sensor's valid range with the beam within ``lidar_max_tilt_deg`` of vertical.

A sample with a non-finite value (or an IMU dt ≤ 0 or above ``max_dt_s``, or a GNSS fix older
than ``gps_max_age_s``) is rejected and counted (:meth:`BranchFilter.rejected_counts`); an update
whose innovation covariance is singular, or whose result is not finite, is undone and counted.

Software-fault hook (SPEC §7, thesis §6.7.4–5): :meth:`BranchFilter.force_covariance` forces a
term of the position covariance block (names of :mod:`companion.faults.vocabulary`: ``xx``,
``yy``, ``zz``, ``xy``, ``xz``, ``yz``) after every predict and update, as the thesis did. The
forced terms are a defect of this instance, as a bug in its code would be: a snapshot
(:meth:`BranchFilter.copy_state`) does not carry them, :meth:`BranchFilter.reset_from` does not
remove them, and a new instance has none.

Independence: a filter holds only its own arrays; the config and origin it is given are
frozen. Nothing mutable is shared between two instances.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from filterpy.kalman import ExtendedKalmanFilter

from companion.estimation.filter_config import FilterConfig
from companion.model.frames import (
    dcm_from_quat,
    dcm_rows_from_quat,
    euler_from_quat,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
    wrap_pi,
)
from companion.model.geodesy import GeodeticOrigin
from companion.model.params import GRAVITY_M_S2
from companion.samples import GpsSample, ImuSample, MagSample, RangeSample

STATE_SIZE = 12
#: Slices of the state vector.
POSITION, VELOCITY, ATTITUDE_ERROR, GYRO_BIAS = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
#: Position covariance terms that :meth:`BranchFilter.force_covariance` accepts.
COVARIANCE_TERMS = {"xx": (0, 0), "yy": (1, 1), "zz": (2, 2), "xy": (0, 1), "xz": (0, 2),
                    "yz": (1, 2)}
#: Keys of :meth:`BranchFilter.rejected_counts`.
REJECTION_KINDS = ("imu", "imu_dt", "gps", "gps_age", "mag", "lidar", "lidar_tilt", "update")

_GRAVITY_NED = np.array([0.0, 0.0, -GRAVITY_M_S2])   # specific force of a body at rest, NED
_GRAVITY_NED.flags.writeable = False


def _skew(v: Sequence[float]) -> np.ndarray:
    """[v]×: the matrix of the cross product v × ·."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


_SKEW_GRAVITY = _skew(_GRAVITY_NED)
_SKEW_GRAVITY.flags.writeable = False

#: Flat indices into the row-major 12×12 F of the terms :meth:`BranchFilter.predict_imu` sets:
#: F_pv's diagonal, F_vθ's off-diagonal terms (row by row), F_θb's nine (row by row).
_F_TERMS = np.ravel_multi_index(
    ([0, 1, 2] + [3, 3, 4, 4, 5, 5] + [6] * 3 + [7] * 3 + [8] * 3,
     [3, 4, 5] + [7, 8, 6, 8, 6, 7] + [9, 10, 11] * 3), (STATE_SIZE, STATE_SIZE))


def _rotation_quat(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    """exp of the rotation vector (rx, ry, rz) (rad) as a unit quaternion."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return quat_normalize((1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz))
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), rx * s, ry * s, rz * s)


def _angle_residual(z: np.ndarray, hx: np.ndarray) -> np.ndarray:
    return np.array([wrap_pi(float(z[0] - hx[0]))])


def _inverse(s: np.ndarray) -> np.ndarray:
    """``scipy.linalg.inv(s)``, with a 1×1 ``s`` (a scalar measurement's innovation covariance)
    inverted as 1/s: the quotient LAPACK's getri returns for it, bit for bit, without scipy's
    per-call cost. The same errors: LinAlgError when singular, ValueError when not finite."""
    if s.shape != (1, 1):
        return scipy.linalg.inv(s)
    value = float(s[0, 0])
    if not math.isfinite(value):
        raise ValueError("array must not contain infs or NaNs")
    if value == 0.0:
        raise np.linalg.LinAlgError("singular matrix")
    return np.array([[1.0 / value]])


def _finite(values: Sequence[float]) -> bool:
    return all(math.isfinite(v) for v in values)


class _ErrorStateEkf(ExtendedKalmanFilter):
    """filterpy's EKF with the state propagated outside: :meth:`BranchFilter.predict_imu`
    integrates the nonlinear model itself and sets ``F`` for the covariance propagation."""

    def predict(self, u: object = 0) -> None:
        """P = F·P·Fᵀ + Q, filterpy's covariance propagation (the same products); no linear
        state propagation (``x`` was already moved by the nonlinear model) and none of
        filterpy's copies of the prior, which nothing reads (at IMU rate, in every branch).
        Q is added in place into the new product (the same sums, one array fewer)."""
        P = np.dot(self.F, self.P).dot(self.F.T)
        P += self.Q
        self.P = P

    def correct(self, z: np.ndarray, h: np.ndarray, hx: np.ndarray, r: np.ndarray,
                residual: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
        """filterpy's :meth:`update` with the Jacobian ``h`` and the prediction ``hx`` given:
        the same products in the same order (gain through :func:`_inverse`, i.e.
        ``scipy.linalg.inv``; Joseph-form covariance), without filterpy's copies of z and of
        the posterior, which nothing reads.
        Raises ``LinAlgError`` on a singular innovation covariance, x and P untouched."""
        pht = np.dot(self.P, h.T)
        gain = pht.dot(_inverse(np.dot(h, pht) + r))
        self.x = self.x + np.dot(gain, residual(z, hx))
        i_kh = self._I - np.dot(gain, h)
        self.P = np.dot(i_kh, self.P).dot(i_kh.T) + np.dot(gain, r).dot(gain.T)


@dataclass(frozen=True)
class BranchState:
    """A snapshot of a branch filter (read-only arrays): time of its last IMU sample (s,
    ``None`` before the first), state ``x`` (12), nominal quaternion and covariance ``P``."""

    t: float | None
    x: np.ndarray
    quaternion: tuple[float, float, float, float]
    P: np.ndarray


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


class BranchFilter:
    """One Kalman branch: IMU prediction, GNSS / compass / lidar / accelerometer-tilt corrections."""

    def __init__(
        self,
        config: FilterConfig,
        origin: GeodeticOrigin,
        declination_rad: float,
        *,
        position_ned: Sequence[float] = (0.0, 0.0, 0.0),
        velocity_ned: Sequence[float] = (0.0, 0.0, 0.0),
        euler: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        """A filter started at ``position_ned`` (m, NED about ``origin``), ``velocity_ned``
        (m/s) and ZYX ``euler`` (roll, pitch, yaw, rad) with the initial uncertainty of
        ``config``; ``declination_rad``: the magnetic declination at the origin (rad, positive
        east of true north)."""
        self.config = config
        self.origin = origin
        self.declination_rad = declination_rad
        pn, m, init = config.process, config.measurement, config.initial
        ekf = _ErrorStateEkf(dim_x=STATE_SIZE, dim_z=1)
        ekf.x = np.zeros(STATE_SIZE)
        ekf.x[POSITION] = position_ned
        ekf.x[VELOCITY] = velocity_ned
        ekf.P = np.diag([init.position_m ** 2] * 3 + [init.velocity_m_s ** 2] * 3
                        + [init.tilt_rad ** 2] * 2 + [init.heading_rad ** 2]
                        + [init.gyro_bias_rad_s ** 2] * 3)
        ekf.F = np.eye(STATE_SIZE)
        self._f_flat = ekf.F.reshape(-1)      # a view: predict_imu stores F's terms through it
        self._ekf = ekf
        self._q = quat_from_euler(*euler)
        self._t: float | None = None
        # Q per second of integration: densities² (white accel and velocity walk on v,
        # gyro white noise on the attitude, bias walk on b_g).
        self._q_rate = np.diag([0.0] * 3
                               + [pn.accel_noise_m_s2_rthz ** 2 + pn.velocity_walk_m_s_rts ** 2] * 3
                               + [pn.gyro_noise_rad_s_rthz ** 2] * 3
                               + [pn.gyro_bias_walk_rad_s2_rthz ** 2] * 3)
        # NED position and the *horizontal* velocity: GPS_RAW_INT / GPS2_RAW carry ground speed
        # and course only, the link's down velocity is a placeholder 0.0 (companion/link/
        # decode.py), never a measurement
        self._r_gps = np.diag(np.square(m.gps_position_m + m.gps_velocity_m_s))
        self._h_gps = np.eye(5, STATE_SIZE)
        self._r_lidar = np.array([[m.lidar_m ** 2]])
        self._h_lidar = np.eye(1, STATE_SIZE, 2)
        self._r_mag = np.array([[m.mag_heading_rad ** 2]])
        self._h_mag = np.eye(1, STATE_SIZE, 8)
        self._r_tilt = np.eye(3) * m.accel_tilt_m_s2 ** 2
        self._h_tilt = np.zeros((3, STATE_SIZE))
        self._cos_lidar_max_tilt = math.cos(m.lidar_max_tilt_rad)
        self._accel_sum = [0.0, 0.0, 0.0]
        self._accel_count = 0
        # (IMU time s, Σ position increments (3, m), Σ velocity increments (3, m/s)) of the
        # predictions over the last gps_max_age_s: motion_since's record
        self._motion: deque[tuple[float, float, float, float, float, float, float]] = deque()
        self._motion_s = m.gps_max_age_s
        self._forced: dict[tuple[int, int], float] = {}
        self._rejected = dict.fromkeys(REJECTION_KINDS, 0)

    # ------------------------------------------------------------------ accessors
    @property
    def t(self) -> float | None:
        """Time of the last IMU sample integrated (s), ``None`` before the first."""
        return self._t

    def pose(self) -> np.ndarray:
        """[x, y, z, φ, θ, ψ]: NED position (m) and ZYX Euler angles (rad): the voter's format."""
        return np.array([*self._ekf.x[POSITION], *euler_from_quat(self._q)])

    def velocity(self) -> np.ndarray:
        """NED velocity, m/s."""
        return self._ekf.x[VELOCITY].copy()

    def quaternion(self) -> tuple[float, float, float, float]:
        """Attitude (w, x, y, z), body FRD → NED."""
        return self._q

    def gyro_bias(self) -> np.ndarray:
        """Estimated gyro bias, rad/s, body FRD."""
        return self._ekf.x[GYRO_BIAS].copy()

    def state(self) -> np.ndarray:
        """A copy of the 12-state vector (see module docstring)."""
        return self._ekf.x.copy()

    def covariance(self) -> np.ndarray:
        """A copy of the 12×12 covariance P."""
        return self._ekf.P.copy()

    def covariance_position(self) -> np.ndarray:
        """A copy of the 3×3 NED position covariance block, m²."""
        return self._ekf.P[POSITION, POSITION].copy()

    def covariance_defect(self) -> str | None:
        """Why P is not a valid covariance (non-finite, asymmetric, a negative variance, not
        positive semi-definite), or None when it is one. A tolerance of 1e-9 relative to the
        largest variance absorbs rounding."""
        P = self._ekf.P
        if not np.isfinite(P).all():
            return "non-finite covariance"
        scale = max(float(np.max(np.abs(np.diag(P)))), 1e-12)
        if np.max(np.abs(P - P.T)) > 1e-9 * scale:
            return "asymmetric covariance"
        diagonal = np.diag(P)
        worst = int(np.argmin(diagonal))
        if diagonal[worst] < -1e-9 * scale:
            return f"negative variance P[{worst},{worst}] = {diagonal[worst]:.3g}"
        lowest = float(np.linalg.eigvalsh(P)[0])
        if lowest < -1e-9 * scale:
            return f"covariance not positive semi-definite (eigenvalue {lowest:.3g})"
        return None

    def rejected_counts(self) -> dict[str, int]:
        """Samples and updates rejected so far, by kind (:data:`REJECTION_KINDS`)."""
        return dict(self._rejected)

    # ------------------------------------------------------------------ software-fault hook
    def force_covariance(self, term: str, value: float) -> None:
        """Force P[term] (and its symmetric entry) to ``value`` after every predict and update
        from now on (SPEC §7 software fault; ``term`` one of :data:`COVARIANCE_TERMS`)."""
        if term not in COVARIANCE_TERMS:
            raise ValueError(f"unknown covariance term {term!r}, known: {', '.join(COVARIANCE_TERMS)}")
        if not math.isfinite(value):
            raise ValueError(f"forced covariance value must be finite, got {value!r}")
        self._forced[COVARIANCE_TERMS[term]] = float(value)
        self._apply_forced()

    def release_covariance(self, term: str | None = None) -> None:
        """Stop forcing ``term`` (every term when ``None``); P evolves freely from its value."""
        if term is None:
            self._forced.clear()
        else:
            self._forced.pop(COVARIANCE_TERMS[term], None)

    def forced_covariance(self) -> dict[str, float]:
        """The terms currently forced and their values."""
        names = {ij: name for name, ij in COVARIANCE_TERMS.items()}
        return {names[ij]: v for ij, v in self._forced.items()}

    def _apply_forced(self) -> None:
        P = self._ekf.P
        for (i, j), value in self._forced.items():
            P[i, j] = P[j, i] = value

    # ------------------------------------------------------------------ state transfer
    def copy_state(self) -> BranchState:
        """A read-only snapshot of this filter (independent of its later evolution)."""
        return BranchState(self._t, _frozen(self._ekf.x), self._q, _frozen(self._ekf.P))

    def reset_from(self, other: BranchState) -> None:
        """Re-initialise from a healthy branch's snapshot (recovery Sol1, SPEC §7).

        Position, velocity, attitude, their covariance and the clock come from ``other``; the
        gyro bias and its variance stay this filter's own (they belong to its own IMU), without
        cross-covariance. This instance's forced covariance terms (its defect) stay forced:
        re-initialising the state does not repair the code, so Sol1 resets a new instance.
        """
        ekf = self._ekf
        nav = slice(0, 9)
        ekf.x[nav] = other.x[nav]
        ekf.x[ATTITUDE_ERROR] = 0.0
        bias_cov = ekf.P[GYRO_BIAS, GYRO_BIAS].copy()
        ekf.P = np.zeros((STATE_SIZE, STATE_SIZE))
        ekf.P[nav, nav] = other.P[nav, nav]
        ekf.P[GYRO_BIAS, GYRO_BIAS] = bias_cov
        self._q = other.quaternion
        self._t = other.t
        self._accel_sum = [0.0, 0.0, 0.0]
        self._accel_count = 0
        self._motion.clear()          # restarted at the new clock by the next prediction
        self._apply_forced()

    # ------------------------------------------------------------------ prediction
    def predict_imu(self, sample: ImuSample) -> bool:
        """Integrate one IMU sample over the time since the previous one; False if rejected.

        The first sample only starts the clock. Every ``accel_tilt_every`` integrated samples the
        mean specific force corrects the tilt.

        Written on scalars (it runs at IMU rate in every branch; numpy's per-call cost on
        3-vectors exceeds the arithmetic): each float is the one the vector expressions of the
        module docstring give, element by element and in the same order.
        """
        isfinite = math.isfinite
        fx, fy, fz = sample.accel
        gx, gy, gz = sample.gyro
        t = sample.t
        if not (isfinite(fx) and isfinite(fy) and isfinite(fz) and isfinite(gx)
                and isfinite(gy) and isfinite(gz) and isfinite(t)):
            self._rejected["imu"] += 1
            return False
        t_prev, self._t = self._t, t
        motion = self._motion
        if not motion:                # the record starts at the clock's start (or reset)
            motion.append((t if t_prev is None else t_prev, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        if t_prev is None:
            return True
        dt = t - t_prev
        if not 0.0 < dt <= self.config.process.max_dt_s:
            self._rejected["imu_dt"] += 1
            return False
        ekf = self._ekf
        x = ekf.x
        px, py, pz, vx, vy, vz, _, _, _, bx, by, bz = x.tolist()
        # Attitude: body-frame increment of the bias-corrected rate (R̂ before it, for F).
        q = self._q
        rot = dcm_rows_from_quat(q)
        self._q = quat_normalize(quat_multiply(
            q, _rotation_quat((gx - bx) * dt, (gy - by) * dt, (gz - bz) * dt)))
        # Position and velocity: a = R̂·f + g·e_z (specific force to NED plus gravity).
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rot
        afx = r00 * fx + r01 * fy + r02 * fz
        afy = r10 * fx + r11 * fy + r12 * fz
        afz = r20 * fx + r21 * fy + r22 * fz
        ax, ay, az = afx, afy, afz + GRAVITY_M_S2
        half_dt2 = 0.5 * dt * dt
        dpx, dpy, dpz = vx * dt + half_dt2 * ax, vy * dt + half_dt2 * ay, vz * dt + half_dt2 * az
        dvx, dvy, dvz = ax * dt, ay * dt, az * dt
        x[0:6] = (px + dpx, py + dpy, pz + dpz, vx + dvx, vy + dvy, vz + dvz)
        _, spx, spy, spz, svx, svy, svz = motion[-1]
        motion.append((t, spx + dpx, spy + dpy, spz + dpz, svx + dvx, svy + dvy, svz + dvz))
        horizon = t - self._motion_s
        while len(motion) > 2 and motion[1][0] <= horizon:
            motion.popleft()
        # F's time-varying terms (_F_TERMS' order): F_pv = I·dt, F_vθ = −[a_f]×·dt (its
        # diagonal stays 0), F_θb = −R̂·dt (module docstring); one indexed store.
        self._f_flat[_F_TERMS] = (
            dt, dt, dt,
            afz * dt, -afy * dt, -afz * dt, afx * dt, afy * dt, -afx * dt,
            r00 * -dt, r01 * -dt, r02 * -dt, r10 * -dt, r11 * -dt, r12 * -dt,
            r20 * -dt, r21 * -dt, r22 * -dt)
        np.multiply(self._q_rate, dt, out=ekf.Q)      # Q = Q_rate·dt, into filterpy's own array
        ekf.predict(u=None)
        self._apply_forced()
        self._accumulate_tilt(fx, fy, fz)
        return True

    def _accumulate_tilt(self, fx: float, fy: float, fz: float) -> None:
        """Add one specific force (m/s², body FRD) to the tilt mean; correct when it is full."""
        s = self._accel_sum
        s[0] += fx
        s[1] += fy
        s[2] += fz
        self._accel_count += 1
        if self._accel_count < self.config.measurement.accel_tilt_every:
            return
        mean = np.array(s) / self._accel_count
        self._accel_sum = [0.0, 0.0, 0.0]
        self._accel_count = 0
        if abs(float(np.linalg.norm(mean)) - GRAVITY_M_S2) > self.config.measurement.accel_tilt_gate_m_s2:
            return
        rot_t = dcm_from_quat(self._q).T
        self._h_tilt[:, ATTITUDE_ERROR] = rot_t @ _SKEW_GRAVITY
        self._update(mean, self._h_tilt, rot_t @ _GRAVITY_NED, self._r_tilt)

    # ------------------------------------------------------------------ corrections
    def update_gps(self, sample: GpsSample) -> bool:
        """Correct with a GNSS fix (3D fix required): NED position, and velocity when finite."""
        if not (sample.fix_type >= 3 and _finite((sample.lat_deg, sample.lon_deg, sample.alt_m))):
            self._rejected["gps"] += 1
            return False
        measured = sample.t - self.config.measurement.gps_receiver_lag_s
        age = 0.0 if self._t is None else self._t - measured
        if not -1e-6 <= age <= self.config.measurement.gps_max_age_s:
            self._rejected["gps_age"] += 1
            return False
        # SPEC §7 SB2/SB4 correction (thesis eq 1.10, innovation z − H·x̂): z is the fix at its
        # measurement time moved forward by the motion the IMU propagated since (module
        # docstring), so that it measures the state of now
        moved = self.motion_since(measured)
        north, east, down = self.origin.to_ned(sample.lat_deg, sample.lon_deg, sample.alt_m)
        position = np.array([north, east, down]) + moved[:3]
        if _finite(sample.vel_ned):
            z = np.concatenate([position,
                                np.asarray(sample.vel_ned[:2], dtype=float) + moved[3:5]])
            h, r = self._h_gps, self._r_gps
        else:
            z, h, r = position, self._h_gps[:3], self._r_gps[:3, :3]
        return self._update(z, h, h @ self._ekf.x, r)

    def motion_since(self, t: float) -> np.ndarray:
        """[Δp (3, m), Δv (3, m/s)] NED: the position and velocity increments the IMU
        predictions integrated from time ``t`` (s) to the latest IMU sample — the motion the
        filter believes happened, without the corrections made in between. Linear between the
        two IMU samples around ``t``; zero for ``t`` at or after the latest sample; from the
        oldest sample kept (``gps_max_age_s`` back, or since the start or a
        :meth:`reset_from`) for a ``t`` before it."""
        motion = self._motion
        if not motion or t >= motion[-1][0]:
            return np.zeros(6)
        latest = np.array(motion[-1][1:])
        i = len(motion) - 1
        while i > 0 and motion[i - 1][0] > t:
            i -= 1
        if i == 0:
            return latest - np.array(motion[0][1:])
        (t0, *a), (t1, *b) = motion[i - 1], motion[i]
        w = (t - t0) / (t1 - t0)
        return latest - (np.array(a) + w * (np.array(b) - np.array(a)))

    def update_mag(self, sample: MagSample) -> bool:
        """Correct the heading with a compass reading (gauss, body FRD)."""
        if not _finite(sample.field):
            self._rejected["mag"] += 1
            return False
        # The field's horizontal NED components, R̂·m's first two rows (on scalars).
        (r00, r01, r02), (r10, r11, r12), _ = dcm_rows_from_quat(self._q)
        mx, my, mz = sample.field
        north, east = r00 * mx + r01 * my + r02 * mz, r10 * mx + r11 * my + r12 * mz
        if math.hypot(north, east) < 1e-6:
            self._rejected["mag"] += 1
            return False
        # Yaw correction that turns the field's NED horizontal direction onto the declination.
        error = wrap_pi(self.declination_rad - math.atan2(east, north))
        return self._update(np.array([error]), self._h_mag, np.zeros(1), self._r_mag,
                            _angle_residual)

    def update_lidar(self, sample: RangeSample) -> bool:
        """Correct the height with a downward range (m) inside its valid range: −z = d·cos(tilt)."""
        d = sample.distance_m
        if not (math.isfinite(d) and sample.min_m <= d <= sample.max_m):
            self._rejected["lidar"] += 1
            return False
        _, qx, qy, _ = self._q
        cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)
        if cos_tilt < self._cos_lidar_max_tilt:
            self._rejected["lidar_tilt"] += 1
            return False
        return self._update(np.array([-d * cos_tilt]), self._h_lidar, self._ekf.x[2:3],
                            self._r_lidar)

    def _update(self, z: np.ndarray, h: np.ndarray, hx: np.ndarray, r: np.ndarray,
                residual: Callable[[np.ndarray, np.ndarray], np.ndarray] = np.subtract) -> bool:
        """The EKF update (:meth:`_ErrorStateEkf.correct`) with a precomputed Jacobian ``h`` and
        prediction ``hx``; then fold δθ into the quaternion. A singular or non-finite update is
        undone and counted."""
        ekf = self._ekf
        # correct() binds new arrays to x and P (and leaves them on LinAlgError): the arrays
        # before are kept as they are, no copy needed to undo.
        x_before, p_before = ekf.x, ekf.P
        try:
            ekf.correct(z, h, hx, r, residual)
        except np.linalg.LinAlgError:
            ekf.x, ekf.P = x_before, p_before
            self._rejected["update"] += 1
            return False
        dx, dy, dz = ekf.x[ATTITUDE_ERROR].tolist()
        # finite, and an attitude error whose rotation is finite too (a diverging filter — a
        # forced negative variance — reached errors whose square overflows)
        if not (np.isfinite(ekf.x).all() and np.isfinite(ekf.P).all()
                and math.isfinite(dx * dx + dy * dy + dz * dz)):
            ekf.x, ekf.P = x_before, p_before
            self._rejected["update"] += 1
            return False
        self._q = quat_normalize(quat_multiply(_rotation_quat(dx, dy, dz), self._q))
        ekf.x[ATTITUDE_ERROR] = 0.0
        self._apply_forced()
        return True
