"""The 121 target-object and 48 receptacle classes, their aliases and raw-category lookup.

API (the contract other modules use):
    targets() -> list[str]; receptacles() -> list[str]
    normalize(raw: str) -> str          # case, spacing, punctuation, word order
    lookup(raw: str) -> tuple[str | None, str | None]   # (class, role) with role 'target' | 'receptacle' | None
"""
