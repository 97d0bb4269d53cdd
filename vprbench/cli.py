"""The ``vprbench`` command line: ``run``, ``report``, ``list``, ``train``, ``export``, ``datasets``.

Errors caused by input (missing folders, unknown methods, bad config…) print one line
``error: …`` and exit with status 2; an interrupted run exits 130 and keeps what it finished.
"""
from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from vprbench.errors import VprbenchError

_STARTED = time.perf_counter()  # the command's start (what it imports before a run is the run's "startup")


def _cpu_policy_before_torch() -> None:
    """OMP_WAIT_POLICY=PASSIVE before anything loads torch, and glibc keeping large blocks
    (vprbench.engine.threads and vprbench.engine.allocator say why)."""
    from vprbench.engine.allocator import keep_large_blocks
    from vprbench.engine.threads import set_wait_policy

    set_wait_policy()
    keep_large_blocks()

EPILOG_RUN = """examples:
  vprbench run --methods all                         # every method on the built-in synthetic-seasons
  vprbench run --methods seqslam-sad,mdfl --datasets synthetic-seasons,synthetic-weather
  vprbench run --methods seqslam-sad --datasets ../shared/data/nordland_64x32_dev \\
      --set dataset.train_frames=788 --set dataset.test_frames=1000 --set dataset.tolerance=1
  vprbench run --datasets nordland --data-root /data/nordland --device cuda --set mdfl.profile=paper
  vprbench run --config run.toml --plugin my_method.py
  vprbench run --methods seqslam-sad,mdfl --executor ray --address HEAD:6379 --device cuda

A run writes results/<run-id>/ (run.json, metrics.csv, methods.csv, pr/, training/). Descriptors and
checkpoints are cached under $VPRBENCH_CACHE (default ~/.cache/vprbench); an interrupted run is
resumed by running the same command again."""


def _add_run_options(p: argparse.ArgumentParser, *, methods: bool = True) -> None:
    from vprbench.engine.config import DEFAULT_DATASET

    if methods:
        p.add_argument("--methods", help="'all' or comma-separated method names (see `vprbench list`); default all")
        p.add_argument("--datasets", help=f"comma-separated dataset names or folders; default {DEFAULT_DATASET}")
        p.add_argument("--matchers", metavar="NAME[,NAME…]",
                       help="the matchers every cell is scored with (see `vprbench list`): default seqslam,single "
                            "(and every plugin's); e.g. seqslam,single,delta,smooth; their parameters with "
                            "--set delta.window=16")
    else:
        p.add_argument("--datasets", default=DEFAULT_DATASET, metavar="DATASET",
                       help=f"the dataset name or folder to train on (one; default {DEFAULT_DATASET})")
    p.add_argument("--config", metavar="RUN.toml", help="TOML file with the run configuration (see README)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a parameter: METHOD.PARAM=V, dataset.PARAM=V, matcher.PARAM=V, seed=N (repeatable)")
    p.add_argument("--plugin", dest="plugins", action="append", default=None, metavar="FILE.py|MODULE[:CLASS]",
                   help="load extra methods from a Python file or module (repeatable)")
    p.add_argument("--device", metavar="DEVICE",
                   help="where torch methods run: cpu (default), cuda, cuda:N, or auto (cuda if available, else cpu)")
    p.add_argument("--seed", type=int, help="seed for learned methods and sampling (default 0)")
    if methods:
        p.add_argument("--seeds", metavar="S1,S2,…",
                       help="train and score every learned method once per seed, e.g. 0,1,2,3,4 (methods that learn "
                            "nothing run once); the report gives mean ± sd over seeds and bootstrap intervals")
    p.add_argument("--threads", type=int, help="torch threads (default 1: the same numbers on any machine, and a "
                                                "busy neighbour costs little; 0: torch's choice, one per core); "
                                                "recorded in run.json")
    p.add_argument("--data-root", help="folder holding the nordland/gtav data (presets only)")


#: The sub-commands in ``--help`` order: name → one-line help. Each one's options are added by
#: ``_build_<name>`` only when that command runs (or when the full parser is asked for), so that
#: ``vprbench --help`` and ``vprbench list`` import neither pandas, SciPy, torch nor matplotlib.
COMMANDS = {
    "run": "describe, match and score datasets with methods",
    "report": "tables and figures from finished runs",
    "list": "registered methods (with status) and datasets",
    "train": "train a learned method on a dataset and cache the checkpoint",
    "export": "a finished run's descriptors (HDF5) and top-K predictions (CSV)",
    "datasets": "download public datasets (GardensPoint, SPED, …)",
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``vprbench`` argument parser: every sub-command with its options (``command=None``), or
    every sub-command by name and help with only ``command``'s options (what :func:`main` uses:
    a command's modules are imported when it runs, not whenever the parser is built)."""
    parser = argparse.ArgumentParser(
        prog="vprbench", allow_abbrev=False,
        description="Benchmark visual place recognition descriptors under changing conditions "
                    "(season, weather, day/night) with SeqSLAM sequence matching.",
    )
    parser.add_argument("--version", action="version", version=f"vprbench {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        if command is None or command == name:
            _BUILDERS[name](sub, help_text)
        else:
            sub.add_parser(name, allow_abbrev=False, help=help_text, add_help=False)
    return parser


def _build_run(sub, help_text: str) -> None:
    p_run = sub.add_parser("run", allow_abbrev=False, help=help_text,
                           description="Run methods on datasets: every condition pair, SeqSLAM and single-image "
                                       "matching, PR curves and AUC.",
                           epilog=EPILOG_RUN, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_run_options(p_run)
    p_run.add_argument("--out", default="results", help="folder for run folders (default results/)")
    p_run.add_argument("--run-id", help="name of the run folder (default: UTC timestamp + random suffix)")
    p_run.add_argument("--ordered-pairs", action="store_true", default=None,
                       help="score every ordered condition pair, not only first-named-as-reference")
    p_run.add_argument("--executor", choices=("local", "ray"),
                       help="where the stage calls run: local (this machine, default) or ray (a Ray cluster; pip "
                            "install \"vprbench[ray]\"); the results are the same")
    p_run.add_argument("--jobs", type=int, metavar="N",
                       help="worker processes of the local executor for independent fits, describes and cells "
                            "(default: the CPU count; 1: everything in this process); the same numbers for every N")
    p_run.add_argument("--address", dest="ray_address", metavar="HOST:PORT",
                       help="the Ray cluster for --executor ray (default: a local Ray instance on this machine)")
    p_run.add_argument("--no-resume", action="store_true", help="start a new run even if a partial one matches")
    p_run.add_argument("--no-overlap", dest="overlap", action="store_false", default=None,
                       help=argparse.SUPPRESS)  # removed: refused with a line naming --jobs 1


def _build_report(sub, help_text: str) -> None:
    p_report = sub.add_parser("report", allow_abbrev=False, help=help_text,
                              description="Tables (Markdown, CSV, LaTeX), figures and report.html from run folders.")
    from vprbench.report import cli as report_cli

    report_cli.add_arguments(p_report)


def _build_list(sub, help_text: str) -> None:
    p_list = sub.add_parser("list", allow_abbrev=False, help=help_text,
                            description="List methods (with their source and whether their weights are here) and "
                                        "datasets. Imports no method: --check imports each and asks it.")
    p_list.add_argument("--plugin", dest="plugins", action="append", default=[], metavar="FILE.py|MODULE[:CLASS]",
                        help="also load these plugins (implies --check)")
    p_list.add_argument("--check", action="store_true",
                        help="import every method (and entry-point plugins) and ask whether it can run here")


def _build_train(sub, help_text: str) -> None:
    p_train = sub.add_parser("train", allow_abbrev=False, help=help_text,
                             description="Train a learned method (e.g. mdfl, bigan) on a dataset's training split. "
                                         "The checkpoint goes to the cache that `vprbench run` reads.")
    p_train.add_argument("method", help="learned method name, e.g. mdfl")
    _add_run_options(p_train, methods=False)
    p_train.add_argument("--force", action="store_true", help="train again even if a checkpoint exists")


def _build_export(sub, help_text: str) -> None:
    p_export = sub.add_parser("export", allow_abbrev=False, help=help_text,
                              description="Write a finished run's descriptors with their image names (HDF5: names + "
                                          "descriptors matrix per dataset × method) and each condition pair's top-K "
                                          "single-image predictions with distances (CSV). Descriptors missing from "
                                          "the cache are computed again the way the run computed them. Read them back "
                                          "with --methods precomputed --set precomputed.file=FILE.h5.")
    p_export.add_argument("run", metavar="RUN", help="run folder, or a run id under --results")
    p_export.add_argument("--results", default="results", metavar="DIR", help="folder holding run folders (default: results)")
    p_export.add_argument("--out", metavar="DIR", help="output folder (default: RUN/export)")
    p_export.add_argument("--top-k", type=int, default=10, metavar="K", help="predictions per query (default 10)")


def _build_datasets(sub, help_text: str) -> None:
    from vprbench.plugins.dataset_registry import download_command

    datasets_cli = download_command()
    p_datasets = sub.add_parser("datasets", allow_abbrev=False, help=help_text,
                                description=datasets_cli.DESCRIPTION, epilog=datasets_cli.EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    datasets_cli.add_arguments(p_datasets)


_BUILDERS = {"run": _build_run, "report": _build_report, "list": _build_list, "train": _build_train,
             "export": _build_export, "datasets": _build_datasets}


def _command_in(argv: list[str]) -> str | None:
    """The sub-command ``argv`` names (its first argument that is not an option); ``""`` where it
    names none (``vprbench --help``: no command's options needed), ``None`` where it is no known
    command (the full parser then says which there are)."""
    first = next((a for a in argv if not a.startswith("-")), "")
    return first if first in COMMANDS or first == "" else None


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("vprbench")
    except PackageNotFoundError:  # running from a source tree that is not installed
        from vprbench import __version__

        return f"{__version__} (not installed)"


def cmd_run(args: argparse.Namespace) -> int:
    from vprbench.engine.config import build_config

    # The configuration is checked before torch is imported (seconds): input errors come at once.
    cfg = build_config(args.config, args.overrides, methods=args.methods, datasets=args.datasets, plugins=args.plugins,
                       device=args.device, seed=args.seed, seeds=args.seeds, threads=args.threads,
                       data_root=args.data_root, ordered_pairs=args.ordered_pairs, executor=args.executor,
                       ray_address=args.ray_address, jobs=args.jobs, overlap=args.overlap, matchers=args.matchers)
    from vprbench.engine.runner import run

    command = "vprbench " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    summary = run(cfg, Path(args.out), run_id=args.run_id, resume=not args.no_resume, command=command,
                  startup_seconds=time.perf_counter() - _STARTED)
    print(f"\nrun folder: {summary.path}")
    if summary.skipped:  # each reason was printed as it happened (and is in run.log): names only here
        names = list(dict.fromkeys(line.split(": ", 1)[0] for line in summary.skipped))
        print(f"skipped ({len(names)}): {', '.join(names)} — why: the lines above, run.log in the run folder, "
              "or `vprbench list --check`")
    for line in summary.failed:
        print(f"FAILED: {line}")
    print(f"next: vprbench report {summary.path}")
    return 1 if summary.failed else 0


def cmd_list(args: argparse.Namespace) -> int:
    """Methods and datasets. Fast by default: nothing is imported (no torch); ``--check`` imports
    every method (and plugins) and asks each whether it can run here."""
    from vprbench.plugins.dataset_registry import list_datasets
    from vprbench.plugins.method_registry import listing, load_plugin, plugin_errors

    if args.check or args.plugins:
        from vprbench.plugins.method_registry import list_methods, method_class, method_source

        for plugin in args.plugins:
            load_plugin(plugin)
        rows = []
        for name in list_methods():
            cls = method_class(name)
            doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
            rows.append((name, "learned" if cls.learned else "fixed", method_source(name), doc, _method_status(cls)))
        errors = plugin_errors()
    else:
        rows, errors = listing(), {}
    print("methods:")
    for name, kind, source, doc, status in rows:
        print(f"  {name:<16} {kind:<8} {source:<24} {doc}")
        if status != "ok":
            print(f"  {'':<16} {status}")
    for where, err in errors.items():
        print(f"  (failed to load {where}: {err})")
    from vprbench.plugins.extensions import load_group
    from vprbench.scoring.registry import all_matchers

    load_group("vprbench.matchers")  # seqnet, seqnet-seqslam and plugins' (their modules import no torch)
    print("\nmatchers (--matchers; * = used by default):")
    for spec in all_matchers():
        print(f"  {spec.name:<16} {'*' if spec.default else ' '} {spec.title}")
    print("\ndatasets (or give a folder path):")
    for name, doc in list_datasets().items():
        print(f"  {name:<20} {doc}")
    return 0


def _method_status(cls) -> str:
    try:
        reason = cls.availability()
    except Exception as exc:  # noqa: BLE001 - a broken check is itself worth showing
        reason = f"{type(exc).__name__}: {exc}"
    return "ok" if not reason else f"unavailable ({reason})"


def cmd_train(args: argparse.Namespace) -> int:
    from vprbench.engine.config import build_config
    from vprbench.engine.fitting import ensure_fitted
    from vprbench.plugins.method_registry import load_plugin
    from vprbench.engine.preflight import apply_threads, load_datasets, make_method
    from vprbench.plugins.containment import contained_reason, kept_process_state, stop_exception
    from vprbench.plugins.tensors import resolve_device
    from vprbench.store.cache import anchor_cache_root

    cfg = build_config(args.config, args.overrides, datasets=args.datasets, plugins=args.plugins,
                       device=args.device, seed=args.seed, threads=args.threads, data_root=args.data_root)
    anchor_cache_root()  # the checkpoint goes where `vprbench run` from here reads it, whatever a plugin's cwd
    if len(cfg.datasets) != 1:
        raise VprbenchError(f"vprbench train takes one dataset, got {', '.join(cfg.datasets)}; "
                            "train once per dataset (or let `vprbench run` train every one)")
    apply_threads(cfg)
    for plugin in cfg.plugins:
        load_plugin(plugin)
    cfg.device = str(resolve_device(cfg.device))
    (ds,) = load_datasets(cfg)
    method = make_method(args.method, cfg)
    if not method.learned:
        raise VprbenchError(f"method {args.method!r} learns nothing; `vprbench train` is for learned methods (e.g. mdfl, bigan)")
    try:
        with kept_process_state(f"method {args.method!r} (fit)"):
            outcome = ensure_fitted(method, ds, force=args.force)
    except BaseException as exc:  # sys.exit(), or a KeyboardInterrupt without Ctrl-C, from its fit: one line
        if isinstance(exc, Exception) or stop_exception(exc):
            raise
        raise VprbenchError(f"method {args.method!r} failed to train: {contained_reason(exc)}") from None
    verb = "already trained; reused" if outcome.from_cache else f"trained in {outcome.fit_seconds:.1f} s; saved"
    print(f"{method.label} on {ds.name}: {verb} checkpoint {outcome.checkpoint}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from vprbench.engine.export import export_run

    run = Path(args.run)
    if not run.is_dir() and (Path(args.results) / args.run).is_dir():
        run = Path(args.results) / args.run
    summary = export_run(run, args.out, top_k=args.top_k)
    print(f"exported {len(summary.descriptor_files)} descriptor file(s) and {len(summary.prediction_files)} "
          f"prediction file(s) to {summary.folder}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run one ``vprbench`` command; returns its exit status.

    ``argv=None`` is this process's own command line (the ``vprbench`` console script): then,
    once everything is written, the process ends without waiting for threads that a plugin left
    running (:func:`_exit_past_lingering_threads`). A list of arguments (the Python API, tests)
    returns normally."""
    console = argv is None
    argv = sys.argv[1:] if argv is None else list(argv)
    code = _main(argv)
    if console:
        _exit_past_lingering_threads(code)
    return code


def _exit_past_lingering_threads(code: int) -> None:
    """Exit now with ``code`` if threads that are no daemons are still running (a plugin's: the
    interpreter would wait for them forever after ``run.json`` says ``complete``), naming them in
    one warning; return otherwise (the normal exit)."""
    import os
    import threading

    lingering = [t for t in threading.enumerate() if t is not threading.current_thread() and t.is_alive()
                 and not t.daemon]
    if not lingering:
        return
    names = ", ".join(f"{t.name!r}" + (f" ({getattr(t, '_target', None).__qualname__})"
                                       if callable(getattr(t, "_target", None)) else "") for t in lingering)
    print(f"warning: {len(lingering)} thread(s) that are not daemons were still running when vprbench finished: "
          f"{names}; exiting without waiting for them (a plugin that starts a thread should make it a daemon "
          "or stop it)", file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _main(argv: list[str]) -> int:
    from vprbench.plugins.containment import watching_interrupts

    _cpu_policy_before_torch()
    parser = build_parser(_command_in(argv))
    args = parser.parse_args(argv)
    with watching_interrupts():  # a KeyboardInterrupt a method raises itself is that method's failure
        return _dispatch(args)


def _dispatch(args: argparse.Namespace) -> int:
    try:
        if args.command == "run":
            return cmd_run(args)
        if args.command == "list":
            return cmd_list(args)
        if args.command == "train":
            return cmd_train(args)
        if args.command == "export":
            return cmd_export(args)
        if args.command == "datasets":
            from vprbench.plugins.dataset_registry import download_command

            return download_command().main(args)
        from vprbench.report import cli as report_cli

        return int(report_cli.main(args) or 0)
    except VprbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted: finished cells are kept; run the same command again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
