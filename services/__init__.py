"""Application layer shared by the API and the workers: settings, database, orchestration.

Thin until the service lands (see the issue "Distributed tuning service").
"""
