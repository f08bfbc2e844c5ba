"""The ordered registry of estimators: the one list the pipeline, the configuration, the
error code, the report tables and figures, the sweep and the BOP import iterate.

Order is pipeline order: an estimator comes after everything it ``requires``. An estimator
that is not registered (an imported BOP result) is an :class:`ImportedEstimator`.
"""

from __future__ import annotations

from collections.abc import Iterable

from vtbench.errors import VtbenchError
from vtbench.evaluation.builtin import Fusion, FusionAdaptive, FusionSmoothed, Tactile, Vision
from vtbench.evaluation.estimator import Estimator, ImportedEstimator
from vtbench.evaluation.vision_detect import VisionDetect

REGISTRY: tuple[Estimator, ...] = (
    Vision(),
    Tactile(),
    Fusion(),
    FusionAdaptive(),
    FusionSmoothed(),
    VisionDetect(),
)
_BY_NAME = {e.name: e for e in REGISTRY}
for _i, _e in enumerate(REGISTRY):  # pipeline order: every requirement registered before
    if any(r not in {x.name for x in REGISTRY[:_i]} for r in _e.requires):
        raise RuntimeError(f"registry order: {_e.name} requires {_e.requires}")


def names() -> list[str]:
    """Every registered estimator, in pipeline order."""
    return [e.name for e in REGISTRY]


def default_names() -> list[str]:
    """The default set (`vtbench eval`, the demo): registered estimators marked ``default``."""
    return [e.name for e in REGISTRY if e.default]


def is_registered(name: str) -> bool:
    return name in _BY_NAME


def get(name: str) -> Estimator:
    """The registered estimator ``name``, else an imported one of that name."""
    return _BY_NAME.get(name) or ImportedEstimator(name)


def resolve(requested: Iterable[str]) -> list[Estimator]:
    """The requested estimators plus everything they require, in pipeline order."""
    req = list(requested)
    bad = [e for e in req if e not in _BY_NAME]
    if bad:
        raise VtbenchError(f"unknown estimator(s) {bad}; choose from {', '.join(names())}")
    need: set[str] = set()
    todo = list(req)
    while todo:
        n = todo.pop()
        if n not in need:
            need.add(n)
            todo.extend(_BY_NAME[n].requires)
    return [e for e in REGISTRY if e.name in need]


def ordered(present: Iterable[str]) -> list[str]:
    """``present`` estimator names in report order: registered ones in registry order, then
    the others (imported) sorted."""
    s = set(present)
    return [e.name for e in REGISTRY if e.name in s] + sorted(n for n in s if n not in _BY_NAME)


def parse(text: str) -> list[str]:
    """``--estimators``: a comma list, ``default`` for the default set, ``all`` for every
    registered estimator (each alone: in a list they are refused, with the list to give). An empty list (``-e ""``, ``-e ,``: an unset shell variable, say) is
    refused: it would run the default set while asking for none."""
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise VtbenchError(f"--estimators {text!r} names no estimator; give a comma list of {', '.join(names())},"
                           " 'default' or 'all'")
    if items == ["default"]:
        return default_names()
    if items == ["all"]:
        return names()
    sets = {"default": default_names(), "all": names()}
    words = [w for w in sets if w in items]
    resolve([e for e in items if e not in sets])  # unknown names -> one-line error now
    if words:  # 'default,vision-detect': the default set plus one, written out
        want = ordered({e for e in items if e not in sets}.union(*(sets[w] for w in words)))
        same = next((f" (that is -e {w})" for w, v in sets.items() if want == v), "")
        raise VtbenchError(f"--estimators {text!r}: 'default' and 'all' stand alone, never in a list ('default': "
                           f"{', '.join(sets['default'])}; 'all': every registered estimator); to add estimators"
                           f" list them all, e.g. -e {','.join(want)}{same}")
    return items
