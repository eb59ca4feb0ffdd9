"""The code version results are tagged with (a leaf module: importing it imports nothing else).

Bump it when a change alters what a run computes: RESULTS_DIRs and shards of another version are
then refused (resume, merge) instead of being mixed.  Analysis-only changes need no bump: finished
runs are relabelled from their kept series."""

__version__ = "0.1.0"


def version_line(prog: str) -> str:
    """What ``--version`` prints: the program's name and warp_pf's version."""
    return f"{prog} (warp_pf {__version__})"


def exit_early_on_version(prog: str, argv: list[str] | None = None) -> None:
    """Print :func:`version_line` and exit 0 when ``--version`` is on the command line (before a ``--``),
    so a command line can answer it before it imports Warp, SciPy or matplotlib (seconds): called at
    the top of a CLI module under ``if __name__ == "__main__"``, above its heavy imports.  The same text
    as argparse's ``--version`` (:func:`add_version`), which still answers a call through ``main()``."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if "--version" in (args[: args.index("--")] if "--" in args else args):
        print(version_line(prog))
        raise SystemExit(0)


def add_version(parser) -> None:
    """``--version`` on a command line: the program's name and warp_pf's version."""
    parser.add_argument("--version", action="version", version=version_line("%(prog)s"))
