"""Celery workers: the application and its tasks (``pidpole.workers.celery_app``) and the dispatcher
that sends them (``pidpole.workers.dispatch``)."""
