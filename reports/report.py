"""The report's content from a pipeline's results: the document and results.json.

results.json holds every number the report prints: the stages' own
``to_dict()`` forms (so each number is the value the stage computed, not a
rounded copy), the paper table, the figures' captions and the provenance.
Two kinds of key are dropped so that the same input gives the same file:
wall times (:data:`TIMING_KEYS`) and codegen's absolute output path (``out``
becomes ``"c"``, the directory beside the report). Its schema is
``results.schema.json`` beside this module (:data:`SCHEMA_PATH`).
"""

from __future__ import annotations

from pathlib import Path

from .content import bounds_section, closure_section, gains_section, robot_section, split_section
from .content_extra import robustness_section, tune_section
from .content_sim import codegen_section, findings_items, simulation_section, stages_section
from .document import Document, Items, Para, Section, Table
from .fmt import num
from .paper import paper_rows, paper_section
from .pipeline import CODEGEN_SUBDIR, OPTIONAL_STAGES, STAGE_NAMES
from .provenance import provenance

__all__ = ["assemble", "clean", "stage_dicts", "figure_list", "stamp_line", "TIMING_KEYS", "SCHEMA_PATH",
           "SCHEMA_ID", "MEASURED_KEY"]

# robustness execution times too (set-up, CPU per process): machine- and load-dependent.
TIMING_KEYS = frozenset({"seconds", "wall_time_s", "setup_s", "runs_cpu_s", "cpu_s_per_process"})
SCHEMA_PATH = Path(__file__).with_name("results.schema.json")
SCHEMA_ID = "dracon-report-results/1"
# results.json's one machine-dependent entry (written on one line, beside "generated").
MEASURED_KEY = "measured_here"


def clean(obj):
    """A JSON-able value without the keys in TIMING_KEYS, at any depth."""
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [clean(v) for v in obj]
    return obj


def stage_dicts(pipeline):
    """dict name -> the stage's cleaned ``to_dict()`` (None when it did not give a result).

    The stages of OPTIONAL_STAGES are keys only when they were requested.
    """
    out = {}
    for name in (*STAGE_NAMES, *(n for n in OPTIONAL_STAGES if n in pipeline.outcomes)):
        r = pipeline.result(name)
        out[name] = None if r is None else clean(r.to_dict())
    if out["codegen"] is not None:
        # The report's copy of the C sources is the directory beside it, always written afresh
        # (a given codegen result may come from a directory it found unchanged).
        out["codegen"].update(out=CODEGEN_SUBDIR, written=True)
    return out


def _glance(dicts, rows):
    items = []
    dd, vd, cd, cg = dicts["design"], dicts["verify"], dicts["closure"], dicts["codegen"]
    if dd is not None:
        m = dd["matching"]
        items.append(f"matching condition (2-7a): {'satisfied' if m['satisfied'] else 'violated'} "
                     f"(sup ||E||_2 = {num(m['norm_E_sup'])})")
    if vd is not None:
        items.append("verify: " + ", ".join(f"{c['name']} {c['verdict']}" for c in vd["checks"]))
    if cd is not None:
        items.append(f"closure check: {cd['verdict']}")
    if cg is not None and cg.get("check"):
        items.append(f"generated C: check {'passed' if cg['check']['passed'] else 'failed'}")
    if rows:
        counts = {}
        for r in rows:
            counts[r[3]] = counts.get(r[3], 0) + 1
        items.append("the paper's statements: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())))
    blocks = [Items(tuple(items))]
    if dd is not None and dd["findings"]:
        blocks += [Para("Findings of the design step:"), findings_items(dd)]
    return Section("glance", "At a glance", tuple(blocks))


def figure_list(figures):
    """Every figure in the report's order: list of (stem, caption, svg)."""
    out = [figures["heatmap"]] if figures.get("heatmap") else []
    for key in ("simulation", *OPTIONAL_STAGES):
        out += list(figures.get(key, []))
    return out


def _optional_sections(dicts, figures):
    makers = {"tune": tune_section, "robustness": robustness_section}
    return [makers[n](dicts[n], figures.get(n, [])) for n in OPTIONAL_STAGES if dicts.get(n) is not None]


def _provenance_section(prov):
    rows = [("dracon", prov["dracon"]), ("design hash (sha256 of the design step's JSON)", prov["design_hash"] or "n/a"),
            ("C sources' content hash", prov["codegen_hash"] or "n/a")]
    rows += [(p, v) for p, v in prov["packages"].items()]
    m = prov["machine"]
    rows += [("python", prov["python"]), ("machine", f"{m['system']} {m['release']} {m['arch']}, {m['cpu']}, "
                                                     f"{m['cpus']} CPUs")]
    return Section("provenance", "Provenance", (
        Table(("what", "value"), tuple(rows)),
        Para("The same input gives the same report, apart from the one line under the title: the timestamp "
             "and the nanoseconds per step measured on this machine (in results.json the lines of the keys "
             "generated and measured_here). No other wall time is reported, for that reason."),
    ))


def stamp_line(stamp, timing):
    """The report's one machine-dependent line: the timestamp and, when measured, ns per step."""
    if timing is None:
        return f"Generated {stamp}"
    joints = ", ".join(f"{x:.4g}" for x in timing["joint_step_ns"])
    return (f"Generated {stamp}; measured on this machine now (differs from run to run): whole-arm step "
            f"{timing['arm_step_ns']:.4g} ns, each joint's step [{joints}] ns (generated C, "
            f"{' '.join(timing['flags'])}, best of {timing['passes']} passes over {timing['samples']} samples)")


def _sections(pipeline, dicts, figures, rows, prov, sizes):
    dr = pipeline.result("design")
    dd, vd, cd, sd, cg = (dicts[k] for k in STAGE_NAMES)
    secs = [_glance(dicts, rows), stages_section(pipeline.to_dict())]
    if dd is not None:
        secs.append(paper_section(rows, dr.design.claims.source or "the design's source"))
        secs += [robot_section(dr, dd), split_section(dd, figures.get("heatmap")), gains_section(dd)]
    if vd is not None:
        secs.append(bounds_section(vd, len(dd["joints"])))
    if cd is not None:
        secs.append(closure_section(cd))
    if sd is not None:
        secs.append(simulation_section(sd, figures.get("simulation", [])))
    if cg is not None:
        secs.append(codegen_section(cg, sizes))
    secs += _optional_sections(dicts, figures)
    secs.append(_provenance_section(prov))
    return tuple(s for s in secs if s is not None)


def assemble(pipeline, figures, stamp, name, measured=None):
    """The report's document and results.json content.

    Parameters
    ----------
    pipeline : Pipeline
    figures : dict
        ``"heatmap"``: (stem, caption, svg) or absent; ``"simulation"``,
        ``"tune"``, ``"robustness"``: lists of them.
    stamp : str
        The one timestamp.
    name : str
        The design's name.
    measured : dict, optional
        ``"timing"``: :func:`.measure.step_timing` (on the stamp line and
        under MEASURED_KEY), ``"sizes"``: :func:`.measure.joint_sizes`
        (under ``"flash"``); either may be None.

    Returns
    -------
    Document, dict
    """
    measured = measured or {}
    dicts = stage_dicts(pipeline)
    dr = pipeline.result("design")
    rows = [] if dr is None else paper_rows(dr, dicts["design"], dicts["verify"], dicts["closure"], dicts["simulate"])
    cg = dicts["codegen"]
    prov = provenance(dicts["design"], None if cg is None else cg["hash"])
    doc = Document(f"Design report: {name}",
                   "Decentralized robust adaptive control (Yuan & Book, ACC 1988), by dracon " + prov["dracon"],
                   stamp_line(stamp, measured.get("timing")),
                   _sections(pipeline, dicts, figures, rows, prov, measured.get("sizes")))
    figs = figure_list(figures)
    results = {
        "schema": SCHEMA_ID,
        "generated": stamp,
        MEASURED_KEY: measured.get("timing"),
        "name": name,
        **pipeline.to_dict(),
        **dicts,
        "paper": [dict(zip(("item", "paper_says", "dracon_finds", "verdict", "assumption"), r)) for r in rows],
        "figures": [{"stem": s, "caption": c, "file": f"figures/{s}.svg"} for s, c, _ in figs],
        "flash": measured.get("sizes"),
        "provenance": prov,
    }
    return doc, results
