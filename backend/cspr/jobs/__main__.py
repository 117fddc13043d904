"""``python -m cspr.jobs api|token ...``: the job service's commands without the main ``cspr`` CLI."""

import argparse
import logging
import sys

from cspr.jobs.cli_commands import add_api_parsers
from cspr.settings import get_settings


def main(argv: list[str] | None = None) -> int:
    """Parse and run ``api`` or ``token``."""
    parser = argparse.ArgumentParser(prog="python -m cspr.jobs")
    sub = parser.add_subparsers(dest="command", required=True)
    add_api_parsers(sub)
    args = parser.parse_args(argv)
    logging.basicConfig(level=get_settings().log_level, format="%(levelname)s %(name)s: %(message)s")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
