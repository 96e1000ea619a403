"""`lcb`: one command line for people with or without ros2cli.

Each area of the project owns its subcommands in its own module and registers them here; this file
only builds the groups. Registration must stay import-light (no torch / rclpy at import time) so
that `lcb --help` is instant; handlers import what they need.

    lcb sim ...      simulator: oracle runs, renders            (sim_bridge/cli.py)
    lcb data ...     datasets: generate, from-bags              (sim_bridge/cli.py, lcb_ros/cli_runtime.py)
    lcb train ...    policy, controller, lcb, language-planner  (lcb_ros/cli_models.py)
    lcb eval ...     evaluation and reports                     (lcb_ros/cli_eval.py)
    lcb run/launch/topic/bag/demo   the ROS 2 runtime           (lcb_ros/cli_runtime.py)
"""
from __future__ import annotations

import argparse
import importlib
import sys

GROUPS = {
    "sim": "simulator: scripted-expert (oracle) runs and renders",
    "data": "demonstration datasets: generate from the simulator, convert recorded bags",
    "train": "train the policy, the LCB planner, or the language-planner baseline",
    "bag": "rosbag2 episode bags: record, inspect, render, play back",
    "topic": "live topics without ros2cli: list, echo, hz, info, pub",
}
# Modules with a `register(top, groups)` function. Missing optional modules are skipped so the
# CLI keeps working while an area is being built.
COMMAND_MODULES = (
    "sim_bridge.cli",
    "sim_bridge.panda.cli",
    "lcb_ros.cli_models",
    "lcb_ros.cli_eval",
    "lcb_ros.cli_runtime",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lcb", description=__doc__.split("\n\n")[0])
    top = parser.add_subparsers(dest="command", metavar="COMMAND")
    groups = {}
    for name, help_text in GROUPS.items():
        group_parser = top.add_parser(name, help=help_text, description=help_text)
        groups[name] = group_parser.add_subparsers(dest="subcommand", metavar="SUBCOMMAND")
        group_parser.set_defaults(func=lambda args, p=group_parser: p.print_help() or 2)
    for module_name in COMMAND_MODULES:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            # Skip only when the module itself (or its package) is absent, not a broken import inside it.
            if exc.name is None or not module_name.startswith(exc.name):
                raise
            continue
        module.register(top, groups)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    result = args.func(args)
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
