"""The ``campaign`` and ``campaign-report`` subcommands: a campaign file's grid run on Ray
(`baselines.campaigns.run.run_campaign`) and its report rewritten from its tables
(`baselines.campaigns.report.write_report`); docs/campaigns.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from baselines.campaigns.grid import CampaignError, load_campaign
from baselines.campaigns.report import write_report
from baselines.campaigns.run import MISSING_RAY, import_ray, run_campaign
from baselines.commands.options import print_json
from ff_gym.arguments import out_dir, positive_int


def register(commands: Any) -> None:
    """Add ``campaign`` and ``campaign-report`` to the ``ff-gym`` subparsers."""
    text = "run a campaign file's grid of evaluations (and training runs) as Ray tasks"
    command = commands.add_parser(
        "campaign",
        help=text,
        description=text,
        epilog="example: ff-gym campaign baselines/campaigns/example.toml --out out/example",
    )
    command.add_argument("file", type=Path, metavar="CAMPAIGN.toml", help="docs/campaigns.md")
    command.add_argument(
        "--out",
        type=out_dir,
        default=Path("out") / "campaign",
        help="results folder; a rerun into it runs only what is missing",
    )
    command.add_argument(
        "--address",
        default=None,
        help="a Ray cluster's address (HOST:PORT, as `ray start --head` prints it); "
        "default: a local instance on this machine, loopback only",
    )
    command.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="episodes at once: the local instance's CPUs (default: this machine's), or "
        "with --address a cap (default: the cluster's CPUs)",
    )
    command.set_defaults(func=_campaign, parser=command)
    text = "write a campaign's report (report.md, cells.csv, figures) from its tables"
    report = commands.add_parser(
        "campaign-report",
        help=text,
        description=text,
        epilog="example: ff-gym campaign-report out/example",
    )
    report.add_argument("out", type=Path, metavar="DIR", help="a campaign's --out")
    report.set_defaults(func=_campaign_report, parser=report)


def _campaign(args: argparse.Namespace) -> None:
    try:
        import_ray(local=args.address is None)
    except ImportError:
        raise SystemExit(f"ff-gym campaign: {MISSING_RAY}") from None
    try:
        campaign = load_campaign(args.file)
    except CampaignError as error:
        raise SystemExit(f"ff-gym campaign: {error}") from None

    def bar(total: int) -> tqdm:
        return tqdm(total=total, desc="campaign", unit="episode", file=sys.stderr)

    summary = run_campaign(campaign, args.out, args.address, args.workers, bar)
    print_json(summary)
    print(f"results, summary.json and the report written to {args.out}/", file=sys.stderr)


def _campaign_report(args: argparse.Namespace) -> None:
    if not (args.out / "episodes.csv").is_file():
        raise SystemExit(f"ff-gym campaign-report: {args.out} has no episodes.csv")
    for path in write_report(args.out):
        print(path)
