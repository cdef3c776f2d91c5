"""The ``ompl-handnet`` command line."""
from __future__ import annotations

import argparse
import sys

from . import __version__


def _cmd_info(args: argparse.Namespace) -> int:
    from .geometry import HandGeometry
    from .hand import Hand

    hand = Hand.load(args.hand)
    geo = HandGeometry(hand)
    out = print
    out(f"hand        {hand.name}  ({hand.spec.description})")
    out(f"description {hand.spec.source}")
    out(f"urdf        {hand.urdf_path}")
    out(f"meshes      {hand.mesh_files()[0].parent}  ({len(hand.mesh_files())} files)")
    out(f"geometry    sha256 {geo.hash[:16]}")
    out("")
    out(f"joints ({hand.dof}, canonical order; rad)")
    for i, (n, lo, hi) in enumerate(zip(hand.joint_names, hand.lower, hand.upper)):
        out(f"  {i:2d}  {n:<11s} [{lo:+.3f}, {hi:+.3f}]  {hand.joint_groups[i] or ''}")
    out("")
    out(f"groups ({len(hand.groups)}): {', '.join(hand.groups)}")
    for g in hand.groups:
        out(f"  {g:<7s} {' '.join(hand.spec.groups[g])}")
    out(f"group pairs (self-distance columns): {', '.join(f'{a}-{b}' for a, b in hand.group_pairs)}")
    out("")
    out(f"collision bodies ({len(geo.bodies)}, convex hulls of the URDF meshes)")
    for b in geo.bodies:
        out(f"  {b.name:<15s} {b.group:<7s} {len(b.vertices):4d} vertices  {len(b.planes):4d} faces  bounding radius {b.radius * 1e3:5.1f} mm")
    for c in hand.spec.cuts:
        out(f"  {c.link} cut into {len(c.offsets) + 1} slabs at n.x = {', '.join(f'{o * 1e3:.1f}' for o in c.offsets)} mm, n = {list(c.normal)}")
    out("")
    out(f"self-collision body pairs checked: {len(geo.self_pairs)}; excluded: {len(geo.excluded_pairs)}")
    for a, b in hand.spec.exclude:
        out(f"  excluded  {a} - {b}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ompl-handnet", description="Collision-free finger motion planning for multi-fingered hands.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="print the hand: joints, limits, groups, collision bodies, excluded pairs, files")
    info.add_argument("hand", nargs="?", default="allegro_left", help="hand name or path to a hand.toml (default: allegro_left)")
    info.set_defaults(func=_cmd_info)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as e:  # bad input: a clear message, no traceback
        print(f"ompl-handnet: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.
        return 0


if __name__ == "__main__":
    sys.exit(main())
