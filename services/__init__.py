"""The service layer, shared by the API and the workers: settings, database models and
migrations, the job and study lifecycle, the steps that compute, their dispatch, and the
``pidpole`` command with its service commands (``pidpole.services.cli``)."""
