"""``lanenav perception train|eval``: lane / multi-task network training and the perception evaluation.

The options are those of ``lanenav_gym.perception.train`` and ``lanenav_gym.perception.evaluate``
(``lanenav perception train --help``).
"""

from __future__ import annotations

import argparse


def register(sub) -> None:
    p = sub.add_parser("perception", help="train the lane network or evaluate the perception stages")
    psub = p.add_subparsers(dest="perception_command", metavar="{train,eval}")
    psub.required = True
    for name, helptext in (("train", "train the lane network, or with --heads lane,drivable,detect the three-head net, on simulator frames"),
                           ("eval", "lane accuracy of net / classical / oracle and the multi-task net's lane/drivable IoU, "
                                   "detection mAP@0.5 and ground-position error on held-out scenes")):
        q = psub.add_parser(name, help=helptext, add_help=False)
        q.add_argument("args", nargs=argparse.REMAINDER)
        q.set_defaults(func=run, which=name)


def run(args: argparse.Namespace) -> int:
    """Run ``lanenav perception train|eval`` with its own options (``args.args``)."""
    if args.which == "train":
        from lanenav_gym.perception.train import main
    else:
        from lanenav_gym.perception.evaluate import main
    return int(main(args.args) or 0)
