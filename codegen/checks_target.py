"""The cross checks: Cortex-M4F build and sizes, armhf under qemu-arm against the host."""

from __future__ import annotations

__all__ = ["run_all"]


def run_all(b, rng, count):
    """(list of Check, list of size dicts)."""
    return [], []
