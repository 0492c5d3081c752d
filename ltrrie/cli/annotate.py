"""``ltrrie annotate``: the annotation site (init, serve, invite, export, import, pairs). DB is a SQLite file path
or a ``postgresql://`` URL. Needs the 'web' extra."""
from __future__ import annotations

import json
import sys

from ltrrie.core.errors import InputError, require


def register(sub) -> None:
    from annotation_site.limits import DEFAULT_LIMIT, DEFAULT_WINDOW_S  # plain Python: no 'web' extra needed
    from ltrrie.cli._command import add_assignments

    p = sub.add_parser("annotate", help="the annotation site: crowd instructions for the image pairs of a build",
                       description="Collect carry instructions for BUILD/pairs.jsonl from crowd workers (Prolific, "
                                   "MTurk, invite links) or import them from SoSci Survey. DB is a SQLite file path "
                                   "or a postgresql:// URL.")
    asub = p.add_subparsers(dest="annotate_command", metavar="ACTION")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    q = asub.add_parser("init", help="create or extend a study from a pairs file (re-importing adds nothing twice)")
    q.add_argument("db", metavar="DB")
    q.add_argument("--pairs", help="BUILD/pairs.jsonl; its images are read relative to its folder")
    q.add_argument("--per-pair", type=int, metavar="K", help="annotations wanted per pair (default 3 for a new study)")
    q.add_argument("--study", default="default", help="study name (default: default)")
    q.add_argument("--gold", metavar="FILE", help="gold / attention-check pairs (see --set gold_every=N)")
    q.add_argument("--tasks-per-session", type=int, metavar="N", help="tasks one visit gets (default 10)")
    q.add_argument("--lease-minutes", type=float, metavar="M", help="how long a task is reserved (default 15)")
    q.add_argument("--completion-code", help="code shown after the last task (default: a random one)")
    q.add_argument("--completion-url", help="redirect after the last task, e.g. "
                   "https://app.prolific.com/submissions/complete?cc={code}")
    add_assignments(q, "--set", "any study setting, e.g. qc.min_seconds=8 entry=invite gold_every=5")
    q.add_argument("--images-root", metavar="DIR",
                   help="also allow image files (links resolved) under DIR; by default they must lie inside the "
                        "pairs file's folder")
    q.add_argument("--admin-password", help="set the admin token (default: a random one, printed on first init); "
                                            "a new one ends every admin session")
    q.set_defaults(func=_init)

    q = asub.add_parser("serve", help="run the web site")
    q.add_argument("db", metavar="DB")
    q.add_argument("--host", default="127.0.0.1")
    q.add_argument("--port", type=int, default=8000, help="1-65535 (default 8000)")
    q.add_argument("--workers", type=int, default=1, help="server processes (default 1)")
    q.add_argument("--log-level", default="warning")
    q.add_argument("--auth-failures", type=int, default=DEFAULT_LIMIT, metavar="N",
                   help="failed tokens of one kind (admin, session, invite) one address may send within the window "
                        f"before it gets 429 (default {DEFAULT_LIMIT})")
    q.add_argument("--auth-window", type=float, default=DEFAULT_WINDOW_S, metavar="SECONDS",
                   help=f"that window (default {DEFAULT_WINDOW_S:g}); successful requests are never counted")
    q.set_defaults(func=_serve)

    q = asub.add_parser("invite", help="print N invite entry URLs, one a line")
    q.add_argument("db", metavar="DB")
    q.add_argument("--count", type=int, default=1, metavar="N")
    q.add_argument("--base-url", default="http://127.0.0.1:8000", metavar="URL")
    q.add_argument("--study", help="study name (needed when the database has several)")
    q.add_argument("--platform-links", action="store_true",
                   help="also print the study's Prolific and MTurk entry URL templates (to stderr)")
    q.set_defaults(func=_invite)

    q = asub.add_parser("export", help="write the accepted annotations, one JSON object a line")
    q.add_argument("db", metavar="DB")
    q.add_argument("--out", required=True, metavar="FILE")
    q.add_argument("--study", help="one study (default: all)")
    q.add_argument("--status", default="accepted",
                   help="comma-separated statuses to export: accepted (default), pending, rejected")
    q.add_argument("--include-gold", action="store_true", help="also export gold/attention-check annotations")
    q.set_defaults(func=_export)

    q = asub.add_parser("import", help="import instructions collected elsewhere (SoSci Survey)")
    q.add_argument("db", metavar="DB")
    q.add_argument("file", metavar="FILE")
    q.add_argument("--format", required=True, choices=["sosci"])
    q.add_argument("--study", help="study name (needed when the database has several)")
    q.add_argument("--map", metavar="FILE", help="CSV of column,pair_id when BXnn is not the nn-th pair")
    q.add_argument("--first-item-page", type=int, default=2, metavar="P",
                   help="SoSci: item nn is on page P + nn - 1 (its time is TIME of that page; default 2, the kit's)")
    q.set_defaults(func=_import)

    q = asub.add_parser("sosci-kit", help="what a SoSci Survey study of the pairs needs: one picture per pair "
                        "(target in red on the left, receptacle in green on the right), the list for the random "
                        "generator, the questionnaire's setup")
    q.add_argument("db", metavar="DB")
    q.add_argument("--out", required=True, metavar="DIR")
    q.add_argument("--items", type=int, default=30, metavar="N", help="items per respondent (default 30, the lab's)")
    q.add_argument("--study", help="study name (needed when the database has several)")
    q.set_defaults(func=_sosci_kit)

    q = asub.add_parser("pairs", help="list a study's pairs with their numbers (SoSci question BXnn = pair nn)")
    q.add_argument("db", metavar="DB")
    q.add_argument("--study")
    q.set_defaults(func=_pairs)


def _db(args, migrate: bool = False):
    """The database of ``args.db``: migrated (init) or checked to be at the current schema (every other action).
    Errors name the database (a URL without its password)."""
    require("sqlalchemy", "web", "the annotation site")
    require("alembic", "web", "the annotation site")
    from annotation_site.db import Database, current_revision, head_revision, redact
    from annotation_site.db import migrate as run_migrations

    where = redact(args.db) if "://" in str(args.db) else args.db
    try:
        db = Database(args.db)
        if migrate:
            run_migrations(db)
        rev = current_revision(db)
    except Exception as e:  # noqa: BLE001 - a bad URL, an unreachable server, a file we can't open
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise InputError(where, f"cannot open the database: {e.__class__.__name__}: {first}") from None
    if rev != head_revision():
        raise InputError(where, "not an annotation database at the current schema: run `ltrrie annotate init DB` first")
    return db


def _init(args) -> int:
    from annotation_site import security, studies

    settings = dict(studies.parse_setting(s) for s in args.set)
    flags = {}
    for key, flag, value in (("tasks_per_session", "--tasks-per-session", args.tasks_per_session),
                             ("lease_seconds", "--lease-minutes",
                              None if args.lease_minutes is None else args.lease_minutes * 60),
                             ("completion_code", "--completion-code", args.completion_code),
                             ("completion_url", "--completion-url", args.completion_url)):
        if value is not None:
            settings[key], flags[key] = value, flag
    db = _db(args, migrate=True)
    report = studies.init_study(db, args.study, args.pairs, args.per_pair, args.gold, settings, args.images_root,
                                 flags)
    new_token = None
    with db.write() as s:
        security.load_keys(s)
        if args.admin_password:
            security.set_admin_token(s, args.admin_password)
        elif not security.has_admin_token(s):
            import secrets

            new_token = secrets.token_urlsafe(18)
            security.set_admin_token(s, new_token)
    print(json.dumps(report.to_dict()))
    for pid in report.pairs_changed_kept[:10]:
        print(f"warning: pair {pid} differs from the stored one; kept the stored one", file=sys.stderr)
    if new_token:
        print(f"admin token (keep it; /admin asks for it): {new_token}", file=sys.stderr)
    return 0


def _serve(args) -> int:
    require("uvicorn", "web", "the annotation site")
    import os

    import uvicorn

    from annotation_site.app import DB_ENV
    from annotation_site.limits import LIMIT_ENV, WINDOW_ENV

    if not 1 <= args.port <= 65535:
        raise InputError("--port", f"{args.port} is not a port: ports are 1-65535")
    if args.workers < 1:
        raise InputError("--workers", f"{args.workers}: need at least 1 server process")
    if args.auth_failures < 1 or not args.auth_window > 0:
        raise InputError("--auth-failures/--auth-window", "need N >= 1 and a window > 0 seconds")
    db = _db(args)
    _check_stored_settings(db)
    db.dispose()
    _check_can_listen(args.host, args.port)
    os.environ[DB_ENV] = args.db
    os.environ[LIMIT_ENV], os.environ[WINDOW_ENV] = str(args.auth_failures), repr(args.auth_window)
    print(f"serving on http://{args.host}:{args.port}/ (admin: /admin)", file=sys.stderr, flush=True)
    uvicorn.run("annotation_site.app:create_app_from_env", factory=True, host=args.host, port=args.port,
                workers=max(1, args.workers), log_level=args.log_level, access_log=False,
                timeout_graceful_shutdown=5, backlog=2048)
    return 0


def _check_can_listen(host: str, port: int) -> None:
    """Bind ``host:port`` as uvicorn will (SO_REUSEADDR, IPv6 for a host with ':') and let go, so a port in use is
    one line before 'serving on' (was uvicorn's log lines, exit 3)."""
    import socket

    try:
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((host, port))
    except OSError as e:
        raise InputError(f"--host {host} --port {port}", f"cannot listen there: {e.strerror or e}") from None


def _check_stored_settings(db) -> None:
    """Every study's stored settings pass the settings model (a database written before init checked them may
    hold a bad one, which would make requests fail): else an error naming the study and the key."""
    from sqlalchemy import select

    from annotation_site import studies
    from annotation_site.models import Study

    with db.read() as s:
        for name, config in s.execute(select(Study.name, Study.config)).all():
            try:
                studies.check_settings(config or {})
            except InputError as e:
                raise InputError(f"study {name!r}", f"{e.reason}; fix it with `ltrrie annotate init DB --study "
                                                    f"{name} --set KEY=VALUE`") from None


def _invite(args) -> int:
    from annotation_site import studies

    if args.count < 1 or args.count > 100000:
        raise InputError("--count", "N must be 1..100000")
    db = _db(args)
    tokens = studies.create_invites(db, args.study, args.count)
    base = args.base_url.rstrip("/")
    for t in tokens:
        print(f"{base}/i/{t}")
    if args.platform_links:
        with db.read() as s:
            study = studies.get_study(s, args.study)
            name, entry = study.name, studies.merged_config(study.config)["entry"]
        if entry == "invite":
            print(f"study {name!r} is invite-only: its Prolific and MTurk links would be refused (403), so none "
                  f"are printed; open it to them with `ltrrie annotate init DB --study {name} --set entry=open`",
                  file=sys.stderr)
            return 0
        print(f"Prolific: {base}/s/{name}?PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}&STUDY_ID={{{{%STUDY_ID%}}}}"
              f"&SESSION_ID={{{{%SESSION_ID%}}}}", file=sys.stderr)
        print(f"MTurk (ExternalQuestion): {base}/s/{name}", file=sys.stderr)
    return 0


def _export(args) -> int:
    from annotation_site.export import EXPORT_STATUSES, export_jsonl

    statuses = [x.strip() for x in args.status.split(",") if x.strip()]
    bad = [x for x in statuses if x not in EXPORT_STATUSES]
    if bad or not statuses:
        raise InputError("--status", f"unknown status {bad}; use {', '.join(EXPORT_STATUSES)}")
    db = _db(args)
    n = export_jsonl(db, args.out, args.study, statuses, args.include_gold)
    print(f"wrote {n} annotations to {args.out}", file=sys.stderr)
    if statuses == ["accepted"]:
        from annotation_site.export import pending_count

        pending = pending_count(db, args.study, args.include_gold)
        if pending:
            print(f"{pending} annotations are still pending review (not exported): review them on /admin, or "
                  "export them with --status accepted,pending", file=sys.stderr)
    return 0


def _import(args) -> int:
    from annotation_site.sosci import import_sosci

    db = _db(args)
    report = import_sosci(db, args.file, args.study, args.map, args.first_item_page)
    print(json.dumps(report.to_dict()))
    if report.unfinished:
        print(f"{report.unfinished} unfinished interview(s) not imported (FINISHED != 1): CASE "
              f"{', '.join(report.unfinished_cases[:20])}", file=sys.stderr)
    if report.unknown_columns:
        print(f"warning: columns with no pair in the study (not imported): {', '.join(report.unknown_columns)}",
              file=sys.stderr)
    return 0


def _sosci_kit(args) -> int:
    from annotation_site.sosci import make_kit

    print(json.dumps(make_kit(_db(args), args.out, args.items, args.study)))
    return 0


def _pairs(args) -> int:
    from sqlalchemy import select

    from annotation_site import studies
    from annotation_site.models import Pair

    db = _db(args)
    with db.read() as s:
        study = studies.get_study(s, args.study)
        for seq, pid, gold in s.execute(select(Pair.seq, Pair.pair_id, Pair.is_gold)
                                        .where(Pair.study_id == study.id).order_by(Pair.seq)):
            print(f"{seq}\tBX{seq:02d}_01\t{pid}{chr(9) + 'gold' if gold else ''}")
    return 0
