"""Thermal 3D campaign: many surveys of one TOML file, each a thermal_batch.py job.

    python scripts/thermal_campaign.py CAMPAIGN.toml --out DIR [--workers N]
        [--scheduler ADDRESS] [--resume] [--retries K]

First step of issue 21: the campaign file is read and checked whole (docs/campaign.md):
every problem is printed on stderr, one line each naming the survey and the key, with exit
status 2, and nothing is written. Running the surveys is NOT implemented yet: after a
successful check the script prints the batch command line of each survey it would run and
exits with status 3. --workers, --scheduler, --resume and --retries are accepted (and their
values checked) so that campaign command lines keep working once running is added.
No Blender needed.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXIT_BAD_INPUT = 2
EXIT_NOT_IMPLEMENTED = 3


def _positive(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number >= 1")
    return n


def _count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number >= 0")
    return n


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="thermal_campaign.py",
        description="Check a campaign file (many surveys, docs/campaign.md). NOT YET "
                    "IMPLEMENTED: running the surveys. After a successful check this prints "
                    "the surveys it would run and exits with status 3; a bad file: every "
                    "problem on stderr, status 2. Nothing is written either way.")
    ap.add_argument("campaign", metavar="CAMPAIGN.toml",
                    help="[defaults] + one [[survey]] table per survey; paths relative to it")
    ap.add_argument("--out", required=True,
                    help="output folder: each survey will write DIR/<name>/")
    ap.add_argument("--workers", type=_positive, default=1, metavar="N",
                    help="surveys run side by side (not implemented yet)")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="Dask scheduler address to run the surveys on a cluster (not "
                         "implemented yet)")
    ap.add_argument("--resume", action="store_true",
                    help="skip the surveys already finished in DIR (not implemented yet)")
    ap.add_argument("--retries", type=_count, default=0, metavar="K",
                    help="times a failed survey is tried again (not implemented yet)")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    sys.path.insert(0, ROOT)
    from addon.compute.campaign import CampaignError, load_campaign

    try:
        campaign = load_campaign(args.campaign, args.out)
    except CampaignError as e:
        print(f"thermal_campaign: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    batch = os.path.join(ROOT, "scripts", "thermal_batch.py")
    for s in campaign.surveys:
        print(f"{s.name}: {shlex.join(['python', batch, *s.argv])}")
    print(f"thermal_campaign: running campaigns is not implemented yet: the file was checked "
          f"({len(campaign.surveys)} surveys)", file=sys.stderr)
    return EXIT_NOT_IMPLEMENTED


if __name__ == "__main__":
    sys.exit(main())
