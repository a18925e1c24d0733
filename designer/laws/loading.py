"""Which law a design flies, and where its gains come from: the one entry point of the CLI.

A law is named by a *spec*: a registered name (:data:`designer.laws.LAWS`, or ``ctsmbaadc``,
the paper's law, :mod:`designer.law`, which has no :class:`Law` object yet and is returned as
``None``); else the name of an entry point in the group ``designer.laws`` (an installed
package's law); else the path of a ``.py`` file that defines ``LAW``, a :class:`Law`,
imported under a unique module name.  A user's law gets a name of its own
(``[a-z][a-z0-9_]{0,15}``, no built-in law's nor a design section's), which is also the
design file's section of its rows.

:func:`load` reads a design file with every known law's table (:func:`law_tables`): the
built-in laws' sections are accepted whatever law the file names (the simulator compares
them all), and the selected user law's section too.  Every error is a :class:`LawError`, a
:class:`designer.design.DesignError`, naming the spec and the rule.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import importlib.util
import itertools
import json
import os
import re
import sys
from pathlib import Path

from designer import laws as registry
from designer.design import (
    DEFAULT_LAW,
    LAW_KEY,
    LAW_NAME_RULE,
    SECTIONS,
    Design,
    DesignError,
    LawTables,
    default_design,
    design_from_dict,
    design_to_toml,
    law_spec_of,
    read_design_data,
)
from designer.laws import LAWS
from designer.laws.base import Law

GROUP = "designer.laws"  # the entry-point group of installed laws
_COUNTER = itertools.count()
# id(law) -> (law, the resolved file it was imported from): every law loaded from a file
_SOURCES: dict[int, tuple[Law, Path]] = {}


class LawError(DesignError):
    """A law spec that names no usable law; the message names the spec and the rule."""


def builtin_names() -> tuple[str, ...]:
    """Every built-in law's name, the paper's first (what ``--law``'s help lists)."""
    return tuple(dict.fromkeys((DEFAULT_LAW, *LAWS)))


def resolve(spec: str, base: Path | None = None) -> Law | None:
    """The law ``spec`` names (see the module docstring); ``None`` is the paper's law.  A file
    path is relative to ``base`` (default: the working directory)."""
    return _resolve(spec, base)[0]


def _resolve(spec: str, base: Path | None,
             head: str | None = None) -> tuple[Law | None, Path | None]:
    """(law, the file it came from or None); ``head`` starts every message (the spec)."""
    head = head if head is not None else f"law {spec!r}"
    if spec in LAWS:
        return LAWS[spec], None
    if spec == DEFAULT_LAW:
        return None, None
    found = list(importlib.metadata.entry_points(group=GROUP, name=spec))
    if len(found) > 1:
        where = ", ".join(sorted(ep.value for ep in found))
        raise LawError(f"{head}: {len(found)} entry points in group {GROUP} have this "
                       f"name ({where}): uninstall all but one")
    if found:
        ep = found[0]
        try:
            obj = ep.load()
        except (Exception, SystemExit) as exc:
            raise LawError(f"{head}: importing its entry point {ep.value} (group "
                           f"{GROUP}) failed: {type(exc).__name__}: {exc}") from None
        law = _user_law(head, obj, f"its entry point {ep.value} (group {GROUP})")
        if law.name != spec:
            raise LawError(f"{head}: its entry point {ep.value} gives a law named "
                           f"{law.name!r}: an entry point's name must be its law's name")
        return law, None
    path = Path(spec).expanduser()
    if not path.is_absolute():
        path = (base if base is not None else Path.cwd()) / path
    if not spec.endswith(".py"):
        if path.exists():
            raise LawError(f"{head}: {path} is not a .py file: a law file is Python "
                           "source that defines LAW")
        raise LawError(f"{head}: no such law: not a built-in one "
                       f"({', '.join(builtin_names())}), no entry point of that name in group "
                       f"{GROUP}, and no .py file")
    if not path.exists():
        raise LawError(f"{head}: no such file {path}")
    if not path.is_file():
        raise LawError(f"{head}: {path} is not a .py file (a directory?)")
    law = _user_law(head, _import_file(head, path), str(path))
    _SOURCES[id(law)] = (law, path.resolve())
    return law, path


def _import_file(head: str, path: Path) -> object:
    """The ``LAW`` of the file, imported as a fresh module of its own."""
    name = f"designer_user_law_{next(_COUNTER)}_{re.sub(r'[^0-9A-Za-z_]', '_', path.stem)}"
    mspec = importlib.util.spec_from_file_location(name, path)
    if mspec is None or mspec.loader is None:
        raise LawError(f"{head}: {path} cannot be imported as a Python module")
    module = importlib.util.module_from_spec(mspec)
    sys.modules[name] = module  # dataclasses and pickling look the module up by name
    try:
        mspec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:
        del sys.modules[name]
        raise LawError(f"{head}: importing {path} failed: {type(exc).__name__}: "
                       f"{exc}") from None
    if not hasattr(module, "LAW"):
        del sys.modules[name]
        raise LawError(f"{head}: {path} defines no LAW: a law file sets LAW to a "
                       "designer.laws.base.Law")
    return module.LAW


def _user_law(head: str, obj: object, where: str) -> Law:
    """``obj`` if it is a Law with a name of its own, else LawError."""
    if not isinstance(obj, Law):
        raise LawError(f"{head}: the LAW of {where} is a {type(obj).__name__}, not a "
                       "designer.laws.base.Law")
    pattern, rule = LAW_NAME_RULE
    if not isinstance(obj.name, str) or not re.fullmatch(pattern, obj.name):
        raise LawError(f"{head}: the name {obj.name!r} of the law of {where} must be a "
                       f"{rule} ({pattern}): it names the design section of its rows")
    if obj.name in builtin_names():
        raise LawError(f"{head}: the law of {where} is named {obj.name!r}, a built-in "
                       "law's name: give it a name of its own")
    if obj.name in SECTIONS or obj.name == LAW_KEY:
        raise LawError(f"{head}: the law of {where} is named {obj.name!r}, a design "
                       f"file's own key: give it another name (not {', '.join(SECTIONS)}, "
                       f"{LAW_KEY})")
    return obj


def law_tables(law: Law | None = None) -> LawTables:
    """The law sections a design file may hold: every registered law's table, and ``law``'s
    (a user's law) -- what :func:`designer.design.design_from_dict` is given."""
    tables = {name: reg.params for name, reg in LAWS.items()}
    if law is not None:
        tables[law.name] = law.params
    return tables


def load(design_path: str | Path | None,
         law_spec: str | None = None) -> tuple[Design, Law | None]:
    """The design of ``design_path`` (None: the built-in one) and its law: ``law_spec``
    (``--law``; a file relative to the working directory) in place of the file's ``law`` (a
    file relative to the file's folder).  The law is None for the paper's law (no Law object
    yet).  ``Design.law`` keeps the spec, a file path made relative to the design's folder."""
    if design_path is None:
        data, source, base = None, "<built-in>", Path.cwd()
    else:
        data = read_design_data(design_path)
        source, base = str(Path(design_path)), Path(design_path).parent
    if law_spec is not None:
        law, path = _resolve(law_spec, Path.cwd(), f"--law {law_spec}")
        spec = law_spec if path is None else relative(path, base)
    else:
        spec = law_spec_of(data, source) if data is not None else DEFAULT_LAW
        law, _ = _resolve(spec, base, f"{source}: {LAW_KEY} = {json.dumps(spec)}")
    design = (design_from_dict(data, source, law_tables(law)) if data is not None
              else default_design())
    return dataclasses.replace(design, law=spec), law


def law_of(design: Design) -> Law | None:
    """The law ``design.law`` names, a file relative to the design file's folder (the working
    directory for a design not read from a file), as :func:`load` returned it."""
    return _resolve(design.law, _base(design),
                    f"{design.source}: {LAW_KEY} = {json.dumps(design.law)}")[0]


def _base(design: Design) -> Path:
    """The folder a design's law file is relative to: the design file's, else the working
    directory."""
    source = Path(design.source)
    return source.parent if source.is_file() else Path.cwd()


def source_of(law: Law) -> Path | None:
    """The resolved file this process loaded ``law`` from (None: a built-in law, an entry
    point's, or one made in code)."""
    found = _SOURCES.get(id(law))
    return found[1] if found is not None and found[0] is law else None


def registered(design: Design) -> Law | None:
    """The user law registered in this process (:data:`designer.laws.USER_LAWS`) that
    ``design.law`` names, without importing anything: the one loaded from the file it names
    (relative to the design's folder), else the one of that name (an entry point's law is
    named as its entry point); None when there is none."""
    spec = design.law
    if not spec.endswith(".py"):
        return registry.USER_LAWS.get(spec)
    path = (_base(design) / Path(spec).expanduser()).resolve()
    return next((law for law in registry.USER_LAWS.values() if source_of(law) == path), None)


def init_toml(target: str | Path | None, law_spec: str | None = None) -> str:
    """What ``designer init [--law SPEC] TARGET`` writes: the paper's design naming the law
    (a file relative to TARGET's folder; None or "-": the working directory), the law's own
    section with its rows as comments to fill in."""
    base = Path.cwd() if target in (None, "-") else Path(target).parent
    law, path = (None, None) if law_spec is None else _resolve(law_spec, Path.cwd(),
                                                                f"--law {law_spec}")
    spec = DEFAULT_LAW if law_spec is None else (
        law_spec if path is None else relative(path, base))
    design = dataclasses.replace(default_design(), law=spec)
    return design_to_toml(design, {law.name: law.params} if law is not None else None)


def relative(path: Path, base: Path) -> str:
    """``path`` as the design file would name it: relative to its folder where possible."""
    try:
        return os.path.relpath(path.resolve(), base.resolve())
    except ValueError:  # another drive
        return str(path)
