from __future__ import annotations


def register(sub) -> None:
    from ltrrie.cli._command import command

    p = command(sub, "schemas", run, "write or check the JSON Schemas in schemas/ (generated from the records)")
    p.add_argument("--write", action="store_true", help="regenerate schemas/*.schema.json")
    p.add_argument("--check", action="store_true", help="exit 1 when schemas/ differs from the records")


def run(args) -> int:
    from ltrrie import schemas

    if args.write:
        for name in schemas.write():
            print(f"wrote schemas/{name}")
        return 0
    problems = schemas.diff()
    for p in problems:
        print(p)
    if not problems:
        print("schemas/ is up to date")
    return 1 if problems else 0
