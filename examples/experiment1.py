#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.experiment1``
(also ``optas demo experiment1``)."""

import sys

from optas.examples.experiment1 import main

if __name__ == "__main__":
    sys.exit(main())
