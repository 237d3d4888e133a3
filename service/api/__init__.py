"""The HTTP API (FastAPI): `create_app(settings)` in `app`; routes by resource in `routes/`."""
