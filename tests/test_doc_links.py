"""Every relative link of the README and docs/ resolves: the file exists, and a #anchor names one of its headings
(GitHub's rule: lower case, punctuation dropped, spaces as hyphens). Results move between the README, docs/ and
docs/history/ as they are rerun; a link left behind is a dead end for a new user."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _prose(md: Path) -> str:
    """The file without its fenced code blocks (a `# comment` there is no heading, a `](x)` no link)."""
    return re.sub(r"^```.*?^```", "", md.read_text(), flags=re.S | re.M)


def _anchors(md: Path) -> set[str]:
    out, seen = set(), {}
    for line in _prose(md).splitlines():
        m = re.match(r"^#+\s+(.*)", line)
        if m:
            a = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-")
            n = seen.get(a, 0)
            seen[a] = n + 1
            out.add(a if n == 0 else f"{a}-{n}")   # GitHub's suffix for a repeated heading
    return out


def test_relative_links_and_anchors_resolve():
    bad = []
    for md in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for link in re.findall(r"\]\(([^)\s]+)\)", _prose(md)):
            if re.match(r"^[a-z]+:", link):
                continue
            path, _, anchor = link.partition("#")
            target = (md.parent / path) if path else md
            if not target.exists():
                bad.append(f"{md.relative_to(ROOT)}: {link} (no such file)")
            elif anchor and target.suffix == ".md" and anchor not in _anchors(target):
                bad.append(f"{md.relative_to(ROOT)}: {link} (no such heading)")
    assert not bad, "\n".join(bad)
