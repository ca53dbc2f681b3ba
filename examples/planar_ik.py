#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.planar_ik`` (also ``optas demo planar_ik``)."""

import sys

from optas.examples.planar_ik import main

if __name__ == "__main__":
    sys.exit(main())
