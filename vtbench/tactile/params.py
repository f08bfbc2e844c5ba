"""All parameters of the tactile particle filter in one config (section 2.2 of the paper).

The paper gives no numeric values for its sigmas; the defaults below are ours, chosen for the
ReFlex TakkTile hand (sensor pitch 7.9 mm) and documented in ``docs/tactile.md``. Load from a
TOML section / dict with :meth:`TactileParams.from_dict`; unknown keys are an error.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from vtbench.errors import VtbenchError

SDF_BACKENDS = ("grid", "open3d", "fcl")
#: the most particles a filter takes (the paper's 1000; the sweeps go to 5000): a larger count is a
#: typo, and 1e10 particles asked numpy for hundreds of GiB (an internal MemoryError)
MAX_PARTICLES = 1_000_000
COLLISION_METHODS = ("sdf", "fcl", "off")


@dataclass(frozen=True)
class TactileParams:
    """Particle-filter configuration. SI units (m, rad)."""

    n_particles: int = 1000
    """N_p of Algorithm 1."""
    sigma_nc: float = 0.002
    """sigma_nc of eq. 2 [m]: non-contact sensors, soft step of width sigma_nc at d = 0."""
    sigma_c: float = 0.003
    """sigma_c of eq. 3 [m]: contact sensors, Gaussian in the signed distance."""
    sigma_a: float = 0.35
    """sigma_a of eq. 4 [rad] (20 deg): angle between object inward normal and sensor normal."""
    init_sigma_t: float = 0.01
    """Std of the Gaussian around the prior position for the initial particles [m]."""
    init_sigma_r: float = 0.05
    """Std of the Gaussian rotation vector around the prior orientation [rad] (2.9 deg)."""
    process_sigma_t: float = 0.0005
    """Process noise on the translation [m] per ``process_interval_s`` of hand time (system
    model): a random walk, so a step of dt seconds gets ``sigma * sqrt(dt / process_interval_s)``
    and the spread grows with time, not with the number of samples (the same per second at
    20, 40 or 100 Hz, and a dropped sample's gap is covered)."""
    process_sigma_r: float = 0.003
    """Process noise on the rotation vector [rad] per ``process_interval_s`` (as ``process_sigma_t``)."""
    process_interval_s: float = 0.025
    """The hand time the process sigmas are given for [s]: one sample of the rig's 40 Hz stream."""
    use_input: bool = True
    """Move particles by U_t, the mean displacement of the sensors in contact at t-1 and t."""
    measurement_correlation_s: float = 0.5
    """Correlation time [s] of the measurement model's errors (the driver's distal estimate,
    the pad's compression, the mesh's deviations from the object, eq. 9's contact location stay
    the same from one hand sample to the next while the grasp holds still). Each sample's
    likelihood is raised to ``min(1, dt / measurement_correlation_s)`` (dt the time since the
    previous sample), so a second of samples counts as 1 / correlation_s independent
    measurements, not as 40. 0 = every sample independent (the paper's Algorithm 1)."""
    resample_threshold: float = 0.5
    """Resample (systematic) when N_eff <= resample_threshold * N_p (Algorithm 1 line 7)."""
    anneal_ess: float = 0.3
    """Progressive correction: when one update would leave N_eff below anneal_ess * N_p, apply
    the likelihood in stages L^b1, L^b2, ... (b1 + b2 + ... = 1, each stage keeping N_eff at
    that level) with resampling and process-noise jitter between stages. 0 disables."""
    anneal_stages: int = 5
    """At most this many stages per update (the last one takes the rest of the exponent)."""
    contact_threshold: float | None = None
    """Pressure above which a sensor is in contact; None uses the contacts of
    ``vtbench.hand.contact`` (the trial's ``hand.contact_threshold``, default 20, above each
    sensor's baseline, within the grasp)."""
    interpolate_contacts: bool = True
    """Eq. 9: merge neighbouring pressed sensors of one link into one force-weighted contact."""
    pressed_flags: bool = False
    """Each pressed sensor also enters as the complement of eq. 2, ``log Phi(-d / sigma_nc)``
    (its flag's probability under the same sensor model that gives eq. 2 for the unpressed
    ones), besides eq. 9's contact in eqs. 3-4. False (default) = the paper: pressed sensors
    only through eq. 9's contacts. On for a model that is the specimen itself (a scan of the
    very object): it removes most of the position bias on curved faces, but with a model of
    the product (a few % off in scale) it turns the estimate (docs/tactile.md, "Pressed
    sensors on curved faces")."""
    model_spread_cov: bool = False
    """Run a second filter with ``pressed_flags`` the other way (same seed) and add the outer
    product of the two estimates' difference ``[dt, rotvec]`` to the reported covariance: the
    posterior then includes the spread between the two sensor models (the estimate is this
    filter's). Twice the work."""
    collision: str = "sdf"
    """Hand-object penetration penalty: "sdf" (link boxes sampled, looked up in the object's
    signed distance), "fcl" (FCL solid collision, object Convex vs link Boxes), "off"."""
    sigma_collision: float = 0.002
    """Penetration depth [m] at which the collision penalty reaches exp(-0.5)."""
    collision_spacing: float = 0.01
    """Spacing [m] of the sample points on the link boxes for collision == "sdf"."""
    float_tolerance: float = 0.005
    """A particle whose nearest sensor is farther than this [m] while some sensor reads
    contact "floats" and is penalised."""
    float_log_penalty: float = 5.0
    """Log-weight subtracted from a floating particle."""
    sdf_backend: str = "grid"
    """Signed-distance backend: "grid" (default, fastest), "open3d" (exact), "fcl" (paper)."""
    grid_resolution: float = 0.002
    """Voxel size [m] of the precomputed SDF grid."""
    grid_padding: float = 0.04
    """Margin [m] around the object's bounding box covered by the grid."""
    min_contacts: int = 1
    """Start the filter at the first hand sample with at least this many contact sensors."""

    def __post_init__(self) -> None:
        if self.n_particles < 1:
            raise VtbenchError(f"tactile.n_particles must be >= 1, got {self.n_particles}")
        if self.n_particles > MAX_PARTICLES:
            raise VtbenchError(f"tactile.n_particles = {self.n_particles} is over {MAX_PARTICLES:_} (the paper's filter"
                               " has 1000): a count this large does not fit in memory; give a smaller one")
        for name in ("sigma_nc", "sigma_c", "sigma_a", "sigma_collision", "grid_resolution", "collision_spacing",
                     "process_interval_s"):
            if not getattr(self, name) > 0:
                raise VtbenchError(f"tactile.{name} must be > 0, got {getattr(self, name)}")
        for name in ("init_sigma_t", "init_sigma_r", "process_sigma_t", "process_sigma_r", "grid_padding",
                     "float_tolerance", "float_log_penalty", "measurement_correlation_s"):
            if not getattr(self, name) >= 0:
                raise VtbenchError(f"tactile.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.anneal_ess < 1.0:
            raise VtbenchError(f"tactile.anneal_ess must be in [0, 1), got {self.anneal_ess}")
        if self.anneal_stages < 1:
            raise VtbenchError(f"tactile.anneal_stages must be >= 1, got {self.anneal_stages}")
        if not 0.0 <= self.resample_threshold <= 1.0:
            raise VtbenchError(f"tactile.resample_threshold must be in [0, 1], got {self.resample_threshold}")
        if self.sdf_backend not in SDF_BACKENDS:
            raise VtbenchError(f"tactile.sdf_backend must be one of {SDF_BACKENDS}, got {self.sdf_backend!r}")
        if self.collision not in COLLISION_METHODS:
            raise VtbenchError(f"tactile.collision must be one of {COLLISION_METHODS}, got {self.collision!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None = None, **overrides: Any) -> TactileParams:
        """Defaults, updated by ``d`` (e.g. the ``[tactile]`` TOML section), then ``overrides``."""
        merged = {**(d or {}), **overrides}
        known = {f.name for f in fields(cls)}
        bad = sorted(set(merged) - known)
        if bad:
            raise VtbenchError(f"unknown tactile parameter(s) {bad}; known: {sorted(known)}")
        return cls(**merged)

    def replace(self, **changes: Any) -> TactileParams:
        return replace(self, **changes)
