#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.minimum_time``
(also ``optas demo minimum_time``)."""

import sys

from optas.examples.minimum_time import main

if __name__ == "__main__":
    sys.exit(main())
