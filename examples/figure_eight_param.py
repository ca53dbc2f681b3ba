#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.figure_eight_param``
(also ``optas demo figure_eight_param``)."""

import sys

from optas.examples.figure_eight_param import main

if __name__ == "__main__":
    sys.exit(main())
