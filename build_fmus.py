#!/usr/bin/env python3
"""Build the project's FMUs (build/fmus/*.fmu) and, once the SSP writer exists, the .ssp archives.

Usage: python build_fmus.py [--out build]
"""
import sys

from formation_fmu.cli import main

if __name__ == "__main__":
    sys.exit(main(["build", *sys.argv[1:]]))
