"""The ``formation`` command line."""
import argparse
import sys


def _cmd_build(args):
    from .build import build_all
    build_all(f"{args.out}/fmus")
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog="formation", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("build", help="build build/fmus/*.fmu")
    p.add_argument("--out", default="build", help="output folder (default: build)")
    p.set_defaults(func=_cmd_build)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
