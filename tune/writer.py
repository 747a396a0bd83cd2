"""Write a design as a commented TOML design file (``--write`` of tune and propose).

The file is the design's own source text (the built-in case or the file it
was read from) with the tuned numbers put in, edited with tomlkit, which
keeps every comment and the layout of what it does not change. What is
written is parsed and validated by :func:`dracon.design.config.loads_design`
before anything touches the disk, and it is written atomically (a temporary
file in the same folder, then a rename), so an error leaves no half-written
file. The numbers are written as Python's shortest round-trip decimal, so
``api.design(path)`` reproduces them bit for bit.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import tomlkit

from dracon.design.cases import case_names, case_text
from dracon.design.config import loads_design
from dracon.design.drive_model import DRIVE_KEYS, DriveModel
from dracon.errors import DesignError
from dracon.writable import folder_problem, path_problem, write_problem

__all__ = ["source_text", "design_toml", "write_design", "write_proposal", "write_path_problems", "JOINT_KEYS",
           "GAIN_CLAIMS"]

# What the tuner and the helper set per joint (moved out of [defaults]); w0 is written only when not 0.
JOINT_KEYS = ("reference", "Q", "rho", "delta", "alpha", "w0")
# The comment on a written w0 other than 0 (docs/method.md s.4 states w_i(0) = 0).
W0_NOTE = "w_i(0) != 0: a documented deviation from docs/method.md s.4 (w_i(0) = 0)"
# Every joint note the writer adds starts so (and is replaced on a rewrite).
NOTE = "# tuned:"
# Claims that state the source's gains: they no longer describe the written design.
GAIN_CLAIMS = ("K_x", "K_b", "P")


def source_text(design):
    """(text, base_dir) of the TOML a design was read from.

    Parameters
    ----------
    design : Design

    Returns
    -------
    (str, Path or None)
        ``base_dir`` is the file's folder (None for a built-in case).

    Raises
    ------
    DesignError
        When the design was not read from a file or a built-in case.
    """
    src = design.source or ""
    if src.startswith("case ") and src[5:] in case_names():
        return case_text(src[5:]), None
    p = Path(src)
    if src and p.is_file():
        return p.read_text(encoding="utf-8"), p.resolve().parent
    raise DesignError([f"write: design {design.name!r} was not read from a file or a built-in case "
                       f"(source {src!r}), so there is no text to rewrite"])


def _num(x):
    return float(np.asarray(x, float))


def _inline(mapping):
    t = tomlkit.inline_table()
    t.update(mapping)
    return t


def _robot_path(doc, base_dir, out_dir):
    """Re-point a relative ``robot.urdf`` from the source's folder to the output's."""
    robot = doc.get("robot")
    if base_dir is None or not hasattr(robot, "get") or not isinstance(robot.get("urdf"), str):
        return
    p = Path(str(robot["urdf"]))
    if not p.is_absolute():
        robot["urdf"] = os.path.relpath((base_dir / p).resolve(), out_dir)


def design_toml(result, *, text=None, base_dir=None, out_dir=None, name=None, description=None,
                header=None, joint_notes=None, beta_note="written by dracon"):
    """The TOML text of ``result``'s design, edited into its source text.

    Parameters
    ----------
    result : DesignResult
        Its beta and every joint's reference model, Q, rho, delta and alpha
        are written (per joint), and its w0 when not 0.
    text : str, optional
        Source TOML (default: :func:`source_text` of the design).
    base_dir, out_dir : Path, optional
        Folder of the source and of the output (for a relative URDF path).
    name, description : str, optional
        New ``name`` / ``description``.
    header : str, optional
        Comment lines put at the top (each line gets ``# ``).
    joint_notes : sequence of str, optional
        One comment per joint, written in its ``[[joints]]`` table.
    beta_note : str
        The comment after ``beta`` (replacing the source's).

    Returns
    -------
    str
    """
    d = result.design
    if text is None:
        text, base_dir = source_text(d)
    doc = tomlkit.parse(text)
    if header:  # prepended as text: the body keeps its own comments and layout
        first = "# " + header.splitlines()[0].split(":")[0].split("(")[0]
        if text.startswith(first):  # a previous header of the writer: replaced, up to its blank line
            text = text.split("\n\n", 1)[1] if "\n\n" in text else ""
        text = "".join(f"# {ln}\n" if ln else "#\n" for ln in header.splitlines()) + "\n" + text
        doc = tomlkit.parse(text)
    if name is not None:
        doc["name"] = name
    if description is not None:
        doc["description"] = description
    doc["beta"] = [_num(b) for b in result.beta]
    doc["beta"].comment(beta_note)
    defaults = doc.get("defaults")
    if defaults is not None:
        for k in JOINT_KEYS:
            if k in defaults:
                del defaults[k]
    joints = doc["joints"]
    for i, jd in enumerate(d.joints):
        t = joints[i]
        for k in JOINT_KEYS:  # re-added below, after the note, in one order
            if k in t:
                del t[k]
        t = joints[i] = _without_notes(t)
        if joint_notes is not None and joint_notes[i]:
            t.add(tomlkit.comment(joint_notes[i]))
        ref = jd.reference
        t["reference"] = _inline({"a1": _num(ref.a1), "a2": _num(ref.a2), "beta_m": _num(ref.beta_m)})
        t["Q"] = [[_num(x) for x in row] for row in np.asarray(jd.Q, float)]
        for k in ("rho", "delta", "alpha"):
            t[k] = _num(getattr(jd, k))
        if isinstance(jd.w0, str) or jd.w0 != 0.0:
            t["w0"] = jd.w0 if isinstance(jd.w0, str) else _num(jd.w0)
            t["w0"].comment(W0_NOTE + (": the nominal holding torque at the start" if isinstance(jd.w0, str) else ""))
        t.add(tomlkit.nl())
    claims = doc.get("claims")
    if claims is not None:
        dropped = [k for k in GAIN_CLAIMS if k in claims]
        for k in dropped:
            del claims[k]
        if dropped:
            claims.add(tomlkit.comment(f"({', '.join(dropped)} of the source dropped: they state its gains, "
                                       f"not these)"))
    _drive_table(doc, d.drive, text, base_dir)
    _robot_path(doc, base_dir, Path(out_dir) if out_dir is not None else Path.cwd())
    return tomlkit.dumps(doc)


def _without_notes(table):
    """A copy of a joint table without a previous writer's notes (blank lines dropped)."""
    new = tomlkit.table()
    for k, v in table.value.body:
        if k is not None:
            new.add(k, v)
        elif isinstance(v, tomlkit.items.Comment):
            text = v.as_string().strip()
            if not text.startswith(NOTE):
                new.add(tomlkit.comment(text[1:].strip()))
    return new


def _drive_table(doc, drive, text, base_dir):
    """Write ``drive`` as the ``[drive]`` table when the text's differs (else keep the text's)."""
    try:
        old = loads_design(text, "<source>", base_dir).drive
    except DesignError:
        old = None
    if old == drive:
        return
    ideal = DriveModel()
    t = tomlkit.table()
    t.add(tomlkit.comment("the drive the design was tuned on (dracon.design.drive_model)"))
    for k in DRIVE_KEYS:
        v = getattr(drive, k)
        if v != getattr(ideal, k):
            t[k] = list(v) if isinstance(v, tuple) else v
    doc["drive"] = t


def _same_design(path, design):
    """True when ``path`` is a valid design file of the same robot and joint count."""
    try:
        old = loads_design(path.read_text(encoding="utf-8"), str(path), path.resolve().parent)
    except (DesignError, OSError, UnicodeDecodeError):
        return False
    return old.robot.name == design.robot.name and old.n == design.n


def write_design(result, path, **kw):
    """Write ``result``'s design to ``path`` (validated first, atomically).

    Parameters
    ----------
    result : DesignResult
    path : str or Path
        The ``.toml`` file to write (its folder must exist). An existing
        design file there of the same robot is rewritten in place, keeping
        its comments (it is then the text edited); any other file is
        replaced.
    **kw
        Of :func:`design_toml` (``name``, ``description``, ``header``,
        ``joint_notes``).

    Returns
    -------
    Path

    Raises
    ------
    DesignError
        ``write: ...`` for a folder that does not exist, or text that does
        not validate (nothing is written then).
    """
    out = Path(path)
    folder = out.resolve().parent
    problems = write_path_problems(out)
    if problems:
        raise DesignError(problems)
    if out.is_file() and "text" not in kw and _same_design(out, result.design):
        kw["text"], kw["base_dir"] = out.read_text(encoding="utf-8"), folder
    text = design_toml(result, out_dir=folder, **kw)
    loads_design(text, str(out), folder)  # raises DesignError: nothing written
    try:
        _replace_file(folder, out, text)
    except OSError as exc:
        raise DesignError([write_problem(out, "write", exc)]) from None
    return out


def _replace_file(folder, out, text):
    """``text`` into a new file in ``folder``, then renamed to ``out`` (OSError passes, nothing left)."""
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{out.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_path_problems(path):
    """Why a design file cannot be written at ``path`` (``write: ...``): an empty list when it can.

    Checked by :func:`write_design` and, with the other parameters and before any search, by
    ``api.propose`` and ``api.tune`` given ``write``: the folder must exist and take a new file
    (:func:`dracon.writable.folder_problem`), and ``path`` must not be a directory.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    list of str
    """
    if (problem := path_problem(path, "write")) is not None:
        return [problem]
    out = Path(path)
    folder = out.resolve().parent
    if not folder.is_dir():
        return [f"write: folder {str(folder)!r} does not exist"]
    if out.is_dir():
        return [f"write: {str(out)!r} is a directory"]
    problem = folder_problem(folder, "write")
    return [] if problem is None else [problem]


def write_proposal(result, proposal, path):
    """Write ``result``'s design with a feasible Proposal's beta and rho (``dracon propose --write``).

    Parameters
    ----------
    result : DesignResult
        The design the proposal was made for.
    proposal : Proposal
    path : str or Path

    Returns
    -------
    Path

    Raises
    ------
    DesignError
        For an infeasible proposal (nothing written).
    """
    from dataclasses import replace

    from dracon.design.gains import joint_gains

    if not proposal.feasible:
        raise DesignError(["write: the proposal is infeasible (no rho): nothing to write"])
    d = result.design
    beta = np.asarray(proposal.beta, float)
    joints = tuple(replace(jd, rho=float(r)) for jd, r in zip(d.joints, proposal.rho))
    gains = tuple(joint_gains(float(b), jd.reference, jd.Q) for b, jd in zip(beta, joints))
    new = replace(result, design=replace(d, joints=joints, beta=beta), beta=beta, joints=gains)
    note = (f"beta and rho from `dracon propose` (pointwise form of docs/method.md s.5, margin "
            f"{proposal.margin:g}, {proposal.points} points); certify with `dracon verify`")
    return write_design(new, path, beta_note="proposed by dracon propose", header=note)
