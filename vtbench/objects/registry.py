"""The object registry: names -> :class:`ObjectModel`.

Names resolve in this order: an explicit ``model_dir``; a procedural stand-in (``cracker_box``,
``chips_can``); a YCB model fetched into the cache (``vtbench.config.cache_dir("objects")/<id>``,
e.g. ``003_cracker_box``); a path to a model folder or OBJ file.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

from vtbench.config import vtbench_home
from vtbench.errors import VtbenchError
from vtbench.objects.model import ObjectModel

#: The paper's two objects: YCB id -> (name in the paper, procedural stand-in).
PAPER_OBJECTS: dict[str, tuple[str, str]] = {
    "003_cracker_box": ("Cheez-it box", "cracker_box"),
    "001_chips_can": ("Pringles can", "chips_can"),
}
STANDIN_NAMES = ("cracker_box", "chips_can")

_lock = threading.Lock()
_memo: dict[tuple, ObjectModel] = {}  # process-local cache of built/parsed models (not a setting)


@dataclass(frozen=True)
class ObjectInfo:
    """One registry entry (cheap: nothing is loaded)."""

    name: str
    source: str  # "procedural" | "ycb" | "obj"
    available: bool  # usable now (stand-ins always; YCB only once fetched)
    cached: bool  # the model files are in the cache
    model_dir: Path | None
    ycb_id: str | None
    paper_name: str | None
    description: str


def objects_cache() -> Path:
    """Where fetched models live (not created here)."""
    return vtbench_home() / "objects"


def _cached_model_dir(name: str) -> Path | None:
    if not name or name.startswith(".") or "/" in name or "\\" in name or name != Path(name).name:
        return None  # a path, not a cache name
    d = objects_cache() / name
    return d if d.is_dir() else None


def _memoized(key: tuple, build) -> ObjectModel:
    with _lock:
        m = _memo.get(key)
    if m is None:
        m = build()
        with _lock:
            m = _memo.setdefault(key, m)
    return m


def _load_path(path: Path, name: str | None) -> ObjectModel:
    from vtbench.objects.ycb import find_mesh_file, load_model_dir  # cycle: objects/__init__

    mesh_file, _ = find_mesh_file(path)
    st = mesh_file.stat()
    key = ("path", str(mesh_file.resolve()), st.st_mtime_ns, st.st_size, name)
    return _memoized(key, lambda: load_model_dir(path, name=name))


def get_object(name: str, *, model_dir: str | Path | None = None) -> ObjectModel:
    """The model called ``name`` (see module docstring). Models are built/parsed once per
    process and shared: their arrays are read-only (copy before drawing on a texture).

    Raises :class:`VtbenchError` for unknown names (listing the known ones) and bad folders.
    """
    if model_dir is not None:
        return _load_path(Path(model_dir).expanduser(), name or None)
    if name in STANDIN_NAMES:
        from vtbench.objects.procedural import STANDINS  # cycle: objects/__init__ imports us

        return _memoized(("standin", name), STANDINS[name])
    cached = _cached_model_dir(name)
    if cached is not None:
        return _load_path(cached, name)
    p = Path(name).expanduser()
    if p.exists():
        return _load_path(p, None)
    if name in PAPER_OBJECTS:
        raise VtbenchError(
            f"object {name!r} is not in the cache {objects_cache()}; run "
            f"'vtbench objects fetch {name}' or use the stand-in {PAPER_OBJECTS[name][1]!r}"
        )
    known = [i.name for i in list_objects() if i.available]
    raise VtbenchError(f"unknown object {name!r}; known: {', '.join(known)} (or give a model folder path)")


def is_known_name(name: str, model_dir: str | Path | None = None) -> bool:
    """True if ``name`` names an object :func:`get_object` can resolve here, or a paper YCB id
    (a known name even before its fetch), without loading any mesh."""
    if model_dir is not None and Path(model_dir).expanduser().exists():  # a folder or a mesh file
        return True
    return (name in STANDIN_NAMES or name in PAPER_OBJECTS or _cached_model_dir(name) is not None
            or Path(name).expanduser().exists())


def list_objects() -> list[ObjectInfo]:
    """Stand-ins, the paper's YCB objects (available once fetched), and every other fetched
    model in the cache, sorted by name within each group."""
    out: list[ObjectInfo] = []
    for ycb_id, (paper, standin) in PAPER_OBJECTS.items():
        if standin in STANDIN_NAMES:
            out.append(ObjectInfo(standin, "procedural", True, False, None, ycb_id, paper,
                                  f"stand-in for {ycb_id} ({paper})"))
    for ycb_id, (paper, _) in sorted(PAPER_OBJECTS.items()):
        d = _cached_model_dir(ycb_id)
        out.append(ObjectInfo(ycb_id, "ycb", d is not None, d is not None, d, ycb_id, paper,
                              f"YCB scan ({paper})" + ("" if d else ", not fetched")))
    root = objects_cache()
    if root.is_dir():
        for d in sorted(root.iterdir()):
            if d.is_dir() and not d.name.startswith(".") and d.name not in PAPER_OBJECTS:
                out.append(ObjectInfo(d.name, "ycb", True, True, d, d.name, None, "fetched model"))
    return out
