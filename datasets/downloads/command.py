"""``vprbench datasets list`` and ``vprbench datasets download NAME…`` (wired into ``vprbench/cli.py``)."""
from __future__ import annotations

import argparse
import os

DESCRIPTION = """Fetch public VPR datasets into the layout vprbench reads, so that
`vprbench run --datasets NAME` opens them by name.

Each download resumes where it stopped (HTTP range requests), shows its size and rate, checks the
file's SHA-256 before anything is unpacked, and installs the dataset in one step (an interrupted
or corrupt attempt never leaves a folder that looks like the dataset). Where the publisher gives
no SHA-256, the file is downloaded and its digest printed, and nothing is unpacked until you
vouch for it: --sha256 FILE=HEX (a digest you trust) or --trust-unverified (pins the computed
digest, so later downloads are checked against it).

Datasets go to the data root: --root DIR, else $VPRBENCH_DATA_ROOT, else
~/.local/share/vprbench/datasets ($XDG_DATA_HOME/vprbench/datasets). `vprbench run` reads them
from the same place (export VPRBENCH_DATA_ROOT=DIR if you used --root). Sources, licences and
citations: docs/datasets-download.md."""

EPILOG = """examples:
  vprbench datasets list
  vprbench datasets download gardens-point --trust-unverified
  vprbench run --methods seqslam-sad,netvlad --datasets gardens-point
  vprbench datasets download sped --sha256 SPEDTEST.zip=<64 hex digits> --root /data/vpr"""


#: Most reconnections ``--retries`` may ask for (each waits twice as long as the one before).
MAX_RETRIES = 100


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``datasets`` sub-commands."""
    sub = parser.add_subparsers(dest="datasets_command", required=True, metavar="ACTION")
    p_list = sub.add_parser("list", allow_abbrev=False, help="the datasets of the catalogue and whether they are here",
                            description="Every dataset vprbench can name: its layout, whether it is downloaded "
                                        "(and where), or how to get it by hand.")
    p_list.add_argument("--root", metavar="DIR", help="the data root (default: $VPRBENCH_DATA_ROOT or "
                                                      "~/.local/share/vprbench/datasets)")
    p_dl = sub.add_parser("download", allow_abbrev=False, help="download, check and install datasets",
                          description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p_dl.add_argument("names", nargs="+", metavar="NAME", help="catalogue names (`vprbench datasets list`)")
    p_dl.add_argument("--root", metavar="DIR", help="the data root (default: $VPRBENCH_DATA_ROOT or "
                                                    "~/.local/share/vprbench/datasets)")
    p_dl.add_argument("--sha256", action="append", default=[], metavar="FILE=HEX",
                      help="the SHA-256 a file must have, where the publisher gives none (repeatable; a bare HEX "
                           "for a dataset with one such file)")
    p_dl.add_argument("--trust-unverified", action="store_true",
                      help="unpack files whose SHA-256 nobody publishes, and pin the digest computed now")
    p_dl.add_argument("--mirror", metavar="URL", help="fetch every file from URL/<name>/<file> instead (a local "
                                                      "mirror); the SHA-256 checks are the same")
    p_dl.add_argument("--force", action="store_true", help="download and install again over a complete download")
    p_dl.add_argument("--keep-archives", action="store_true", help="keep the downloaded files after installing")
    p_dl.add_argument("--retries", type=int, default=5, metavar="N",
                      help="reconnections after a cut connection, each resuming where it stopped (default 5)")


def main(args: argparse.Namespace) -> int:
    from .catalogue import ENTRIES, entry
    from .install import data_root, install, installed, parse_sha256_options

    root = data_root(args.root)
    if args.datasets_command == "list":
        print(f"data root: {root}")
        for e in ENTRIES:
            done = installed(e, root)
            state = (f"installed ({root / e.name})" if done else
                     "downloadable" if e.downloadable else "by hand")
            print(f"  {e.name:<18} {e.kind:<24} {state:<14} {e.title}")
        return 0
    if not 0 <= args.retries <= MAX_RETRIES:
        from vprbench.errors import ConfigError

        raise ConfigError(f"--retries {args.retries}: give the reconnections after a cut connection, 0 to {MAX_RETRIES} "
                          "(default 5)")
    for name in args.names:
        e = entry(name)
        outcome = install(e, root, mirror=args.mirror, sha256=parse_sha256_options(args.sha256, e),
                          trust_unverified=args.trust_unverified, force=args.force, keep_archives=args.keep_archives,
                          fetch_options={"retries": args.retries})
        if outcome.already:
            print(f"{name}: already installed at {outcome.folder} (--force to download it again)")
        else:
            print(f"{name}: installed at {outcome.folder} ({e.kind} layout)")
            for note in outcome.notes:
                print(f"  {note}")
    hint = "" if args.root is None or os.environ.get("VPRBENCH_DATA_ROOT") == str(root) else \
        f"export VPRBENCH_DATA_ROOT={root} and "
    print(f"next: {hint}vprbench run --datasets {','.join(args.names)}")
    return 0
