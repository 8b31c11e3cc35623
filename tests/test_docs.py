"""The documentation stands alone: no tracked file points at documents a user of the repository does not have,
every relative link of README.md and docs/*.md resolves, and every ``docs/<name>.md §Section`` citation names a
section that exists."""
from __future__ import annotations

import pathlib
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".html", ".htm", ".j2", ".jinja", ".txt", ".cfg", ".ini"}

# Patterns are assembled from pieces so that this file does not match itself.
_SPEC = "PAPER" + "_METHODS"
FORBIDDEN = [
    (re.compile(_SPEC), "the methods summary this project was built from (use docs/PAPER.md)"),
    (re.compile("ENVIRONMENT" + "_FIDELITY"), "a document that does not exist (see docs/ENVIRONMENT.md §Fidelity)"),
    (re.compile(r"\.\./" + "shared"), "a folder outside the repository"),
    (re.compile("/work/" + "shared"), "a folder outside the repository"),
    (re.compile("shared/" + "(specs|data)/"), "a folder outside the repository"),
    (re.compile(r"\bthe " + r"issue\b", re.IGNORECASE), "a task description users do not have"),
    (re.compile(r"\bissue" + r"'s\b", re.IGNORECASE), "a task description users do not have"),
    (re.compile(r"\b" + "STACK" + r"\.md\b"), "an outside note (the project's is docs/DEPENDENCIES.md)"),
    (re.compile(r"\b" + "TDMPC2" + r"\.md\b"), "an outside note (the project's is docs/TD_MPC2.md)"),
]
# Names of outside notes; a mention is fine only where it resolves to the project's own file under docs/.
SPEC_NAMES = re.compile(r"[\w./-]*?\b(ENVIRONMENT|ANCHORS|STYLE)\.md\b")
DOCS_PATH = re.compile(r"(?<![\w/.-])docs/[\w./-]+\.md\b")
# Every pattern above needs one of these (lower-cased) substrings: lines without any are skipped unscanned (the
# reports' embedded figures are megabytes of base64 on which the patterns would backtrack for tens of seconds).
NEEDLES = ("_methods", "_fidelity", "shared", "issue", ".md")

# Lines in files that another branch is editing right now; each entry is (path, exact text). Remove an entry once
# its line is fixed (an entry that no longer matches anything is harmless, but should go).
PENDING: set[tuple[str, str]] = set()  # (file, text) lines allowed to keep an outside reference for now


def _tracked() -> list[pathlib.Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    files = [ROOT / p for p in out.decode().split("\0") if p]
    return [f for f in files if f.suffix in TEXT_SUFFIXES and f.is_file()]


def _lines(path: pathlib.Path):
    rel = path.relative_to(ROOT).as_posix()
    body = path.read_text(encoding="utf-8", errors="replace")
    if not any(needle in body.lower() for needle in NEEDLES):
        return
    for n, line in enumerate(body.splitlines(), 1):
        low = line.lower()
        if not any(needle in low for needle in NEEDLES):
            continue
        if any(rel == p and text in line for p, text in PENDING):
            continue
        yield rel, n, line


def test_no_reference_to_outside_documents():
    bad = []
    for path in _tracked():
        for rel, n, line in _lines(path):
            for pattern, why in FORBIDDEN:
                if pattern.search(line):
                    bad.append(f"{rel}:{n}: {why}: {line.strip()}")
            for m in SPEC_NAMES.finditer(line):
                target = m.group(0)
                candidates = [path.parent / target, ROOT / target]
                if "docs/" in line[:m.start()]:  # a listing such as "docs/   ENVIRONMENT.md (…)"
                    candidates.append(ROOT / "docs" / target)
                ok = [p for p in candidates if p.is_file() and p.resolve().parent == ROOT / "docs"]
                if not ok:
                    bad.append(f"{rel}:{n}: {target!r} is not a file under docs/: {line.strip()}")
            for m in DOCS_PATH.finditer(line):
                if not (ROOT / m.group(0)).is_file() and not (path.parent / m.group(0)).is_file():
                    bad.append(f"{rel}:{n}: {m.group(0)} does not exist")
    assert not bad, "references to documents users do not have:\n" + "\n".join(bad)


_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_REF_LINK = re.compile(r"^\s*\[[^\]]+\]:\s*(\S+)", re.MULTILINE)


def _markdown_files() -> list[pathlib.Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def test_markdown_links_resolve():
    bad = []
    for md in _markdown_files():
        text = md.read_text(encoding="utf-8")
        for target in [*_LINK.findall(text), *_REF_LINK.findall(text)]:
            if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
                continue  # a URL (http:, mailto:) or an anchor in the same page
            path = target.split("#", 1)[0]
            if not (md.parent / path).exists():
                bad.append(f"{md.relative_to(ROOT)}: {target}")
    assert not bad, "relative links to missing files:\n" + "\n".join(bad)


def _sections(doc: pathlib.Path) -> list[str]:
    heads = re.findall(r"^#{1,6}\s+(.+?)\s*$", doc.read_text(encoding="utf-8"), re.MULTILINE)
    return [h.replace("`", "") for h in heads]


_CITE = re.compile(r"\b((?:docs/)?[A-Z][A-Z0-9_]*\.md)`*\)?\s*§\s*([^\s,;:)]+(?: [a-z][\w-]*)*)")


def test_section_citations_exist():
    """``docs/PAPER.md §TISB``, ``[DEPENDENCIES.md](DEPENDENCIES.md) §torchrl``, ``docs/ANALYSIS.md §3``: the section exists."""
    bad, checked = [], 0
    for path in _tracked():
        for rel, n, line in _lines(path):
            for m in _CITE.finditer(line):
                name, ref = m.group(1), m.group(2).rstrip(".")
                if ref.startswith("<"):
                    continue  # "docs/PAPER.md §<name>": the pattern itself, in a doc's introduction
                if ref[0].isdigit():
                    ref = re.match(r"\d+(?:\.\d+)*", ref).group()
                doc = next((d for d in (ROOT / name, path.parent / name, ROOT / "docs" / name) if d.is_file()), None)
                if doc is None or doc.parent != ROOT / "docs":
                    continue  # not one of the project's docs: the reference test reports it
                checked += 1
                heads = _sections(doc)
                numbered = [re.match(r"(\d+(?:\.\d+)*)\.?\s", h) for h in heads]
                titles = [re.sub(r"^\d+(?:\.\d+)*\.?\s+", "", h) for h in heads]
                if ref[0].isdigit():
                    found = any(k and (ref == k.group(1) or ref.startswith(k.group(1) + ".")) for k in numbered)
                else:
                    found = any(re.match(re.escape(ref) + r"\b", t)
                                or re.match(re.escape(t.split(" (")[0]) + r"\b", ref) for t in titles)
                if not found:
                    bad.append(f"{rel}:{n}: {name} has no section {ref!r}")
    assert checked > 10
    assert not bad, "citations of missing sections:\n" + "\n".join(bad)
