#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.point_mass_planner``
(also ``optas demo point_mass_planner``)."""

import sys

from optas.examples.point_mass_planner import main

if __name__ == "__main__":
    sys.exit(main())
