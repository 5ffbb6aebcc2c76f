"""Metric scale of the monocular camera track: metres per odometry unit, one enum of methods.

Monocular odometry recovers the camera path only up to scale; the paper keeps its SLAM's
"scale factor 1.0" (the first baseline has length 1). This module fixes the scale metrically:

    fixed   1.0, the paper's choice (odometry units taken as metres)
    manual  a factor given by the user (`WristConfig.odometry_scale`)
    imu     least squares between the camera acceleration of the odometry (positions
            differentiated twice over a window) and the accelerometer's specific force, rotated
            into the first camera's frame C1 by the odometry's rotations, under the same
            kernel on both sides (`imu_scale`):
                R_c1_ct(t) f(t) = s * p''(t) - g_c1     (g_c1: gravity in C1; unknowns s, g_c1)
            solved with Huber-reweighted least squares (`imu_scale`). The gyro, when given,
            measures the camera-IMU rotation by aligning its angular rates with the
            odometry's (`imu_camera_rotation`) - a check of the accelerometer axis order.
    hand    the hand's metric depth from PnP against the odometry map: a hand never lies behind
            the surface it occludes, so along each hand keypoint's ray the metric distance d
            and the map surface's distance lambda (odometry units; a plane fitted to the map
            points around the hand) obey d <= s * lambda, with equality while the hand touches
            that surface (grasping, pushing, wiping: the clips this project learns from).
            s is a high quantile of d / lambda over the frames (`hand_scale`). Without contact
            the estimate is a lower bound (reported as such in `quality`).

Frames: C1 the first camera (OpenCV axes), A the GoPro accelerometer frame (`geometry.frames`).
Units: m, s, m/s^2, rad/s; positions of the odometry in its own units.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import numpy as np

from videodex.geometry.errors import DegenerateInputError, ShapeError
from videodex.geometry.frames import CAMERA_FROM_A
from videodex.geometry.intrinsics import Intrinsics
from videodex.geometry.signal import lowpass_zero_phase
from videodex.geometry.so3 import log_so3, slerp

G = 9.80665  # m/s^2


class ScaleMethod(enum.StrEnum):
    """How the metric scale of the camera track (metres per odometry unit) is found."""

    FIXED = "fixed"  # the paper: scale 1.0
    MANUAL = "manual"  # a user-given factor
    IMU = "imu"  # accelerometer vs. odometry accelerations
    HAND = "hand"  # PnP hand depth vs. the map surface the hand touches


class ScaleError(DegenerateInputError):
    """Inputs from which no metric scale can be estimated (too little motion, no map, ...)."""


@dataclasses.dataclass(frozen=True)
class ScaleEstimate:
    """scale: metres per odometry unit (> 0); method; quality: method-specific diagnostics."""

    scale: float
    method: ScaleMethod
    quality: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ImuSamples:
    """Accelerometer (and gyro) samples in frame A on the clip's clock: accel (N, 3) m/s^2 at
    t_accel (N,) s; gyro (M, 3) rad/s at t_gyro (M,) s, or None."""

    accel: np.ndarray
    t_accel: np.ndarray
    gyro: np.ndarray | None = None
    t_gyro: np.ndarray | None = None


def _tracked(T_c1_ct: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T = np.asarray(T_c1_ct, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or t.shape != (len(T),):
        raise ShapeError(f"T_c1_ct (T, 4, 4) and times (T,) expected, got {T.shape}, {t.shape}")
    ok = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    return T, ok


def _interp_rows(t_src: np.ndarray, x: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, t_src, x[:, k]) for k in range(x.shape[1])], axis=1)


def imu_camera_rotation(
    T_c1_ct: np.ndarray,
    times: np.ndarray,
    gyro: np.ndarray,
    t_gyro: np.ndarray,
    cutoff_hz: float = 3.0,
) -> tuple[np.ndarray, dict[str, float]]:
    """R_CA (3, 3): the rotation taking gyro (frame A) vectors into the camera frame, found by
    aligning (Kabsch, no centring) the low-passed gyro rates with the odometry's body rates.

    T_c1_ct: (T, 4, 4) odometry poses (NaN where lost); times (T,) s; gyro (M, 3) rad/s in
    frame A at t_gyro (M,) s on the same clock. Returns (R_CA, {"angle_to_nominal_deg": angle
    to `frames.CAMERA_FROM_A`, "rms_rad_s": fit residual, "rate_rms_rad_s": excitation}).
    Raises ScaleError when the camera barely turns (rotation unobservable).
    """
    T, ok = _tracked(T_c1_ct, times)
    t = np.asarray(times, dtype=np.float64)
    w = np.asarray(gyro, dtype=np.float64)
    tg = np.asarray(t_gyro, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 3 or tg.shape != (len(w),):
        raise ShapeError(f"gyro (M, 3) and t_gyro (M,) expected, got {w.shape}, {tg.shape}")
    pair = ok[:-1] & ok[1:]
    if pair.sum() < 5:
        raise ScaleError(f"imu_camera_rotation: {int(pair.sum())} tracked frame pairs, need 5")
    R = T[:, :3, :3]
    dt = np.diff(t)
    idx = np.flatnonzero(pair)
    rel = np.einsum("nji,njk->nik", R[idx], R[idx + 1])  # R_t^T R_t+1: body-frame increments
    w_cam = log_so3(rel) / dt[idx, None]
    fs = (len(tg) - 1) / (tg[-1] - tg[0])
    if cutoff_hz < fs / 2:
        w = lowpass_zero_phase(w, fs, cutoff_hz)
    w_a = _interp_rows(tg, w, 0.5 * (t[idx] + t[idx + 1]))
    fs_v = 1.0 / np.median(dt)
    if len(w_cam) > 12 and cutoff_hz < fs_v / 2:
        w_cam = lowpass_zero_phase(w_cam, fs_v, cutoff_hz)
        w_a = lowpass_zero_phase(w_a, fs_v, cutoff_hz)
    excitation = float(np.sqrt(np.mean(np.sum(w_cam**2, axis=1))))
    if excitation < np.deg2rad(2.0):
        raise ScaleError(
            f"imu_camera_rotation: the camera turns at {np.degrees(excitation):.2f} deg/s RMS; "
            "need >= 2 deg/s to align the gyro"
        )
    U, _, Vt = np.linalg.svd(w_cam.T @ w_a)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R_ca = U @ D @ Vt
    res = w_cam - w_a @ R_ca.T
    cos = (np.trace(R_ca.T @ CAMERA_FROM_A) - 1) / 2
    return R_ca, {
        "angle_to_nominal_deg": float(np.degrees(np.arccos(np.clip(cos, -1, 1)))),
        "rms_rad_s": float(np.sqrt(np.mean(np.sum(res**2, axis=1)))),
        "rate_rms_rad_s": excitation,
    }


def _huber_weights(r: np.ndarray, k: float) -> np.ndarray:
    return np.where(r <= k, 1.0, k / np.maximum(r, 1e-12))


def imu_scale(
    T_c1_ct: np.ndarray,
    times: np.ndarray,
    accel: np.ndarray,
    t_accel: np.ndarray,
    R_camera_accel: np.ndarray = CAMERA_FROM_A,
    window_s: float = 0.5,
    min_excitation: float = 0.05,
    min_correlation: float = 0.5,
    huber: float = 1.5,
) -> ScaleEstimate:
    """Metric scale of an odometry track from the accelerometer (see module docstring).

    The odometry is differentiated twice over frames t1 < t2 < t3 about window_s apart,
    D = (p3 - p2) / h2 - (p2 - p1) / h1, which equals the integral of the acceleration under
    the hat kernel B (0 at t1 and t3, 1 at t2). The accelerometer side gets the same kernel,
    integrated over its samples, so both sides see the same filter (no smoothing bias):
        s * D - g_c1 (h1 + h2) / 2 = integral of B(tau) R_c1_c(tau) f(tau) dtau.
    (s, g_c1) by Huber-reweighted least squares, then |g_c1| = G enforced with s from the
    reverse regression (D on the accelerometer side: the odometry's noise would otherwise bias
    s low, by var(noise) / var(D)); a long window keeps that noise small against the signal.

    T_c1_ct: (T, 4, 4) camera in C1, odometry units (NaN where lost); times: (T,) s;
    accel: (N, 3) m/s^2 specific force in frame A (a static camera reads +G up) at t_accel
    (N,) s on the same clock as `times`; R_camera_accel: (3, 3) A -> camera rotation
    (`frames.CAMERA_FROM_A`, or `imu_camera_rotation`'s); window_s: the differencing span
    (shortened down to half where lost frames leave fewer than 8 windows);
    min_excitation: least RMS variation of the specific force in C1 (m/s^2; gravity is
    constant there, so this is the camera acceleration the accelerometer sees);
    min_correlation: least correlation of the two sides' accelerations; huber: robust
    threshold as a multiple of the residuals' median deviation.

    quality: gravity_norm (free fit, m/s^2; a check: ~9.81), residual_rms (m/s^2),
    excitation (m/s^2), correlation, n_windows, weight_mean. Raises ScaleError for too little
    motion or sides that disagree.
    """
    T, ok = _tracked(T_c1_ct, times)
    t = np.asarray(times, dtype=np.float64)
    a, ta = _accel_samples(accel, t_accel)
    if ok.sum() < 10:
        raise ScaleError(f"imu_scale: {int(ok.sum())} tracked frames, need >= 10")
    k, i2 = _difference_windows(t, ok, ta, window_s)
    ts, f_c1 = _specific_force_c1(T, ok, t, a, ta, R_camera_accel, t[i2[0] - k], t[i2[-1] + k])
    D, F, H = _window_integrals(T[:, :3, 3], t, i2, k, ts, f_c1)
    x, w = _fit_free_gravity(D, F, H, huber)
    g_free = x[1:]
    s, g, w, r = _fit_unit_gravity(D, F, H, x, w, huber)
    window = float(np.median(t[i2 + k] - t[i2 - k]) / 2)
    quality = _imu_quality(D, F, H, g, g_free, r, w, window)
    _check_imu_fit(s, quality, min_excitation, min_correlation)
    return ScaleEstimate(s, ScaleMethod.IMU, quality)


def _accel_samples(accel: np.ndarray, t_accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """accel (N, 3) and t_accel (N,) as float arrays; ShapeError otherwise."""
    a = np.asarray(accel, dtype=np.float64)
    ta = np.asarray(t_accel, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or ta.shape != (len(a),):
        raise ShapeError(f"accel (N, 3) and t_accel (N,) expected, got {a.shape}, {ta.shape}")
    return a, ta


def _difference_windows(
    t: np.ndarray, ok: np.ndarray, ta: np.ndarray, window_s: float
) -> tuple[int, np.ndarray]:
    """(k, i2): the windows t[i - k] < t[i] < t[i + k] (frames) of the second differences.

    All three frames of a window are tracked (`ok` (T,) bool) and lie within the IMU record
    (ta (N,) s). k is window_s in frames, shortened down to half where lost frames leave
    fewer than 8 windows; i2 (n,) are the windows' centre frames. Raises ScaleError.
    """
    k_max = max(1, round(window_s / float(np.median(np.diff(t)))))
    for k in range(k_max, max(1, k_max // 2) - 1, -1):  # shorter windows where tracks break
        i2 = np.arange(k, len(t) - k)
        i2 = i2[ok[i2 - k] & ok[i2] & ok[i2 + k]]
        i2 = i2[(t[i2 - k] >= ta[0]) & (t[i2 + k] <= ta[-1])]
        if len(i2) >= 8:
            return k, i2
    raise ScaleError(f"imu_scale: {len(i2)} tracked windows overlap the IMU record, need 8")


def _specific_force_c1(
    T: np.ndarray,
    ok: np.ndarray,
    t: np.ndarray,
    a: np.ndarray,
    ta: np.ndarray,
    R_camera_accel: np.ndarray,
    t_lo: float,
    t_hi: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(ts (S,) s, f_c1 (S, 3) m/s^2): the accelerometer samples a (N, 3) in frame A at ta
    (N,) s within [t_lo, t_hi], rotated into C1 by the odometry rotations T (T, 4, 4) of the
    tracked frames (`ok`), slerped to the sample times (held beyond the first and last)."""
    span = (ta >= t_lo) & (ta <= t_hi)
    ts = ta[span]
    tt = t[ok]
    R_c1_ct = slerp(tt, T[ok, :3, :3], np.clip(ts, tt[0], tt[-1]))
    R_ct = np.asarray(R_camera_accel, dtype=np.float64)
    return ts, np.einsum("ijk,ik->ij", R_c1_ct, a[span] @ R_ct.T)


def _window_integrals(
    p: np.ndarray, t: np.ndarray, i2: np.ndarray, k: int, ts: np.ndarray, f_c1: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both sides of the model per window (see `imu_scale`), for positions p (T, 3) at t (T,):
    D (n, 3) the second difference (p3 - p2) / h2 - (p2 - p1) / h1, F (n, 3) the integral of
    the hat kernel times f_c1 (S, 3) over its samples ts (S,), H (n,) = (h1 + h2) / 2 s."""
    dts = np.gradient(ts)
    n = len(i2)
    D = np.zeros((n, 3))
    F = np.zeros((n, 3))
    H = np.zeros(n)
    for r, i in enumerate(i2):
        t1, t2, t3 = t[i - k], t[i], t[i + k]
        h1, h2 = t2 - t1, t3 - t2
        D[r] = (p[i + k] - p[i]) / h2 - (p[i] - p[i - k]) / h1
        sel = (ts > t1) & (ts < t3)
        B = np.where(ts[sel] <= t2, (ts[sel] - t1) / h1, (t3 - ts[sel]) / h2)
        F[r] = np.sum((B * dts[sel])[:, None] * f_c1[sel], axis=0)
        H[r] = 0.5 * (h1 + h2)
    return D, F, H


def _fit_free_gravity(
    D: np.ndarray, F: np.ndarray, H: np.ndarray, huber: float
) -> tuple[np.ndarray, np.ndarray]:
    """(x, w): x = (s, g_c1) (4,) fitting s D - H g = F per window with free gravity, by
    Huber-reweighted least squares (10 rounds); w (n,) the last window weights."""
    n = len(D)
    # linear model per window (3 rows): [D | -H I] [s, g] = F; Huber IRLS
    M = np.zeros((3 * n, 4))
    M[:, 0] = D.reshape(-1)
    M[:, 1:] = -np.repeat(H, 3)[:, None] * np.tile(np.eye(3), (n, 1))
    b = F.reshape(-1)
    w = np.ones(n)
    x = np.zeros(4)
    for _ in range(10):
        sw = np.repeat(np.sqrt(w), 3)
        x, *_ = np.linalg.lstsq(M * sw[:, None], b * sw, rcond=None)
        r = np.linalg.norm((M @ x - b).reshape(n, 3), axis=1) / H
        w = _huber_weights(r, huber * (1.4826 * np.median(r) + 1e-9))
    return x, w


def _fit_unit_gravity(
    D: np.ndarray, F: np.ndarray, H: np.ndarray, x: np.ndarray, w: np.ndarray, huber: float
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(s, g, w, r): the free fit x = (s, g) refined with |g| = G (50 rounds alternating the
    closed-form s and the projected gravity, Huber-reweighted from the weights w);
    r (n,) the last residuals per window (m/s^2)."""
    g_free = x[1:]
    # refine with |g| = G: alternate the closed-form s and the projected gravity
    s, g = float(x[0]), G * g_free / max(np.linalg.norm(g_free), 1e-9)
    for _ in range(50):
        Fg = F + H[:, None] * g  # = s D + noise; the odometry's noise dominates, so regress
        # D on the accelerometer side (no attenuation by the odometry's noise)
        s = float(np.sum(w[:, None] * Fg**2) / max(np.sum(w[:, None] * D * Fg), 1e-12))
        mean = np.sum((w * H)[:, None] * (s * D - F), axis=0)
        g = G * mean / max(np.linalg.norm(mean), 1e-9)
        r = np.linalg.norm(s * D - H[:, None] * g - F, axis=1) / H
        w = _huber_weights(r, huber * (1.4826 * np.median(r) + 1e-9))
    return s, g, w, r


def _imu_quality(
    D: np.ndarray,
    F: np.ndarray,
    H: np.ndarray,
    g: np.ndarray,
    g_free: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    window_s: float,
) -> dict[str, Any]:
    """The fit's diagnostics (`imu_scale`'s quality) from the windows' sums D, F, H, the fitted
    gravity g (|g| = G) and free g_free, the last residuals r and weights w (n,)."""
    Fg = F + H[:, None] * g  # the accelerometer's view of s * D
    var = F / H[:, None] - np.mean(F / H[:, None], axis=0)  # gravity is constant in C1
    return {
        "gravity_norm": float(np.linalg.norm(g_free)),
        "residual_rms": float(np.sqrt(np.mean(r**2))),
        "excitation": float(np.sqrt(np.mean(np.sum(var**2, axis=1)))),
        "correlation": float(np.sum(D * Fg) / max(np.sqrt(np.sum(D**2) * np.sum(Fg**2)), 1e-12)),
        "n_windows": len(D),
        "window_s": window_s,
        "weight_mean": float(w.mean()),
    }


def _check_imu_fit(
    s: float, quality: dict[str, Any], min_excitation: float, min_correlation: float
) -> None:
    """ScaleError unless the camera accelerated enough and both sides agree (scale > 0)."""
    excitation, corr = quality["excitation"], quality["correlation"]
    if excitation < min_excitation:
        raise ScaleError(
            f"imu_scale: the accelerometer sees {excitation:.3f} m/s^2 RMS of camera "
            f"acceleration, too small (need >= {min_excitation} m/s^2)"
        )
    if not s > 0 or corr < min_correlation:
        raise ScaleError(
            f"imu_scale: odometry and accelerometer accelerations disagree (correlation "
            f"{corr:.2f}, need >= {min_correlation}; scale {s:.3g}) - a bad track, or the "
            "wrong accelerometer axes"
        )


def _plane(X: np.ndarray, rng: np.random.Generator, iters: int = 30) -> tuple[np.ndarray, float]:
    """Robust plane n . X = c through points (K, 3): RANSAC on 3 points, then least squares on
    the inliers (threshold: 2 % of the median distance to the camera)."""
    thr = 0.02 * float(np.median(np.linalg.norm(X, axis=1)))
    best, best_n = None, -1
    for _ in range(iters):
        a, b, c = X[rng.choice(len(X), 3, replace=False)]
        nrm = np.cross(b - a, c - a)
        if np.linalg.norm(nrm) < 1e-12:
            continue
        nrm /= np.linalg.norm(nrm)
        inl = np.abs((X - a) @ nrm) < thr
        if inl.sum() > best_n:
            best, best_n = inl, int(inl.sum())
    if best is None or best_n < 3:
        best = np.ones(len(X), bool)
    Y = X[best]
    mu = Y.mean(0)
    nrm = np.linalg.svd(Y - mu)[2][2]
    return nrm, float(nrm @ mu)


def hand_scale(
    T_c1_ct: np.ndarray,
    map_points: np.ndarray,
    keypoints_cam: np.ndarray,
    intrinsics: Intrinsics,
    radius_px: float = 60.0,
    min_points: int = 8,
    quantile: float = 0.9,
    min_frames: int = 5,
    max_spread: float = 3.0,
    rng: np.random.Generator | None = None,
) -> ScaleEstimate:
    """Metric scale from the hand's PnP depth against the map surface behind it (module
    docstring: d <= s * lambda, equality at contact).

    T_c1_ct: (T, 4, 4) camera in C1 (odometry units, NaN where lost); map_points: (M, 3)
    triangulated points in C1 (odometry units); keypoints_cam: (T, K, 3) metric hand keypoints
    in each camera (PnP pose applied to the hand model; NaN where PnP failed); intrinsics of
    the frames. Per frame the map points that project within radius_px of a hand keypoint
    (also those the hand hides: they were triangulated from other views) give a plane, and
    the median over keypoints of d / lambda a ratio; scale = the `quantile` of the ratios.

    quality: n_frames, ratio_median, ratio_spread (the quantile over the (1 - quantile)
    quantile: hover heights make it 1.1-2 on good tracks; above max_spread the map or the
    track is inconsistent - a ScaleError; a gross check only), contact_fraction (frames within 3 % of the scale). The ratios
    cannot tell contact from hovering at a constant height: without contact the scale is a
    lower bound.
    """
    T, ok = _tracked(T_c1_ct, np.zeros(len(T_c1_ct)))
    X = np.asarray(map_points, dtype=np.float64)
    kp = np.asarray(keypoints_cam, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ShapeError(f"map_points: expected (M, 3), got {X.shape}")
    if kp.ndim != 3 or kp.shape[0] != len(T) or kp.shape[2] != 3:
        raise ShapeError(f"keypoints_cam: expected ({len(T)}, K, 3), got {kp.shape}")
    if not 0 < quantile <= 1:
        raise ValueError(f"quantile must lie in (0, 1], got {quantile}")
    rng = np.random.default_rng(0) if rng is None else rng
    X = X[np.all(np.isfinite(X), axis=1)]
    ok &= np.all(np.isfinite(kp.reshape(len(kp), -1)), axis=1)
    ratios = []
    for i in np.flatnonzero(ok):
        R, c = T[i, :3, :3], T[i, :3, 3]
        Xc = (X - c) @ R  # map points in camera i
        front = Xc[:, 2] > 1e-6
        if front.sum() < min_points:
            continue
        Xc = Xc[front]
        uv = intrinsics.project(Xc)
        kuv = intrinsics.project(kp[i])
        d2 = np.min(np.sum((uv[:, None, :] - kuv[None, :, :]) ** 2, axis=2), axis=1)
        near = Xc[d2 <= radius_px**2]
        if len(near) < min_points:
            continue
        nrm, c0 = _plane(near, rng)
        rays = kp[i] / np.linalg.norm(kp[i], axis=1, keepdims=True)
        denom = rays @ nrm
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = c0 / denom
        good = np.isfinite(lam) & (lam > 0)
        if good.sum() < 3:
            continue
        ratios.append(float(np.median(np.linalg.norm(kp[i][good], axis=1) / lam[good])))
    if len(ratios) < min_frames:
        raise ScaleError(
            f"hand_scale: {len(ratios)} frames have a hand and >= {min_points} map points "
            f"around it, need {min_frames}"
        )
    r = np.asarray(ratios)
    s = float(np.quantile(r, quantile))
    contact = float(np.mean(r >= 0.97 * s))
    quality = {
        "n_frames": len(r),
        "ratio_median": float(np.median(r)),
        "ratio_spread": float(s / np.quantile(r, 1 - quantile)),
        "contact_fraction": contact,
    }
    if quality["ratio_spread"] > max_spread:
        raise ScaleError(
            f"hand_scale: hand-to-surface ratios spread by {quality['ratio_spread']:.2f}x "
            f"(quantile ratio, need <= {max_spread}): the map or the camera track is "
            "inconsistent with a hand near a surface"
        )
    return ScaleEstimate(s, ScaleMethod.HAND, quality)


def imu_scale_from_samples(
    T_c1_ct: np.ndarray,
    times: np.ndarray,
    imu: ImuSamples,
    realign_deg: float = 30.0,
    **kwargs: Any,
) -> ScaleEstimate:
    """`imu_scale` with the camera-IMU rotation checked by the gyro when there is one: if the
    gyro-aligned rotation is more than realign_deg from the documented axes (a wrong axis order
    for this camera model), the gyro's rotation is used instead. quality gains gyro_angle_deg
    and gyro_aligned."""
    R, extra = CAMERA_FROM_A, {}
    if imu.gyro is not None and imu.t_gyro is not None:
        try:
            R_ca, q = imu_camera_rotation(T_c1_ct, times, imu.gyro, imu.t_gyro)
        except ScaleError as e:
            extra = {"gyro_check": str(e)}
        else:
            aligned = q["angle_to_nominal_deg"] > realign_deg
            R = R_ca if aligned else CAMERA_FROM_A
            extra = {"gyro_angle_deg": q["angle_to_nominal_deg"], "gyro_aligned": aligned}
    est = imu_scale(T_c1_ct, times, imu.accel, imu.t_accel, R_camera_accel=R, **kwargs)
    return ScaleEstimate(est.scale, est.method, {**est.quality, **extra})
