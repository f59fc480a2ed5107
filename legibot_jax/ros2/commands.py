"""CLI subcommand for ROS 2 bags: ``replay`` (re-plan offline from a recorded bag).

The main CLI calls :func:`register` with its ``add_subparsers()`` object; the subcommand sets
``func=handler`` with ``handler(args) -> int``. Bad input raises :class:`~legibot_jax.errors.InputError`
(the main CLI exits 2).
"""

from __future__ import annotations

import argparse
import sys

from legibot_jax.errors import InputError
from legibot_jax.ros2.replay import replay_bag  # rosbags itself is imported only when a bag is read


def register(subparsers) -> None:
    """Add the ``replay`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(
        "replay", help="re-plan offline from a ROS 2 bag (MCAP or sqlite3)",
        description="Read /odom, /scan, /map and people (/humans PoseArray) from a ROS 2 bag, run the "
                    "occupancy mapping and the planner offline, and write the plans as JSON.")
    p.add_argument("bag", help="a .mcap or .db3 file, or a rosbag2 directory")
    p.add_argument("--out", default=None, metavar="JSON", help="output (default: BAG_STEM.plans.json beside it)")
    p.add_argument("--scenario", default=None, help="take goals, target and static obstacles from this scenario")
    p.add_argument("--target", type=int, default=0,
                   help="without --scenario: index of the target person in the PoseArray (default 0)")
    p.add_argument("--planner", choices=("legible", "baseline"), default="legible")
    p.add_argument("--people-topic", default="/humans", help="PoseArray topic with the people (default: /humans)")
    p.add_argument("--max-plans", type=int, default=None, metavar="N", help="stop after N plans")
    p.add_argument("--salvage", action="store_true",
                   help="a damaged bag (corrupted bytes, missing messages): re-plan from the messages read before "
                        "the damage and say how many (default: a damaged bag is an error, exit 2)")
    p.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    """``legibot replay BAG``: plans from a recorded bag, written as JSON beside it."""
    if args.max_plans is not None and args.max_plans < 1:
        raise InputError("--max-plans", "a positive integer", args.max_plans)
    result = replay_bag(args.bag, args.out, scenario=args.scenario, target=args.target, planner=args.planner,
                        people_topic=args.people_topic, max_plans=args.max_plans, salvage=args.salvage)
    read = result["bag_read"]
    if not read["complete"]:
        print(f"salvaged {read['messages_read']} of {read['messages_indexed']} messages of {args.bag} (bag time "
              f"0–{read['read_until_s'] or 0:g} s), read before the damage: {read['damage']}", file=sys.stderr)
    print(f"replayed {args.bag}: {len(result['plans'])} plans → {result['out']}")
    return 0
