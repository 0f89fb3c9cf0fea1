"""``groundgazer score --truth T.csv --estimate E.csv [--plot OUT.png]``: the paper's error table."""

from __future__ import annotations

import argparse
import json

from groundgazer.floor import load_floor
from groundgazer.metrics import compute_errors, table_from_errors
from groundgazer.poses import read_poses_csv


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "score",
        help="compare estimated poses with truth (simulator or labels): the paper's Table I",
        description="Print bias, MAE, 95th/99th percentile and max of the errors (x, y in mm, theta in degrees), "
        "coverage and wrong-square frames; optionally write the error and CDF figures.",
    )
    parser.add_argument(
        "--truth", required=True, help="ground truth CSV (frame,t,x_m,y_m,theta_deg,...)"
    )
    parser.add_argument(
        "--estimate", required=True, help="estimated poses CSV from 'groundgazer localize'"
    )
    parser.add_argument(
        "--plot",
        metavar="OUT.png",
        help="write errors over time to OUT.png and CDFs to OUT-cdf.png",
    )
    parser.add_argument(
        "--floor", help="floor.yaml, to derive squares for rows without square columns"
    )
    parser.add_argument(
        "--json", action="store_true", help="print the table as JSON instead of text"
    )
    parser.add_argument(
        "--no-paper", action="store_true", help="do not print the paper's Table I beside the rows"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    truth = read_poses_csv(args.truth)
    estimate = read_poses_csv(args.estimate)
    floor = load_floor(args.floor) if args.floor else None
    errors = compute_errors(truth, estimate, floor=floor)
    table = table_from_errors(errors)
    if args.json:
        print(json.dumps(table.to_json(), indent=2))
    else:
        print(table.format(compare_paper=not args.no_paper))
    if args.plot:
        from groundgazer.plots import save_error_figures

        for path in save_error_figures(errors, args.plot):
            print(f"wrote {path}")
    return 0
