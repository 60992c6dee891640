"""The docs name what the tree holds: every module is in the architecture map, and the
README's links point at files and sections that exist."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def modules():
    for folder, pattern in (("harness/prigo_harness", "*.py"), ("rust/core/src", "*.rs"), ("rust/py/src", "*.rs")):
        for p in sorted((ROOT / folder).rglob(pattern)):
            if p.name not in ("__init__.py", "__main__.py", "lib.rs", "mod.rs"):
                yield p


def test_every_module_is_in_the_architecture_map():
    text = (ROOT / "docs" / "architecture.md").read_text()
    named = set(re.findall(r"[A-Za-z0-9_]+\.(?:py|rs)\b", text))
    missing = [str(p.relative_to(ROOT)) for p in modules() if p.name not in named]
    assert not missing, f"docs/architecture.md does not name {missing}"


def anchor(title: str) -> str:
    """GitHub's anchor of a heading."""
    return re.sub(r"[^a-z0-9 _-]", "", title.strip().lower()).replace(" ", "-")


def test_the_front_page_links_resolve():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    for target in re.findall(r"\]\(([^)]+)\)", readme):
        path, _, frag = target.partition("#")
        doc = ROOT / path if path else ROOT / "README.md"
        assert doc.exists(), target
        if frag:
            heads = {anchor(h) for h in re.findall(r"^#+ (.+)$", doc.read_text(), re.M)}
            assert frag in heads, target
