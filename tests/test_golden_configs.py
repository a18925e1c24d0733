"""Golden output for every generator configuration a user can pick besides the default.

generated/ is the built-in design's output in the default configuration (PX4 API main,
external layout, exact maths; tests/test_generated_in_sync.py).  Each folder
tests/golden/<config>/ holds the files, and the manifest, of the output with one choice of
`designer generate` changed from the default that differ from generated/; every other file of
that output must equal generated/'s byte for byte (so no copy of an unchanged file is kept):

* ``px4-v1.16``: ``--px4-api v1.16`` (the module class on ``ModuleBase<T>``);
* ``in-tree``: ``--px4-layout in-tree`` (no ``EXTERNAL`` in CMakeLists.txt, the .px4board line);
* ``fast``: ``--math fast`` (the float32 core with the polynomial helpers, and its PX4 copy,
  beside which the module carries the exact core, ``<prefix>_f32_exact.c``, that its
  CMakeLists.txt compiles instead on the 1 MB boards).

The three choices reach disjoint code but for one file: the API only the module's .hpp/.cpp
templates, the layout only CMakeLists.txt and the .px4board file, the maths only the float32
core and CMakeLists.txt's choice of it (the f64 core and the module's own sources never read
it).  So the one combination with output of its own is fast + in-tree's CMakeLists.txt, which
is fast's without ``EXTERNAL`` (tested below).

After an intentional change to the generator, the templates or the default design, refresh
them with `python -m pytest tests/test_golden_configs.py --update-generated` (and generated/
with tests/test_generated_in_sync.py the same way).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from designer.codegen import generate_files
from designer.codegen.config import MATH_MODES
from designer.codegen.output import MANIFEST, manifest_text
from designer.codegen.px4 import APIS, DEFAULT_API, LAYOUTS
from designer.design import default_design

GOLDEN = Path(__file__).resolve().parent / "golden"
GENERATED = Path(__file__).resolve().parents[1] / "generated"
REFRESH = "python -m pytest tests/test_golden_configs.py --update-generated"

# config name -> the generate_files options it changes from the default
CONFIGS: dict[str, dict[str, Any]] = {
    "px4-v1.16": {"px4_api": "v1.16"},
    "in-tree": {"px4_layout": "in-tree"},
    "fast": {"math": "fast"},
}
DEFAULTS: dict[str, Any] = {"px4_api": DEFAULT_API, "px4_layout": LAYOUTS[0],
                            "math": MATH_MODES[0]}


@pytest.fixture(scope="module")
def design():
    return default_design()


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def _differences(expected: dict[str, bytes], on_disk: dict[str, bytes]) -> list[str]:
    """One line per file that is missing, extra or different on disk."""
    lines = [f"missing: {rel}" for rel in sorted(set(expected) - set(on_disk))]
    lines += [f"extra:   {rel}" for rel in sorted(set(on_disk) - set(expected))]
    lines += [f"differs: {rel}" for rel in sorted(set(expected) & set(on_disk))
              if expected[rel] != on_disk[rel]]
    return lines


def _write_golden(root: Path, files: dict[str, bytes]) -> None:
    """Rewrite ``root`` with exactly ``files`` (relative path -> bytes)."""
    for p in sorted(root.rglob("*"), reverse=True) if root.is_dir() else []:
        p.unlink() if p.is_file() else p.rmdir()
    for rel, data in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)


@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_golden_tree_matches_the_generator(config, design, request):
    files = generate_files(design, **CONFIGS[config])
    root = GOLDEN / config
    data = {rel: text.encode("utf-8") for rel, text in files.items()}
    default = _tree(GENERATED)
    own = {rel: b for rel, b in data.items() if default.get(rel) != b}
    own[MANIFEST] = manifest_text(data).encode("utf-8")
    if request.config.getoption("--update-generated"):
        _write_golden(root, own)
    assert root.is_dir(), f"no golden tree {root}; create it with `{REFRESH}`"
    diff = _differences(own, _tree(root))
    flags = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in CONFIGS[config].items())
    assert not diff, (f"tests/golden/{config} (designer generate {flags}) is out of date:\n  "
                      + "\n  ".join(diff) + f"\n(the other files equal generated/'s); refresh "
                      f"with `{REFRESH}`")
    assert set(data) - set(own) <= set(default)  # the rest is generated/'s, byte for byte


def test_every_choice_has_a_golden_tree():
    """Each non-default value of each `designer generate` choice has a config of its own
    (a new PX4 API version, layout or maths mode needs its golden tree here)."""
    choices = {"px4_api": APIS, "px4_layout": LAYOUTS, "math": MATH_MODES}
    assert set(DEFAULTS) == set(choices)
    covered = {(k, v) for opts in CONFIGS.values() for k, v in opts.items()}
    wanted = {(k, v) for k, values in choices.items() for v in values if v != DEFAULTS[k]}
    assert covered == wanted
    assert all(len(opts) == 1 for opts in CONFIGS.values()), "one axis changed per config"


@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_each_config_changes_the_output(config, design):
    """A golden tree that equalled generated/ would diff nothing the default does not."""
    default = generate_files(design, **DEFAULTS)
    files = generate_files(design, **CONFIGS[config])
    assert [rel for rel in files if default.get(rel) != files[rel]]


def test_fast_in_tree_is_fast_without_external(design):
    both = generate_files(design, math="fast", px4_layout="in-tree")
    fast = generate_files(design, math="fast")
    tree = generate_files(design, px4_layout="in-tree")
    cmake = f"px4/{design.module.name}/CMakeLists.txt"
    assert "\tEXTERNAL\n" in fast[cmake]
    assert both[cmake] == fast[cmake].replace("\tEXTERNAL\n", "")
    assert {rel for rel in both if both[rel] != fast.get(rel)} <= {cmake, *set(tree) - set(fast)}


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__])
