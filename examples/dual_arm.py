#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.dual_arm`` (also ``optas demo dual_arm``)."""

import sys

from optas.examples.dual_arm import main

if __name__ == "__main__":
    sys.exit(main())
