"""What an entry point wrote: its directory and the files in it, in one line (every app ends by printing it)."""
from __future__ import annotations

import pathlib


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return ""


def describe_dir(path) -> str:
    """``wrote <path>: a.csv (1.2 kB), figures/ (3 files), ...`` — the top-level entries, sorted, hidden ones
    (``.hydra/``, lock files) left out; a folder is shown with its number of files."""
    path = pathlib.Path(path)
    if not path.is_dir():
        return f"wrote nothing: {path} does not exist"
    items = []
    for p in sorted(path.iterdir()):
        if p.name.startswith("."):
            continue
        if p.is_dir():
            items.append(f"{p.name}/ ({sum(1 for q in p.rglob('*') if q.is_file())} files)")
        else:
            items.append(f"{p.name} ({_size(p.stat().st_size)})")
    return f"wrote {path}: {', '.join(items) or 'nothing'}"
