#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.code_example``
(also ``optas demo code_example``)."""

import sys

from optas.examples.code_example import main

if __name__ == "__main__":
    sys.exit(main())
