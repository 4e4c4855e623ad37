"""FastAPI service (arrives with the distributed tuning service issue)."""
