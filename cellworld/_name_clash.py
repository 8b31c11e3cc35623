"""The import name ``cellworld`` is also that of the MacIver lab's own PyPI package (which the original
environment depends on). Installed in one environment, one package silently shadows the other; this check warns
once, at import, with what to do."""
from __future__ import annotations

import importlib.metadata
import warnings

OURS = "micebench"


def foreign_distributions(candidates=("cellworld",)) -> list[str]:
    """Installed distributions among ``candidates`` (the lab's PyPI names) that provide a top-level ``cellworld``
    package (a direct metadata look-up by name: cheap at import time)."""
    found = []
    for name in candidates:
        try:
            dist = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:
            continue
        if dist.metadata["Name"].lower() == OURS:
            continue
        top = (dist.read_text("top_level.txt") or "").split()
        files = [str(f) for f in (dist.files or [])]
        if "cellworld" in top or any(f.startswith("cellworld/") for f in files):
            found.append(dist.metadata["Name"])
    return sorted(set(found))


def warn_if_shadowed() -> None:
    others = foreign_distributions()
    if others:
        warnings.warn(f"the distribution(s) {', '.join(others)} also install a top-level 'cellworld' package (the "
                      "lab's cellworld); they share this import name with micebench's arena, and whichever comes first "
                      "on sys.path wins. Keep the lab's packages in a separate environment (pip uninstall "
                      f"{' '.join(others)}), e.g. one virtual environment for the original cellworld_gym and one for "
                      "micebench.", RuntimeWarning, stacklevel=3)
