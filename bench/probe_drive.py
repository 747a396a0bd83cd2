"""Probe of issue 11: what the drive does to a fast design on the paper's arm.

The paper's arm with 10 kg at the tip, beta = 0.012, each joint's reference
model a double pole at -w (a1 = -w^2, a2 = -2 w, beta_m = w^2), the paper's
rho, delta, alpha and move, sampled at 1 kHz: the maximum tracking error and
peak torque for w = 120 and w = 200 rad/s, on the ideal drive and on a
17-bit encoder with finite-difference velocity and one sample of delay
(cvodes between samples). Not a test: it prints what it measures.

    python bench/probe_drive.py [--w 120,200]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from dracon import api
from dracon.design.cases import case_text
from dracon.design.config import loads_design
from dracon.design.drive_model import DriveModel
from dracon.simulate import SimOptions, SimulationError, run_sampled

DRIVES = (("ideal", DriveModel()),
          ("17-bit, FD, 1 delay", DriveModel(encoder_counts=2**17, velocity="difference", delay=1)))


def design_for(w):
    """The probe's design for double reference poles at -w."""
    text = case_text("yuan-book-1988").replace("beta = 0.001", "beta = 0.012").replace(
        "reference = { a1 = -1.0, a2 = -2.0, beta_m = 1.0 }",
        f"reference = {{ a1 = {-w * w!r}, a2 = {-2 * w!r}, beta_m = {w * w!r} }}")
    return api.design(loads_design(text, f"probe-w{w:g}"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--w", default="120,200")
    args = ap.parse_args(argv)
    print(f"{'w rad/s':>8} {'drive':<20} {'max|e_q| shoulder':>18} {'elbow':>10} {'peak|tau| N m':>22}")
    for w in (float(x) for x in args.w.split(",")):
        dr = design_for(w)
        for label, drive in DRIVES:
            try:
                r = run_sampled(dr, 1e-3, SimOptions(payload=10.0), drive=drive)
            except SimulationError as exc:
                print(f"{w:>8g} {label:<20} diverged: {exc}")
                continue
            e = np.max(np.abs(r.qd - r.q), axis=0)
            tau = np.max(np.abs(r.tau), axis=0)
            print(f"{w:>8g} {label:<20} {e[0]:>18.4g} {e[1]:>10.4g} {tau[0]:>11.4g} {tau[1]:>10.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
