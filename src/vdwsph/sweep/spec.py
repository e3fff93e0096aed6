"""Sweep files: a base scene and the keys to vary, expanded into validated members.

A sweep file is TOML::

    [sweep]
    name = "phase_diagram"     # default: the file's stem
    scene = "slab"             # base scene: a bundled scene name or a path
                               # (relative to the sweep file); or give [scene]
    set = ["numerics.h=1.5"]   # overrides applied to every member (optional)
    threads = 1                # OpenMP threads per member (default 1)
    backend = "fortran"        # compute backend (default: the scene's)
    seed_key = "particles.seed"  # the key whose members are grouped as seeds
    reference = {"numerics.dt" = 5e-5}  # the group the others are compared with
                               # (accuracy.csv: difference and seed scatter)

    [scene]                    # an inline base scene instead of sweep.scene:
    [scene.domain]             # the tables of a scene file under "scene."
    ...

    [axes]                     # dotted scene keys (those of `sph-run --set`)
    "stage.2.temperature" = [0.5, 0.6, 0.7]      # mapped to lists of values,
    "particles.seed" = [1, 2, 3, 4]              # combined as a product

    [[member]]                 # explicit members: each table sets keys that go
    "stage.1.temperature" = 0.5                  # together; when [axes] is also
    "domain.box" = [10.0, 10.0, 30.0]            # given, each member table is
                                                 # crossed with the axes' product
    [quick]                    # the --quick variant: replaces sweep.set ("set"),
    set = ["stage.1.steps=200"]  # axes of the same key ([quick.axes]) and the
    [quick.axes]               # member tables ([[quick.member]]) it gives
    "particles.seed" = [1]

Every member's resolved scene is validated before anything runs; all errors
are reported together by :class:`SweepError`, each naming the member and the
key.  A member is identified by a short hash of its resolved scene text (with
the run-file names left out), which names its folder: running a sweep again
finds the members it has already run.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from vdwsph import backends
from vdwsph.scene import Scene, SceneError, find_scene, parse_scene, toml_value

__all__ = [
    "SweepError",
    "Member",
    "Sweep",
    "load_sweep",
    "parse_sweep",
    "make_sweep",
    "find_sweep",
    "bundled_sweeps",
    "RUN_FILE",
    "CHECKPOINT_FILE",
]

RUN_FILE = "run.h5"
CHECKPOINT_FILE = "run.checkpoint.h5"
HASH_LENGTH = 12

_SWEEP_KEYS = ("name", "scene", "set", "threads", "backend", "seed_key", "reference")
_TOP_KEYS = ("sweep", "scene", "axes", "member", "quick")
_QUICK_KEYS = ("set", "axes", "member")


class SweepError(ValueError):
    """An invalid sweep: ``errors`` lists every problem found (one line each)."""

    def __init__(self, errors: Sequence[str]) -> None:
        self.errors = list(errors)
        super().__init__("\n".join(self.errors))


@dataclass(frozen=True)
class Member:
    """One run of a sweep: its number (from 1), the values it sets, its resolved scene.

    ``values`` maps dotted scene keys to the TOML values this member gives them
    (the axis values and its member table); ``scene`` is validated with the
    sweep's threads and backend and placeholder run-file names; ``key`` is the
    short hash of its resolved text that names its folder.
    """

    index: int
    values: dict[str, Any]
    overrides: tuple[str, ...]
    scene: Scene = field(repr=False)
    key: str

    def label(self) -> str:
        """``member 3 (particles.seed=2, stage.2.temperature=0.6)``."""
        inner = ", ".join(f"{k}={toml_value(v)}" for k, v in self.values.items())
        return f"member {self.index}" + (f" ({inner})" if inner else "")


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: its members, threads and backend per member, and its source."""

    name: str
    source: str
    base_text: str
    base_source: str
    members: tuple[Member, ...]
    axes: tuple[str, ...]
    threads: int
    backend: str
    seed_key: str
    common: tuple[str, ...] = ()
    reference: dict[str, Any] = field(default_factory=dict)

    def member_scene_text(self, member: Member, folder: str | os.PathLike[str]) -> str:
        """The resolved scene of ``member`` with its run and checkpoint files in ``folder``."""
        folder = Path(folder).resolve()
        out = [f"output.file={toml_value(str(folder / RUN_FILE))}",
               f"output.checkpoint_file={toml_value(str(folder / CHECKPOINT_FILE))}"]
        scene = parse_scene(_strip_comments(member.scene.to_toml()),
                            source=f"{self.name}: {member.label()}", overrides=out)
        return scene.to_toml()


def _strip_comments(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if not line.startswith("#")) + "\n"


def _scene_table_text(raw: Mapping[str, Any]) -> str:
    """TOML text of an inline scene (tables of tables and arrays of tables)."""
    lines: list[str] = []

    def table(prefix: str, body: Mapping[str, Any], header: str) -> None:
        lines.append(header)
        subs = []
        for k, v in body.items():
            if isinstance(v, dict):
                subs.append((k, v))
            else:
                lines.append(f"{k} = {toml_value(v)}")
        for k, v in subs:
            table(f"{prefix}.{k}", v, f"[{prefix}.{k}]")
        lines.append("")

    for name, body in raw.items():
        if isinstance(body, list) and all(isinstance(b, dict) for b in body):
            for b in body:
                table(name, b, f"[[{name}]]")
        elif isinstance(body, dict):
            table(name, body, f"[{name}]")
        else:
            lines.append(f"{name} = {toml_value(body)}")
    return "\n".join(lines) + "\n"


def bundled_sweeps() -> list[str]:
    """Names of the sweeps shipped in ``vdwsph/sweeps``."""
    folder = resources.files("vdwsph.sweeps")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def find_sweep(name_or_path: str | os.PathLike[str]) -> Path:
    """The file of a sweep: an existing path, or the name of a bundled sweep."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    name = path.name[:-5] if path.name.endswith(".toml") else path.name
    if path.parent == Path("."):
        resource = resources.files("vdwsph.sweeps") / f"{name}.toml"
        if resource.is_file():
            return Path(str(resource))
    raise SweepError([f"{name_or_path}: no such sweep file and no bundled sweep of that name "
                      f"(bundled: {', '.join(bundled_sweeps())})"])


def _axes(raw: Any, where: str, errors: list[str]) -> dict[str, list[Any]]:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        errors.append(f"{where}: must be a table of dotted keys mapped to lists")
        return {}
    axes: dict[str, list[Any]] = {}
    for key, values in raw.items():
        if isinstance(values, dict):
            errors.append(f"{where}: {key}: write the dotted key in quotes, "
                          f'e.g. "stage.2.temperature" = [0.5, 0.6]')
        elif not isinstance(values, list):
            errors.append(f"{where}: {key}: expected a list of values, got {_describe(values)}")
        elif not values:
            errors.append(f"{where}: {key}: empty list; give at least one value")
        elif "." not in key:
            errors.append(f"{where}: {key}: not a dotted scene key (table.key, e.g. numerics.dt)")
        else:
            axes[key] = values
    return axes


def _members(raw: Any, where: str, errors: list[str]) -> list[dict[str, Any]]:
    if raw is None:
        return []
    if not isinstance(raw, list) or not all(isinstance(m, dict) for m in raw):
        errors.append(f"{where}: must be an array of tables ([[{where}]])")
        return []
    out = []
    for i, table in enumerate(raw, start=1):
        bad = [k for k, v in table.items() if isinstance(v, dict) or "." not in k]
        for k in bad:
            errors.append(f"{where} table {i}: {k}: not a dotted scene key with a value "
                          f'(write e.g. "stage.2.temperature" = 0.5)')
        if not table:
            errors.append(f"{where} table {i}: empty; give at least one key")
        out.append({k: v for k, v in table.items() if k not in bad})
    return out


def _unsourced(exc: Exception, source: str) -> str:
    text = str(exc)
    return text[len(source) + 2:] if text.startswith(source + ": ") else text


def _describe(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def _keyed_table(raw: Mapping[str, Any], name: str, allowed: Sequence[str],
                 errors: list[str]) -> dict[str, Any]:
    """Table ``name`` of the sweep file ({} if absent); not a table or an unknown key: errors."""
    table = raw.get(name, {})
    if not isinstance(table, dict):
        errors.append(f"{name}: must be a table")
        return {}
    for key in table:
        if key not in allowed:
            errors.append(f"{name}.{key}: unknown key (keys are {', '.join(allowed)})")
    return table


def _strings(raw: Any, where: str, errors: list[str]) -> list[str]:
    if raw is None:
        return []
    if not isinstance(raw, list) or not all(isinstance(s, str) for s in raw):
        errors.append(f'{where}: expected a list of "table.key=value" strings')
        return []
    return list(raw)


def _grouped(messages: list[tuple[int, str]], total: int) -> list[str]:
    """One line per distinct message, naming every member it applies to."""
    by_text: dict[str, list[int]] = {}
    for index, text in messages:
        by_text.setdefault(text, []).append(index)
    lines = []
    for text, idx in by_text.items():
        who = (f"member {idx[0]}" if len(idx) == 1 else
               "all members" if len(idx) == total else
               "members " + ", ".join(str(i) for i in idx))
        lines.append(f"{who}: {text}")
    return lines


def make_sweep(
    base: str | os.PathLike[str] | Mapping[str, Any],
    axes: Mapping[str, Sequence[Any]] | None = None,
    members: Iterable[Mapping[str, Any]] = (),
    *,
    name: str = "sweep",
    common: Iterable[str] = (),
    threads: int = 1,
    backend: str | None = None,
    seed_key: str = "particles.seed",
    reference: Mapping[str, Any] | None = None,
    source: str = "<sweep>",
    relative_to: str | os.PathLike[str] | None = None,
) -> Sweep:
    """A validated :class:`Sweep` from a base scene and the values to vary.

    ``base`` is a bundled scene name, a scene file, or a mapping of scene
    tables; ``axes`` maps dotted keys to lists (a product); ``members`` gives
    explicit tables of key values (each crossed with the axes' product when
    both are given); ``common`` are overrides ("table.key=value") for every
    member.  Raises :class:`SweepError` listing every error at once.
    """
    errors: list[str] = []
    reference = dict(reference or {})
    axes_d = _axes(dict(axes) if axes is not None else None, "axes", errors)
    member_tables = _members([dict(m) for m in members], "member", errors) if members else []
    common = tuple(common)
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        errors.append(f"sweep.threads: expected an integer >= 1, got {_describe(threads)}")
        threads = 1
    if backend is not None and backend not in backends.NAMES:
        errors.append(f"sweep.backend: {backend!r} is not one of {', '.join(backends.NAMES)}")
        backend = None
    # The base scene.
    base_text, base_source = "", source
    if isinstance(base, Mapping):
        base_text, base_source = _scene_table_text(base), f"{source}: [scene]"
    else:
        path = Path(base)
        if relative_to is not None and not path.is_absolute():
            candidate = Path(relative_to) / path
            if candidate.is_file():
                path = candidate
        try:
            found = find_scene(path)
            base_text, base_source = found.read_text(encoding="utf-8"), str(found)
        except (SceneError, OSError) as exc:
            errors.append(f"sweep.scene: {exc}")
    if errors:
        raise SweepError([f"{source}: {e}" for e in errors])
    points = [dict(zip(axes_d, combo, strict=True))
              for combo in itertools.product(*axes_d.values())] if axes_d else [{}]
    tables = member_tables or [{}]
    combos = [{**t, **p} for t in tables for p in points]
    if combos == [{}] and not common:
        raise SweepError([f"{source}: no members: give [axes] with lists of values or "
                          "[[member]] tables"])
    # Resolve and validate every member.
    messages: list[tuple[int, str]] = []
    resolved: list[Member] = []
    for index, values in enumerate(combos, start=1):
        try:
            sets = [f"{k}={toml_value(v)}" for k, v in values.items()]
        except TypeError as exc:
            messages.append((index, f"{exc}"))
            continue
        runtime = [f"numerics.threads={threads}", f"output.file={toml_value(RUN_FILE)}",
                   f"output.checkpoint_file={toml_value(CHECKPOINT_FILE)}"]
        if backend is not None:
            runtime.append(f"numerics.backend={toml_value(backend)}")
        try:
            scene = parse_scene(base_text, source=base_source,
                                overrides=[*common, *sets, *runtime])
        except SceneError as exc:
            # Every key on its own, so that all the bad keys are named at once.
            alone = []
            for one in sets:
                try:
                    parse_scene(base_text, source=base_source, overrides=[*common, one])
                except SceneError as single:
                    alone.append(_unsourced(single, base_source))
            for text in alone or [_unsourced(exc, base_source)]:
                messages.append((index, text))
            continue
        digest = hashlib.sha256(_strip_comments(scene.to_toml()).encode()).hexdigest()
        resolved.append(Member(index, values, tuple(sets), scene, digest[:HASH_LENGTH]))
    lines = _grouped(messages, len(combos))
    seen: dict[str, int] = {}
    for m in resolved:
        if m.key in seen:
            lines.append(f"members {seen[m.key]} and {m.index} resolve to the same scene")
        seen.setdefault(m.key, m.index)
    if lines:
        raise SweepError([f"{source}: {line}" for line in lines])
    used_backend = backend or resolved[0].scene.numerics.backend
    keys = list(dict.fromkeys(k for m in resolved for k in m.values))
    if reference:
        bad = [k for k in reference if k not in keys or k == seed_key]
        if bad:
            raise SweepError([f"{source}: sweep.reference: {k}: not a key the members vary "
                              f"(they vary {', '.join(keys)})" for k in bad])
        if not any(all(m.values.get(k) == v for k, v in reference.items()) for m in resolved):
            raise SweepError([f"{source}: sweep.reference: no member has "
                              + ", ".join(f"{k}={toml_value(v)}" for k, v in reference.items())])
    return Sweep(name=name, source=source, base_text=base_text, base_source=base_source,
                 members=tuple(resolved), axes=tuple(keys), threads=threads,
                 backend=used_backend, seed_key=seed_key, common=common,
                 reference=reference)


def parse_sweep(text: str, source: str = "<sweep>", quick: bool = False,
                relative_to: str | os.PathLike[str] | None = None,
                threads: int | None = None, backend: str | None = None) -> Sweep:
    """Validate sweep ``text`` (TOML); ``quick`` applies its [quick] table;
    ``threads`` and ``backend`` replace the file's sweep.threads and sweep.backend."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError([f"{source}: invalid TOML: {exc}"]) from None
    errors: list[str] = []
    for key in raw:
        if key not in _TOP_KEYS:
            errors.append(f"{key}: unknown table (tables are {', '.join(_TOP_KEYS)})")
    head = _keyed_table(raw, "sweep", _SWEEP_KEYS, errors)
    quick_t = _keyed_table(raw, "quick", _QUICK_KEYS, errors)
    if quick and not quick_t:
        errors.append("quick: this sweep has no [quick] variant")
    has_scene, has_inline = "scene" in head, "scene" in raw
    if has_scene == has_inline:
        errors.append("sweep.scene: give the base scene either as sweep.scene (a bundled "
                      "name or a file) or as inline [scene] tables, exactly one of them")
    for key, kind in (("name", str), ("scene", str), ("seed_key", str), ("backend", str)):
        if key in head and not isinstance(head[key], kind):
            errors.append(f"sweep.{key}: expected a string, got {_describe(head[key])}")
    common = _strings(head.get("set"), "sweep.set", errors)
    if "reference" in head and not isinstance(head["reference"], dict):
        errors.append("sweep.reference: expected a table of axis values, e.g. "
                      '{"numerics.dt" = 5e-5}')
    axes = _axes(raw.get("axes"), "axes", errors)
    members = _members(raw.get("member"), "member", errors)
    if quick and quick_t:
        if "set" in quick_t:
            common = _strings(quick_t["set"], "quick.set", errors)
        axes.update(_axes(quick_t.get("axes"), "quick.axes", errors))
        if "member" in quick_t:
            members = _members(quick_t["member"], "quick.member", errors)
    if errors:
        raise SweepError([f"{source}: {e}" for e in errors])
    name = head.get("name") or Path(source).stem
    if quick:
        name = f"{name}_quick"
    base = raw["scene"] if has_inline else head["scene"]
    return make_sweep(base, axes or None, members, name=name, common=common,
                      threads=threads if threads is not None else head.get("threads", 1),
                      backend=backend or head.get("backend"),
                      seed_key=head.get("seed_key", "particles.seed"),
                      reference=head.get("reference") if isinstance(head.get("reference"),
                                                                     dict) else None,
                      source=source,
                      relative_to=relative_to)


def load_sweep(path_or_name: str | os.PathLike[str], quick: bool = False,
               threads: int | None = None, backend: str | None = None) -> Sweep:
    """Read and validate a sweep file or bundled sweep; see :func:`parse_sweep`."""
    path = find_sweep(path_or_name)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError([f"{path}: cannot read the sweep: {exc}"]) from None
    return parse_sweep(text, source=str(path), quick=quick, relative_to=path.parent,
                       threads=threads, backend=backend)
