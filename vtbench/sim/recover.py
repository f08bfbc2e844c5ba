"""The truth of a synthetic trial its ``vtbench sim`` never closed, for ``vtbench record --repair``.

SIGTERM, SIGKILL or a failure half way leave a synthetic trial ``status: recording`` with no
``truth/`` (Ctrl-C closes it itself, :func:`vtbench.sim.rig.generate_trial`). Everything of a
trial but its images is a function of its scenario, object and seed
(:func:`vtbench.sim.rig.plan_trial`), and its ``meta.json`` holds all three: ``extra.scenario``
(the scenario after every ``--set``, realism block and ``--duration``), ``extra.sim.seed`` and
``object`` (name, ``model_dir``, ``model_sha256`` of the model). :func:`replan` plans the trial
again and accepts the plan only if it is the one the trial was written from: the same model
hash, and the metadata it gives (recorded camera, tags, hand, ``extra.sim``, which carries
what the plan itself found: grasp times, the hand tag's surface, the camera pose, ...) equal
to the trial's. :meth:`Replanned.write_truth` then checks every frame time, hand sample
(every value) and event on disk against the plan's first ones and writes the truth of those,
byte for byte what the generation would have written. Anything else is refused in one line
(the trial stays ``recording``): run ``vtbench sim`` again.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.io.trial import META_FILE, Event, HandStream, TrialMeta, resolve_model_dir
from vtbench.sim.rig import TrialPlan, build_meta, plan_trial, scaled_object, write_truth

_SAME_META = ("object", "camera", "hand", "tags")  # meta.json fields the plan gives


def _refused(root: Path, meta: TrialMeta, why: str) -> VtbenchError:
    seed = meta.extra.get("sim", {}).get("seed")
    return VtbenchError(f"synthetic trial whose truth cannot be re-planned exactly ({why}); it is left unclosed:"
                        f" run vtbench sim again (its scenario, --set and --seed {seed}) into a new --out",
                        root / META_FILE)


def _json(v: Any) -> Any:
    return json.loads(json.dumps(v))


@dataclass
class Replanned:
    """The plan of a synthetic trial, checked against its metadata (:func:`replan`)."""

    root: Path
    meta: TrialMeta
    plan: TrialPlan

    def write_truth(self, frame_t_ns: NDArray[np.int64], hand: HandStream, events: list[Event]) -> dict[str, Any]:
        """Check the trial's frame times, hand samples and events (as repair keeps them) against
        the plan's first ones and write the truth of the frames and samples; returns what to add
        to ``meta.extra``: ``interrupted`` (what was kept of the plan, as Ctrl-C records it) when
        it is cut short, nothing when it is whole. VtbenchError (nothing written) otherwise."""
        p = self.plan
        nf, nh = len(frame_t_ns), len(hand)
        if nf > len(p.frame_t_ns) or not np.array_equal(frame_t_ns, p.frame_t_ns[:nf]):
            raise _refused(self.root, self.meta, "its frame times are not the first ones of the plan")
        if nh > len(p.hand_t_ns) or not all(
                np.array_equal(a, b[:nh]) for a, b in ((hand.t_ns, p.hand_t_ns), (hand.preshape, p.hand_preshape),
                                                       (hand.proximal, p.hand_proximal), (hand.distal, p.hand_distal),
                                                       (hand.pressure, p.pressure), (hand.contact, p.contact))):
            raise _refused(self.root, self.meta, "its hand samples are not the first ones of the plan")
        if [(e.t_ns, e.name) for e in events] != [(int(t), n) for t, n in p.events[:len(events)]]:
            raise _refused(self.root, self.meta, "its events are not the first ones of the plan")
        write_truth(p, self.root, nf, nh)
        if nf == len(p.frame_t_ns) and nh == len(p.hand_t_ns):
            return {}
        return {"interrupted": {"frames": nf, "frames_planned": len(p.frame_t_ns),
                                "hand_samples": nh, "hand_samples_planned": len(p.hand_t_ns)}}


def replan(root: str | Path, meta: TrialMeta) -> Replanned:
    """Plan the synthetic trial at ``root`` again from its ``meta`` (:meth:`TrialMeta.rig_written`)
    and check the plan gives its metadata; VtbenchError naming meta.json when it does not (the
    scenario, the object model or the rig changed since)."""
    from vtbench.objects import get_object
    from vtbench.sim.scenario import Scenario

    root = Path(root)
    try:
        sc = Scenario.from_dict(meta.extra["scenario"], root / META_FILE)
        obj = get_object(meta.object.name, model_dir=resolve_model_dir(root, meta.object.model_dir))
    except VtbenchError as e:
        raise _refused(root, meta, e.message) from None
    if meta.object.model_sha256 is not None and obj.content_hash != meta.object.model_sha256:
        raise _refused(root, meta, f"the model of {meta.object.name!r} is not the one it was generated with")
    plan = plan_trial(sc, scaled_object(obj, sc.scene.object_scale), int(meta.extra["sim"]["seed"]),
                      meta.object.name)
    again = build_meta(plan, meta.trial_id, meta.object.model_dir, meta.object.model_sha256).to_json()
    have = meta.to_json()
    diff = [k for k in _SAME_META if _json(again[k]) != _json(have[k])]
    diff += [f"extra.{k}" for k in ("sim", "scenario") if _json(again["extra"][k]) != _json(have["extra"].get(k))]
    if diff:
        raise _refused(root, meta, f"the plan gives another {', '.join(diff)}: vtbench's rig changed since?")
    return Replanned(root, meta, plan)
