"""`cubex verify [--params FILE] [--out DIR]`: the verification report."""

from __future__ import annotations

import argparse

from ..params import load_params


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "verify", help="cross-check the thesis' model against Pinocchio; write report.html/json",
        description="Run every model, linearization and controller check; write DIR/report.html "
                    "(self-contained) and DIR/report.json. Exit status 0 only if every check "
                    "passes.")
    parser.add_argument("--params", metavar="FILE", help="TOML file overriding any parameter "
                        "(keys named after the thesis symbols, e.g. m_w, r, I_c0, mu, b, k_t)")
    parser.add_argument("--out", metavar="DIR", default="report",
                        help="output folder (default: ./report)")
    parser.add_argument("--states", type=int, default=300, metavar="N",
                        help="random states per check (default 300)")
    parser.add_argument("--seed", type=int, default=2017, help="random seed (default 2017)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import ParameterError
    from ..report.verify import build_report, write_report

    if args.states < 1:
        raise ParameterError(f"--states {args.states}: expected a positive number")
    params = load_params(args.params, warn=False)
    report = build_report(params, n_states=args.states, seed=args.seed)
    html_path, json_path = write_report(report, args.out)
    checks = report.checks
    failed = [c for c in checks if not c.passed]
    for warning in report.warnings:
        print(f"warning: {warning}")
    for c in failed:
        print(f"FAIL {c.name}: max rel error {c.max_rel_error:.3g} > tolerance {c.tolerance:.3g}")
    print(f"{len(checks) - len(failed)} of {len(checks)} checks pass; {len(report.errata)} errata; "
          f"{len(report.warnings)} warnings")
    print(f"wrote {html_path} and {json_path}")
    return 0 if not failed else 1
