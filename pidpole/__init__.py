"""pidpole's service, installed under one name: :mod:`pidpole.services` (settings, models,
the job lifecycle shared by the API and the workers), :mod:`pidpole.api` (FastAPI) and
:mod:`pidpole.workers` (Celery).

In the repository these are the top-level folders ``services/``, ``api/`` and ``workers/``;
the links in this folder give them their installed names, so that the same imports work in a
checkout and in site-packages and no generic name (``api``, ``services``) is claimed there.
The numerical core is the separate package :mod:`pidpole_core`.
"""
