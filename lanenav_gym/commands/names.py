"""``lanenav list``: the names every option accepts (tracks, controllers, profiles, obstacle scenarios)."""

from __future__ import annotations

import argparse

#: what can be listed -> (heading, the option that takes it)
KINDS = {"tracks": ("tracks", "--track, gym.make(track=...): a name, random, random:<seed> or a CSV path"),
         "controllers": ("controllers", "--controller, agents.make(name)"),
         "profiles": ("robot profiles", "--profile, gym.make(profile=...): a name or a .toml path"),
         "scenarios": ("obstacle scenarios", "--obstacles, gym.make(obstacles=...): a name or a .toml path")}


def register(sub) -> None:
    p = sub.add_parser("list", help="list the built-in tracks, controllers, profiles and obstacle scenarios")
    p.add_argument("what", nargs="*", metavar="WHAT",
                   help=f"one or more of {', '.join(KINDS)} (default: all)")
    p.set_defaults(func=run)


def names(kind: str) -> list[str]:
    """The names of one kind (``KINDS``), as the options accept them."""
    if kind == "tracks":
        from lanenav_gym import tracks

        return tracks.names() + ["random", "random:<seed>"]
    if kind == "controllers":
        import agents

        return agents.all_names()
    if kind == "profiles":
        from lanenav_gym import profiles

        return profiles.names()
    from lanenav_gym.world.scenario import BUILTINS

    return list(BUILTINS)


def run(args: argparse.Namespace) -> int:
    from lanenav_gym.errors import UsageError, check_known_keys

    try:
        check_known_keys("list WHAT", args.what, KINDS)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    for kind in args.what or list(KINDS):
        title, where = KINDS[kind]
        print(f"{title} ({where}):")
        print("  " + " ".join(names(kind)))
    return 0
