"""Sections of the report about the closed loop and the C code: simulation, code generation, failures.

As in :mod:`.content`, each takes the stage's ``to_dict()`` form.
"""

from __future__ import annotations

from .document import Code, Figure, Items, Para, Section, Table
from .fmt import num, vec

__all__ = ["simulation_section", "codegen_section", "stages_section", "NS_PER_STEP_NOTE"]

NS_PER_STEP_NOTE = ("Nanoseconds per step are measured on this machine as the report is written and shown on the "
                    "one line under the title (they differ from run to run, so nowhere else); "
                    "python bench/bench_codegen.py compares them with hand-written C and Pinocchio.")


def _metric_rows(sim_dict):
    rows = []
    for run, r in sim_dict["runs"].items():
        for j in r["joints"]:
            pe, ve = j["position_error_vs_desired"], j["velocity_error_vs_desired"]
            rows.append((run, j["joint"], num(pe["max_abs"]), num(pe["rms"]), num(pe["final"]), num(ve["max_abs"]),
                         num(j["peak_abs_torque"]), num(j["max_abs_s"]), num(j["fraction_in_boundary_layer"], 3),
                         "yes" if j["chattering"] else "no", num(j["operating_box"]["fraction_outside"], 3)))
    return tuple(rows)


def simulation_section(sim_dict, figures):
    """The closed loop: runs, metrics with and without w, baselines, the sampled run, figures.

    Parameters
    ----------
    sim_dict : dict
        ``SimulationResult.to_dict()``.
    figures : list of (str, str, str)
        (stem, caption, svg) of :func:`.plots.simulation_svgs`.
    """
    o = sim_dict["options"]
    runs = tuple((name, r["label"], r["integrator"]["integrator"]) for name, r in sim_dict["runs"].items())
    tol = sim_dict["checks"]["tolerance"]
    blocks = [
        Para(f"0 to {num(o['t_end'])} s, output every {num(o['output_step'])} s, cvodes rtol {num(o['rtol'])}, "
             f"atol {num(o['atol'])}; plant: {sim_dict['plant']['description']} (payload "
             f"{num(sim_dict['plant']['payload_kg'])} kg, mass scale {vec(sim_dict['plant']['mass_scale'])}). "
             f"Errors are model minus plant, e = x_m - x (docs/method.md s.4)."),
        Table(("run", "law", "integrator"), runs, "Runs"),
        Table(("run", "joint", "max |q_d - q| [rad]", "RMS [rad]", "final [rad]", "max |q_d' - q'| [rad/s]",
               "peak |tau| [N m]", "max |s|", "time in |s| <= delta", "chattering", "time outside the box"),
              _metric_rows(sim_dict), "Tracking, with (adaptive_integral) and without (adaptive) the integral "
              "signal, the sampled-data run and the baselines"),
        Para(f"Integrator cross-check: the runs at rtol {num(tol['tight_rtol'])} differ from these by at most "
             f"{num(tol['max_abs_diff'], 3)} (max abs over q, q', w); the reference model integrated against its "
             f"closed form: {num(sim_dict['checks']['reference_model_max_abs_diff'], 3)}.", "note"),
    ]
    claims = sim_dict["checks"].get("claims") or []
    if claims:
        blocks.append(Table(("claim", "stated", "measured", "holds", "how"),
                            tuple((c["claim"], str(c["stated"]), str(c["measured"]),
                                   "holds" if c["holds"] else "fails", c["message"]) for c in claims),
                            "The source's claims about the responses", verdict_column=3))
    blocks.extend(Figure(*f) for f in figures)
    return Section("simulation", "Simulation", tuple(blocks))


def _size_blocks(chk, sizes):
    """Flash per joint: the cortex-m4 check's sizes, else the report's own Cortex-M4F build, else why not."""
    if chk.get("sizes"):
        return [Table(("object", "flash [B]", "library [B]", "RAM [B]", "stack [B]", "step + library [B]"),
                      tuple((s["file"], str(s["flash"]), str(s["library"]), str(s["ram"]), str(s["stack"]),
                             str(s["step"])) for s in chk["sizes"]), "Cortex-M4F sizes per joint")]
    if sizes:
        return [Table(("object", "flash [B]", "RAM [B]"),
                      tuple((s["file"], str(s["flash"]), str(s["ram"])) for s in sizes["joints"]),
                      f"Cortex-M4F flash (text + data) and RAM (data + bss) per joint: {sizes['compiler']}, "
                      f"{' '.join(sizes['flags'])}")]
    return [Para("Flash per joint: not measured (arm-none-eabi-gcc is not installed here; Debian's "
                 "gcc-arm-none-eabi package provides it).", "note")]


def codegen_section(cg_dict, sizes=None):
    """The C code: files, the checks (back-to-back, loop), flash per joint.

    Parameters
    ----------
    cg_dict : dict
        ``CodegenResult.to_dict()``.
    sizes : dict or None
        :func:`.measure.joint_sizes` (used when the check has no sizes).
    """
    chk = cg_dict.get("check") or {}
    blocks = [
        Para(f"Generated C ({cg_dict['precision']}, prefix {cg_dict['prefix']}, period {num(cg_dict['period'])} s) "
             f"in the directory c/ beside this report; design content hash {cg_dict['hash']}."),
        Code("\n".join(f"c/{f}" for f in cg_dict["files"])),
    ]
    if chk:
        blocks.append(Para(f"Check ({chk['target']}): {'PASS' if chk['passed'] else 'FAIL'}.",
                           "pass" if chk["passed"] else "fail"))
        blocks.append(Table(("check", "verdict", "value", "tolerance", "detail"),
                            tuple((c["name"], "pass" if c["passed"] else "fail", num(c["value"], 3),
                                   num(c["tolerance"], 3), c["detail"]) for c in chk["checks"]),
                            "Compile-and-compare checks (back-to-back with CasADi, software in the loop)",
                            verdict_column=1))
    blocks += _size_blocks(chk, sizes)
    blocks.append(Para(NS_PER_STEP_NOTE, "note"))
    return Section("codegen", "Code generation", tuple(blocks))


def stages_section(pipeline_dict):
    """Which stages ran, and why one failed (first in the report when any did)."""
    rows = tuple((s["name"], s["status"], s["error"] or "") for s in pipeline_dict["stages"])
    failed = [s for s in pipeline_dict["stages"] if s["status"] == "failed"]
    blocks = [Table(("stage", "status", "why"), rows, verdict_column=1)]
    if failed:
        blocks.insert(0, Para("This report is incomplete: " + "; ".join(
            f"stage {s['name']} failed: {s['error']}" for s in failed), "fail"))
    return Section("stages", "Stages", tuple(blocks))


def findings_items(design_dict):
    """The design step's findings as list items (``severity: message``)."""
    return Items(tuple(f"{f['severity']} ({f['code']}): {f['message']}" for f in design_dict["findings"]))
