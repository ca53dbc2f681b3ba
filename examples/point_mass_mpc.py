#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.point_mass_mpc``
(also ``optas demo point_mass_mpc``)."""

import sys

from optas.examples.point_mass_mpc import main

if __name__ == "__main__":
    sys.exit(main())
