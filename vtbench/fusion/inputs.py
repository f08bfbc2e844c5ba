"""The prediction input ``U_t`` of eq. 7: the average motion of the fingers in contact.

Per hand sample, each finger with sensors in contact at this sample and the previous one gives
one point, the centroid of those sensors (so a finger counts once, however many of its pads
touch: "the average movement of the fingers", not of the sensors). Between the two samples:

- ``dt`` (eq. 7's translation ``dt_t``): the mean displacement of the finger points;
- ``dR`` (eq. 7's rotation ``dq_t``): the rotation that best maps the finger points at the
  previous sample onto the current ones about their centroid (Kabsch, via
  ``scipy.spatial.transform.Rotation.align_vectors``). Two fingers fix it up to the rotation
  about the line between them (the smallest rotation turning one segment into the other is
  taken); one finger gives no rotation.

``FingerMotion.dT`` is the rigid motion ``p -> dR (p - c) + c + dt`` of the finger points
(``c`` their centroid at the previous sample), in the wrist frame.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vtbench import pose
from vtbench.fusion.ekf import FingerMotion, ray_sensitivity
from vtbench.groundtruth.io import load_detections
from vtbench.hand.reflex import ReflexHand
from vtbench.io.trial import N_FINGER_SENSORS, N_FINGERS, HandStream, TagSpec
from vtbench.render.tags import tag_corners
from vtbench.tactile.estimator import process_noise_scale
from vtbench.vision.detector import pnp_covariance
from vtbench.vision.estimator import camera_poses
from vtbench.vision.params import VisionParams

MODEL_SCALE_POINTS = 400  # surface samples for the scale sensitivity (a first-order quantity)


def finger_points(positions: NDArray[np.float64], contact: NDArray[np.bool_]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Per-finger contact centroids at consecutive samples, over the sensors of each finger in
    contact at both. ``positions`` (N, 38, 3) wrist frame, ``contact`` (N, 38). Returns
    ``prev`` (N, 3, 3), ``cur`` (N, 3, 3) (finger points at k-1 and k, NaN where unused) and
    ``used`` (N, 3); row 0 has no previous sample (nothing used)."""
    n = len(positions)
    prev = np.full((n, N_FINGERS, 3), np.nan)
    cur = np.full((n, N_FINGERS, 3), np.nan)
    used = np.zeros((n, N_FINGERS), bool)
    if n < 2:
        return prev, cur, used
    both = contact[1:] & contact[:-1]  # (N-1, 38)
    for f in range(N_FINGERS):
        s = slice(f * N_FINGER_SENSORS, (f + 1) * N_FINGER_SENSORS)
        m = both[:, s]  # (N-1, 9)
        cnt = m.sum(axis=1)
        has = cnt > 0
        w = m[has][..., None] / cnt[has, None, None]
        prev[1:, f][has] = (positions[:-1, s][has] * w).sum(axis=1)
        cur[1:, f][has] = (positions[1:, s][has] * w).sum(axis=1)
        used[1:, f] = has
    return prev, cur, used


def rigid_motion(prev: NDArray[np.float64], cur: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The motion of M >= 1 points ``prev`` (M, 3) -> ``cur`` (M, 3), each point weighted once:
    ``(dR (3, 3), dt (3,) mean displacement, c (3,) centroid of prev)``."""
    c0 = prev.mean(axis=0)
    c1 = cur.mean(axis=0)
    dR = np.eye(3)
    if len(prev) >= 2:
        a = cur - c1
        b = prev - c0
        keep = np.linalg.norm(b, axis=1) > 1e-9
        if keep.sum() >= 1:
            with warnings.catch_warnings():  # two points: the rotation about their line is free
                warnings.simplefilter("ignore", UserWarning)
                if len(prev) == 2:
                    r, _ = Rotation.align_vectors(a[:1], b[:1])
                else:
                    r, _ = Rotation.align_vectors(a[keep], b[keep])
            dR = r.as_matrix()
    return dR, c1 - c0, c0


def motion_from_points(t_ns: NDArray[np.int64], prev: NDArray[np.float64], cur: NDArray[np.float64],
                       used: NDArray[np.bool_]) -> FingerMotion:
    """``U_t`` per sample from per-finger points (see :func:`finger_points`)."""
    n = len(t_ns)
    dT = np.repeat(np.eye(4)[None], n, axis=0)
    dt = np.zeros((n, 3))
    for k in np.flatnonzero(used.any(axis=1)):
        u = used[k]
        dR, d, c0 = rigid_motion(prev[k][u], cur[k][u])
        dT[k, :3, :3] = dR
        dT[k, :3, 3] = c0 + d - dR @ c0
        dt[k] = d
    return FingerMotion(t_ns=np.asarray(t_ns, np.int64).copy(), dT=dT, dt=dt)


def finger_motion(hand_stream: HandStream, hand=None) -> FingerMotion:  # hand: ReflexHand
    """``U_t`` per hand sample of a hand stream: the rigid motion of the fingers in contact
    (eq. 7), averaged per finger."""
    hand = hand or ReflexHand()
    pos, _ = hand.sensors_batch(hand_stream.preshape, hand_stream.proximal, hand_stream.distal)
    prev, cur, used = finger_points(pos, np.asarray(hand_stream.contact, bool))
    return motion_from_points(hand_stream.t_ns, prev, cur, used)


# -- the adaptive fusion's measurement covariances ----------------------------------------------


def _sym(P: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def hand_tag_covariance(trial, gt, *, min_sigma_px: float = 0.1) -> NDArray[np.float64]:  # Trial, GroundTruth
    """Covariance (F, 6, 6) of the hand pose ``T_cam_wrist`` of every frame (camera-frame
    tangent ``T [+] delta``; NaN where the hand tags were not used): the Gauss-Newton covariance
    of one PnP over the corners of the frame's reliable hand tags (their layout in the wrist
    frame), ``sigma^2 (J^T J)^-1``, with the corner noise ``sigma^2 = sum r^2 / (2M - 6)`` from
    the M corners' reprojection residuals (at least ``min_sigma_px``)."""
    F = len(gt.frame_t_ns)
    out = np.full((F, 6, 6), np.nan)
    det = load_detections(trial)
    specs = {t.id: t for t in trial.meta.tags if t.mount == "hand"}
    rel = det["reliable"].astype(str).str.lower().isin(("true", "1"))
    det = det[(det["mount"] == "hand") & rel & det["tag_id"].isin(list(specs))]
    K = np.asarray(trial.meta.camera.K, float)
    dist = np.asarray(trial.meta.camera.dist, float)
    exact = VisionParams(cov_inflation=1.0, sigma_floor_m=0.0, sigma_floor_rad=0.0)
    ok = np.all(np.isfinite(gt.T_cam_wrist.reshape(F, -1)), axis=1)
    for frame, g in det.groupby("frame"):
        f = int(frame)
        if not (0 <= f < F and ok[f]):
            continue
        X = np.concatenate([pose.apply(specs[int(i)].T_mount_tag, tag_corners(specs[int(i)].size_m)) for i in g["tag_id"]])
        m = len(X)
        r = g["reproj_err_px"].to_numpy(float)
        s2 = max(float(np.sum(4 * r**2)) / max(2 * m - 6, 1), min_sigma_px**2)
        out[f] = pnp_covariance(gt.T_cam_wrist[f], X, K, dist, float(np.sqrt(s2)), exact)
    return out


def vision_wrist_covariance(vision, T_cam_wrist: NDArray[np.float64], cov_cam_wrist: NDArray[np.float64],
                            *, scale_sigma: float = 0.0) -> NDArray[np.float64]:  # vision: EstimateTrack
    """The covariance (N, 6, 6) of each vision pose in the wrist frame, ``T_wrist_object =
    inv(T_cam_wrist) T_cam_object``, with both poses' errors propagated (first order, tangent
    ``T [+] delta`` of ``vtbench.pose``): ``B C_obj B^T + J C_wrist J^T``, ``B = blockdiag(R_wc,
    R_wc)``, ``J = [[-R_wc, R_wc [t_co - t_cw]x], [0, -R_wc]]`` (a hand-tag rotation error swings
    the object by the lever arm between them). ``C_obj`` is the track's own covariance (stored in
    the wrist frame, ``B C_obj B^T``); ``T_cam_wrist``/``cov_cam_wrist`` (N, ...) are the hand
    poses and their camera-frame covariances at the vision rows. ``scale_sigma`` adds the
    unknown model scale (relative sigma): the object moves along the camera ray,
    ``scale_sigma^2 v v^T``, ``v = R_wc t_co``. NaN rows where a part is unknown."""
    n = len(vision)
    out = np.array(vision.cov, dtype=float, copy=True)
    T_co, cam_ok = camera_poses(vision)
    for i in range(n):
        if not (vision.valid[i] and cam_ok[i] and np.all(np.isfinite(out[i]))):
            out[i] = np.nan
            continue
        R_wc = T_cam_wrist[i, :3, :3].T
        C = out[i]
        if np.all(np.isfinite(cov_cam_wrist[i])):
            lever = T_co[i, :3, 3] - T_cam_wrist[i, :3, 3]
            Lx = np.array([[0, -lever[2], lever[1]], [lever[2], 0, -lever[0]], [-lever[1], lever[0], 0]])
            J = np.zeros((6, 6))
            J[:3, :3] = -R_wc
            J[:3, 3:] = R_wc @ Lx
            J[3:, 3:] = -R_wc
            C = C + J @ cov_cam_wrist[i] @ J.T
        else:
            C = np.full((6, 6), np.nan)
        if scale_sigma > 0:
            v = R_wc @ T_co[i, :3, 3]
            C[:3, :3] = C[:3, :3] + scale_sigma**2 * np.outer(v, v)
        out[i] = _sym(C)
    return out


def hand_tag_mount_jacobian(T_wrist_tags: NDArray[np.float64], sigmas: NDArray[np.float64]
                            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """How the hand tags' mount errors move the hand pose. Each tag ``k`` sits off its declared
    ``T_wrist_tag`` by a shift ``s`` in its plane and a turn ``a`` about its normal ``n``
    through its centre ``p``; the hand pose from the tags is off by the mean of their motions,
    and every vision pose ``T_wrist_object`` by the inverse, ``beta = [-s + a n x p; -a n]`` (a
    rigid motion about the wrist origin, tangent of ``vtbench.pose``: an object at ``t`` moves
    by ``H_beta(t) beta``, :func:`vtbench.pose.frame_motion_jacobian`). ``T_wrist_tags`` (K, 4, 4), ``sigmas``
    (K, 2): each tag's (shift m, turn rad) 1 sigma. Returns ``J`` (6, M), ``beta = J m``, and
    the variances (M,) of the mount parameters ``m``, one per (tag, axis) with a sigma > 0
    (shift along the tag's x, its y, turn)."""
    cols: list[NDArray[np.float64]] = []
    var: list[float] = []
    K = len(T_wrist_tags)
    for Tt, (s_sig, a_sig) in zip(np.asarray(T_wrist_tags, float), np.asarray(sigmas, float)):
        R, p = Tt[:3, :3], Tt[:3, 3]
        nrm = R[:, 2]
        if s_sig > 0:
            for ax in (0, 1):
                cols.append(np.r_[-R[:, ax], 0.0, 0.0, 0.0] / K)
                var.append(float(s_sig) ** 2)
        if a_sig > 0:
            cols.append(np.r_[np.cross(nrm, p), -nrm] / K)
            var.append(float(a_sig) ** 2)
    J = np.array(cols, float).T.reshape(6, len(cols))
    return J, np.array(var, float)


def hand_tag_mount_covariance(vision, T_wrist_tags: NDArray[np.float64], sigmas: NDArray[np.float64]
                              ) -> NDArray[np.float64]:  # vision: EstimateTrack
    """The covariance (N, 6, 6) the hand tags' mount errors add to each vision pose in the
    wrist frame, ``H_beta(t) J diag(var) J^T H_beta(t)^T`` (:func:`hand_tag_mount_jacobian`;
    ``t`` the object's position; zeros where a row has no pose). One offset shared by every
    frame: the adaptive fusion carries it as a state instead (``hand_tag_bias_state``); this is
    its per-frame form."""
    n_rows = len(vision)
    J, var = hand_tag_mount_jacobian(T_wrist_tags, sigmas)
    out = np.zeros((n_rows, 6, 6))
    if not var.size:
        return out
    t = np.asarray(vision.T_wrist_object, float)[:, :3, 3]
    ok = np.all(np.isfinite(t), axis=1)
    HJ = pose.frame_motion_jacobian(t[ok]) @ J  # (n, 6, M)
    out[ok] = np.einsum("nim,m,njm->nij", HJ, var, HJ)
    return _sym(out)


def tactile_covariances(tactile, mode: str, *, init_sigma: tuple[float, float], process_sigma: tuple[float, float],
                        inflation: float = 1.0, process_interval_s: float | None = None
                        ) -> NDArray[np.float64]:  # tactile: EstimateTrack
    """The tactile measurement covariance (N, 6, 6) for the adaptive fusion (NaN where none).

    - ``posterior``: the particle filter's posterior covariance ``P_k`` as it is;
    - ``divided``: the information the step's contacts added, the filter's prior divided out:
      ``I_k = P_k^-1 - (P_(k-1) + Q)^-1`` (``Q`` its process noise, ``P_(k-1)`` at the first
      step the initial spread around the vision prior ``init_sigma``), the negative part (Monte
      Carlo noise) dropped in coordinates whitened by ``P_k``; returned as ``I_k^-1`` (a huge
      variance along directions the contacts do not observe);
    - ``inflated``: ``inflation * P_k`` (``inflation`` = the autocorrelation time of the
      tactile error in samples: successive posteriors share their error).

    ``init_sigma``/``process_sigma`` = (metres, radians) of the particle filter; with
    ``process_interval_s`` the process sigmas are per that much hand time and each step's ``Q``
    is scaled by its own interval (as the filter does, ``TactileParams.process_interval_s``),
    without it ``Q`` is per row."""
    P = np.asarray(tactile.cov, float)
    n = len(P)
    out = np.full((n, 6, 6), np.nan)
    fin = np.array([np.all(np.isfinite(P[k])) for k in range(n)], bool)
    if mode == "posterior":
        out[fin] = P[fin]
        return out
    if mode == "inflated":
        out[fin] = P[fin] * float(inflation)
        return out
    if mode != "divided":
        raise ValueError(f"unknown tactile covariance mode {mode!r}")
    Q = np.diag([process_sigma[0] ** 2] * 3 + [process_sigma[1] ** 2] * 3)
    if process_interval_s is None:
        q_scale = np.ones(n)
    else:
        q_scale = process_noise_scale(np.asarray(tactile.t_ns, np.int64), process_interval_s) ** 2
    P0 = np.diag([init_sigma[0] ** 2] * 3 + [init_sigma[1] ** 2] * 3)
    prev = None
    for k in range(n):
        if not fin[k]:
            prev = None
            continue
        prior = P0 if prev is None else prev + q_scale[k] * Q
        prev = P[k]
        d = np.sqrt(np.clip(np.diag(P[k]), 1e-30, None))
        Pk = P[k] / np.outer(d, d)
        Pp = prior / np.outer(d, d)
        try:
            Iw = np.linalg.inv(Pk) - np.linalg.inv(Pp)
        except np.linalg.LinAlgError:
            continue
        w, V = np.linalg.eigh(_sym(Iw))
        w = np.maximum(w, 1e-12)
        Rw = (V / w) @ V.T
        out[k] = _sym(Rw * np.outer(d, d))
    return out


def with_hand_pose_covariance(vision, gt, hand_cov: NDArray[np.float64]):  # EstimateTrack, GroundTruth -> EstimateTrack
    """The vision track with its wrist-frame covariance completed by the hand pose's
    (:func:`vision_wrist_covariance`; ``hand_cov`` (F, 6, 6) from :func:`hand_tag_covariance`).
    Marked with the extra column ``cov_hand`` = 1, so applying it twice changes nothing."""
    from dataclasses import replace

    if "cov_hand" in vision.extra or len(vision) == 0:
        return vision
    idx = np.searchsorted(gt.frame_t_ns, vision.t_ns)
    idx = np.clip(idx, 0, len(gt.frame_t_ns) - 1)
    same = gt.frame_t_ns[idx] == vision.t_ns
    T_cw = np.where(same[:, None, None], gt.T_cam_wrist[idx], np.nan)
    C_cw = np.where(same[:, None, None], hand_cov[idx], np.nan)
    cov = vision_wrist_covariance(vision, T_cw, C_cw)
    return replace(vision, cov=cov, extra={**vision.extra, "cov_hand": np.ones(len(vision))})


def hand_tag_mount_sigmas(hand_tags: list[TagSpec], override: list[float] | None) -> NDArray[np.float64]:
    """Per hand tag (K, 2): its mount's 1 sigma (shift m, turn rad), the layout's declared
    ``mount_sigma_m`` / ``mount_sigma_deg``, or ``override`` (the fusion's
    ``hand_tag_mount_sigma``) for every tag."""
    if override is not None:
        return np.tile(np.asarray(override, float), (len(hand_tags), 1)).reshape(-1, 2)
    return np.array([[t.mount_sigma_m, np.radians(t.mount_sigma_deg)] for t in hand_tags], float).reshape(-1, 2)


def scale_sensitivities(vision, fparams, obj, K: NDArray[np.float64] | None) -> NDArray[np.float64]:  # ObjectModel
    """How each vision pose moves per relative error of the model's scale (N, 6, k): per model
    axis (:func:`model_scale_jacobians`, k = 3) with ``fparams.model_scale_per_axis`` and a
    model and camera matrix, else isotropic along the camera ray (k = 1)."""
    if fparams.model_scale_per_axis and obj is not None and K is not None:
        pts, nrm = obj.sample_surface(MODEL_SCALE_POINTS, seed=0)
        return model_scale_jacobians(vision, pts, nrm, K)
    return ray_sensitivity(vision)


def _hand_mounts(hand_tags: list[TagSpec], fparams) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The hand tags' declared poses (K, 4, 4) and mount sigmas (K, 2, :func:`hand_tag_mount_sigmas`)."""
    T_tags = np.array([t.T_mount_tag for t in hand_tags], float).reshape(-1, 4, 4)
    return T_tags, hand_tag_mount_sigmas(hand_tags, fparams.hand_tag_mount_sigma)


def adaptive_inputs(vision, tactile, fparams, tparams, hand_tags: list[TagSpec] | None = None, obj=None,
                    K: NDArray[np.float64] | None = None
                    ) -> dict[str, Any]:  # EstimateTrack x2, FusionParams, TactileParams, ObjectModel
    """Keyword arguments of :func:`vtbench.fusion.ekf.fuse` for the adaptive variant: the hand
    tags' mount errors (``hand_tags`` the layout's hand tags, sigmas from
    :func:`hand_tag_mount_sigmas`) as states (``hand_mount``) or, without
    ``hand_tag_bias_state``, added to each vision covariance (:func:`hand_tag_mount_covariance`),
    the model-scale sensitivities of ``obj`` seen through camera matrix ``K``
    (:func:`scale_sensitivities`), and the tactile
    measurement covariance chosen by ``fparams.tactile_cov`` (see :func:`tactile_covariances`)."""
    out: dict[str, Any] = {}
    if fparams.model_scale_sigma > 0 and len(vision):
        out["scale_sens"] = scale_sensitivities(vision, fparams, obj, K)
    T_tags, sigmas = _hand_mounts(hand_tags or [], fparams)
    if len(vision) and np.any(sigmas > 0):
        if fparams.hand_tag_bias_state:
            out["hand_mount"] = hand_tag_mount_jacobian(T_tags, sigmas)
        else:
            out["vision_cov"] = np.asarray(vision.cov, float) + hand_tag_mount_covariance(vision, T_tags, sigmas)
    if fparams.tactile_update == "ci" or len(tactile) == 0:
        return out
    out["tactile_cov"] = tactile_covariances(
        tactile, fparams.tactile_cov, init_sigma=(tparams.init_sigma_t, tparams.init_sigma_r),
        process_sigma=(tparams.process_sigma_t, tparams.process_sigma_r), inflation=fparams.tactile_inflation,
        process_interval_s=tparams.process_interval_s)
    return out


def model_scale_jacobians(vision, points: NDArray[np.float64], normals: NDArray[np.float64],
                          K: NDArray[np.float64]) -> NDArray[np.float64]:  # vision: EstimateTrack
    """How a model that is off in scale along each of its axes moves each vision pose: ``S``
    (N, 6, 3), wrist-frame tangent per relative scale error ``(s_x, s_y, s_z)`` of the real
    object against its model (NaN where a row has no camera pose). A monocular pose fits the
    model to the image of the real object: with the real points at ``R diag(1 + s) X + t``, the
    least-squares pose of the model moves by ``xi = (A^T A)^-1 A^T B s`` (Gauss-Newton over the
    model's surface ``points`` (M, 3) facing the camera, ``normals`` (M, 3); ``A`` the image
    Jacobian of the pose, ``B`` that of the scales; camera matrix ``K`` (3, 3)), then rotated
    into the wrist frame. An isotropic error moves the pose along the camera ray (``-s t``);
    an anisotropic one also turns it, which the ray alone does not hold."""
    out = np.full((len(vision), 6, 3), np.nan)
    try:
        T_co, ok = camera_poses(vision)
    except (KeyError, ValueError):
        return out
    rows = np.flatnonzero(ok & np.asarray(vision.valid, bool))
    X, nrm = np.asarray(points, float), np.asarray(normals, float)
    f = np.array([K[0, 0], K[1, 1]], float)
    for chunk in np.array_split(rows, max(1, -(-len(rows) // 256))):  # memory flat in trial length
        if not len(chunk):
            continue
        R, t = T_co[chunk, :3, :3], T_co[chunk, :3, 3]
        P = np.einsum("nij,mj->nmi", R, X) + t[:, None]  # (n, M, 3) camera frame
        w = ((np.einsum("nij,mj,nmi->nm", R, nrm, -P) > 0) & (P[..., 2] > 1e-3)).astype(float)
        z = np.where(P[..., 2] > 1e-3, P[..., 2], 1.0)
        du = np.zeros(P.shape[:2] + (2, 3))  # d(u, v) / dP
        du[..., 0, 0], du[..., 1, 1] = f[0] / z, f[1] / z
        du[..., :, 2] = -f * P[..., :2] / z[..., None] ** 2
        dP = np.zeros(P.shape[:2] + (3, 6))  # dP / d[dt, dw] (rotation on the left, about the camera origin)
        dP[..., :, :3] = np.eye(3)
        dP[..., 0, 4], dP[..., 0, 5], dP[..., 1, 5] = P[..., 2], -P[..., 1], P[..., 0]
        dP[..., 1, 3], dP[..., 2, 3], dP[..., 2, 4] = -P[..., 2], P[..., 1], -P[..., 0]
        A = ((du @ dP) * w[..., None, None]).reshape(len(chunk), -1, 6)  # (n, 2M, 6), hidden points 0
        B = (du @ (R[:, None] * X[None, :, None, :])).reshape(len(chunk), -1, 3)  # dP/ds_k = R[:, k] X_k
        At = np.swapaxes(A, 1, 2)
        AtA, AtB = At @ A, At @ B
        good = (w.sum(axis=1) >= 4) & (np.linalg.cond(AtA) < 1e12)
        xi = np.linalg.solve(AtA[good], AtB[good])  # (g, 6, 3) camera frame
        R_wc = vision.T_wrist_object[chunk[good], :3, :3] @ np.swapaxes(R[good], 1, 2)
        # the rotation is about the camera origin; vtbench's tangent turns about the object's
        # position, so the translation picks up w x t (camera frame); then both into the wrist frame
        xi_t = xi[:, :3] + np.cross(np.swapaxes(xi[:, 3:], 1, 2), t[good][:, None]).swapaxes(1, 2)
        out[chunk[good], :3], out[chunk[good], 3:] = R_wc @ xi_t, R_wc @ xi[:, 3:]
    return out


def vision_offset_covariance(vision, fparams, hand_tags: list[TagSpec], obj, K: NDArray[np.float64]
                             ) -> NDArray[np.float64]:  # EstimateTrack, FusionParams, ObjectModel
    """The covariance (N, 6, 6) of the offsets the adaptive fusion carries as states for vision,
    at their prior, per vision row: the model's scale error (``model_scale_sigma^2 S S^T``, per
    axis or along the ray as ``fparams`` says) and the hand tags' mount errors
    (:func:`hand_tag_mount_covariance`); zeros where a row has neither. Added to vision's own
    covariance it is what the fusion assumes of a vision pose's error before touch."""
    out = np.zeros((len(vision), 6, 6))
    if not len(vision):
        return out
    sig = fparams.model_scale_sigma
    if sig > 0:
        S = scale_sensitivities(vision, fparams, obj, K)
        ok = np.all(np.isfinite(S), axis=(1, 2))
        out[ok] += sig**2 * S[ok] @ np.swapaxes(S[ok], 1, 2)
    out += hand_tag_mount_covariance(vision, *_hand_mounts(hand_tags, fparams))
    return _sym(out)
