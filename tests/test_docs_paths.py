"""The docs name only what a checkout has: no machine paths, and every script they cite exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md")])


def test_docs_cite_no_machine_paths():
    bad = []
    for doc in DOCS:
        for n, line in enumerate(doc.read_text().splitlines(), 1):
            if re.search(r"(?<![\w.])/(work|tmp|home|root)/", line):
                bad.append(f"{doc.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not bad, "machine paths in the docs (use a repo-relative command or a working folder):\n" + "\n".join(bad)


def test_every_cited_docs_script_is_in_the_repo():
    cited = {m for doc in DOCS for m in re.findall(r"docs/scripts/[\w.-]+\.(?:py|sh)", doc.read_text())}
    assert cited, "the docs cite docs/scripts/ (the check would be vacuous otherwise)"
    missing = sorted(c for c in cited if not (ROOT / c).is_file())
    assert not missing, missing
