"""The cube's firmware side: the exported C library (:func:`export_c`) and its targets.

:func:`export_c` is imported lazily, so that ``cubex_pin.embedded.target`` and the
firmware tools do not pull in the MPC and the estimators.
"""

from __future__ import annotations

__all__ = ["export_c"]


def __getattr__(name: str):
    if name == "export_c":
        from .export import export_c

        return export_c
    raise AttributeError(f"module 'cubex_pin.embedded' has no attribute {name!r}")
