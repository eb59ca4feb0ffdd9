"""The code version results are tagged with (a leaf module: importing it imports nothing else).

Bump it when a change alters what a run computes: RESULTS_DIRs and shards of another version are
then refused (resume, merge) instead of being mixed.  Analysis-only changes need no bump: finished
runs are relabelled from their kept series."""

__version__ = "0.1.0"


def add_version(parser) -> None:
    """``--version`` on a command line: the program's name and warp_pf's version."""
    parser.add_argument("--version", action="version", version=f"%(prog)s (warp_pf {__version__})")
