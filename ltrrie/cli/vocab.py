"""``ltrrie vocab``: the class vocabulary (121 targets, 48 receptacles) as a table or JSON; ``--lookup`` maps names."""
from __future__ import annotations

import json


def register(sub) -> None:
    from ltrrie.cli._command import add_json_flag, command

    p = command(sub, "vocab", run, "print the target / receptacle class vocabulary (or map raw names with --lookup)")
    add_json_flag(p, '{"targets": [...], "receptacles": [...]}')
    p.add_argument("--lookup", nargs="+", metavar="NAME", help="map raw category names to (class, role)")


def run(args) -> int:
    from ltrrie import vocab

    if args.lookup:
        rows = [(raw, *vocab.lookup(raw)) for raw in args.lookup]
        if args.json:
            print(json.dumps([{"raw": r, "class": c, "role": ro} for r, c, ro in rows]))
        else:
            w = max(len(r) for r, _, _ in rows)
            for r, c, ro in rows:
                print(f"{r:<{w}}  {c or '-'}  {ro or ''}".rstrip())
        return 0
    if args.json:
        print(json.dumps({"targets": vocab.targets(), "receptacles": vocab.receptacles()}))
        return 0
    cls = vocab.classes()
    w = max(len(c["name"]) for c in cls)
    for role, title in (("target", "targets"), ("receptacle", "receptacles")):
        group = [c for c in cls if c["role"] == role]
        print(f"{len(group)} {title}")
        print(f"  {'#':>3}  {'class':<{w}}  {'frequency':>9}  {'aliases':>7}  mpcat40")
        for i, c in enumerate(group, 1):
            print(f"  {i:>3}  {c['name']:<{w}}  {c['frequency']:>9}  {c['n_aliases']:>7}  {c['mpcat40']}")
        print()
    print("frequency: HM3D-Semantics v0.2 instances; aliases: names that map to the class (see ltrrie/vocab/data/)")
    return 0
