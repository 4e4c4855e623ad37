"""The HTTP service (FastAPI): ``pidpole.api.main.create_app``, routes by resource in
``pidpole.api.routes``."""
