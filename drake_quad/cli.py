"""The ``drake-quad`` command: fly a scenario, redraw the diagrams, reproduce the paper, fly a campaign.

Exit codes (also in ``drake-quad fly --help`` and the README):
    0  success (for ``fly``: the flight's verdict is "ok", or "degraded" with a warning);
    1  a failure while running (an error the input did not cause; a failed write, e.g. a
       full disk, is one line and leaves the output folder as it was);
    2  a bad flag, value, scenario or path file, output folder, or a limit exceeded
       (one line on stderr, no traceback, before any work starts);
    3  ``fly`` only: the flight failed: it ran and its outputs were written, but its
       verdict is "failed" (diverged, tumbled, stalled, ...; see drake_quad/evaluation/verdict.py),
       or a strict controller (``fallback: strict``) stopped it (no outputs);
    130  interrupted (Ctrl-C).

Every output folder is written as a transaction (drake_quad/io/output_folder.py): a lock
per folder (a second writer is refused with exit 2, naming the holder), a staging
folder beside it, one atomic swap at the end, nothing changed by a failed or
interrupted run.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from drake_quad.cli_fly import (  # noqa: F401  (re-exported: the fly command's flags)
    FLAG_OF_FIELD,
    PATH_CHOICES,
    PROFILE_CHOICES,
    TRACKING_CHOICES,
    CliError,
    add_fly_arguments,
    flag_message,
    scenario_from_args,
    scenario_message,
)
from drake_quad.viz.progress import ProgressBar

__all__ = [
    "CliError",
    "ProgressBar",
    "EXIT_CODES_HELP",
    "FLAG_OF_FIELD",
    "FLIGHT_FAILED",
    "USAGE_ERROR",
    "build_parser",
    "check_output_folder",
    "flag_message",
    "main",
    "scenario_from_args",
]

USAGE_ERROR = 2
FLIGHT_FAILED = 3

EXIT_CODES_HELP = (
    "exit codes: 0 ok (a 'degraded' verdict prints a warning); 1 an unexpected error while running; "
    "2 a bad flag, value or file, or a limit exceeded (nothing was run); 3 the flight ran and its outputs "
    "were written, but its verdict is 'failed' (or a strict controller stopped it: no outputs); 130 interrupted "
    "(with --live, Ctrl-C after the flight ends the live view and exits with the flight's code). "
    "Limits (drake_quad/io/work_limits.py) are raised with environment variables, e.g. DRAKE_QUAD_MAX_TICKS."
)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one clear line instead of usage + error
        raise CliError(f"{self.prog}: {message} (see {self.prog} --help)")


def check_output_folder(path: str | os.PathLike, flag: str = "--out") -> Path:
    """The checks of an output folder before any work (output_folder.check_output_folder,
    naming ``flag``); CliError (exit 2) if it cannot be one."""
    from drake_quad.io.output_folder import OutputFolderError
    from drake_quad.io.output_folder import check_output_folder as check
    try:
        return check(path, flag=flag)
    except OutputFolderError as e:
        raise CliError(str(e)) from None


def _write_failed(command: str, folder, error: OSError) -> int:
    """One line for a write that failed while running (a full disk): exit code 1."""
    reason = os.strerror(error.errno) if error.errno else str(error)
    print(f"drake-quad {command}: error: writing '{folder}' failed: {reason}; it was left as it was",
          file=sys.stderr)
    return 1


# -- fly ---------------------------------------------------------------------------------

def _add_fly(sub):
    p = sub.add_parser(
        "fly", help="fly one scenario and write its replay, plots and metrics",
        description="Fly one closed-loop scenario (a YAML file and/or flags; flags win) and write "
                    "replay.html, PNG plots, metrics.json and result.npz/json to --out. Every flight gets a "
                    "verdict (ok, degraded or failed, with its reasons), printed as one line.",
        epilog=EXIT_CODES_HELP)
    add_fly_arguments(p)
    o = p.add_argument_group("outputs")
    o.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    o.add_argument("--no-plots", action="store_true", help="do not write the PNG plots")
    o.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    v = p.add_argument_group("live view")
    v.add_argument("--live", action="store_true", help="draw the flight in Meshcat as it flies (localhost only; the "
                   "URL is printed), at real time or --rate, and keep the page open until Ctrl-C")
    v.add_argument("--rate", type=float, metavar="R", help="with --live: simulated seconds per wall second "
                   "(default 1: real time)")
    p.set_defaults(run=_fly)


def _fly(args) -> int:
    from drake_quad.control.mpc import MpcInfeasibleError
    from drake_quad.control.target_selection import TargetUnreachableError
    from drake_quad.io.output_folder import OutputFolderError
    scenario = scenario_from_args(args)
    if args.rate is not None and not args.live:
        raise CliError("drake-quad fly: --rate needs --live")
    if args.rate is not None and not (math.isfinite(args.rate) and args.rate > 0):
        raise CliError(f"drake-quad fly: --rate: must be a finite number > 0, got {args.rate:g}")
    from drake_quad.simulation.preflight import check_setup
    try:  # fly checks it too; first, so that nothing is printed or opened for a refused scenario
        check_setup(scenario)
    except ValueError as e:
        raise CliError(scenario_message(str(e), args)) from None
    if not args.quiet:
        _print_before_flight(scenario)
    meshcat = None
    if args.live:
        from drake_quad.viz.meshcat_scene import make_meshcat
        meshcat = make_meshcat(quiet=True)
        if not args.quiet:
            print(f"drake-quad fly: live view at {meshcat.web_url()}", flush=True)
    bar = None if args.quiet else ProgressBar("flying")
    from drake_quad.simulation.flight import fly, reasons_text
    try:
        flight = fly(scenario, args.out, replay=not args.no_replay, plots=not args.no_plots, progress=bar,
                     flag="--out", meshcat=meshcat, realtime_rate=(args.rate or 1.0) if args.live else None)
    except OutputFolderError as e:
        raise CliError(f"drake-quad fly: {e}") from None
    except (MpcInfeasibleError, TargetUnreachableError) as e:  # fallback: strict, as the user asked
        print(f"drake-quad fly: error: the strict controller stopped the flight (controller.fallback: strict; "
              f"no outputs written): {' '.join(str(e).split())}", file=sys.stderr)
        return FLIGHT_FAILED
    except OSError as e:  # a full disk, an I/O error: the transaction left the folder as it was
        return _write_failed("fly", args.out, e)
    except ValueError as e:  # found before the folder was touched: name the flag or the file that set it
        raise CliError(scenario_message(str(e), args)) from None
    metrics = flight.result.metrics
    if not args.quiet:
        print(f"drake-quad fly: {len(flight.files)} files in {args.out}")
        print("\n".join(flight.summary_lines()))
        if flight.verdict == "ok":
            print(flight.verdict_line())
    # A degraded or failed verdict goes to stderr as one line (also under --quiet).
    code = 0
    if flight.verdict == "failed":
        print(f"drake-quad fly: error: the flight failed ({reasons_text(metrics)}); its outputs are in {args.out}",
              file=sys.stderr)
        code = FLIGHT_FAILED
    elif flight.verdict == "degraded":
        print(f"drake-quad fly: warning: the flight is degraded ({reasons_text(metrics)})", file=sys.stderr)
    if meshcat is not None:
        _hold_live_view(meshcat, quiet=args.quiet)
    return code


def _print_before_flight(scenario) -> None:
    """The reference's peak speed and acceleration (a path), and the note that the force
    model rejects what the output model cannot (a wind or a mass error)."""
    from drake_quad.evaluation.flight_task import output_model_hint
    from drake_quad.simulation.flight_setup import build_trajectory, reference_text
    text = reference_text(scenario, build_trajectory(scenario))
    if text is not None:
        print(f"drake-quad fly: {text}", flush=True)
    hint = output_model_hint(scenario)
    if hint is not None:
        print(f"drake-quad fly: note: {hint}", flush=True)


def _hold_live_view(meshcat, *, quiet: bool) -> None:
    """Keep the live page served until Ctrl-C (the flight is over and written)."""
    try:
        if not quiet:
            print(f"drake-quad fly: the flight is over; the live view stays at {meshcat.web_url()} until Ctrl-C",
                  flush=True)
        while True:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass


# -- diagrams -------------------------------------------------------------------------------

def _int_at_least(lowest: int):
    """An argparse type: an integer >= ``lowest``, else a message with the value."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lowest}, got {text!r}") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lowest}, got {value}")
        return value
    return parse


def _add_diagrams(sub):
    p = sub.add_parser("diagrams", help="regenerate the block diagrams (diagrams/)",
                       description="Write the standard closed loops' block diagrams as Graphviz .dot (and .svg "
                                   "when the 'dot' program is installed).",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", metavar="DIR", default="diagrams", help="output folder")
    p.add_argument("--depth", type=_int_at_least(0), default=1, help="how many levels of sub-diagrams to open "
                   "(an integer ≥ 0)")
    p.set_defaults(run=_diagrams)


def _diagrams(args) -> int:
    from drake_quad.io.output_folder import OutputFolderError, output_transaction
    from drake_quad.simulation.block_diagrams import write_diagrams
    out = Path(args.out)
    try:
        # keep_old_files: without Graphviz only the .dot files are redrawn; the .svg stay
        with output_transaction(out, what="diagrams", flag="--out", keep_old_files=True) as staging:
            written = write_diagrams(staging, max_depth=args.depth,
                                     on_skip=lambda message: print(f"drake-quad diagrams: {message}", file=sys.stderr))
    except OutputFolderError as e:
        raise CliError(f"drake-quad diagrams: {e}") from None
    except OSError as e:
        return _write_failed("diagrams", out, e)
    for path in written:
        print(out / path.name)
    return 0


# -- reproduce ------------------------------------------------------------------------------

def _add_reproduce(sub):
    p = sub.add_parser("reproduce", help="reproduce every numerical study of the paper (§V) and write REPORT.md",
                       description="Run every experiment of experiments/, write its figures, JSON and replays, "
                                   "and REPORT.md with each of the paper's claims against the measured numbers.")
    p.add_argument("--out", metavar="DIR", default="results",
                   help="output folder: figures, numbers, REPORT.md (default: results)")
    p.add_argument("--replays", metavar="DIR", default="meshcat_recordings",
                   help="folder for the HTML replays (default: meshcat_recordings)")
    p.add_argument("--smoke", action="store_true", help="tiny versions of every study (seconds, for tests)")
    _add_engine_flags(p, local="processes")
    p.add_argument("--only", nargs="+", metavar="STUDY", help="run only these studies")
    p.set_defaults(run=_reproduce)


def _reproduce(args) -> int:
    try:
        from drake_quad_experiments.reproduce import reproduce
    except ImportError as e:
        raise CliError(f"drake-quad reproduce: needs the experiments/ folder of the source checkout ({e})") from None
    from drake_quad.io.output_folder import OutputFolderError
    executor = _executor("reproduce", args.workers, args.scheduler, local="processes")
    try:
        reproduce(args.out, smoke=args.smoke, only=args.only, replays=args.replays, executor=executor,
                  flags=("--out", "--replays"))
    except OutputFolderError as e:
        raise CliError(f"drake-quad reproduce: {e}") from None
    except OSError as e:
        return _write_failed("reproduce", args.out, e)
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
    return 0


def _add_engine_flags(p, *, local: str) -> None:
    g = p.add_mutually_exclusive_group()
    where = ("a Dask LocalCluster of K worker processes; 1 = in this process, without Dask" if local == "dask"
             else "worker processes on this machine; 1 = in this process")
    g.add_argument("--workers", type=_int_at_least(1), metavar="K", default=None,
                   help=f"{where} (default: the CPU count)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on an existing Dask cluster, e.g. tcp://host:8786 (needs the cluster extra: "
                        "pip install -e \".[cluster]\"; its workers need drake_quad installed)")


def _executor(command: str, workers, scheduler, *, local: str):
    """The executor of --workers/--scheduler; CliError naming the flag if it cannot be made."""
    from drake_quad.campaign.executors import ExecutorError, make_executor
    try:
        return make_executor(workers, scheduler, local=local)
    except ExecutorError as e:
        raise CliError(_engine_message(command, e, workers, scheduler)) from None


def _engine_message(command: str, e, workers, scheduler) -> str:
    if e.field == "scheduler":
        return f"drake-quad {command}: --scheduler {scheduler}: {e.reason}"
    if workers is None:
        return (f"drake-quad {command}: running on this machine's cores: {e.reason}; or --workers 1 to fly in "
                "this process")
    if "cores" in e.reason:  # the count itself is the problem
        return f"drake-quad {command}: --workers {workers}: {e.reason}"
    return f"drake-quad {command}: --workers {workers}: {e.reason}; or --workers 1 to fly in this process"


# -- campaign --------------------------------------------------------------------------------

def _add_campaign(sub):
    p = sub.add_parser(
        "campaign", help="fly a Monte-Carlo campaign (many flights with drawn plant errors, wind, starts, ...)",
        description="Fly every flight of a campaign file (a base scenario, a count, a seed and the varied fields; "
                    "see drake_quad/campaign/spec.py) on Dask, and write flights.csv, campaign.json, journal.jsonl, "
                    "figures and worst.yaml to --out. Every flight ends as a row: one that raises, whose process "
                    "dies or that runs past --time-limit is recorded with its error and the verdict 'failed'. The "
                    "exit code is 0 whatever the verdicts (2: bad input, nothing flown; 1: the run itself failed, "
                    "e.g. a full disk or a cluster without workers: the finished flights are kept for --resume; "
                    "130: interrupted, likewise).")
    p.add_argument("--spec", metavar="FILE", required=True, help="campaign file (YAML)")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder (replaced as a whole at the end)")
    _add_engine_flags(p, local="dask")
    p.add_argument("--oversubscribe", action="store_true",
                   help="allow --workers above this machine's cores (refused otherwise)")
    p.add_argument("--time-limit", type=float, metavar="S", default=None,
                   help="wall time of one flight, s, after which it is stopped and recorded as failed "
                        "(default 600, or DRAKE_QUAD_MAX_FLIGHT_SECONDS)")
    p.add_argument("--resume", action="store_true",
                   help="carry on an interrupted campaign of the same spec into the same --out, without flying "
                        "its finished flights again (a finished one: nothing is flown); another spec's is refused")
    p.add_argument("--no-figures", action="store_true", help="do not draw the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(run=_campaign)


def _campaign(args) -> int:
    from drake_quad.campaign.executors import ExecutorError, require_distributed
    from drake_quad.campaign.run import NoWorkersLeft, run_campaign
    from drake_quad.campaign.spec import CampaignSpec
    from drake_quad.io.output_folder import OutputFolderError

    if args.time_limit is not None and not (math.isfinite(args.time_limit) and args.time_limit > 0):
        raise CliError(f"drake-quad campaign: --time-limit: must be a finite number of seconds > 0, "
                       f"got {args.time_limit:g}")
    try:
        spec = CampaignSpec.load(args.spec)
    except ValueError as e:
        raise CliError(f"drake-quad campaign: --spec {' '.join(str(e).split())}") from None
    if args.scheduler is not None or (args.workers or os.cpu_count() or 1) > 1:
        try:  # say what to install before validating thousands of flights
            require_distributed("a scheduler address" if args.scheduler else "a local Dask cluster",
                                field="scheduler" if args.scheduler else "workers")
        except ExecutorError as e:
            raise CliError(_engine_message("campaign", e, args.workers, args.scheduler)) from None
    bar = None if args.quiet else ProgressBar("campaign")

    def progress(done, total, failed):
        if bar is not None:
            bar(done / max(1, total), f"{done}/{total} flights, {failed} failed")

    try:
        run = run_campaign(spec, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                           progress=progress, flag="--out", figures=not args.no_figures,
                           time_limit=args.time_limit, oversubscribe=args.oversubscribe)
    except ExecutorError as e:
        raise CliError(_engine_message("campaign", e, args.workers, args.scheduler)) from None
    except OutputFolderError as e:
        raise CliError(f"drake-quad campaign: {' '.join(str(e).split())}") from None
    except ValueError as e:  # an invalid flight (index and field named), a resume of another spec
        raise CliError(f"drake-quad campaign: --spec {args.spec}: {' '.join(str(e).split())}"
                       if not str(e).startswith(("--", str(args.spec))) else
                       f"drake-quad campaign: {' '.join(str(e).split())}") from None
    except NoWorkersLeft as e:
        print(f"\ndrake-quad campaign: error: {e}; run the same command with --resume", file=sys.stderr)
        return 1
    except OSError as e:  # a full disk: the message names the folder and says to resume
        print(f"\ndrake-quad campaign: error: {' '.join(str(e.strerror or e).split())}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\ndrake-quad campaign: interrupted; the finished flights are kept: run the same command with "
              "--resume to carry on", file=sys.stderr)
        return 130
    if not args.quiet:
        from drake_quad.campaign.report import summary_lines as campaign_summary
        print("\n".join(campaign_summary(run)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="drake-quad", description="Constrained, offset-free MPC of a quadrotor in Drake.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_fly(sub)
    _add_diagrams(sub)
    _add_reproduce(sub)
    _add_campaign(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return USAGE_ERROR
        return args.run(args)
    except CliError as e:
        print(str(e), file=sys.stderr)
        return USAGE_ERROR
    except ValueError as e:  # configuration errors name their field or file
        print(f"drake-quad: error: {' '.join(str(e).split())}", file=sys.stderr)
        return USAGE_ERROR
    except OSError as e:  # a full disk, an I/O error while writing: one line, not a traceback
        print(f"drake-quad: error: {e.strerror or e}{f' ({e.filename})' if e.filename else ''}", file=sys.stderr)
        return 1
    except SystemExit as e:
        if isinstance(e.code, str) and e.code.startswith("Failure at"):  # a Drake-internal assertion
            print(f"drake-quad: internal error (please report): {' '.join(e.code.split())}", file=sys.stderr)
            return 1
        raise
    except KeyboardInterrupt:
        print("drake-quad: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
