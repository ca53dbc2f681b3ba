#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.mixed_integer``
(also ``optas demo mixed_integer``)."""

import sys

from optas.examples.mixed_integer import main

if __name__ == "__main__":
    sys.exit(main())
