#!/usr/bin/env python3
"""Build the project's FMUs (build/fmus/*.fmu) and the SSP archives (build/ssp/*.ssp).

Usage: python build_fmus.py [--out build]
"""
import sys

from formation_fmu.cli import main

if __name__ == "__main__":
    sys.exit(main(["build", *sys.argv[1:]]))
