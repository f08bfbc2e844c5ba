"""Object detector: SIFT matching to the feature model and RANSAC PnP (paper section 2.1).

It needs no previous pose: SIFT keypoints of the frame (optionally restricted to a mask or a
region of interest) are matched to the model descriptors with FLANN and Lowe's ratio test,
``cv2.solvePnPRansac`` (with the lens distortion) gives the 6-DOF pose from the 2D-3D matches,
and Levenberg-Marquardt refinement on the inliers polishes it. The inlier count and the
reprojection error give the confidence; a frame where the evidence is too weak gives ``None``
("no pose"), never a guess.

"Too weak" is decided by an a-contrario test (Moisan & Stival, "A probabilistic criterion to
detect rigid point matches between two images", IJCV 2004: ORSA) rather than by an inlier
count tuned on one object: under the null hypothesis that the matches are unrelated to the
object, a match lands within the RANSAC threshold ``r`` of its model point's projection with
probability ``p0 = pi r^2 / A`` (A: the searched image area), and the number of false alarms
``NFA(k) = n_cand (M - 4) C(M, k) C(k, 4) p0^(k - 4)`` bounds the expected number of poses
that ``k`` of the ``M`` matches would support by chance. A detection needs
``NFA <= max_false_detections``; :func:`inliers_needed` gives the smallest such ``k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vtbench import pose
from vtbench.io.trial import CameraInfo
from vtbench.vision.features import FeatureModel, make_sift
from vtbench.vision.params import VisionParams


@dataclass
class Detection:
    """A detected pose. ``T_cam_object`` (4, 4); ``cov`` (6, 6) in the camera-frame tangent
    space ``[t, rotvec]`` of ``docs/conventions.md``; ``inlier_uv`` (M, 2) pixels."""

    T_cam_object: NDArray[np.float64]
    n_inliers: int
    n_matches: int
    n_keypoints: int
    rmse_px: float
    confidence: float
    cov: NDArray[np.float64]
    inlier_uv: NDArray[np.float64]


N_SAMPLE = 4  # AP3P's minimal sample (3 points + 1 to pick the solution)


def log10_nfa(n_matches: int, k: int, p0: float, n_candidates: int = 1) -> float:
    """log10 of the number of false alarms of a pose supported by ``k`` of ``n_matches`` matches
    (module docstring), ``p0`` the chance that a random match is an inlier of a given pose."""
    from scipy.special import gammaln

    M, k = int(n_matches), int(k)
    if k <= N_SAMPLE or M <= N_SAMPLE or k > M:
        return float("inf")

    def log_c(n: int, r: int) -> float:
        return float(gammaln(n + 1) - gammaln(r + 1) - gammaln(n - r + 1))

    ln = (np.log(max(1, n_candidates) * (M - N_SAMPLE)) + log_c(M, k) + log_c(k, N_SAMPLE)
          + (k - N_SAMPLE) * np.log(min(1.0, max(p0, 1e-300))))
    return float(ln / np.log(10.0))


def inliers_needed(n_matches: int, area_px: float, params: VisionParams, n_candidates: int = 4) -> int:
    """Fewest distinct inliers for which a pose from ``n_matches`` ratio-test matches searched
    in ``area_px`` pixels passes the a-contrario test (at least ``params.min_inliers``);
    ``n_matches + 1`` if no count can."""
    p0 = np.pi * float(params.ransac_reproj_px) ** 2 / max(float(area_px), 1.0)
    limit = np.log10(float(params.max_false_detections))
    for k in range(max(int(params.min_inliers), N_SAMPLE + 1), int(n_matches) + 1):
        if log10_nfa(n_matches, k, p0, n_candidates) <= limit:
            return k
    return int(n_matches) + 1


def project(T_cam_obj: NDArray[np.float64], X_obj: NDArray[np.float64], K: NDArray[np.float64],
            dist: NDArray[np.float64]) -> NDArray[np.float64]:
    """Project object-frame points (N, 3) with OpenCV's model (distortion included) -> (N, 2)."""
    import cv2

    rvec, _ = cv2.Rodrigues(T_cam_obj[:3, :3])
    uv, _ = cv2.projectPoints(np.asarray(X_obj, np.float64).reshape(-1, 1, 3), rvec, T_cam_obj[:3, 3].copy(), K, dist)
    return uv.reshape(-1, 2)


def projection_jacobian(T_cam_obj: NDArray[np.float64], X_obj: NDArray[np.float64], K: NDArray[np.float64],
                        dist: NDArray[np.float64]) -> NDArray[np.float64]:
    """Jacobian (2N, 6) of the projections (px, rows u0, v0, u1, ...) of the model points
    ``X_obj`` (N, 3, object frame, m) with respect to the camera-frame tangent ``T [+] delta``
    (``vtbench.pose.boxplus``: m, rad). ``T [+] delta`` moves a camera-frame point ``P = R X + t``
    to ``P + dt + w x (R X)``, so ``J = dp/dP [I, -[R X]x]`` with ``dp/dP`` (distortion included)
    OpenCV's own derivative with respect to the translation of points already in the camera
    frame (``cv2.projectPoints`` at the identity pose)."""
    import cv2

    X = np.asarray(X_obj, float).reshape(-1, 3)
    RX = X @ np.asarray(T_cam_obj, float)[:3, :3].T  # (N, 3)
    P = RX + np.asarray(T_cam_obj, float)[:3, 3]
    _, jac = cv2.projectPoints(P.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, dist)
    dp = jac[:, 3:6].reshape(-1, 2, 3)  # (N, 2, 3) d(u, v) / dP
    J = np.empty((len(X), 2, 6))
    J[:, :, :3] = dp
    J[:, :, 3:] = np.einsum("nij,njk->nik", dp, _neg_skew(RX))  # d(w x RX) / dw = -[RX]x
    return J.reshape(-1, 6)


def _neg_skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``-[v]x`` (N, 3, 3) for vectors ``v`` (N, 3): ``-[v]x w = w x v``."""
    S = np.zeros((len(v), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = v[:, 2], -v[:, 1], v[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = -v[:, 2], v[:, 1], -v[:, 0]
    return S


def pnp_covariance(
    T_cam_obj: NDArray[np.float64],
    X_obj: NDArray[np.float64],
    K: NDArray[np.float64],
    dist: NDArray[np.float64],
    sigma_px: float,
    params: VisionParams,
    max_points: int = 120,
) -> NDArray[np.float64]:
    """Gauss-Newton covariance (6, 6) of a PnP pose in the camera-frame tangent space
    ``T [+] delta`` (``vtbench.pose.boxplus``): ``inflation * sigma^2 (J^T J)^-1`` plus the
    standard-deviation floors, with J the Jacobian (2N, 6, closed form) of the projections of the
    model points ``X_obj`` (N, 3, object frame, m), each an independent measurement with image
    noise ``sigma_px`` (px); at most ``max_points`` of them, evenly subsampled."""
    X = np.asarray(X_obj, float)
    if len(X) > max_points:
        X = X[np.linspace(0, len(X) - 1, int(max_points)).astype(int)]
    J = projection_jacobian(T_cam_obj, X, K, dist)
    floor = np.diag([params.sigma_floor_m**2] * 3 + [params.sigma_floor_rad**2] * 3)
    try:
        info = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return np.diag([1.0] * 3 + [np.pi**2] * 3)
    return params.cov_inflation * sigma_px**2 * info + floor


class Detector:
    """SIFT + FLANN + RANSAC PnP detector of one object in frames of one camera."""

    def __init__(self, features: FeatureModel, camera: CameraInfo, params: VisionParams | None = None) -> None:
        self.features = features
        self.camera = camera
        self.params = params or VisionParams()
        self.K = np.asarray(camera.K, float)
        self.dist = np.asarray(camera.dist, float)
        self._sift = make_sift(self.params, self.params.frame_max_features)
        self._index = features.index(self.params)
        per_view = np.bincount(features.view) if len(features) else np.zeros(1)
        per_view = per_view[per_view > 0]
        #: distinct inliers at which the detection confidence saturates (see VisionParams)
        self.full_inliers = max(int(self.params.min_inliers),
                                int(round(self.params.full_inliers_share * float(np.median(per_view))))
                                if len(per_view) else 1)
        self.last_reason = ""
        """Why the last :meth:`detect` gave no pose ("" after a detection)."""
        self.last_inliers = 0
        """Distinct inliers of the last call's best candidate pose (0 if none was found)."""
        self.last_needed = 0
        """Distinct inliers the last call's acceptance test needed (0 if it never got there)."""

    def _fail(self, reason: str) -> Detection | None:
        """No detection, for ``reason`` (kept in ``last_reason``): always None."""
        self.last_reason = reason
        return None

    def keypoints(self, frame: NDArray[np.uint8], mask: NDArray[np.bool_] | None = None,
                  roi: tuple[int, int, int, int] | None = None) -> tuple[NDArray[np.float64], NDArray[np.float32] | None]:
        """SIFT keypoints (N, 2) and descriptors (N, 128) of ``frame`` (H, W, 3) BGR; ``mask``
        (H, W) keeps only keypoints where True; ``roi`` = (x0, y0, x1, y1) crops first."""
        import cv2

        gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        x0 = y0 = 0
        if roi is not None:
            x0, y0, x1, y1 = (int(v) for v in roi)
            x0, y0 = max(0, x0), max(0, y0)
            x1, y1 = min(gray.shape[1], x1), min(gray.shape[0], y1)
            if x1 - x0 < 16 or y1 - y0 < 16:
                return np.zeros((0, 2)), None
            gray = gray[y0:y1, x0:x1]
            if mask is not None:
                mask = mask[y0:y1, x0:x1]
        m8 = None if mask is None else (np.asarray(mask, bool).astype(np.uint8) * 255)
        kps, desc = self._sift.detectAndCompute(gray, m8)
        if desc is None or len(kps) == 0:
            return np.zeros((0, 2)), None
        uv = np.array([kp.pt for kp in kps], dtype=float)
        if m8 is not None and not m8.all():
            # a descriptor sees kp.size px around its keypoint: near the mask's edge it
            # describes what the mask hides (the hand, or an object that must not be matched)
            free = cv2.distanceTransform((m8 > 0).astype(np.uint8), cv2.DIST_L2, 3)
            px = np.clip(np.rint(uv).astype(int), 0, [gray.shape[1] - 1, gray.shape[0] - 1])
            keep = free[px[:, 1], px[:, 0]] >= 0.5 * np.array([kp.size for kp in kps])
            uv, desc = uv[keep], desc[keep]
            if len(uv) == 0:
                return np.zeros((0, 2)), None
        return uv + (x0, y0), desc

    def _predicted_spread(self, T: NDArray[np.float64], shape: tuple[int, int], mask: NDArray[np.bool_] | None,
                          roi: tuple[int, int, int, int] | None) -> float:
        """RMS spread (px) of the model features that pose ``T`` shows facing the camera
        (within ``max_view_angle_deg``) inside the searched pixels: where a true detection's
        inliers would lie. Text or a logo repeated in the clutter can match a small patch of
        the model consistently; its inliers then cover a small part of that spread."""
        P, N = self.features.points, self.features.normals
        if len(P) > 3000:
            sel = np.linspace(0, len(P) - 1, 3000).astype(int)
            P, N = P[sel], N[sel]
        c_obj = pose.invert(T)[:3, 3]
        v = c_obj - P
        cosang = np.einsum("ij,ij->i", v, N) / (np.linalg.norm(v, axis=1) + 1e-12)
        P = P[cosang > np.cos(np.radians(self.params.max_view_angle_deg))]
        if len(P) < 4:
            return 0.0
        uv = project(T, P, self.K, self.dist)
        H, W = shape
        x0, y0, x1, y1 = (0, 0, W, H) if roi is None else roi
        ok = (uv[:, 0] >= max(0, x0)) & (uv[:, 1] >= max(0, y0)) & (uv[:, 0] < min(W, x1)) & (uv[:, 1] < min(H, y1))
        uv = uv[ok]
        if mask is not None and len(uv):
            px = np.clip(np.rint(uv).astype(int), 0, [W - 1, H - 1])
            uv = uv[np.asarray(mask, bool)[px[:, 1], px[:, 0]]]
        if len(uv) < 4:
            return 0.0
        return float(np.sqrt(np.mean(np.sum((uv - uv.mean(axis=0)) ** 2, axis=1))))

    @staticmethod
    def _search_area(shape: tuple[int, int], mask: NDArray[np.bool_] | None,
                     roi: tuple[int, int, int, int] | None) -> float:
        """Pixels searched for keypoints (the frame, its ROI, the mask's True pixels in it)."""
        H, W = shape
        x0, y0, x1, y1 = (0, 0, W, H) if roi is None else (max(0, int(roi[0])), max(0, int(roi[1])),
                                                          min(W, int(roi[2])), min(H, int(roi[3])))
        if mask is not None:
            return float(np.count_nonzero(np.asarray(mask, bool)[y0:y1, x0:x1]))
        return float(max(0, x1 - x0) * max(0, y1 - y0))

    def match(self, desc: NDArray[np.float32]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Ratio-test matches: (query indices (M,), model indices (M,)). The second neighbour
        of the ratio test is the nearest descriptor of a *different* model point, so a point
        seen in several views does not fail its own test (a query whose neighbours all show
        one model point passes)."""
        p = self.params
        k = min(int(p.knn), len(self.features))
        idx, d2 = self._index.knnSearch(np.ascontiguousarray(desc, np.float32), k,
                                        params=dict(checks=int(p.flann_checks)))
        idx = idx.astype(np.int64).reshape(len(desc), k)
        dist = np.sqrt(np.maximum(d2.reshape(len(desc), k), 0.0))
        ok_row = idx[:, 0] >= 0
        P = self.features.points
        if k == 1:
            q = np.flatnonzero(ok_row)
            return q, idx[q, 0]
        far = np.linalg.norm(P[np.clip(idx[:, 1:], 0, None)] - P[np.clip(idx[:, :1], 0, None)], axis=2) > p.same_point_m
        far &= idx[:, 1:] >= 0
        has = far.any(axis=1)
        first = np.argmax(far, axis=1) + 1
        second = dist[np.arange(len(desc)), first]
        keep = ok_row & (~has | (dist[:, 0] < p.ratio * second))
        q = np.flatnonzero(keep)
        return q, idx[q, 0]

    def _polish(self, obj: NDArray[np.float64], img: NDArray[np.float64], rvec, tvec):
        """LM refinement on the inliers of a pose, re-selecting them twice. Returns (T (4, 4),
        inlier indices, reprojection errors of all matches (M,)) or None."""
        import cv2

        p = self.params
        T = pose.make(cv2.Rodrigues(np.asarray(rvec, float))[0], np.asarray(tvec, float).ravel())
        if not np.all(np.isfinite(T)):
            return None
        err = np.linalg.norm(project(T, obj, self.K, self.dist) - img, axis=1)
        inl = np.flatnonzero(err < p.ransac_reproj_px)
        rvec, tvec = np.asarray(rvec, float).reshape(3, 1), np.asarray(tvec, float).reshape(3, 1)
        for _ in range(2):
            if len(inl) < 6:
                return None
            rvec, tvec = cv2.solvePnPRefineLM(obj[inl].reshape(-1, 1, 3), img[inl].reshape(-1, 1, 2),
                                              self.K, self.dist, rvec, tvec)
            T = pose.make(cv2.Rodrigues(rvec)[0], tvec.ravel())
            err = np.linalg.norm(project(T, obj, self.K, self.dist) - img, axis=1)
            inl = np.flatnonzero(err < p.ransac_reproj_px)
        if len(inl) < 6:
            return None
        return T, inl, err

    def detect(self, frame: NDArray[np.uint8], mask: NDArray[np.bool_] | None = None,
               roi: tuple[int, int, int, int] | None = None, seed: int = 0) -> Detection | None:
        """Detect the object in ``frame`` (H, W, 3) BGR; None when not confident. ``seed``
        seeds OpenCV's RNG for RANSAC (same inputs and seed -> same pose)."""
        import cv2

        p = self.params
        self.last_inliers = self.last_needed = 0
        uv, desc = self.keypoints(frame, mask, roi)
        area = self._search_area(frame.shape[:2], mask, roi)
        if desc is None or len(uv) < p.min_inliers:
            return self._fail("too few keypoints")
        qi, mi = self.match(desc)
        n_matches = len(qi)
        if n_matches < p.min_inliers:
            return self._fail("too few ratio-test matches")
        img = uv[qi].astype(np.float64)
        obj = self.features.points[mi].astype(np.float64)
        cv2.setRNGSeed(int(seed) & 0x7FFFFFFF)
        # P3P-family minimal solver (AP3P): the 4-6 point EPnP/SQPnP samples break down on
        # the near-planar point sets of a box face and let RANSAC settle on a wrong pose
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            obj.reshape(-1, 1, 3), img.reshape(-1, 1, 2), self.K, self.dist,
            iterationsCount=int(p.ransac_iterations), reprojectionError=float(p.ransac_reproj_px),
            confidence=float(p.ransac_confidence), flags=cv2.SOLVEPNP_AP3P,
        )
        if not ok or inl is None or len(inl) < p.min_inliers:
            return self._fail(f"RANSAC found no consensus among {n_matches} matches")
        inl = inl.ravel()
        # Candidates: the RANSAC pose, SQPnP on its inliers and both IPPE solutions (the two
        # poses a near-planar point set, e.g. one face of a box seen from afar, cannot tell
        # apart well); each is refined, and the one explaining most matches best wins.
        cands = [(rvec, tvec)]
        o_in, i_in = obj[inl].reshape(-1, 1, 3), img[inl].reshape(-1, 1, 2)
        for flag in (cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_IPPE):
            try:
                n_sol, rvs, tvs, _ = cv2.solvePnPGeneric(o_in, i_in, self.K, self.dist, flags=flag)
            except cv2.error:
                continue
            cands += [(rvs[j], tvs[j]) for j in range(int(n_sol))]
        best = None
        for rv, tv in cands:
            polished = self._polish(obj, img, rv, tv)
            if polished is None:
                continue
            T_c, inl_c, err_c = polished
            score = (len(inl_c), -float(np.sqrt(np.mean(err_c[inl_c] ** 2))))
            if best is None or score > best[0]:
                best = (score, T_c, inl_c, err_c)
        if best is None:
            return self._fail("refinement lost the inliers")
        _, T, inl, err = best
        # a refinement may not cross the camera plane
        if not np.all(pose.apply(T, obj[inl])[:, 2] > 0):
            return self._fail("pose behind the camera")
        # the inlier model points must face the camera (a wrong pose often "sees" points from
        # behind or at grazing angles, where SIFT could never have matched them)
        c_obj = pose.invert(T)[:3, 3]
        X = self.features.points[mi[inl]]
        v_now = c_obj - X
        cosang = np.einsum("ij,ij->i", v_now, self.features.normals[mi[inl]]) / (np.linalg.norm(v_now, axis=1) + 1e-12)
        if np.mean(cosang > np.cos(np.radians(p.max_view_angle_deg))) < p.min_view_consistent:
            return self._fail(f"viewpoint inconsistent with the feature views ({len(inl)} inliers)")
        n_inl = len(inl)
        rmse = float(np.sqrt(np.mean(err[inl] ** 2)))
        spread = float(np.sqrt(np.mean(np.sum((img[inl] - img[inl].mean(axis=0)) ** 2, axis=1))))
        # distinct model points among the inliers (several keypoints may hit one point)
        distinct = len(np.unique(np.round(obj[inl] / max(p.same_point_m, 1e-6)).astype(np.int64), axis=0))
        needed = inliers_needed(n_matches, area, p, n_candidates=len(cands))
        self.last_inliers, self.last_needed = distinct, needed
        min_spread = max(p.min_spread_px, p.min_spread_fraction * self._predicted_spread(T, frame.shape[:2], mask, roi))
        if distinct < needed or n_inl < p.min_inlier_ratio * n_matches:
            return self._fail(f"best candidate {distinct} distinct inliers of {n_matches} matches, needed {needed}")
        if rmse > p.max_rmse_px or spread < min_spread:
            return self._fail(f"weak evidence: {distinct} distinct inliers of {n_matches} matches, "
                              f"rmse {rmse:.2f} px (max {p.max_rmse_px}), spread {spread:.0f} px (min {min_spread:.0f})")
        conf = min(1.0, distinct / self.full_inliers) * (1.0 - 0.5 * (rmse / p.max_rmse_px) ** 2)
        cov = pnp_covariance(T, obj[inl], self.K, self.dist, max(rmse, p.pixel_sigma_px), p)
        self.last_reason = ""
        return Detection(
            T_cam_object=T, n_inliers=n_inl, n_matches=n_matches, n_keypoints=len(uv), rmse_px=rmse,
            confidence=float(conf), cov=cov, inlier_uv=img[inl],
        )
