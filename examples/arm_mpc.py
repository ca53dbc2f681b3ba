#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.arm_mpc``
(also ``optas demo arm_mpc``)."""

import sys

from optas.examples.arm_mpc import main

if __name__ == "__main__":
    sys.exit(main())
