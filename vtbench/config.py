"""Where vtbench keeps things, and the TOML settings files it reads.

Nothing here runs at import time: paths are computed when asked for.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vtbench.errors import VtbenchError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def vtbench_home() -> Path:
    """Cache folder for downloaded models and built feature/SDF caches:
    ``$VTBENCH_HOME``, default ``~/.cache/vtbench``. Not created here."""
    env = os.environ.get("VTBENCH_HOME")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "vtbench"


def cache_dir(kind: str) -> Path:
    """``vtbench_home()/kind``, created on first use."""
    p = vtbench_home() / kind
    p.mkdir(parents=True, exist_ok=True)
    return p


def read_text(path: str | Path, *, newline: str | None = None) -> str:
    """The text of the UTF-8 file ``path`` (a byte-order mark is dropped; ``newline`` as for
    :func:`open`): the one reader of vtbench's text inputs, so a missing, unreadable or
    non-UTF-8 file is a VtbenchError naming it."""
    path = Path(path)
    if not path.is_file():
        raise VtbenchError("is a folder, not a file" if path.is_dir() else "file is missing", path)
    try:
        with open(path, encoding="utf-8-sig", newline=newline) as fh:
            return fh.read()
    except UnicodeDecodeError as e:
        raise VtbenchError(f"not UTF-8 text (byte {e.object[e.start]:#04x} at offset {e.start})", path) from None
    except OSError as e:
        raise VtbenchError(f"cannot read the file ({e.strerror})", path) from None


def read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    text = read_text(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise VtbenchError(f"bad TOML: {e}", path) from None
    except RecursionError:
        raise VtbenchError("bad TOML: nested too deeply", path) from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"tactile.particles=300"`` -> (["tactile", "particles"], 300); values parse as TOML."""
    if "=" not in text:
        raise VtbenchError(f"override {text!r} must look like section.key=value")
    key, value = text.split("=", 1)
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return key.strip().split("."), parsed


@dataclass(frozen=True)
class Renamed:
    """A setting that was renamed when its unit changed (a count of samples became seconds):
    the old key is refused, with the new key, its unit and what the old default was in it."""

    old: str  # the old key, e.g. "spike_half_window"
    new: str  # the new key, e.g. "spike_half_window_s"
    old_unit: str  # what the old key counted, e.g. "hand samples"
    example: str  # the old default in the new unit at the rig's rate, e.g. "3 samples at 40 Hz = 0.075 s"

    def message(self, section: str) -> str:
        return (f"{section}.{self.old} ({self.old_unit}) is now {section}.{self.new}, in seconds"
                f" ({self.example}): rename the key and give the time")


def check_renamed(section: str, keys: Iterable[str], renamed: Iterable[Renamed], where: str | Path | None = None
                  ) -> None:
    """A VtbenchError naming the new key and its unit if ``keys`` (of ``[section]``) holds a
    renamed one (:class:`Renamed`), so an old settings file fails in one line that says the fix."""
    ks = set(keys)
    for r in renamed:
        if r.old in ks:
            raise VtbenchError(r.message(section), where)


def _kind(v: Any) -> str | None:
    """The TOML type a setting's default asks for (None: any)."""
    if isinstance(v, bool):
        return "true or false"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, (list, tuple)):
        return "a list"
    return None


def check_type(key: str, value: Any, default: Any, where: str | Path | None = None) -> None:
    """``value`` for setting ``key`` must have the type of its ``default`` (an integer where a
    number is asked is fine; a None default takes anything); a VtbenchError quoting it."""
    want = _kind(default)
    if want is None or (isinstance(value, dict) and isinstance(default, dict)):
        return
    got = _kind(value)
    if want == "a number" and got == "a number" and not math.isfinite(value) and math.isfinite(default):
        raise VtbenchError(f"{key} must be a finite number, got {value!r}", where)  # TOML's inf, nan
    if got == want or (want == "a number" and got == "an integer"):
        return
    raise VtbenchError(f"{key} must be {want}, got {value!r}", where)


def check_types(defaults: dict[str, Any], values: dict[str, Any], where: str | Path | None = None,
                prefix: str = "") -> None:
    """:func:`check_type` for every key of ``values`` present in ``defaults``."""
    for k, v in values.items():
        if k in defaults:
            check_type(f"{prefix}{k}", v, defaults[k], where)


def apply_overrides(cfg: dict[str, Any], overrides: list[str],
                    renamed: Mapping[str, tuple[Renamed, ...]] | None = None) -> dict[str, Any]:
    """Return a copy of the nested dict ``cfg`` with ``section.key=value`` overrides applied.
    Unknown keys are an error (a typo must not pass silently), and so is a value of another
    type than the one it replaces; a key of ``renamed[section]`` says its new name."""
    import copy

    out = copy.deepcopy(cfg)
    for text in overrides:
        keys, value = parse_override(text)
        node = out
        for k in keys[:-1]:
            if not isinstance(node.get(k), dict):
                raise VtbenchError(f"override {text!r}: no section {k!r}; known: {sorted(node)}")
            node = node[k]
        if keys[-1] not in node:
            if renamed and len(keys) == 2:
                check_renamed(keys[0], keys[-1:], renamed.get(keys[0], ()), f"--set {text}")
            raise VtbenchError(f"override {text!r}: no key {keys[-1]!r}; known: {sorted(node)}")
        if isinstance(node[keys[-1]], dict):  # a whole table: its keys would skip every check
            raise VtbenchError(f"override {text!r}: {'.'.join(keys)!r} is a section, not a setting; give one key of it,"
                               f" {'.'.join(keys)}.KEY=value (known: {sorted(node[keys[-1]])})")
        check_type(".".join(keys), value, node[keys[-1]], f"--set {text}")
        node[keys[-1]] = value
    return out
