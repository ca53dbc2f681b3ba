#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.experiment2``
(also ``optas demo experiment2``)."""

import sys

from optas.examples.experiment2 import main

if __name__ == "__main__":
    sys.exit(main())
