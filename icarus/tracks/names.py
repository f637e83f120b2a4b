"""Track names: the built-in families (``circle-8``, ``random-4-seed1``), the fixed
courses, generated tracks by seed (``gen-seed7``) and TOML files, resolved by
``get_track``; unknown names get a "did you mean" hint."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

from ..errors import IcarusUserError
from .builtin import circle, grandprix_17, hover, random_track, slalom, split_s, straight
from .model import Track, load_track_file

MAX_GENERATED_GATES = 50

# name pattern -> (generator, help). Generators take the gate count (and seed).
_FAMILIES: dict[str, tuple[Callable[..., Track], str]] = {
    "straight": (straight, "N gates in a line, 5 m apart"),
    "slalom": (slalom, "N gates alternating left and right"),
    "circle": (circle, "N gates on a circle, counter-clockwise"),
    "random": (random_track, "N gates by a seeded random walk (random-N-seedS)"),
}
_FIXED: dict[str, Callable[[], Track]] = {"split-s": split_s, "grandprix-17": grandprix_17,
                                          "hover": hover}
_GENERATED_RE = re.compile(r"^gen-seed(?P<seed>\d+)$")
_OTHER_GENERATED_RE = re.compile(r"^gen-(?P<digest>[0-9a-f]{6})-seed(?P<seed>\d+)$")
_FAMILY_RE = re.compile(r"^(?P<family>[a-z]+)-(?P<n>\d+)(?:-seed(?P<seed>\d+))?$")


def builtin_track_names() -> list[str]:
    """Names to show users; families with their gate count as N."""
    return [f"{family}-N" for family in _FAMILIES] + list(_FIXED) + ["gen-seedS"]


def builtin_track_help() -> dict[str, str]:
    out = {f"{family}-N": text for family, (_, text) in _FAMILIES.items()}
    out.update({name: (fn.__doc__ or "").split("\n")[0] for name, fn in _FIXED.items()})
    out["gen-seedS"] = ("the procedural generator's track of seed S at its default difficulty "
                        "(3-20 gates, turns, climbs, split-S, leaning gates; docs/tracks.md)")
    return out


def get_track(name_or_path: str | Path | Track) -> Track:
    """A built-in track by name, or a track read from a TOML file."""
    from ..errors import did_you_mean

    if isinstance(name_or_path, Track):
        return name_or_path
    name = str(name_or_path)
    if name in _FIXED:
        return _FIXED[name]()
    generated = _GENERATED_RE.match(name)
    if generated:
        from .generator import generate

        return generate(seed=int(generated["seed"]))[0]
    other = _OTHER_GENERATED_RE.match(name)
    if other:
        raise IcarusUserError(
            f"track {name!r} is seed {other['seed']} of a generator config other than the "
            f"default (settings digest {other['digest']}), which its name cannot rebuild; "
            f"fly gen-seed{other['seed']} (the default config's), write it with `icarus "
            "tracks generate --config RUN_CONFIG --out DIR` and give the TOML file, or "
            "evaluate the run with --tracks generated")
    match = _FAMILY_RE.match(name)
    if match and match["family"] in _FAMILIES:
        n = int(match["n"])
        if not 1 <= n <= MAX_GENERATED_GATES:
            raise IcarusUserError(
                f"track {name!r}: gate count must be 1..{MAX_GENERATED_GATES}, got {n}"
            )
        generator = _FAMILIES[match["family"]][0]
        if match["seed"] is not None:
            if match["family"] != "random":
                raise IcarusUserError(f"track {name!r}: only random-N takes a -seedS suffix")
            return generator(n, int(match["seed"]))
        return generator(n)
    if name == "generated":
        raise IcarusUserError(
            "track 'generated' is a track per episode, not one track: train with [train] "
            "track = 'generated', evaluate with icarus eval --tracks generated --count N "
            "--seed S, or fly one generated track by name (gen-seed7)")
    path = Path(name)
    if path.suffix == ".toml" or path.exists():
        return load_track_file(path)
    examples = [f"{f}-{n}" for f in _FAMILIES for n in (3, 5, 8, 10)] + list(_FIXED)
    close = did_you_mean(name, examples).rpartition(" (")[2]
    hint = f" ({close}" if "did you mean" in close else ""
    raise IcarusUserError(
        f"unknown track {name!r}: not a built-in name and not a .toml file; built-in: "
        f"{', '.join(builtin_track_names())} (N = gate count){hint}"
    )

