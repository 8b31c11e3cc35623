"""The import name ``cellworld`` is also that of the MacIver lab's own PyPI package (which the original
environment depends on). Installed in one environment, one package silently shadows the other; this check warns
once, at import, with what to do."""
from __future__ import annotations

import importlib.metadata
import warnings

OURS = "micebench"


def foreign_distributions() -> list[str]:
    """Installed distributions other than micebench that provide a top-level ``cellworld`` package."""
    try:
        owners = importlib.metadata.packages_distributions().get("cellworld", [])
    except Exception:  # broken metadata of some other package must not break the import
        return []
    return sorted({d for d in owners if d.lower() != OURS})


def warn_if_shadowed() -> None:
    others = foreign_distributions()
    if others:
        warnings.warn(f"the distribution(s) {', '.join(others)} also install a top-level 'cellworld' package (the "
                      "lab's cellworld); they share this import name with micebench's arena, and whichever comes first "
                      "on sys.path wins. Keep the lab's packages in a separate environment (pip uninstall "
                      f"{' '.join(others)}), e.g. one virtual environment for the original cellworld_gym and one for "
                      "micebench.", RuntimeWarning, stacklevel=3)
