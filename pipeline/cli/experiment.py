"""``exanav experiment NAME [--seed N] [--device D] [--json]``: seeded experiments."""

from __future__ import annotations

import argparse
import json

from exanav.pipeline.cli.common import (
    UsageError,
    add_device_argument,
    add_seed_argument,
    print_json,
)

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``experiment`` subcommand."""
    from exanav.pipeline.experiments import registry

    experiments = registry()
    names = ", ".join(sorted(experiments)) or "(none yet)"
    parser = sub.add_parser(
        "experiment",
        help="run a seeded experiment in the simulator",
        description=f"Run a seeded experiment. Available: {names}.",
    )
    parser.add_argument("name", help=f"experiment to run: {names}")
    add_seed_argument(parser)
    add_device_argument(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--set",
        dest="options",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="experiment option, typed (repeatable; numbers, true/false, a,b lists, "
        "160x120 sizes, JSON objects; an unknown key or a wrong type is refused and the "
        "valid keys named), e.g. --set beta=0.004 --set report_dir=out/follow",
    )
    parser.set_defaults(func=_run, _experiments=experiments)


def _run(args: argparse.Namespace) -> int:
    from exanav.pipeline.experiments.params import parse_options

    experiments = args._experiments
    exp = experiments.get(args.name)
    if exp is None:
        raise UsageError(
            f"experiment {args.name!r} is unknown; choose one of {', '.join(sorted(experiments))}"
        )
    options = parse_options(args.options, exp.parameters, experiment=f"experiment {exp.name}")
    result = exp.run(seed=args.seed, device=args.device, **options)
    if args.json:
        print_json(result)
    elif exp.format_table is not None:
        print(exp.format_table(result))
    else:
        print(json.dumps(result, indent=2))
    return 0
