"""Sub-commands of the ``cubex`` CLI, one module each.

Each module exposes ``register(subparsers)``, which adds its parser and sets
``func`` to a callable ``(args) -> int`` (the exit status).  Library code
never prints; these modules do.
"""
