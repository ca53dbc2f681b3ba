#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.pushing`` (also ``optas demo pushing``)."""

import sys

from optas.examples.pushing import main

if __name__ == "__main__":
    sys.exit(main())
