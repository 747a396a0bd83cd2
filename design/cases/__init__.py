"""Built-in designs: the TOML files in this folder, by file stem."""

from __future__ import annotations

from importlib import resources

from dracon.errors import DesignError

__all__ = ["case_names", "case_text", "load_case", "case_info", "DEFAULT_CASE"]

# The design every command and API call uses when given none: the paper's arm.
DEFAULT_CASE = "yuan-book-1988"


def case_names():
    """Sorted list of str: the built-in design names."""
    root = resources.files(__name__)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def case_text(name):
    """str: the TOML text of built-in design ``name``."""
    if name not in case_names():
        raise DesignError([f"case: unknown built-in design {name!r} (known: {', '.join(case_names())})"])
    return resources.files(__name__).joinpath(f"{name}.toml").read_text(encoding="utf-8")


def load_case(name):
    """Design: the validated built-in design ``name``."""
    from ..config import loads_design

    return loads_design(case_text(name), f"case {name}")


def case_info(name):
    """dict: ``{name, description, joints, robot, urdf}`` of built-in design ``name``.

    ``urdf`` is the file the robot was read from (None for a model entered
    in :mod:`dracon.design.models`); ``source`` cites the robot's parameters.
    """
    d = load_case(name)
    return {"name": name, "description": d.description, "joints": d.n, "robot": d.robot.name,
            "urdf": d.robot.urdf, "source": d.robot.source}
