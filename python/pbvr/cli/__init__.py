"""The ``pbvr`` command line: ``pbvr render``, ``pbvr sample``, ``pbvr info`` (and the
reference and comparison commands).

``main(argv)`` is testable without a shell. Every error that bad input can cause prints one
line, ``pbvr: error: ...``, and exits with status 1 (2 for a malformed command line); nothing
prints a traceback unless ``PBVR_DEBUG=1`` is set.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import warnings

from ..errors import PbvrError
from . import info, options, render, sample

EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 70
#: 128 + SIGPIPE, what a shell reports for a program stopped by a closed pipe.
EXIT_PIPE = 141


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors."""

    def error(self, message):  # noqa: D401 - argparse API
        # Under mpiexec every rank parses the same command line: rank 0 says what is wrong.
        quiet = _launcher_rank() not in (None, 0)
        self.exit(EXIT_USAGE, None if quiet else
                  f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _launcher_rank() -> int | None:
    """This process's rank as mpiexec's environment gives it (MPICH/Hydra, Open MPI, PMIx),
    before MPI is started; None outside mpiexec."""
    for name in ("PMI_RANK", "OMPI_COMM_WORLD_RANK", "PMIX_RANK"):
        value = os.environ.get(name, "")
        if value.isdigit():
            return int(value)
    return None


#: A value that starts like a negative number: ``-1:2``, ``-.5,0,0,1,0,0``, ``-5:10,0:8,0:5``.
_NEGATIVE = re.compile(r"-\.?\d")


def _value_options(parser: argparse.ArgumentParser, every: bool = False) -> set:
    """The option strings (of ``parser`` and its subcommands) that take one value (``every``:
    all of them)."""
    out = set()
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for sub in a.choices.values():
                out |= _value_options(sub, every)
        elif a.option_strings and (every or a.nargs is None):
            out.update(a.option_strings)
    return out


def join_negative_values(parser: argparse.ArgumentParser, argv) -> list:
    """``--range -1:2`` as ``--range=-1:2``: argparse takes a value that starts with ``-``
    for an option unless it is a plain number, so ranges, clip planes and boxes with a
    negative first number could only be given with ``=``."""
    argv = list(argv)
    takes_value = _value_options(parser)
    every = _value_options(parser, every=True)
    out, i = [], 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            out.extend(argv[i:])
            break
        if tok.startswith("--") and tok not in takes_value and "=" not in tok:
            # An abbreviation argparse would take (--ran for --range), if it names one option.
            matches = [o for o in every if o.startswith(tok)]
            tok = matches[0] if len(matches) == 1 and i + 1 < len(argv) and \
                _NEGATIVE.match(argv[i + 1]) else tok
        if tok in takes_value and i + 1 < len(argv) and _NEGATIVE.match(argv[i + 1]):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def default_colorbar_position(argv) -> list:
    """``--colorbar INPUT`` as ``--colorbar=right INPUT``: the option's value is optional, and
    argparse would take the next word (the input) for it."""
    out = list(argv)
    for i, tok in enumerate(out[:-1]):
        if tok == "--":
            break
        if tok == "--colorbar" and out[i + 1] not in options.COLORBAR_POSITIONS and \
                not out[i + 1].startswith("-"):
            out[i] = "--colorbar=right"
    return out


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
    given = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(join_negative_values(parser, default_colorbar_position(given)))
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
    except BrokenPipeError:
        # The reader of the output went away (``pbvr info ... | head``): stop quietly, as
        # command-line tools do on SIGPIPE, and keep the interpreter's last flush from failing.
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_PIPE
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
