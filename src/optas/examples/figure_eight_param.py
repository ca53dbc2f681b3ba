"""The figure-of-eight plan with one joint held fixed as a parameter (``param_joints``).

A joint listed in ``RobotModel(..., param_joints=[...])`` is no decision
variable: its values are parameters (``"<robot>/q/p"``), set like any other
with ``reset_parameters``. Here the third joint is held at its start value and
the other six still draw the figure of eight.

    python -m optas.examples.figure_eight_param [--quick] [--out DIR] [--gui]
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

import optas
from optas.examples import _common as C, figure_eight

NAME = "figure_eight_param"


def run(quick: bool = False, out: Optional[str] = None, gui: bool = False) -> dict:
    """The figure-of-eight plan with the arm's third joint held; same metrics as :mod:`figure_eight`."""
    urdf, _ = C.kuka_lwr()
    held = optas.RobotModel(urdf_filename=urdf).actuated_joint_names[2]
    metrics = figure_eight.run(quick=quick, out=out, gui=gui, param_joints=[held], name=NAME)
    metrics["held_joint"] = held
    return metrics


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run from the command line."""
    return C.example_main(NAME, run, argv, __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
