"""The annotation site: crowd workers write carry instructions for the image pairs of a build.

``ltrrie annotate init|serve|invite|export|import`` drive it (:mod:`ltrrie.cli.annotate`); the web app is
:func:`annotation_site.app.create_app`. Modules: ``db`` (engines, transactions, migrations), ``models`` (tables),
``studies`` (pairs import, study settings), ``queue`` (leases, claims, submissions, reviews), ``qc`` (quality
flags), ``images`` (resized copies), ``export`` and ``sosci`` (files out and in), ``security`` (ids, signed
tokens, admin sessions), ``limits`` (failed-authentication limit).
HTTP: ``app`` (the factory: routers, error handlers, middleware) includes the routers ``routes_api``,
``routes_pages``, ``routes_admin`` and ``routes_docs``; they share ``site`` (per-process state), ``auth`` (who is
asking), ``web`` (pages, error answers, form values), ``views`` (tasks as shown) and never import each other or
``app``; ``middleware`` (security headers, the last-resort 500, the body limit)."""
from ltrrie.core import numba_cache

numba_cache.ensure()  # QC's kernel (qc_kernels) imports on a read-only install with no writable home
