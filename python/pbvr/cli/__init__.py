"""The ``pbvr`` command line: ``pbvr render``, ``pbvr sample``, ``pbvr info`` (and the
reference and comparison commands).

``main(argv)`` is testable without a shell. Every error that bad input can cause prints one
line, ``pbvr: error: ...``, and exits with status 1 (2 for a malformed command line); nothing
prints a traceback unless ``PBVR_DEBUG=1`` is set.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings

from ..errors import PbvrError
from . import info, render, sample

EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 70


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pbvr", description="Particle-based volume rendering of irregular "
                     "volume meshes (tetrahedra, hexahedra, wedges, pyramids, quadratic "
                     "tetrahedra and hexahedra, mixed) without visibility sorting.")
    from .. import __version__
    parser.add_argument("--version", action="version", version=f"pbvr {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    render.add_parser(sub)
    info.add_parser(sub)
    sample.add_parser(sub)
    from . import compare, reference, view
    reference.add_parser(sub)
    compare.add_parser(sub)
    view.add_parser(sub)
    return parser


def main(argv=None) -> int:
    from ..memory import keep_freed_memory

    keep_freed_memory()  # the process's own choice (pbvr.memory)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            status = args.run(args)
        for w in caught:
            print(f"pbvr: warning: {w.message}", file=sys.stderr)
        return status
    except PbvrError as e:
        print(f"pbvr: error: {e}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("pbvr: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print("pbvr: error: out of memory; lower --repetitions, --size or the opacity",
              file=sys.stderr)
        return EXIT_ERROR
    except BaseException as e:  # a bug (also a Rust panic): say so in one line
        if os.environ.get("PBVR_DEBUG") or isinstance(e, (SystemExit, GeneratorExit)):
            raise
        print(f"pbvr: internal error: {type(e).__name__}: {e} (set PBVR_DEBUG=1 for details)",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
