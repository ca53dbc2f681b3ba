#!/usr/bin/env python3
"""Thin launcher: the example lives in the package as ``optas.examples.torque_control``
(also ``optas demo torque_control``)."""

import sys

from optas.examples.torque_control import main

if __name__ == "__main__":
    sys.exit(main())
