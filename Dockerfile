# pidpole service image: the API, the workers and the migration step share it.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY pidpole_core ./pidpole_core
COPY services ./services
COPY api ./api
COPY workers ./workers
COPY pidpole ./pidpole
RUN pip install ".[service]" && useradd --create-home --uid 10001 pidpole
USER pidpole
EXPOSE 8000
CMD ["pidpole", "serve", "--host", "0.0.0.0", "--port", "8000"]
