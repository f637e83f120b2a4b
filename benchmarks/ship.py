"""Ship a trained pilot: copy a run's weights-only pilot into policies/pretrained/.

    python benchmarks/ship.py RUN NAME --command "icarus train --config ... --out RUN"

Writes policies/pretrained/NAME.npz from RUN/pilot.npz with the command that trained it,
the run's stages (RUN/stages/: each session's settings and the steps it ran, recorded by
training) and the env settings its evaluation uses (the run's episode time and drone
preset; laps start from the track's start pose). Add NAME to ``SHIPPED_PILOTS`` in
policies/loader.py so `icarus pilots` lists it and `icarus eval --policy NAME` flies it;
its figures go in docs/results.md.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, help="a run directory of `icarus train`")
    parser.add_argument("name", help="the shipped pilot's name (policies/pretrained/NAME.npz)")
    parser.add_argument("--command", required=True, help="the command that trained it")
    parser.add_argument("--intended-for", nargs="+", metavar="BACKEND",
                        help="the backends it is meant to fly (default: the one it trained on)")
    args = parser.parse_args()

    from icarus.errors import IcarusUserError
    from icarus.policies.export import eval_defaults, ship_pilot
    from icarus.policies.loader import PILOTS_DIR, SHIPPED_PILOTS

    try:
        config = args.run / "config.toml"
        if not config.is_file():
            raise IcarusUserError(f"{args.run}: no config.toml; give a run directory")
        env = tomllib.loads(config.read_text()).get("env", {})
        extra = {"intended_for": args.intended_for} if args.intended_for else {}
        from icarus.training.stages import stage_summary

        stages = stage_summary(args.run)
        if stages:  # each session's settings, from the run directory (not typed by hand)
            extra["stages"] = stages
        out = ship_pilot(args.run / "pilot.npz", PILOTS_DIR / f"{args.name}.npz", args.command,
                         env_defaults=eval_defaults(env), **extra)
    except IcarusUserError as exc:
        sys.exit(f"error: {exc}")
    print(f"shipped {out}")
    if args.name not in SHIPPED_PILOTS:
        print(f"add {args.name!r}: {out.name!r} to SHIPPED_PILOTS in policies/loader.py")


if __name__ == "__main__":
    main()
