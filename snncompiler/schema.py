"""Reading user YAML files into strict pydantic models, with errors that name file and key.

Targets (:mod:`snncompiler.target`) and recipes (:mod:`snncompiler.recipe`) share this: a file
that is not a YAML mapping, an unknown key, a missing key or a wrong value becomes the caller's
error class (``TargetError``, ``ConfigError``) naming the file, listing every problem at once
as ``dotted.key: what is wrong``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from snncompiler.errors import SnncError
from snncompiler.safe_files import MAX_CONFIG_BYTES, read_input_bytes


#: The safe loader, in C when PyYAML was built with libyaml (ten times faster; same documents).
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class StrictOptions(BaseModel):
    """Base of every options model: frozen, unknown keys refused, no silent type coercion.

    A stage's options are one such model, used by the stage itself and embedded as they are
    in the recipe (:class:`snncompiler.recipe.Recipe`) and hence in a build's manifest.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


def read_yaml_mapping(path: Path, error: type[SnncError], what: str) -> dict[str, Any]:
    """Parse ``path`` with the safe loader (:data:`SAFE_LOADER`); it must hold a mapping.

    The file must be a regular file (not a FIFO, device or symlink) of at most
    :data:`~snncompiler.safe_files.MAX_CONFIG_BYTES`.

    Parameters
    ----------
    path
        The YAML file.
    error
        The :class:`SnncError` subclass to raise.
    what
        What the file is, for messages (``"target file"``, ``"recipe"``).
    """
    data = read_input_bytes(path, what, error, max_bytes=MAX_CONFIG_BYTES)
    try:
        data = yaml.load(data.decode("utf-8"), Loader=SAFE_LOADER)
    except (yaml.YAMLError, UnicodeDecodeError, RecursionError) as exc:
        raise error(f"{path} is not valid YAML text: {type(exc).__name__}: {str(exc)[:200]}") from None
    if not isinstance(data, dict):
        raise error(f"{path} must hold a mapping of keys, not {type(data).__name__}")
    return data


def _short_repr(value: Any, max_chars: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= max_chars else text[:max_chars - 3] + "..."


def validation_problems(exc: ValidationError, unknown_key_hint: str) -> list[str]:
    """One ``key: problem`` line per pydantic error; ``unknown_key_hint`` follows unknown keys."""
    problems = []
    for err in exc.errors():
        key = ".".join(str(p) for p in err["loc"]) or "(top level)"
        if err["type"] == "extra_forbidden":
            problems.append(f"{key}: unknown key ({unknown_key_hint})")
        elif err["type"] == "missing":
            problems.append(f"{key}: missing key")
        else:
            problems.append(f"{key}: {err['msg']} (got {_short_repr(err.get('input'))})")
    return problems


def validate_model(model: type[BaseModel], data: dict[str, Any], error: type[SnncError],
                   summary: str, unknown_key_hint: str) -> Any:
    """``model.model_validate(data)``, raising ``error(summary, problems)`` on failure."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise error(summary, validation_problems(exc, unknown_key_hint)) from None
