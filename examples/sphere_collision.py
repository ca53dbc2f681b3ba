#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.sphere_collision``
(also ``optas demo sphere_collision``)."""

import sys

from optas.examples.sphere_collision import main

if __name__ == "__main__":
    sys.exit(main())
