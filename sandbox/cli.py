"""The ``cloth-sandbox`` command line."""

import argparse
import sys

__all__ = ["main"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cloth-sandbox",
        description="A Taichi mass-spring cloth sandbox with plugin integrators.")
    parser.add_argument("--version", action="version", version="cloth-sandbox 0.1.0")
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    parser.parse_args(argv)
    parser.print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
