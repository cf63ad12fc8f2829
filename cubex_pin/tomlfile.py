"""Read a TOML file with one-line errors naming the file (parameters, scenarios)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]


def read_toml(path: str | Path, error: type[Exception], what: str) -> dict[str, Any]:
    """The parsed contents of ``path``.

    Parameters
    ----------
    error : exception class
        Raised (with a one-line message) when the file cannot be read or parsed.
    what : str
        What the file is, for the message ("parameter file", "scenario file").
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"cannot read {what} {str(path)!r}: {exc.strerror or exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None
