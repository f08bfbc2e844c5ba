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

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vtbench import pose
from vtbench.fusion.ekf import FingerMotion
from vtbench.groundtruth.io import load_detections
from vtbench.hand.reflex import ReflexHand
from vtbench.io.trial import N_FINGER_SENSORS, N_FINGERS, HandStream
from vtbench.render.tags import tag_corners
from vtbench.vision.detector import pnp_covariance
from vtbench.vision.estimator import camera_poses
from vtbench.vision.params import VisionParams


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


def hand_tag_mount_covariance(vision, T_wrist_tags: NDArray[np.float64], shift_sigma_m: float,
                              rot_sigma_rad: float) -> NDArray[np.float64]:  # vision: EstimateTrack
    """The covariance (N, 6, 6) a hand tag glued off its declared pose adds to each vision pose
    in the wrist frame (zeros where a row has no pose). A tag sits off ``T_wrist_tag`` by a
    shift ``s`` in its own plane (1 sigma ``shift_sigma_m`` per in-plane axis) and a turn ``a``
    about its normal ``n`` (1 sigma ``rot_sigma_rad``): the hand pose from it is off by that
    motion, and every vision pose reaches the wrist through it, so ``delta = [-s + [t - p]x n a;
    -n a]`` (``t`` the object's position, ``p`` the tag's, wrist frame; tangent of
    ``vtbench.pose``). ``T_wrist_tags`` (K, 4, 4): the hand tags; their independent errors are
    averaged by the hand pose's PnP over all of them, approximated as the mean of their
    covariances over K."""
    n_rows = len(vision)
    out = np.zeros((n_rows, 6, 6))
    if len(T_wrist_tags) == 0 or (shift_sigma_m <= 0 and rot_sigma_rad <= 0):
        return out
    t = np.asarray(vision.T_wrist_object, float)[:, :3, 3]
    for Tt in np.asarray(T_wrist_tags, float):
        R, p = Tt[:3, :3], Tt[:3, 3]
        nrm = R[:, 2]
        Cs = shift_sigma_m**2 * (R[:, :2] @ R[:, :2].T)  # in-plane shift
        lever = np.cross(t - p, nrm)  # [t - p]x n, (N, 3)
        J_a = np.concatenate([lever, np.repeat(-nrm[None], n_rows, 0)], axis=1)  # (N, 6)
        C = rot_sigma_rad**2 * np.einsum("ni,nj->nij", J_a, J_a)
        C[:, :3, :3] += Cs
        out += C
    out /= len(T_wrist_tags) ** 2  # mean of K independent errors: variance / K, summed K times
    out[~np.all(np.isfinite(t), axis=1)] = 0.0
    return _sym(out)


def tactile_covariances(tactile, mode: str, *, init_sigma: tuple[float, float], process_sigma: tuple[float, float],
                        inflation: float = 1.0) -> NDArray[np.float64]:  # tactile: EstimateTrack
    """The tactile measurement covariance (N, 6, 6) for the adaptive fusion (NaN where none).

    - ``posterior``: the particle filter's posterior covariance ``P_k`` as it is;
    - ``divided``: the information the step's contacts added, the filter's prior divided out:
      ``I_k = P_k^-1 - (P_(k-1) + Q)^-1`` (``Q`` its process noise, ``P_(k-1)`` at the first
      step the initial spread around the vision prior ``init_sigma``), the negative part (Monte
      Carlo noise) dropped in coordinates whitened by ``P_k``; returned as ``I_k^-1`` (a huge
      variance along directions the contacts do not observe);
    - ``inflated``: ``inflation * P_k`` (``inflation`` = the autocorrelation time of the
      tactile error in samples: successive posteriors share their error).

    ``init_sigma``/``process_sigma`` = (metres, radians) of the particle filter."""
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
    P0 = np.diag([init_sigma[0] ** 2] * 3 + [init_sigma[1] ** 2] * 3)
    prev = None
    for k in range(n):
        if not fin[k]:
            prev = None
            continue
        prior = P0 if prev is None else prev + Q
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


def adaptive_inputs(vision, tactile, fparams, tparams, T_wrist_tags: NDArray[np.float64] | None = None
                    ) -> dict[str, NDArray[np.float64]]:  # EstimateTrack x2, FusionParams, TactileParams
    """Keyword arguments of :func:`vtbench.fusion.ekf.fuse` for the adaptive variant: the vision
    covariance plus the hand tags' mount uncertainty (:func:`hand_tag_mount_covariance`,
    ``fparams.hand_tag_mount_sigma``; ``T_wrist_tags`` (K, 4, 4) the hand tags), and the tactile
    measurement covariance chosen by ``fparams.tactile_cov`` (see :func:`tactile_covariances`)."""
    out: dict[str, NDArray[np.float64]] = {}
    shift, rot = fparams.hand_tag_mount_sigma
    if len(vision) and T_wrist_tags is not None and len(T_wrist_tags) and (shift > 0 or rot > 0):
        out["vision_cov"] = np.asarray(vision.cov, float) + hand_tag_mount_covariance(vision, T_wrist_tags, shift, rot)
    if fparams.tactile_update == "ci" or len(tactile) == 0:
        return out
    out["tactile_cov"] = tactile_covariances(
        tactile, fparams.tactile_cov, init_sigma=(tparams.init_sigma_t, tparams.init_sigma_r),
        process_sigma=(tparams.process_sigma_t, tparams.process_sigma_r), inflation=fparams.tactile_inflation)
    return out
