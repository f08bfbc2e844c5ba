"""`vtbench bench`: run every area's benchmark in one process, on one core, and gather the figures.

Each section calls the benchmark function its area owns (``vtbench/bench/<area>.py``) and turns
what it returns into flat ``key -> number`` figures; baselines are measured in the same run by
those functions. A section whose module is missing or fails is reported as *unavailable* with
the reason; nothing is filled in for it.

Headline keys (``docs/performance.md``): ``pf.<backend>.<N>`` (particle-filter steps/s for the
signed-distance backends ``fcl``, ``open3d``, ``grid``) and ``pf.<backend>.<N>.ratio_to_fcl``;
``vision.detect_ms`` and ``vision.track_fps`` (640x480); ``render_fps``; ``eval_rtf`` (evaluation
seconds / trial seconds of ``eval`` with all estimators on a synthetic trial) and
``eval_rtf.<stage>``; ``peak_rss_mb``; ``mem.eval_long_ratio`` (peak RSS of eval on a trial 10x as
long over the trial's; the ``memory`` section, run only when named in ``--only``).

Measurement: the process (every thread of it) is pinned to one CPU while a section measures
(``one_core``), OpenCV is limited to one thread and open3d renderers get ``nthreads=1``; the CLI
sets ``OMP_NUM_THREADS``/``OPENBLAS_NUM_THREADS``/``MKL_NUM_THREADS`` to 1 before numpy loads.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vtbench.bench.bop import bench_bop
from vtbench.bench.hand import bench_hand
from vtbench.bench.objects import bench_objects
from vtbench.bench.record import bench_record
from vtbench.bench.render import bench_render, bench_scene
from vtbench.bench.tactile import bench_tactile
from vtbench.bench.vision import bench_vision
from vtbench.errors import VtbenchError
from vtbench.evaluation.config import ESTIMATORS, load_config
from vtbench.evaluation.pipeline import compute_trial, ensure_groundtruth
from vtbench.groundtruth.annotate import AnnotateOptions, annotate_trial
from vtbench.io.trial import load_trial
from vtbench.sim import load_scenario
from vtbench.sim.rig import generate_trial
from vtbench.sim.scenario import check_duration, with_duration

SECTIONS = ("pf", "vision", "render", "eval", "hand", "objects", "bop", "record", "sim", "annotate")
EXTRA_SECTIONS = ("memory",)  # only when named in --only: they take tens of minutes
MEMORY_LENGTH_FACTOR = 10  # the long trial of the memory section: 10x --duration (5 min for 30 s)
CORE_SECTIONS = ("pf", "vision", "render", "eval")
BACKENDS = ("fcl", "open3d", "grid", "grid-generic")
PF_N = (100, 1000, 10000)
PF_N_QUICK = (100,)
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")

# (figure key, comparison, threshold, description) -- the targets for this 2-core machine
TARGETS: tuple[tuple[str, str, float, str], ...] = (
    ("pf.grid.1000", ">=", 200.0, "PF >= 200 steps/s at N=1000 (default grid backend)"),
    ("vision.track_fps", ">=", 30.0, "tracking >= 30 frames/s"),
    ("eval_rtf", "<=", 1.0, "eval real-time factor <= 1 with all estimators"),
    # issue 18, in CPU time of one core
    ("pf.grid.1000.cpu", ">=", 800.0, "PF >= 800 CPU steps/s at N=1000 on one core"),
    ("pf.grid.10000.cpu", ">=", 100.0, "PF >= 100 CPU steps/s at N=10000 on one core"),
    ("eval_rtf_cpu", "<=", 0.5, "eval CPU real-time factor <= 0.5 with all estimators"),
    ("eval_rtf_cpu.annotate", "<=", 0.5, "annotation CPU real-time factor <= 0.5"),
)

Progress = Callable[[str], None]


@dataclass
class BenchResult:
    """Figures (flat ``key -> float``), unavailable sections with the reason, free-text notes
    (what each baseline is), machine information and the settings of the run."""

    figures: dict[str, float] = field(default_factory=dict)
    unavailable: dict[str, str] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)
    machine: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    section_seconds: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Figures at the top level (for comparison across commits), metadata under fixed keys."""
        out: dict[str, Any] = dict(sorted(self.figures.items()))
        out.update(machine=self.machine, settings=self.settings, unavailable=self.unavailable,
                   notes=self.notes, section_seconds=self.section_seconds,
                   targets={k: {"op": op, "value": v, "text": txt, "met": target_met(self.figures, k)}
                            for k, op, v, txt in TARGETS})
        return out


def target_met(figures: dict[str, float], key: str) -> bool | None:
    """Whether the figure meets its target; None if the figure is missing."""
    for k, op, v, _ in TARGETS:
        if k == key:
            x = figures.get(key)
            if x is None or not math.isfinite(x):
                return None
            return bool(x >= v) if op == ">=" else bool(x <= v)
    raise KeyError(key)


# --------------------------------------------------------------------------------------------
# measuring conditions


def _task_ids() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def _cpu_times() -> dict[int, tuple[int, int]]:
    """Per-CPU (idle, total) jiffies from /proc/stat (empty where unavailable)."""
    out: dict[int, tuple[int, int]] = {}
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/stat").read_text().splitlines():
            if line.startswith("cpu") and line[3:4].isdigit():
                name, *vals = line.split()
                v = [int(x) for x in vals]
                out[int(name[3:])] = (v[3] + (v[4] if len(v) > 4 else 0), sum(v))
    return out


def idlest_cpu(allowed: set[int], sample_s: float = 0.2) -> int:
    """The allowed CPU that was idlest over the last ``sample_s`` seconds (shared machines)."""
    a = _cpu_times()
    time.sleep(sample_s)
    b = _cpu_times()
    best, best_idle = max(allowed), -1.0
    for c in sorted(allowed):
        if c in a and c in b and b[c][1] > a[c][1]:
            idle = (b[c][0] - a[c][0]) / (b[c][1] - a[c][1])
            if idle > best_idle:
                best, best_idle = c, idle
    return best


@contextlib.contextmanager
def one_core(enabled: bool = True) -> Iterator[int | None]:
    """Pin every thread of this process to one allowed CPU (Linux), OpenCV to one thread; undo
    afterwards. Yields the CPU number (None when pinning is off or unsupported)."""
    import cv2

    prev_cv = cv2.getNumThreads()
    cv2.setNumThreads(1)
    if not enabled or not hasattr(os, "sched_setaffinity"):
        try:
            yield None
        finally:
            cv2.setNumThreads(prev_cv)
        return
    allowed = os.sched_getaffinity(0)
    cpu = idlest_cpu(allowed)
    for tid in _task_ids():
        with contextlib.suppress(OSError):
            os.sched_setaffinity(tid, {cpu})
    try:
        yield cpu
    finally:
        for tid in _task_ids():  # threads started meanwhile inherited the pin: free them too
            with contextlib.suppress(OSError):
                os.sched_setaffinity(tid, allowed)
        cv2.setNumThreads(prev_cv)


def maxrss_mb() -> float:
    """Peak resident set size of this process so far (MB; Linux reports KiB)."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 if platform.system() != "Darwin" else r / 2**20


def rss_mb() -> float | None:
    """Current resident set size of this process (MB; Linux /proc/self/statm), else None."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _version(dist: str, module: str | None = None) -> str | None:
    try:
        from importlib.metadata import version

        return version(dist)
    except Exception:
        try:
            return str(importlib.import_module(module or dist).__version__)
        except Exception:
            return None


def _git(*args: str) -> str | None:
    """git in the source checkout this package runs from; None for an installed wheel (whose
    folder is no checkout, even when the venv lies inside one)."""
    root = Path(__file__).resolve().parents[2]
    if not (root / "pyproject.toml").is_file() or not (root / ".git").exists():
        return None
    try:
        r = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def machine_info() -> dict[str, Any]:
    """CPU model, cores, load, library versions, thread settings and the git commit."""
    cpu = platform.processor() or ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    import cv2

    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "cpu_model": cpu,
        "cpu_count": os.cpu_count(),
        "cpus_allowed": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "loadavg_1_5_15": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "open3d": _version("open3d"),
        "cv2": cv2.__version__,
        "python-fcl": _version("python-fcl", "fcl"),
        "pandas": _version("pandas"),
        "distributed": _version("distributed"),
        "thread_env": {k: os.environ.get(k) for k in THREAD_ENV},
        "git_commit": _git("rev-parse", "HEAD"),
        "git_dirty": None if status is None else bool(status),
    }


# --------------------------------------------------------------------------------------------
# flattening what the area benchmarks return


def flatten(prefix: str, obj: Any) -> dict[str, float]:
    """Numbers (and booleans, as 0/1) of a nested dict as ``prefix.key.subkey`` figures."""
    out: dict[str, float] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(f"{prefix}.{k}" if prefix else str(k), v))
    elif isinstance(obj, bool):
        out[prefix] = float(obj)
    elif isinstance(obj, (int, float)) or type(obj).__module__ == "numpy" and hasattr(obj, "item"):
        try:
            out[prefix] = float(obj)
        except (TypeError, ValueError):
            pass
    return out


# --------------------------------------------------------------------------------------------
# sections: each returns figures; notes go into ``notes``


@dataclass
class Ctx:
    quick: bool
    seed: int
    pin: bool
    duration_s: float
    trial: Path | None
    notes: dict[str, str]
    progress: Progress


def section_pf(ctx: Ctx) -> dict[str, float]:
    ns = PF_N_QUICK if ctx.quick else PF_N
    with one_core(ctx.pin):
        res = bench_tactile(particles=ns, backends=BACKENDS, steps=2 if ctx.quick else 30,
                            max_seconds=0.2 if ctx.quick else 2.0, seed=ctx.seed)
    figs: dict[str, float] = {}
    for r in res["rows"]:
        key = f"pf.{r['backend']}.{r['n_particles']}"
        figs[key] = float(r["steps_per_s"])
        figs[f"{key}.cpu"] = float(r["cpu_steps_per_s"])
        figs[f"{key}.ratio_to_fcl"] = float(r["ratio_to_fcl"])
    for n in ns:  # the fused grid pass against the generic path (lookup, then assembly), CPU time
        ref = figs.get(f"pf.grid-generic.{n}.cpu")
        if ref and f"pf.grid.{n}.cpu" in figs:
            figs[f"pf.grid.{n}.cpu_ratio_to_generic"] = figs[f"pf.grid.{n}.cpu"] / ref
    for v in res.get("collision_variants", []):
        figs[f"pf.collision_{v['collision']}.{v['backend']}.{v['n_particles']}"] = float(v["steps_per_s"])
    figs.update(flatten("pf.build_s", res.get("build_s", {})))
    ctx.notes["pf"] = (f"{res.get('scene', '')}; collision penalty 'sdf' in the main rows; baselines in the same "
                       "run: the fcl backend (ratio_to_fcl) and the grid through the generic path, lookup then "
                       "assembly (grid-generic, cpu_ratio_to_generic); pf.<backend>.<N> wall, .cpu CPU steps/s")
    return figs


def section_vision(ctx: Ctx) -> dict[str, float]:
    with one_core(ctx.pin):
        res = bench_vision(n_frames=6 if ctx.quick else 40, repeats=1 if ctx.quick else 3, seed=ctx.seed)
    figs = flatten("vision", res)
    # headline keys: full-frame detection and the default tracker; their baselines in the same
    # run: detection in a region of interest, tracking with the DIS "medium" preset
    for key, src in (("vision.detect_ms", "vision.detect_full_frame_ms"), ("vision.track_fps", "vision.track_fps")):
        if src not in figs:
            raise VtbenchError(f"bench_vision() returned no {src.split('.', 1)[1]!r} figure (got {sorted(res)[:12]})")
        figs[key] = figs[src]
    ctx.notes["vision"] = (f"object {res.get('object')}, {res.get('frame_size')}, CPU time, one thread; detect_ms: "
                           "whole frame (baseline: detect_roi_ms); track_fps: default DIS 'fast' tracker "
                           "(baseline: track_medium_fps, DIS 'medium')")
    return figs


def _call_quick(fn: Callable[..., Any], quick: bool, seed: int) -> Any:
    """Call an area benchmark with ``quick``/``seed`` if its signature takes them."""
    import inspect

    params = inspect.signature(fn).parameters
    kw: dict[str, Any] = {}
    if "quick" in params:
        kw["quick"] = quick
    if "seed" in params:
        kw["seed"] = seed
    return fn(**kw)


def section_render(ctx: Ctx) -> dict[str, float]:
    with one_core(ctx.pin):
        one = bench_render(n_frames=3 if ctx.quick else 20, nthreads=1, seed=ctx.seed)
        scene = bench_scene(n_frames=3 if ctx.quick else 10, nthreads=1, seed=ctx.seed)
    figs = {"render_fps": float(one["render_fps"])}
    figs.update(flatten("render", one))
    figs.update(flatten("render", scene))
    figs["render.baseline_full_frame_fps"] = 1e3 / float(one["baseline_full_frame_ms"])
    figs["render.baseline_rebuild_fps"] = 1e3 / float(one["baseline_rebuild_ms"])
    ctx.notes["render"] = ("render_fps: one 16k-triangle textured object, 640x480, culled to its ROI (CPU-time "
                           "median); baselines in the same run: full-frame cast and rebuilding the scene each "
                           "frame; scene12: the 12-body simulator-like scene")
    return figs


def eval_trial_overrides(quick: bool) -> tuple[list[str], list[str]]:
    """(scenario overrides, eval config overrides) of the bench's synthetic trial."""
    if quick:
        return ["camera.fps=10"], ["tactile.n_particles=100", "vision.n_views=8"]
    return [], []


def make_eval_trial(out_dir: Path, duration_s: float, seed: int, quick: bool) -> Path:
    """Generate the side-grasp synthetic trial lasting ``duration_s`` at ``out_dir``."""
    sc = with_duration(load_scenario("side-grasp", eval_trial_overrides(quick)[0]), duration_s)
    return generate_trial(sc, sc.object, seed, out_dir)


def section_eval(ctx: Ctx) -> dict[str, float]:
    duration = min(ctx.duration_s, 4.0) if ctx.quick else ctx.duration_s
    cfg = load_config(None, eval_trial_overrides(ctx.quick)[1])
    with tempfile.TemporaryDirectory(prefix="vtbench-bench-") as tmp:
        if ctx.trial is not None:
            src = Path(ctx.trial)
            load_trial(src)  # validate before copying
            trial_dir = Path(tmp) / src.name
            shutil.copytree(src, trial_dir, ignore=shutil.ignore_patterns("derived"))
        else:
            ctx.progress(f"eval: generating a {duration:g} s synthetic trial")
            t0 = time.perf_counter()
            trial_dir = make_eval_trial(Path(tmp) / "bench_trial", duration, ctx.seed, ctx.quick)
            gen_s = time.perf_counter() - t0
        trial = load_trial(trial_dir)
        stage_rss: dict[str, float] = {}
        stage_cpu: dict[str, float] = {}
        current: list[tuple[str, float]] = []

        def close_stage() -> None:  # at a stage boundary: its CPU seconds and the peak RSS so far
            if current:
                name, c0 = current[0]
                stage_cpu[name] = stage_cpu.get(name, 0.0) + time.process_time() - c0
                stage_rss[name] = rss_mb() or float("nan")

        def on_stage(desc: str, frac: float) -> None:
            close_stage()
            current[:] = [(desc.split(" run ")[0], time.process_time())]
            ctx.progress(f"eval: {desc}")

        with one_core(ctx.pin):
            t0, c0 = time.perf_counter(), time.process_time()
            ctx.progress("eval: ground truth (AprilTag annotation)")
            gt_summary = ensure_groundtruth(trial, cfg).summary or {}
            t_gt, c_gt = time.perf_counter() - t0, time.process_time() - c0
            stage_rss["annotate"] = rss_mb() or float("nan")
            # baseline in the same run: every whole frame searched at quad_decimate (nothing written)
            ctx.progress("eval: ground truth baseline (whole-frame tag search)")
            c0 = time.process_time()
            base_gt = annotate_trial(trial, AnnotateOptions.whole_search(
                interpolate_gaps=cfg.eval.gt_interpolate_gaps))
            c_gt_base = time.process_time() - c0
            t0, c0 = time.perf_counter(), time.process_time()
            ev = compute_trial(trial_dir, cfg=cfg, estimators=list(ESTIMATORS), runs=1, seed=ctx.seed,
                               progress=on_stage, use_stored=False)  # every estimator computed, none taken
            total, total_cpu = time.perf_counter() - t0, time.process_time() - c0
            close_stage()
            # what reading the frames alone costs (vision decodes each once): a floor of its stage
            c0 = time.process_time()
            for i in range(trial.n_frames):
                trial.frame(i)
            c_decode = time.process_time() - c0
    m = ev.metrics
    dur = float(m["duration_s"])
    if not dur > 0:
        raise VtbenchError(f"the bench trial lasts {dur} s; cannot compute a real-time factor")
    figs: dict[str, float] = {"eval_rtf": total / dur, "eval.duration_s": dur, "eval.seconds": total,
                              "eval.frames": float(trial.n_frames), "eval_rtf.annotate": t_gt / dur,
                              "eval_rtf.with_annotate": (total + t_gt) / dur}
    staged = 0.0
    for stage, secs in m["stage_seconds"].items():
        figs[f"eval_rtf.{stage}"] = float(secs) / dur
        staged += float(secs)
    figs["eval_rtf.other"] = max(total - staged, 0.0) / dur
    # the same in CPU seconds of this (pinned) process: what one dedicated core would take,
    # much less disturbed than wall time by other processes on a shared machine
    figs["eval_rtf_cpu"] = total_cpu / dur
    figs["eval_rtf_cpu.annotate"] = c_gt / dur
    figs["eval_rtf_cpu.annotate_baseline"] = c_gt_base / dur
    figs["eval_rtf_cpu.frames_read"] = c_decode / dur
    te_base = base_gt.summary.get("truth_error", {})
    if te_base.get("median_mm") is not None:
        figs["eval.annotate_baseline.truth_median_mm"] = float(te_base["median_mm"])
    te = gt_summary.get("truth_error", {})
    if te.get("median_mm") is not None:
        figs["eval.annotate.truth_median_mm"] = float(te["median_mm"])
    for stage, secs in stage_cpu.items():
        figs[f"eval_rtf_cpu.{'other' if stage == 'errors' else stage}"] = secs / dur
    for stage, mb in stage_rss.items():
        figs[f"mem.eval.{'other' if stage == 'errors' else stage}.rss_mb"] = mb  # current RSS at the stage's end
    if ctx.trial is None:
        figs["eval.generate_s"] = gen_s
    for est, entry in m.get("estimators", {}).items():
        g = entry.get("vs_gt", {})
        for k in ("pos_mean_cm", "rot_mean_deg", "coverage"):
            if g.get(k) is not None:
                figs[f"eval.{est}.{k}"] = float(g[k])
    what = str(ctx.trial) if ctx.trial else f"side-grasp synthetic trial, seed {ctx.seed}"
    ctx.notes["eval"] = (f"{what}, {dur:.1f} s, {trial.n_frames} frames; all estimators, runs=1"
                         + (f"; overrides {eval_trial_overrides(ctx.quick)[1]}" if ctx.quick else "; default config")
                         + "; eval_rtf (wall) and eval_rtf_cpu (CPU seconds) exclude the AprilTag annotation "
                         "(eval_rtf.annotate); eval_rtf_cpu.frames_read: reading and decoding every frame once, "
                         "part of vision's stage")
    return figs


# run in the child: the CLI, then its own peak RSS (VmHWM, kB) into the file argv[1]. Not
# wait4/RUSAGE_CHILDREN: Linux carries the parent's high-water mark over fork + exec into the
# child's ru_maxrss, so a child of a large bench process would read at least the parent's size.
_CHILD_HWM = ("import sys\nfrom vtbench.cli.main import main\nrc = main(sys.argv[2:])\n"
              "hwm = [ln.split()[1] for ln in open('/proc/self/status') if ln.startswith('VmHWM:')]\n"
              "open(sys.argv[1], 'w').write(hwm[0] if hwm else '')\nraise SystemExit(rc)")


def child_peak_rss_mb(cli_args: list[str]) -> float:
    """Run ``vtbench <cli_args>`` in a fresh Python process and return that process's own peak
    resident set size (MB, ``VmHWM`` of ``/proc/self/status`` as it finishes; Linux only)."""
    if not Path("/proc/self/status").is_file():
        raise VtbenchError("the memory section reads /proc/self/status (Linux only)")
    with tempfile.TemporaryDirectory(prefix="vtbench-bench-hwm-") as tmp:
        out, log = Path(tmp) / "hwm", Path(tmp) / "stderr"
        with log.open("wb") as err:  # a file, not a pipe: a full pipe would block the child
            rc = subprocess.run([sys.executable, "-c", _CHILD_HWM, str(out), *cli_args],
                                stdout=subprocess.DEVNULL, stderr=err).returncode
        text = log.read_text(errors="replace").strip()
        if rc != 0:
            raise VtbenchError(f"vtbench {' '.join(cli_args)} exited with {rc}: {text.splitlines()[-1] if text else ''}")
        return float(out.read_text()) / 1024.0


def section_memory(ctx: Ctx) -> dict[str, float]:
    """Peak RSS of ``vtbench eval`` (ground truth included, all estimators, 1 run, 1 worker), each
    in a fresh process, on the side-grasp trial of ``--duration`` and on one
    ``MEMORY_LENGTH_FACTOR`` times as long: the ratio says whether memory grows with length."""
    short = min(ctx.duration_s, 4.0) if ctx.quick else ctx.duration_s
    figs: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="vtbench-bench-mem-") as tmp:
        for key, dur in (("short", short), ("long", short * MEMORY_LENGTH_FACTOR)):
            ctx.progress(f"memory: generating a {dur:g} s synthetic trial")
            trial_dir = make_eval_trial(Path(tmp) / key, dur, ctx.seed, ctx.quick)
            ctx.progress(f"memory: vtbench eval of the {dur:g} s trial in a child process")
            cfg_args = [a for o in eval_trial_overrides(ctx.quick)[1] for a in ("--set", o)]
            figs[f"mem.eval_{key}.peak_rss_mb"] = child_peak_rss_mb(
                ["eval", str(trial_dir), "--runs", "1", "--workers", "1", *cfg_args])
            figs[f"mem.eval_{key}.duration_s"] = dur
            shutil.rmtree(trial_dir)
    figs["mem.eval_long_ratio"] = figs["mem.eval_long.peak_rss_mb"] / figs["mem.eval_short.peak_rss_mb"]
    ctx.notes["memory"] = (f"peak RSS (the child's own VmHWM) of `vtbench eval --runs 1 --workers 1` in a fresh process, annotate "
                           f"included, side-grasp trials of {short:g} s and {short * MEMORY_LENGTH_FACTOR:g} s, seed {ctx.seed}")
    return figs


def section_hand(ctx: Ctx) -> dict[str, float]:
    with one_core(ctx.pin):
        return flatten("hand", bench_hand(n_states=500 if ctx.quick else 5000, repeats=1 if ctx.quick else 5,
                                          seed=ctx.seed))


def section_objects(ctx: Ctx) -> dict[str, float]:
    with one_core(ctx.pin):
        return flatten("objects", bench_objects(n_points=5000 if ctx.quick else 100_000, seed=ctx.seed,
                                                render=not ctx.quick))


def section_bop(ctx: Ctx) -> dict[str, float]:
    with one_core(ctx.pin):
        return flatten("bop", bench_bop(n_frames=5 if ctx.quick else 60, seed=ctx.seed))


def section_record(ctx: Ctx) -> dict[str, float]:
    with one_core(ctx.pin):
        return flatten("record", bench_record(n_messages=200 if ctx.quick else 2000, n_frames=3 if ctx.quick else 30,
                                              seed=ctx.seed))


def _generic(area: str) -> Callable[[Ctx], dict[str, float]]:
    def run(ctx: Ctx) -> dict[str, float]:
        mod = importlib.import_module(f"vtbench.bench.{area}")
        fn = getattr(mod, f"bench_{area}", None)
        if fn is None:
            raise VtbenchError(f"vtbench/bench/{area}.py has no bench_{area}()")
        with one_core(ctx.pin):
            return flatten(area, _call_quick(fn, ctx.quick, ctx.seed))

    return run


SECTION_FUNCS: dict[str, Callable[[Ctx], dict[str, float]]] = {
    "pf": section_pf,
    "vision": section_vision,
    "render": section_render,
    "eval": section_eval,
    "hand": section_hand,
    "objects": section_objects,
    "bop": section_bop,
    "record": section_record,
    "sim": _generic("sim"),
    "annotate": _generic("annotate"),
    "memory": section_memory,
}

# sections whose area module is optional: absent module -> unavailable (not an error)
def parse_sections(text: str | None) -> list[str]:
    """``"pf,render"`` -> those sections, in the canonical order; None/"all" -> every section."""
    if not text or text.strip() == "all":
        return list(SECTIONS)
    names = [s.strip() for s in text.split(",") if s.strip()]
    known = SECTIONS + EXTRA_SECTIONS
    bad = [n for n in names if n not in known]
    if bad:
        raise VtbenchError(f"--only: unknown section(s) {bad}; choose from {', '.join(known)}")
    return [s for s in known if s in names]


def _reason(e: BaseException) -> str:
    msg = str(e).strip().splitlines()
    return f"{type(e).__name__}: {msg[0] if msg else ''}".rstrip(": ")


def run_bench(
    *,
    quick: bool = False,
    sections: list[str] | None = None,
    pin: bool = True,
    seed: int = 0,
    duration_s: float = 30.0,
    trial: Path | None = None,
    progress: Progress | None = None,
) -> BenchResult:
    """Run the selected sections (default: all) and return their figures.

    ``quick``: small particle counts, few frames, a 4-second trial (a smoke run, not figures to
    quote). ``pin``: measure on one CPU. ``trial``: evaluate a copy of this trial folder instead
    of generating the synthetic one.
    """
    check_duration(duration_s)  # the synthetic trial's own bounds
    report = progress or (lambda msg: None)
    res = BenchResult(settings={"quick": quick, "pin_one_core": pin, "seed": seed, "duration_s": duration_s,
                                "trial": str(trial) if trial else None,
                                "sections": list(sections or SECTIONS),
                                "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    res.machine = machine_info()
    ctx = Ctx(quick, seed, pin, duration_s, trial, res.notes, report)
    for name in sections or SECTIONS:
        report(name)
        t0 = time.perf_counter()
        try:
            figs = SECTION_FUNCS[name](ctx)
        except Exception as e:  # a broken area benchmark: report it, never fake its figures
            res.unavailable[name] = _reason(e)
            figs = {}
        res.section_seconds[name] = time.perf_counter() - t0
        res.figures.update({k: v for k, v in figs.items() if math.isfinite(v)})
        if figs:
            res.figures[f"mem.{name}.peak_rss_mb"] = maxrss_mb()
    res.figures["peak_rss_mb"] = maxrss_mb()
    if hasattr(os, "getloadavg"):
        res.machine["loadavg_1_5_15_end"] = list(os.getloadavg())
    return res

