"""Celery workers (arrive with the distributed tuning service issue)."""
