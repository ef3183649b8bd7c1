"""Where the shipped hardware targets and models are: in a checkout or in an installed wheel.

A checkout keeps them at the repository's top level (``targets/``, ``models/``, beside the
package); a wheel installs them inside the package as ``snncompiler/_shipped/<name>``
(setup.py). :func:`shipped_dir` returns whichever exists, the installed copy first.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def shipped_dir(name: str) -> Path:
    """The folder of shipped ``name`` (``"targets"`` or ``"models"``)."""
    installed = _PACKAGE / "_shipped" / name
    return installed if installed.is_dir() else _PACKAGE.parent / name
