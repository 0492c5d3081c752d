"""The annotation site: crowd workers write carry instructions for the image pairs of a build.

``ltrrie annotate init|serve|invite|export|import`` drive it (:mod:`ltrrie.cli.annotate`); the web app is
:func:`annotation_site.app.create_app`. Modules: ``db`` (engines, transactions, migrations), ``models`` (tables),
``studies`` (pairs import, study settings), ``queue`` (leases, claims, submissions, reviews), ``qc`` (quality
flags), ``images`` (resized copies), ``export`` and ``sosci`` (files out and in), ``app`` (HTTP)."""
