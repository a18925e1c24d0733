"""generated/ holds the output for the built-in design and must match the generator.

After an intentional change to the generator or the default design, refresh it with
`python -m pytest tests/test_generated_in_sync.py --update-generated` (or `designer generate`).
The other configurations a user can pick (--px4-api v1.16, --px4-layout in-tree, --math fast)
have golden trees under tests/golden/, refreshed the same way by tests/test_golden_configs.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from designer.codegen import generate_files
from designer.codegen.output import MANIFEST, manifest_text, write_tree
from designer.design import default_design

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"


def test_generated_matches_the_generator(request):
    files = generate_files(default_design())
    if request.config.getoption("--update-generated"):
        write_tree(files, GENERATED, force=True)
    on_disk = sorted(str(p.relative_to(GENERATED)) for p in GENERATED.rglob("*") if p.is_file())
    assert on_disk == sorted([*files, MANIFEST]), "file set differs: regenerate generated/"
    stale = [rel for rel, text in files.items() if (GENERATED / rel).read_text() != text]
    assert not stale, f"out of date: {stale}; run `designer generate` (or --update-generated)"
    expected = manifest_text({k: v.encode() for k, v in files.items()})
    assert (GENERATED / MANIFEST).read_text() == expected


def test_regeneration_is_byte_identical(tmp_path):
    a = write_tree(generate_files(default_design()), tmp_path / "a")
    b = write_tree(generate_files(default_design()), tmp_path / "a")
    assert a.changed and not b.changed


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__])
