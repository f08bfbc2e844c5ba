"""The synthetic rig: grasp scenarios, hand path, grasp physics, sensors, rendering, trial writing.

``generate_trial(scenario, object, seed, out_dir)`` writes an ordinary trial folder plus its
``truth/`` (see ``docs/sim.md``).
"""

from vtbench.sim.scenario import Scenario, builtin_scenarios, load_scenario

__all__ = ["Scenario", "builtin_scenarios", "load_scenario", "generate_trial", "plan_trial"]


def __getattr__(name: str):  # lazy: the rig imports open3d
    if name in ("generate_trial", "plan_trial"):
        from vtbench.sim import rig  # cv2, numba; cycle via rig

        return getattr(rig, name)
    raise AttributeError(name)
