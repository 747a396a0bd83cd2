"""The result of :func:`dracon.simulate.simulate`: every run and what was measured on it."""

from __future__ import annotations

from dataclasses import dataclass

from dracon.results import Result, jsonable

__all__ = ["SimulationResult"]


@dataclass(frozen=True, repr=False)
class SimulationResult(Result):
    """Every run of :func:`~dracon.simulate.simulate` and what was measured on it.

    Attributes
    ----------
    design_name : str
    design_result : DesignResult
    options : SimOptions
        Resolved (``t_end`` filled in).
    runs : dict of str to Run
        ``adaptive`` (3-5), ``adaptive_integral`` (3-13), and when asked
        ``adaptive_integral_sampled``, ``pd``, ``computed_torque``.
    metrics : dict of str to tuple of JointMetrics
        Per run, per joint (see :func:`~dracon.simulate.joint_metrics`).
    checks : SimulationChecks
        Reference-model check, tolerance cross-check, the source's claims.
    plant : dict
        How the simulated plant differs from the design's.
    """

    design_name: str
    design_result: object
    options: object
    runs: dict
    metrics: dict
    checks: dict
    plant: dict

    def headline(self):
        """str: case, number of runs, time span."""
        return f"{self.design_name}: {len(self.runs)} runs, 0 .. {self.options.t_end:g} s"

    def to_dict(self):
        """dict: JSON form (:func:`dracon.results.jsonable`: inf / nan as strings)."""
        d = self.design_result.design
        return jsonable({
            "case": self.design_name,
            "source": d.source,
            "options": self.options.to_dict(),
            "plant": self.plant,
            "runs": {
                name: {"label": r.label, "law": r.law.to_dict(), "integrator": r.info,
                       "joints": [m.to_dict() for m in self.metrics[name]]}
                for name, r in self.runs.items()
            },
            "checks": self.checks.to_dict(),
        })

    def summary(self):
        """str: readable summary."""
        lines = [f"simulation of {self.design_name}: 0 .. {self.options.t_end:g} s"
                 f"{'' if self.plant['nominal'] else ' on a perturbed plant: ' + self.plant['description']}"]
        reg = self.plant.get("coulomb_regularization")
        if reg:
            lines.append(f"Coulomb friction in the simulated plant: {reg['law']}, eps = {reg['eps']:g} rad/s "
                         f"(the design and verification keep F_c sign(q'))")
        for name, r in self.runs.items():
            if "drive" in r.info:
                lines.append(f"run {name} reads and drives through: {r.info['drive']['description']}")
        lines += self._table()
        tol = self.checks.tolerance
        if tol is not None:
            lines.append(f"integrator check: max |difference| to a run at rtol {tol.tight_rtol:g} = "
                         f"{tol.max_abs_diff:.3g}")
        lines.append(f"reference model vs desired trajectory: max |x_m - x_d| = "
                     f"{self.checks.reference_model_max_abs_diff:.3g}")
        lines += self._bounds()
        for cl in self.checks.claims:
            verdict = "holds" if cl.holds else "DOES NOT HOLD"
            lines.append(f"claim {cl.claim}: {verdict}: {cl.message}")
        lines += self._torque_flags()
        for name, per_joint in self.metrics.items():
            for m in per_joint:
                if m.chattering:
                    lines.append(f"CHATTERING: run {name}, joint {m.joint}: psi reverses at full "
                                 f"magnitude {m.psi_full_reversals_per_s:.3g} times per second")
        return "\n".join(lines)

    def _table(self):
        lines = [f"{'run':<27} {'joint':<10} {'max|e_q|':>10} {'rms e_q':>10} {'max|e_dq|':>10}"
                 f" {'final e_q':>10} {'peak|tau|':>10} {'in layer':>8}"]
        for name, rows in self.metrics.items():
            for m in rows:
                eq, edq = m.position_error_vs_desired, m.velocity_error_vs_desired
                lines.append(f"{name:<27} {m.joint:<10} {eq.max_abs:>10.4g} {eq.rms:>10.4g} "
                             f"{edq.max_abs:>10.4g} {eq.final:>10.4g} {m.peak_abs_torque:>10.4g} "
                             f"{m.fraction_in_boundary_layer:>8.1%}")
        lines.append("(errors are desired trajectory minus plant, rad and rad/s; torque N m)")
        return lines

    def _torque_flags(self):
        """Lines flagging every run and joint whose torque demand exceeds its limit."""
        lines = []
        for name, rows in self.metrics.items():
            for m in rows:
                if not m.demand_exceeds_limit:
                    continue
                if m.torque_limit is not None:
                    lines.append(f"TORQUE LIMIT: run {name}, joint {m.joint}: the law asks for up to "
                                 f"{m.peak_abs_demand:.4g} N m, the plant saturates at {m.torque_limit:.4g} "
                                 f"N m ({m.time_saturated:.3g} s saturated)")
                else:
                    lines.append(f"TORQUE LIMIT: run {name}, joint {m.joint}: the law asks for up to "
                                 f"{m.peak_abs_demand:.4g} N m, above the robot's effort limit "
                                 f"{m.effort_limit:.4g} N m (not saturated in this simulation; "
                                 f"[drive] torque_limit = \"effort\" saturates there)")
        return lines

    def _bounds(self):
        lines = []
        for m in self.metrics.get("adaptive", ()):
            ub, box = m.ultimate_bound, m.operating_box
            held = "holds" if ub.holds else "does not hold at t_end"
            lines.append(f"ultimate bound (3-5), joint {m.joint}: ||e|| <= {ub.bound_norm_e:.4g} "
                         f"(docs/method.md s.6), max ||e|| = {ub.max_norm_e:.4g}: {held}")
            if box.fraction_outside > 0:
                lines.append(f"  joint {m.joint} leaves the operating box the design is made for: "
                             f"by up to {box.max_position_excursion:.3g} rad, "
                             f"{box.max_velocity_excursion:.3g} rad/s, "
                             f"{box.fraction_outside:.0%} of the time")
        return lines
