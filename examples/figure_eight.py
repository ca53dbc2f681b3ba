#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.figure_eight``
(also ``optas demo figure_eight``)."""

import sys

from optas.examples.figure_eight import main

if __name__ == "__main__":
    sys.exit(main())
